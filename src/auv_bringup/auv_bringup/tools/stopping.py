"""Stopping a tool on SIGINT / SIGTERM: the signal is noted, the tool's waits raise ``KeyboardInterrupt``.

No rclpy here: :mod:`auv_bringup.cli` installs :func:`stop_on_signals` before it imports
a tool's module (and with it rclpy, 1-3 s), so a Ctrl-C during start-up ends the tool
cleanly; the tools' waits (:func:`sleep`, and :mod:`auv_bringup.tools.rosutil`'s
``spin_until`` / ``wait_for_service``) call :func:`check_stop`.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that end a tool like Ctrl-C (``kill`` sends SIGTERM)."""
_stop: dict[str, Any] = {"depth": 0, "signal": None}


def _on_stop_signal(signum: int, _frame: Any) -> None:
    # only noted here: an exception raised from a signal handler surfaces wherever the main
    # thread happens to be, e.g. inside rclpy's C++ message conversion, which turns a
    # KeyboardInterrupt into "RuntimeError: Unable to convert call argument"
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
    printed) does not turn the exit code into -2 / -15.
    """
    with stop_on_signals(keep=True):
        try:
            return verb(args)
        except KeyboardInterrupt:
            return 0


def stop_requested() -> bool:
    """True once a stop signal was received under :func:`stop_on_signals`."""
    return _stop["signal"] is not None
