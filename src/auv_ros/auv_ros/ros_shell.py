"""Small rclpy helpers shared by the three nodes: diagnostics, descriptors, main idiom."""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rcl_interfaces.srv import ListParameters

# rclpy 7.1 re-exports its C extension's RCLError (a RuntimeError) from this module only
from rclpy.action.server import RCLError
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future

from auv_ros.contract import DIAGNOSTICS_TOPIC
from auv_ros.publishing import is_heard, send
from auv_ros.qos import DIAGNOSTICS_QOS

LEVELS = {
    "OK": DiagnosticStatus.OK,
    "WARN": DiagnosticStatus.WARN,
    "ERROR": DiagnosticStatus.ERROR,
    "STALE": DiagnosticStatus.STALE,
}


def set_result(reason: str | None) -> SetParametersResult:
    """``successful=False`` with ``reason`` if given, else success."""
    if reason:
        return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


class Diagnostics:
    """Publishes one DiagnosticStatus for a node at 1 Hz and on every change of level/message.

    Only while a subscription matches /diagnostics (:func:`auv_ros.publishing.is_heard`);
    the level changes are logged either way.

    Parameters
    ----------
    node : Node
        The owning node; its name becomes the status name, ``hardware_id`` is given.
    hardware_id : str
        What the status is about (``"auv"``, ``"cage"``).
    """

    def __init__(self, node: Node, hardware_id: str) -> None:
        self._node = node
        self._hardware_id = hardware_id
        self._publisher = node.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS
        )
        self._level = "OK"
        self._message = "starting"
        self._values: dict[str, str] = {}
        self._timer = node.create_timer(1.0, self.publish)

    def update(self, level: str, message: str, values: Mapping[str, Any] | None = None) -> None:
        """Set the status; publish at once if the level or message changed."""
        changed = (level, message) != (self._level, self._message)
        self._level, self._message = level, message
        if values is not None:
            self._values = {k: _format(v) for k, v in values.items()}
        if changed:
            text = f"diagnostic {level}: {message}"
            logger = self._node.get_logger()
            if level == "OK":  # one call site per severity: rclpy forbids mixing them
                logger.info(text)
            elif level == "WARN":
                logger.warning(text)
            else:
                logger.error(text)
            self.publish()

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Replace the key figures sent with the next publication."""
        self._values = {k: _format(v) for k, v in values.items()}

    @property
    def level(self) -> str:
        """Current level: OK, WARN, ERROR or STALE."""
        return self._level

    def publish(self) -> None:
        """Publish the current status now, if anyone subscribes to /diagnostics."""
        if not is_heard(self._publisher):
            return
        status = DiagnosticStatus(
            level=LEVELS[self._level],
            name=self._node.get_name(),
            message=self._message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in self._values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        send(self._publisher, array)


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


FLUSH_TIMEOUT = 5.0
"""Longest wait, s, for the readers to acknowledge the last messages when a node finishes."""


def flush_publishers(nodes: Sequence[Node], timeout: float = FLUSH_TIMEOUT) -> bool:
    """Wait until every reliable reader has acknowledged every message of ``nodes``' publishers.

    A reader that fell behind (a bag recorder of a fast lockstep run) gets the samples it
    missed re-sent by the writer, but only while the writer exists, so a node that finishes
    waits here before it is destroyed. Returns False if ``timeout`` (s, over all
    publishers) ran out first.
    """
    deadline = time.monotonic() + timeout
    for node in nodes:
        for publisher in list(node.publishers):
            left = deadline - time.monotonic()
            if left <= 0 or not publisher.wait_for_all_acked(
                Duration(nanoseconds=int(left * 1e9))
            ):
                return False
    return True


def check_overrides_declared(node: Node) -> None:
    """Raise ValueError if a parameter given to ``node`` (``-p``, ``--params-file``) is one it does not declare.

    Stock ROS 2 ignores such a value silently, so a misspelt ``-p depth_autopilot.plane_limt:=0.3``
    would run with the default limit; here it stops the node at start, naming the parameter.
    """
    # rclpy 7.1 has no public accessor for the overrides rcl resolved for this node (the
    # -p values and parameter-file entries): Node keeps them only in _parameter_overrides
    unknown = sorted(name for name in node._parameter_overrides if not node.has_parameter(name))
    if unknown:
        declared = node.list_parameters([], ListParameters.Request.DEPTH_RECURSIVE).names
        raise ValueError(
            f"node '{node.get_name()}' has no parameter {', '.join(repr(n) for n in unknown)} "
            f"(given by -p or a parameter file; misspelt?); its parameters: {sorted(declared)}"
        )


def spin_node(
    factory: Callable[[], Node], args: list[str] | None = None, executor_kind: str = "single"
) -> int:
    """Init rclpy, build the node, spin it, shut down cleanly (the ros2/demos idiom).

    Returns the process exit code: 0 on Ctrl-C / SIGTERM or when the node sets its
    ``finished`` attribute, 1 if the node failed to start (bad configuration).
    """
    return spin_nodes([("", factory)], args, executor_kind)


def spin_nodes(
    factories: Sequence[tuple[str, Callable[[], Node]]],
    args: list[str] | None = None,
    executor_kind: str = "single",
) -> int:
    """:func:`spin_node` for several nodes in one process and one executor (composition).

    Parameters
    ----------
    factories : sequence of (name, factory)
        Built in order; ``name`` prefixes a construction error (empty: no prefix).
    args : list of str, optional
        Process arguments for ``rclpy.init`` (global ROS arguments).
    executor_kind : str
        ``"events"`` (rclpy's EventsExecutor) or ``"single"``; env ``AUV_EXECUTOR`` overrides.

    Returns
    -------
    int
        0 on Ctrl-C / SIGTERM or when any node sets its ``finished`` attribute (a lockstep
        plant at ``end_time``), 1 if a node failed to start (the nodes built so far are
        destroyed).
    """
    executor_kind = os.environ.get("AUV_EXECUTOR", executor_kind)
    # Our own SIGINT/SIGTERM handlers, not rclpy's: rclpy's shut the context down at once,
    # under a running callback, whose next publish then raises "publisher's context is
    # invalid" out of the executor. Ours only ask the loop below to stop between two spins.
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop_requests: list[int] = []
    handlers = {
        s: signal.signal(s, lambda signum, _frame: stop_requests.append(signum))
        for s in (signal.SIGINT, signal.SIGTERM)
    }
    nodes: list[Node] = []
    code = 0
    name = ""
    try:
        for name, factory in factories:
            try:
                nodes.append(factory())
            except (ParameterException, RCLError) as exc:  # a --ros-args value the node rejects
                raise ValueError(str(exc)) from None
            check_overrides_declared(nodes[-1])
        name = ""
        if executor_kind == "events":
            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        if os.environ.get("AUV_GC_FREEZE", "1") != "0":
            # Everything built so far (modules, the node, its designs) lives for the whole
            # process: move it out of the collector's sight, so a full collection scans only
            # what the loop allocates (no tens-of-ms pauses in the control loop).
            gc.collect()
            gc.freeze()
        # Bounded spins in a loop, not spin(): rclpy 7.1's EventsExecutor.spin() does not
        # return on SIGINT/SIGTERM (docs/interfaces.md, "Time"). Each call handles every
        # event of up to 0.1 s inside the executor (C++ for the EventsExecutor), not one
        # event per Python iteration as spin_once() does; the future never completes.
        never = Future()
        while (
            not stop_requests
            and rclpy.ok()
            and not any(getattr(node, "finished", False) for node in nodes)
        ):
            executor.spin_until_future_complete(never, timeout_sec=0.1)
        if not stop_requests and rclpy.ok():
            flush_publishers(
                nodes
            )  # a node finished (the lockstep plant at end_time): deliver what is in flight
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:  # configuration errors: say what was wrong, exit non-zero
        print(f"error: {name + ': ' if name else ''}{exc}", file=sys.stderr)
        code = 1
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    return code
