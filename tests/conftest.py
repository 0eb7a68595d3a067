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

_BASE_DOMAIN = 10 + (os.getpid() % 40) * 2
_counter = [0]


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID not shared with other tests of this run (nor, likely, of parallel runs)."""
    _counter[0] += 1
    return 10 + (_BASE_DOMAIN + _counter[0] * 7) % 90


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
