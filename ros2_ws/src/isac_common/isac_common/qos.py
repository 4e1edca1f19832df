"""rclpy QoS profiles of the kinds in :mod:`isac_common.topics` (the one place they are built)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .topics import BEST_EFFORT, BY_NAME, LATCHED, RELIABLE, STREAM_DEPTH

LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
STREAM_QOS = QoSProfile(depth=STREAM_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
# The visualizer's latched scenes (/isac/markers): a writer history of SCENE_DEPTH, so that a
# reader that is behind (a recorder on a loaded machine) still gets every scene -- a reliable
# KEEP_LAST writer drops a sample not yet acknowledged once it is SCENE_DEPTH samples old.  A late
# joiner (RViz) receives the last SCENE_DEPTH scenes and shows the newest.
SCENE_DEPTH = 50
SCENE_QOS = QoSProfile(depth=SCENE_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)

# A reader of a reliable stream that wants the newest sample, not a backlog: KEEP_LAST 1 on the
# reader (the writer keeps its STREAM_QOS; compatible).  The planner's odometry and control (its
# disturbance observer and replan trigger): at the plant's 200 samples/s (real_time_factor 2, two
# topics) on a loaded machine the planner fell behind -- 650 of 1001 odometry samples processed when
# the flight ended, the estimate 3.5 s of plan time late; a skipped sample only lengthens the
# observer's step.
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)

_BY_KIND = {LATCHED: LATCHED_QOS, RELIABLE: STREAM_QOS, BEST_EFFORT: CLOCK_QOS}


def qos_of_kind(kind: str) -> QoSProfile:
    """The profile of a QoS kind ('latched', 'reliable', 'best_effort')."""
    return _BY_KIND[kind]


def qos_for(topic: str) -> QoSProfile:
    """The contract QoS of a mission topic (KeyError for a topic outside the contract)."""
    return _BY_KIND[BY_NAME[topic].kind]


def reader_qos(kind: str, depth: int) -> QoSProfile:
    """A recording reader of a topic of QoS kind ``kind``: the kind's reliability and durability with a
    history of ``depth`` for every kind, latched too (a latched topic's burst -- scenes, plan
    revisions -- would overwrite samples in a reader history of 1 while the executor is busy)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if kind == BEST_EFFORT else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if kind == LATCHED else DurabilityPolicy.VOLATILE)
