"""Small rclpy helpers of the tools: a short-lived hidden node, waiting for discovery, stopping.

Imported from the tools' ``run`` functions. rclpy is imported by the functions that
use it, so :func:`stop_on_signals` can be installed before the slow rclpy import.
"""
from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that end a tool like Ctrl-C (``kill`` sends SIGTERM)."""
_stop: dict[str, Any] = {"depth": 0, "signal": None}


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
    import os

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


def _on_stop_signal(signum: int, _frame: Any) -> None:
    # only noted here: an exception raised from a signal handler surfaces wherever the main
    # thread happens to be, e.g. inside rclpy's C++ message conversion, which turned a
    # KeyboardInterrupt into "RuntimeError: Unable to convert call argument" (1 Ctrl-C in 30)
    if _stop["signal"] is None:
        _stop["signal"] = signum


def check_stop() -> None:
    """Raise ``KeyboardInterrupt`` if a stop signal was received (every call after it)."""
    if _stop["signal"] is not None:
        raise KeyboardInterrupt(signal.Signals(_stop["signal"]).name)


def sleep(seconds: float, step: float = 0.05) -> None:
    """``time.sleep`` in slices of ``step`` s, calling :func:`check_stop` after each."""
    end = time.monotonic() + max(0.0, seconds)
    while True:
        check_stop()
        left = end - time.monotonic()
        if left <= 0:
            return
        time.sleep(min(step, left))


@contextmanager
def stop_on_signals(keep: bool = False) -> Iterator[None]:
    """Note SIGINT and SIGTERM, whatever their disposition was when the process started.

    A shell runs a background job (``auv topic hz X &`` in a script) with SIGINT ignored,
    and Python keeps it ignored; rclpy's own handler then only shut the context down under
    the running tool (``ExternalShutdownException`` or "context is invalid" tracebacks, exit
    1). Here rclpy never installs its handlers (:func:`tool_node`): the signal is noted,
    and every wait of the tools (:func:`sleep`, :func:`spin_until`, :func:`wait_for_service`)
    calls :func:`check_stop` at least every 0.05 s, which raises ``KeyboardInterrupt`` in
    the tool's own code. The context stays valid for the clean-up; later signals change
    nothing. Nested uses share the state; on exit each restores the handlers it found,
    unless ``keep`` (the handlers stay: a signal while the process exits changes nothing).
    A no-op outside the main thread.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _stop["depth"] == 0:
        _stop["signal"] = None
    saved = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    for signum in STOP_SIGNALS:
        signal.signal(signum, _on_stop_signal)
    _stop["depth"] += 1
    try:
        yield
    finally:
        _stop["depth"] -= 1
        if not keep:
            for signum, handler in saved.items():
                signal.signal(signum, signal.SIG_DFL if handler is None else handler)


def run_stoppable(verb: Callable[[Any], int], args: Any) -> int:
    """``verb(args)`` under :func:`stop_on_signals`; a stop signal ends it with exit code 0.

    A verb that has something to print when stopped (``hz`` statistics, ``list`` topics)
    catches the ``KeyboardInterrupt`` itself; one stopped earlier (while rclpy loads or
    discovery runs) just ends, as a ros2 tool does on Ctrl-C. The handlers stay installed
    afterwards: a signal that comes while the process exits (the verb done, its output
    printed) does not turn the exit code into -2 / -15 (seen with ``topic info``).
    """
    with stop_on_signals(keep=True):
        try:
            return verb(args)
        except KeyboardInterrupt:
            return 0


@contextmanager
def tool_node(verb: str, *, use_sim_time: bool = False, signal_handlers: bool = True) -> Iterator[Node]:
    """rclpy initialised + one hidden node (``_auv_<verb>_<pid>``); shut down on exit.

    rclpy never installs its SIGINT/SIGTERM handlers (they shut the context down under
    the tool). ``signal_handlers=True``: the signals are noted and the tools' waits raise
    ``KeyboardInterrupt`` (:func:`stop_on_signals`). ``False``: nothing is installed, the
    caller's own handlers decide when to stop (the recorder drains its queues first).

    The node has no parameter services and no /rosout publisher, so it stays out of
    ``auv param list`` and adds no topic to ``auv topic list``. While it lives,
    native writes to stdout go to stderr (:func:`native_stdout_to_stderr`).
    """
    from contextlib import nullcontext

    with stop_on_signals() if signal_handlers else nullcontext(), native_stdout_to_stderr():
        with _tool_node(verb, use_sim_time=use_sim_time) as node:
            yield node


@contextmanager
def _tool_node(verb: str, *, use_sim_time: bool = False) -> Iterator[Node]:
    import os

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=[sys.argv[0] if sys.argv else "auv"], signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        overrides = []
        if use_sim_time:
            from rclpy.parameter import Parameter
            overrides = [Parameter("use_sim_time", Parameter.Type.BOOL, True)]
        node = rclpy.create_node(f"_auv_{verb}_{os.getpid()}", start_parameter_services=False,
                                 enable_rosout=False, parameter_overrides=overrides)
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
                return topic_types(node).get(topic, types), node.get_publishers_info_by_topic(topic)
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


def spin_until(node: Node, done: Callable[[], bool], timeout: float | None = None,
               period: float = 0.05) -> bool:
    """Spin ``node`` until ``done()`` is true (True) or ``timeout`` s passed (False).

    Waits at most ``period`` s at a time and calls :func:`check_stop` before each wait,
    so a stop signal raises ``KeyboardInterrupt`` within ``period``. A context shut down
    from outside raises it too (the tool stops as on Ctrl-C).
    """
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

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
