"""Compare two mission bags topic by topic: are the payloads what the product computed, the same?

    python tools/bag_identity.py BAG_A BAG_B        (exit 0: every topic identical, 1: not)

Per topic it prints one of
  identical          the raw CDR payloads are the same, message for message, in order
  identical*         the same once the wall-clock fields below are masked (the raw bytes differ)
  different          what differs (count, or the first differing message and field)

Masked (they read the wall clock, so two runs of one commit differ in them too):
  * every ``builtin_interfaces/Time`` stamp of 10^9 s or later (1 Jan 2001 on): a stamp from the
    wall clock (the planner's plan and status stamps, the scenario's), where sim-time stamps
    start at 1.0 s (isac_common.simtime);
  * ``isac_msgs/msg/PlannerStatus``: ``elapsed_s`` and ``replan_latency_s`` (wall seconds) and,
    in ``message``, numbers followed by `` s`` (the elapsed time in the final progress text);
  * ``isac_msgs/msg/SlotBeamforming.solve_time_s`` (the beamformer's wall seconds; also inside
    ``BeamformingSchedule.slots``);
  * ``isac_msgs/msg/FlightStatus.message``: the ``wall N s`` of the completion text.
/clock is compared like every other topic (it is best effort: a dropped sample shows as a count).
Compared but not counted in the verdict: ``/isac/markers``, the visualizer's scenes, which draw the
user rates and attitude of the scene's stamp or, when those have not arrived yet, the latest
received (isac_bringup.scene_inputs._match): their text and colours depend on the arrival order of three
topics, so two runs of one commit differ there (seen: 19 of 23 scenes, user-rate labels); and
``/uav/disturbance_estimate``, the planner's disturbance observer, which takes the odometry samples
that reach it (latest-value QoS: under load it skips some) and publishes every 10th it took: two runs
of d063170 gave 18 and 15 estimates (quick P1), 13 and 26 (quick P2) with every other topic equal.
The raw comparison is tests/helpers/bag_compare.read_bag (one reader of bags in the repository).
A bag recorded under a namespace (``isac mission --namespace``) is compared by the names its topics
have inside it: ``/uav1/uav/odometry`` against another bag's ``/uav/odometry``.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests' / 'helpers'))
from bag_compare import read_bag  # noqa: E402

WALL_EPOCH_S = 10 ** 9
_SECONDS = re.compile(r'\d+(\.\d+)? s\b')
_WALL = re.compile(r'wall \d+(\.\d+)? s')
ARRIVAL_DEPENDENT = {'/isac/markers', '/uav/disturbance_estimate'}
MASKED_FIELDS = {
    'isac_msgs/msg/PlannerStatus': ('elapsed_s', 'replan_latency_s'),
    'isac_msgs/msg/SlotBeamforming': ('solve_time_s',),
}


def _plain(obj, msgtype: str = ''):
    """A deserialized message as nested tuples of (field, value), wall-clock parts masked."""
    t = getattr(obj, '__msgtype__', None)
    if t is not None:
        if t == 'builtin_interfaces/msg/Time' and obj.sec >= WALL_EPOCH_S:
            return ('<wall-clock stamp>',)
        out = []
        for name in obj.__dataclass_fields__:
            if name == '__msgtype__':
                continue
            v = getattr(obj, name)
            if name in MASKED_FIELDS.get(t, ()):
                v = '<wall seconds>'
            elif name == 'message' and t == 'isac_msgs/msg/PlannerStatus':
                v = _SECONDS.sub('<N s>', v)
            elif name == 'message' and t == 'isac_msgs/msg/FlightStatus':
                v = _WALL.sub('wall <N> s', v)
            out.append((name, _plain(v)))
        return tuple(out)
    if isinstance(obj, np.ndarray):
        return ('<array>', obj.dtype.str, obj.shape, obj.tobytes())
    if isinstance(obj, (list, tuple)):
        return tuple(_plain(v) for v in obj)
    if isinstance(obj, float) and obj != obj:
        return '<nan>'                     # NaN == NaN here: a NaN field is the same value
    return obj


def _first_field_diff(a, b, path: str = '') -> str:
    if isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b):
        for x, y in zip(a, b):
            if x != y:
                if (isinstance(x, tuple) and len(x) == 2 and isinstance(x[0], str)
                        and isinstance(y, tuple) and len(y) == 2 and x[0] == y[0]):
                    return _first_field_diff(x[1], y[1], f'{path}.{x[0]}')
                return _first_field_diff(x, y, path)
    return path or '(message)'


def masked(bag: Path) -> dict[str, list]:
    """topic -> the masked messages of ``bag``, in order."""
    from rosbags.highlevel import AnyReader
    out: dict[str, list] = {}
    with AnyReader([Path(bag)]) as reader:
        for c in reader.connections:
            out.setdefault(c.topic, [])
        for conn, _t, raw in reader.messages():
            out[conn.topic].append(_plain(reader.deserialize(raw, conn.msgtype)))
    return out


def _aside(bag: Path, by_topic: dict) -> dict:
    """``by_topic`` keyed by the names the bag's graph would have at '/': a bag recorded under a
    namespace (its provenance ``namespace``; isac mission --namespace) compares with the same
    mission flown at '/', the namespace aside."""
    from isac_analysis.provenance import bag_namespace
    from isac_common.topics import qualified, relative
    ns = bag_namespace(Path(bag))
    out = {}
    for topic, v in by_topic.items():
        inside = relative(topic, ns)
        out[qualified(inside) if inside is not None else topic] = v
    return out


def compare(a: Path, b: Path) -> dict[str, str]:
    """topic -> verdict line (see the module docstring); the topics named as at '/', whatever
    namespace each bag was recorded in."""
    (ta, ra, _), (tb, rb, _) = read_bag(a), read_bag(b)
    ta, ra, tb, rb = _aside(a, ta), _aside(a, ra), _aside(b, tb), _aside(b, rb)
    ma, mb = _aside(a, masked(a)), _aside(b, masked(b))
    verdict = {}
    for topic in sorted(set(ta) | set(tb)):
        if topic not in ta or topic not in tb:
            verdict[topic] = f'different: only in {"A" if topic in ta else "B"}'
        elif ta[topic] != tb[topic]:
            verdict[topic] = f'different: type {ta[topic]} != {tb[topic]}'
        elif len(ra[topic]) != len(rb[topic]):
            verdict[topic] = f'different: count {len(ra[topic])} != {len(rb[topic])}'
        elif ra[topic] == rb[topic]:
            verdict[topic] = f'identical ({len(ra[topic])} messages)'
        elif ma[topic] == mb[topic]:
            n = sum(x != y for x, y in zip(ra[topic], rb[topic]))
            verdict[topic] = (f'identical* ({len(ra[topic])} messages; {n} differ in wall-clock fields only)')
        else:
            bad = [i for i, (x, y) in enumerate(zip(ma[topic], mb[topic])) if x != y]
            verdict[topic] = (f'different: {len(bad)} of {len(ma[topic])} messages (first #{bad[0]}, field '
                              f'{_first_field_diff(ma[topic][bad[0]], mb[topic][bad[0]])})')
    return verdict


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print('usage: bag_identity.py BAG_A BAG_B', file=sys.stderr)
        return 2
    verdict = compare(Path(argv[0]), Path(argv[1]))
    width = max(map(len, verdict))
    for topic, v in verdict.items():
        print(f'{topic:<{width}}  {v}')
    bad = [t for t, v in verdict.items() if not v.startswith('identical') and t not in ARRIVAL_DEPENDENT]
    noted = [t for t in verdict if t in ARRIVAL_DEPENDENT]
    note = f' ({", ".join(noted)}: arrival-order dependent, not counted)' if noted else ''
    print('bags: identical payloads on every topic (* wall-clock fields masked)' + note if not bad
          else 'bags: DIFFERENT on ' + ', '.join(bad) + note)
    same = not bad
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
