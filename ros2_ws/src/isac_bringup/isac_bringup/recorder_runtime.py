"""The recorder's process around its node (isac_bringup.recorder_node): signals, the parent watch,
the bag's with-block, the shutdown drain, the summary line and the exit code.

Stopping: SIGINT, SIGTERM and SIGHUP make the spin loop return and the bag is closed
normally (metadata.yaml, MCAP summary). So does the death of the parent process (Linux
PR_SET_PDEATHSIG, plus a parent-pid check) and the end of the ROS context. Other nodes
crashing is harmless: their topics simply go quiet. A SIGKILL of the recorder leaves the
flushed part only (at most ``flush_period_s`` of data lost): a storage file without
metadata.yaml (MCAP: no summary or footer), which readers refuse; rebuild it with
``./isac exec python -m isac_analysis.bag_io repair BAG``.

At the end it logs the count of every topic and prints one summary line to stdout. If
nothing was recorded the bag directory is removed and the exit code is 1; exit 2 is a
bad parameter (e.g. an existing ``output``).
"""
from __future__ import annotations

import os
import shlex
import shutil
import signal
import sys
from typing import Any, Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from isac_analysis.bag_io import BagError, BagWriter
from .lifeline import StopFlag, die_with_parent
from isac_analysis.provenance import bag_provenance
from .recorder import drain, summary_line


def run_recorder(factory: Callable[[], Any], args: list[str] | None = None) -> int:
    """Run the recorder node ``factory()`` makes until a stop; the exit code: 0 on a clean stop, 1 when
    nothing was recorded (or the recording failed), 2 for a bad parameter."""
    stop = StopFlag()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop)
    die_with_parent(signal.SIGTERM)   # replaces the SIGKILL a mission arms for its nodes: the bag is closed
    parent = os.getppid()
    # Our own handlers: rclpy's would shut the context down under the spin loop and we
    # want to close the bag inside its with-block first.
    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.NO)
    node = factory()
    cfg, log, code = node.cfg, node.get_logger(), 0
    try:
        cfg.validate()
        metadata, attachments = bag_provenance(cfg.provenance_file, node.namespace, shlex.join(sys.argv))
        writer = BagWriter(cfg.output, cfg.storage, metadata=metadata, attachments=attachments)
    except (BagError, ValueError) as exc:
        log.error(str(exc))
        print(f'recorder: error: {exc}', file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    with writer:
        try:
            node.start(writer)
            log.info(f'recorder ready: recording {len(node.recorder.plans)} topics into {cfg.output} ({cfg.storage})')
            while not stop.reason and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
                if os.getppid() != parent:
                    stop.reason = 'parent exited'
            drain(lambda: executor.spin_once(timeout_sec=0.02),
                  lambda: sum(node.recorder.counts.values()) if node.recorder else 0, rclpy.ok)
        except Exception as exc:  # noqa: BLE001 - keep the bag: leave the with-block normally
            log.error(f'recorder failed: {type(exc).__name__}: {exc}; closing the bag')
            code = 1
        counts = node.recorder.counts if node.recorder else {}
        log.info(f'stopping ({stop.reason or "context shut down"}); messages per topic:')
        for topic, n in counts.items():
            log.info(f'  {topic}: {n}')
    # The with-block closed the bag (metadata.yaml + MCAP summary) at this point; an empty bag must
    # not look like a recording.
    kept = sum(counts.values()) > 0
    if not kept:
        shutil.rmtree(cfg.output, ignore_errors=True)
        log.error(f'no messages recorded; removed {cfg.output}')
        code = code or 1
    print(summary_line(counts, cfg.output, cfg.storage, kept), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return code

