"""Small rclpy helpers of the tools: a short-lived hidden node, waiting for discovery.

Stopping on SIGINT / SIGTERM is :mod:`auv_bringup.tools.stopping` (no rclpy), re-exported
here; the ``auv`` command installs it before it imports a tool and rclpy (:mod:`auv_bringup.cli`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

# run_stoppable and STOP_SIGNALS re-exported: the tools import their helpers from here
from auv_bringup.tools.stopping import STOP_SIGNALS as STOP_SIGNALS
from auv_bringup.tools.stopping import check_stop, sleep, stop_on_signals
from auv_bringup.tools.stopping import run_stoppable as run_stoppable


def full_name(name: str) -> str:
    """``'auv/odometry'`` → ``'/auv/odometry'`` (names are relative to the root namespace)."""
    name = name.strip()
    return name if name.startswith("/") else "/" + name


@contextmanager
def native_stdout_to_stderr() -> Iterator[None]:
    """Send what native code writes on file descriptor 1 to stderr, keep ``print`` on stdout.

    Fast DDS logs its errors (e.g. "RTPS_TRANSPORT_SHM Error ... open_and_lock_file
    failed", after a crashed process left a lock in /dev/shm) on stdout, which would
    break ``auv topic echo | ...`` and YAML parsing of the output.
    """
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield  # not a real file (e.g. captured): nothing to protect
        return
    if fd != 1:
        yield
        return
    saved = os.dup(1)
    os.dup2(2, 1)
    old = sys.stdout
    sys.stdout = os.fdopen(os.dup(saved), "w", buffering=1)
    try:
        yield
    finally:
        try:
            sys.stdout.flush()
            sys.stdout.close()
        finally:
            sys.stdout = old
            os.dup2(saved, 1)
            os.close(saved)


@contextmanager
def tool_node(
    verb: str, *, use_sim_time: bool = False, signal_handlers: bool = True
) -> Iterator[Node]:
    """rclpy initialised + one hidden node (``_auv_<verb>_<pid>``); shut down on exit.

    rclpy never installs its SIGINT/SIGTERM handlers (they shut the context down under
    the tool). ``signal_handlers=True``: the signals are noted and the tools' waits raise
    ``KeyboardInterrupt`` (:func:`stop_on_signals`). ``False``: nothing is installed, the
    caller's own handlers decide when to stop (the recorder drains its queues first).

    The node has no parameter services and no /rosout publisher, so it stays out of
    ``auv param list`` and adds no topic to ``auv topic list``. While it lives,
    native writes to stdout go to stderr (:func:`native_stdout_to_stderr`).
    """
    with stop_on_signals() if signal_handlers else nullcontext(), native_stdout_to_stderr():
        with _tool_node(verb, use_sim_time=use_sim_time) as node:
            yield node


@contextmanager
def _tool_node(verb: str, *, use_sim_time: bool = False) -> Iterator[Node]:
    rclpy.init(
        args=[sys.argv[0] if sys.argv else "auv"], signal_handler_options=SignalHandlerOptions.NO
    )
    node = None
    try:
        overrides = []
        if use_sim_time:
            overrides = [Parameter("use_sim_time", Parameter.Type.BOOL, True)]
        node = rclpy.create_node(
            f"_auv_{verb}_{os.getpid()}",
            start_parameter_services=False,
            enable_rosout=False,
            parameter_overrides=overrides,
        )
        yield node
    finally:
        try:
            if node is not None:
                try:
                    node.destroy_node()
                except Exception:  # noqa: BLE001 - the context may be shut down already
                    pass
        finally:
            rclpy.try_shutdown()


def topic_types(node: Node) -> dict[str, list[str]]:
    """{topic name: [type strings]} as the graph currently knows it."""
    return {name: list(types) for name, types in node.get_topic_names_and_types()}


def wait_for_publishers(node: Node, topic: str, timeout: float) -> tuple[list[str], list[Any]]:
    """Wait up to ``timeout`` s until ``topic`` has a publisher; return (types, publisher infos).

    Returns ``([], [])`` if the topic never appeared.
    """
    deadline = time.monotonic() + timeout
    while True:
        types = topic_types(node).get(topic, [])
        if types:
            pubs = node.get_publishers_info_by_topic(topic)
            if pubs:
                # give discovery a moment to report every publisher of the topic
                sleep(0.1)
                return topic_types(node).get(topic, types), node.get_publishers_info_by_topic(
                    topic
                )
        if time.monotonic() >= deadline:
            return types, []
        sleep(0.05)


def wait_for_service(client: Any, timeout: float) -> bool:
    """``client.wait_for_service`` that checks for a stop signal every 0.05 s (rclpy sleeps 0.25 s)."""
    deadline = time.monotonic() + timeout
    while not client.service_is_ready():
        if time.monotonic() >= deadline:
            return False
        sleep(0.05)
    return True


def spin_until(
    node: Node, done: Callable[[], bool], timeout: float | None = None, period: float = 0.05
) -> bool:
    """Spin ``node`` until ``done()`` is true (True) or ``timeout`` s passed (False).

    Waits at most ``period`` s at a time and calls :func:`check_stop` before each wait,
    so a stop signal raises ``KeyboardInterrupt`` within ``period``. A context shut down
    from outside raises it too (the tool stops as on Ctrl-C).
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = None if timeout is None else time.monotonic() + timeout
    try:
        while not done():
            check_stop()
            if deadline is not None and time.monotonic() >= deadline:
                return False
            try:
                executor.spin_once(timeout_sec=period)
            except ExternalShutdownException:
                raise KeyboardInterrupt("context shut down") from None
        return True
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
