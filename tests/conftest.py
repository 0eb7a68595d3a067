"""Test isolation: every test run gets its own ROS domain and LOCALHOST discovery.

Graph tests start real node processes through :func:`ros_env` and
:class:`ProcessGroup`; every process started there is killed at the end of the
test, and the Fast DDS shared-memory files of the run are removed.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
CONFIG_DIR = REPO / "config"

_DOMAIN_LOCKS: dict[int, object] = {}
_LOCK_DIR = Path(os.environ.get("TMPDIR", "/tmp"))


def _claim_domain(candidate: int) -> bool:
    """Hold an exclusive lock on ``candidate`` for this process's life (other test runs skip it)."""
    import fcntl

    handle = open(_LOCK_DIR / f"auv_ros_domain_{candidate}.lock", "w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return False
    _DOMAIN_LOCKS[candidate] = handle
    return True


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID (10..99) used by no other test of this run nor of a concurrent run."""
    start = os.getpid() % 90
    for offset in range(90):
        candidate = 10 + (start + offset) % 90
        if candidate not in _DOMAIN_LOCKS and _claim_domain(candidate):
            return candidate
    raise RuntimeError("no free ROS_DOMAIN_ID in 10..99")


_BASE_DOMAIN = next_domain_id()


def make_ros_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment for a child process: own domain, LOCALHOST discovery, checked fields."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(next_domain_id() if domain_id is None else domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["AMENT_PREFIX_PATH"] = str(VENV_BIN.parent)
    env["ROS_PYTHON_CHECK_FIELDS"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    env["MPLBACKEND"] = "Agg"
    env["PATH"] = f"{VENV_BIN}:{env.get('PATH', '')}"
    return env


os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_DOMAIN_ID"] = str(_BASE_DOMAIN)
os.environ.setdefault("AMENT_PREFIX_PATH", str(VENV_BIN.parent))
os.environ.setdefault("MPLBACKEND", "Agg")


class ProcessGroup:
    """Child processes of one test, each in its own session; all killed at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, cmd: list[str], env: dict[str, str], **kwargs) -> subprocess.Popen:
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.STDOUT)
        proc = subprocess.Popen(cmd, env=env, start_new_session=True, text=True, **kwargs)
        self.procs.append(proc)
        return proc

    def stop_all(self, timeout: float = 5.0) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for proc in self.procs:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                proc.wait(2)
            except subprocess.TimeoutExpired:
                pass


@pytest.fixture
def processes():
    group = ProcessGroup()
    yield group
    group.stop_all()


@pytest.fixture
def ros_env() -> dict[str, str]:
    return make_ros_env()


def pytest_sessionfinish(session, exitstatus):
    """Remove the per-port Fast DDS files of every domain this run used (none is held any more)."""
    from auv_bringup.launcher import remove_clean_tool_files, remove_unheld_port_files

    for domain in list(_DOMAIN_LOCKS):
        remove_unheld_port_files(domain)
    remove_clean_tool_files()  # tests that call `fastdds shm clean` themselves
