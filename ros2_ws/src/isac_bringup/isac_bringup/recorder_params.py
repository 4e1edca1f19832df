"""The recorder node's parameters (names, defaults, descriptions: one home) and their checks
(:meth:`RecorderSettings.validate`).  No rclpy: the node declares :func:`parameters` with
isac_common.node_runtime.declare.

    output (string, required): bag directory; must not exist yet.
    storage: ``mcap`` (default) or ``sqlite3``.
    topics: topics to record (default: the contract table of isac_common.topics). A relative
        name is resolved in the node's namespace (``-r __ns:=/uav1``: ``/uav1/isac/scenario``),
        as the bag then names it.
        Table topics are subscribed at start with the contract's type and QoS; other names
        are subscribed once discovery sees their type.
    include_regex: also record any discovered topic of the node's namespace whose name there
        (``/isac/x`` for ``/uav1/isac/x`` in ``/uav1``) matches it (default ``^/(isac|uav)/``;
        empty string turns it off).
    discovery_period_s: how often the graph is polled for new topics.
    flush_period_s: how often the bag is made durable on disk.
    queue_depth: history depth of every subscription (latched ones too).
    max_message_bytes: larger messages are dropped (limit; logged once per topic).
    max_topics: at most this many topics are recorded (limit: a graph that creates topics
        without end cannot make the recorder subscribe without end).
    check_messages: drop messages whose bytes do not deserialize as the topic's type
        (default true: a hostile publisher's garbage would make the bag unreadable).
    provenance (string): a provenance request file (``isac mission`` writes OUT/provenance.yaml:
        the record and the files to attach; :mod:`isac_analysis.provenance`). Default '': the
        recorder's own record (commit, dirty flag, command line, package versions). Stored as
        the MCAP metadata record ``isac.provenance`` and attachments (sqlite3: files beside the
        .db3, named in metadata.yaml) and in metadata.yaml's ``custom_data``.
    check_content: also drop mission messages that fail their validator
        (isac_common.validation: NaN odometry, beams of the wrong size or with NaN,
        unflyable plans), so the bag stays analysable (default true).
    use_sim_time (ROS's own): stamp messages with the node's ROS clock (sim time from ``/clock``)
        instead of their reception time (isac_bringup.recorder.LogTimes).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from isac_common import topics
from isac_common.params import Param

from isac_analysis.bag_io import STORAGES, BagError
from .recorder import DEFAULT_INCLUDE_REGEX


def parameters() -> tuple[Param, ...]:
    """The recorder's parameters, in declaration order."""
    return (
        Param('output', '', 'bag directory (must not exist)', read_only=True),
        Param('storage', 'mcap', 'mcap or sqlite3', read_only=True),
        Param('topics', [t.name for t in topics.MISSION_TOPICS],
              'topics to record (relative names: in the node namespace)', read_only=True),
        Param('include_regex', DEFAULT_INCLUDE_REGEX, 'also record discovered topics matching this', read_only=True),
        Param('discovery_period_s', 0.5, 'graph poll period [s]'),
        Param('flush_period_s', 1.0, 'bag flush period [s]'),
        Param('queue_depth', 1000, 'history depth of every subscription'),
        Param('max_message_bytes', 64 * 1024 * 1024, 'limit: larger messages are dropped (logged once per topic)',
              read_only=True),
        Param('max_topics', 256, 'limit: topics recorded at most (further topics are not subscribed)', read_only=True),
        Param('check_messages', True, 'drop messages whose bytes do not deserialize as the topic type', read_only=True),
        Param('check_content', True,
              'drop mission messages that fail their validator (NaN, wrong sizes, unflyable plans)', read_only=True),
        Param('provenance', '', "provenance request file (record + files to attach); '': the recorder's own record",
              read_only=True),
    )


@dataclass(frozen=True)
class RecorderSettings:
    provenance_file: str
    output: Optional[Path]
    storage: str
    topics: list
    include_regex: str
    depth: int
    flush_period: float
    discovery_period: float
    use_sim_time: bool
    max_bytes: int
    max_topics: int
    check_messages: bool
    check_content: bool

    @classmethod
    def from_params(cls, pv: Callable[[str], Any]) -> 'RecorderSettings':
        return cls(provenance_file=str(pv('provenance')), output=Path(pv('output')) if pv('output') else None,
                   storage=str(pv('storage')), topics=list(pv('topics')), include_regex=str(pv('include_regex')),
                   depth=int(pv('queue_depth')), flush_period=float(pv('flush_period_s')),
                   discovery_period=float(pv('discovery_period_s')), use_sim_time=bool(pv('use_sim_time')),
                   max_bytes=int(pv('max_message_bytes')), max_topics=int(pv('max_topics')),
                   check_messages=bool(pv('check_messages')), check_content=bool(pv('check_content')))

    def validate(self) -> None:
        """Raise BagError (a one-line message) for parameters we cannot record with."""
        if self.output is None:
            raise BagError('parameter output (bag directory) is required: -p output:=DIR')
        if self.storage not in STORAGES:
            raise BagError(f'parameter storage is {self.storage!r}; use one of {", ".join(STORAGES)}')
        if self.flush_period <= 0 or self.discovery_period <= 0 or self.depth < 1:
            raise BagError('flush_period_s, discovery_period_s and queue_depth must be positive')
        if self.max_bytes < 1 or self.max_topics < 1:
            raise BagError('max_message_bytes and max_topics must be positive')
