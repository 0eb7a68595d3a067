"""Waiting for events, never for fixed times: a child process's output read as it comes.

:class:`Watched` wraps a :class:`subprocess.Popen` whose stdout (and stderr, merged) is
read line by line on a thread; a test waits for a line (``wait_for``) or for the exit
(``finish``), each with a timeout that is only a backstop for a hung run.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

BACKSTOP = 120.0
"""s, the longest a test waits for an event before it fails (a hung run, not a slow one)."""


class Watched:
    """A child process whose merged output is collected as it arrives.

    Parameters
    ----------
    proc : subprocess.Popen
        Started with ``stdout=PIPE`` (text mode) and ``stderr=STDOUT``.
    """

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.pid = proc.pid
        self._lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._changed:
                self._lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._lines.append("")  # end of output
            self._changed.notify_all()

    @property
    def output(self) -> str:
        """Everything printed so far."""
        with self._changed:
            return "".join(self._lines)

    def _ended(self) -> bool:
        return bool(self._lines) and self._lines[-1] == ""

    def wait_until(
        self, found: Callable[[list[str]], object], what: str, timeout: float
    ) -> object:
        """Block until ``found(lines so far)`` is truthy; its value.

        Raises AssertionError naming ``what``, with the output's tail, when the process ended
        first or ``timeout`` s (a backstop) passed.
        """
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                value = found(self._lines)
                if value:
                    return value
                remaining = deadline - time.monotonic()
                if self._ended() or remaining <= 0:
                    tail = "".join(self._lines)[-3000:]
                    why = "the process ended" if self._ended() else f"{timeout} s passed"
                    raise AssertionError(f"{why} before {what}:\n{tail}")
                self._changed.wait(remaining)

    def wait_for(self, pattern: str, timeout: float = BACKSTOP, count: int = 1) -> re.Match:
        """Block until ``pattern`` (a regular expression) has matched ``count`` lines; the last match.

        Raises AssertionError with the output's tail when the process ended first or the
        backstop ran out.
        """
        regex = re.compile(pattern)
        seen = [0]

        def found(lines: list[str]) -> re.Match | None:
            matches = [m for m in map(regex.search, lines) if m]
            seen[0] = len(matches)
            return matches[count - 1] if len(matches) >= count else None

        try:
            return self.wait_until(found, f"{count}× {pattern!r}", timeout)
        except AssertionError as exc:
            raise AssertionError(str(exc).replace(":\n", f" ({seen[0]} seen):\n", 1)) from None

    def finish(self, timeout: float = BACKSTOP) -> tuple[int, str]:
        """Wait for the exit and the end of the output: (return code, whole output).

        Raises AssertionError with the output's tail when the backstop runs out (the process
        is killed first, so its last lines are there).
        """
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._stop()
            raise AssertionError(
                f"{timeout} s passed before the process exited:\n{self.output[-6000:]}"
            ) from None
        self._reader.join(timeout)
        return self.proc.returncode, self.output

    def _stop(self) -> None:
        # SIGINT first, to the process group where it leads one: a launcher then reports its
        # nodes' state on the way out
        try:
            if os.getpgid(self.pid) == self.pid:
                os.killpg(self.pid, signal.SIGINT)
            else:
                self.proc.send_signal(signal.SIGINT)
            self.proc.wait(10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        self._reader.join(10)

    def join_output(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for the rest of the output of an exited process."""
        self._reader.join(timeout)

    def send_signal(self, signum: int) -> None:
        self.proc.send_signal(signum)

    def poll(self) -> int | None:
        return self.proc.poll()

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode


def wait_for_exit(
    main: subprocess.Popen, beside: dict[str, "Watched"], timeout: float = 240.0
) -> int:
    """Wait for ``main`` to exit while the processes ``beside`` it (by name) keep running.

    Raises AssertionError with every process's output when one of ``beside`` ends first or
    ``timeout`` s pass (a hung run: the output says which side never came up).
    """
    deadline = time.monotonic() + timeout
    while True:
        try:
            return main.wait(timeout=0.1)
        except subprocess.TimeoutExpired:
            pass
        ended = [name for name, proc in beside.items() if proc.poll() is not None]
        if ended or time.monotonic() >= deadline:
            why = f"{', '.join(ended)} ended" if ended else f"{timeout} s passed"
            for proc in beside.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            main.kill()
            main.wait()
            report = [
                f"--- {name} ---\n{proc.finish(10)[1][-3000:]}" for name, proc in beside.items()
            ]
            raise AssertionError(
                f"{why} before the driver finished\n--- driver ---\n"
                f"{main.stdout.read()[-3000:] if main.stdout else ''}\n" + "\n".join(report)
            )


def wait_until(
    condition: Callable[[], object], what: str, timeout: float = BACKSTOP, poll: float = 0.02
) -> object:
    """Poll ``condition`` until it returns something truthy (a file row, a /proc state); its value."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{timeout} s passed before {what}")
        time.sleep(poll)


def file_rows(path: Path) -> int:
    """Complete lines in ``path`` (0 when it does not exist yet)."""
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0
