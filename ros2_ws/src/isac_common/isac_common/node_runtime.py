"""What every mission node shares: the ``main`` loop (rclpy.init with ``sys.argv`` so
``--ros-args`` works, spin, clean exit 0 on SIGINT/SIGTERM, teardown) and :func:`declare` (a
parameter table of isac_common.params with its descriptors).  ``LATCHED_QOS`` is re-exported from
:mod:`isac_common.qos` for the nodes' convenience."""
from __future__ import annotations

import sys
from typing import Any, Callable, Iterable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.exceptions import ParameterException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy_impl
from rclpy.node import Node

from .params import Param
from .qos import LATCHED_QOS

__all__ = ['LATCHED_QOS', 'declare', 'run_node']

RCLError = _rclpy_impl.RCLError


def run_node(factory: Callable[[], Node], threads: int = 1, args: Optional[list[str]] = None) -> None:
    """Create the node and spin it (a multi-threaded executor when ``threads`` > 1, for nodes
    whose callbacks run long or wait on service calls); on exit call the node's
    ``on_shutdown()`` if it has one, destroy it and shut rclpy down."""
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM shut the context down (rclpy's signal handler) between the executor's
        # ok() check and its wait set's creation: "failed to initialize wait set: the given
        # context is not valid" (a loaded fresh-clone run saw it). A clean stop, not an error.
        if rclpy.ok():
            raise
    except ParameterException as exc:   # e.g. -p workers:=abc: one line, not a traceback
        name = getattr(node, 'get_name', lambda: 'node')() if node is not None else 'node'
        raise SystemExit(f'{name}: error: bad parameter: {exc}') from None
    finally:
        if node is not None:
            if hasattr(node, 'on_shutdown'):
                node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()


def declare(node: Node, params: Iterable[Param]) -> Callable[[str], Any]:
    """Declare every parameter of a table (isac_common.params) with its descriptor; returns the
    node's getter ``name -> value``."""
    from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
    for p in params:
        extra = ({'integer_range': [IntegerRange(from_value=p.int_range[0], to_value=p.int_range[1], step=1)]}
                 if p.int_range else {})
        node.declare_parameter(p.name, p.default, ParameterDescriptor(description=p.description,
                                                                      read_only=p.read_only, **extra))
    return lambda name: node.get_parameter(name).value


def await_readers(node: Node, publisher: Any, names: Iterable[str], timeout_s: float) -> list[str]:
    """Wait (bounded by ``timeout_s``) until the nodes ``names`` (plain node names) of this node's namespace read
    ``publisher``'s topic and the writer has matched at least that many readers; returns the names
    still missing (empty: all matched).  Why: a reliable volatile writer delivers only to readers it
    has matched, so a sample published while a recorder's reader is still being discovered (seconds
    on a loaded machine) never reaches the bag.  Matched on the writer's side suffices: its reliable
    history then keeps the sample for that reader until acknowledged."""
    import time
    wanted = set(names)
    deadline = time.monotonic() + timeout_s
    while True:
        infos = node.get_subscriptions_info_by_topic(publisher.topic_name)
        present = {i.node_name for i in infos if i.node_namespace == node.get_namespace()}
        missing = sorted(wanted - present)
        if not missing and publisher.get_subscription_count() >= len(wanted):
            return []
        if time.monotonic() >= deadline:
            return missing or sorted(wanted)
        time.sleep(0.05)
