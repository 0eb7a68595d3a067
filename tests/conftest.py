"""Test isolation: every test run gets its own ROS domain and LOCALHOST discovery.

Graph tests start real node processes through :func:`ros_env` and
:class:`ProcessGroup`; every process started there is killed at the end of the
test, and the Fast DDS shared-memory files of the run are removed.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from events import Watched
from graphutil import SINE_1M_8S, noise_args, record

from auv_bringup.launcher import (
    domain_port_files,
    remove_clean_tool_files,
    remove_unheld_port_files,
)
from auv_bringup.procfs import held_shm_names
from auv_bringup.runner import set_dds_profile

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
CONFIG_DIR = REPO / "src" / "auv_bringup" / "config"
"""The source tree's config/ (auv_bringup package data; auv_ros.paths.default_config_dir finds it installed)."""

_DOMAIN_LOCKS: dict[int, object] = {}
_LOCK_DIR = Path(os.environ.get("TMPDIR", "/tmp"))
DOMAINS = range(10, 230)
"""ROS_DOMAIN_IDs the tests may use (Fast DDS's ports stay below 65535 up to 232)."""


def _claim_domain(candidate: int) -> bool:
    """Hold an exclusive lock on ``candidate`` until released (other test runs skip it)."""
    handle = open(_LOCK_DIR / f"auv_ros_domain_{candidate}.lock", "w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return False
    _DOMAIN_LOCKS[candidate] = handle
    return True


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID held by no other test of this run nor of a concurrent run (locked)."""
    start = os.getpid() % len(DOMAINS)
    for offset in range(len(DOMAINS)):
        candidate = DOMAINS[(start + offset) % len(DOMAINS)]
        if candidate not in _DOMAIN_LOCKS and _claim_domain(candidate):
            return candidate
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {DOMAINS.start}..{DOMAINS.stop - 1}")


def release_domain(domain_id: int, session_end: bool = False) -> None:
    """Give ``domain_id`` back once its processes are stopped: its Fast DDS port files go too
    (``session_end``: those this process still maps as well; its in-process participants,
    which rclpy keeps until the process exits, are done).

    Before the session's end a domain this process still maps a port file of is kept: an
    in-process participant of it lives on, and the next test on it would share its graph."""
    if not session_end:
        mine = held_shm_names(pids=(os.getpid(),))
        if any(path.name in mine for path in domain_port_files(domain_id)):
            return
    remove_unheld_port_files(domain_id, ignore=(os.getpid(),) if session_end else ())
    handle = _DOMAIN_LOCKS.pop(domain_id, None)
    if handle is not None:
        handle.close()  # closing releases the flock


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


# A shell starts background jobs with SIGINT ignored, and the children of the tests would
# inherit that: they must see a Ctrl-C as a vehicle's shell delivers it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_DOMAIN_ID"] = str(_BASE_DOMAIN)
os.environ.setdefault("AMENT_PREFIX_PATH", str(VENV_BIN.parent))
os.environ.setdefault("MPLBACKEND", "Agg")
set_dds_profile(os.environ)  # as `auv launch` / `auv run` do: nodes matched in ~0.3 s, not ~3 s


class ProcessGroup:
    """Child processes of one test, each in its own session; all killed at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []
        self.watched: list[tuple[str, Watched]] = []

    def start(self, cmd: list[str], env: dict[str, str], **kwargs) -> subprocess.Popen:
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.STDOUT)
        proc = subprocess.Popen(cmd, env=env, start_new_session=True, text=True, **kwargs)
        self.procs.append(proc)
        return proc

    def watch(self, cmd: list[str], env: dict[str, str], **kwargs) -> Watched:
        """Start ``cmd`` with its merged output read as it comes (see :class:`events.Watched`)."""
        watched = Watched(self.start(cmd, env, **kwargs))
        self.watched.append(
            (" ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd[:3])), watched)
        )
        return watched

    def report(self) -> list[tuple[str, str]]:
        """Stop every process, then each watched one's output tail: the story of a failed test."""
        self.stop_all()
        sections = []
        for name, watched in self.watched:
            watched.join_output(5.0)
            sections.append((f"output of {name} … (pid {watched.pid})", watched.output[-6000:]))
        return sections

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


@pytest.fixture(autouse=True)
def _release_test_domains():
    """Domains claimed during a test are released after it (after ``processes`` stopped)."""
    before = set(_DOMAIN_LOCKS)
    yield
    for domain in set(_DOMAIN_LOCKS) - before:
        release_domain(domain)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """A failed test's report carries the output of every process it watched (stopped first)."""
    outcome = yield
    report = outcome.get_result()
    group = getattr(item, "funcargs", {}).get("processes")
    if report.when == "call" and report.failed and isinstance(group, ProcessGroup):
        report.sections.extend(group.report())


@pytest.fixture
def processes():
    group = ProcessGroup()
    yield group
    group.stop_all()


@pytest.fixture
def ros_env() -> dict[str, str]:
    return make_ros_env()


@pytest.fixture(scope="session")
def recorded_graph(tmp_path_factory):
    """One process per node, SMC on the 1 m / 8 s sine, no noise, 60 s, recorded (the bag and
    graph tests share it; 60 s because a recorder slower than the loop falls behind steadily)."""
    return record(
        make_ros_env(),
        tmp_path_factory.mktemp("recorded_graph"),
        "--duration",
        "60",
        "--mode",
        "smc",
        *SINE_1M_8S,
    )


@pytest.fixture(scope="session")
def recorded_composed(tmp_path_factory):
    """The three nodes composed in one process, SMC on the 1 m / 8 s sine with seeded sensor
    noise, 15 s, recorded."""
    return record(
        make_ros_env(),
        tmp_path_factory.mktemp("recorded_composed"),
        "--composed",
        "--duration",
        "15",
        "--mode",
        "smc",
        *SINE_1M_8S,
        *noise_args(),
    )


def pytest_collection_modifyitems(config, items):
    """A test that starts ROS processes (it asks for ``ros_env``, ``processes`` or a recorded run,
    or its module starts them in a fixture of its own) is a graph test."""
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        module = getattr(item, "module", None)
        # modules that start processes in their own module fixtures (the tools' stand-ins)
        starts_processes = any(hasattr(module, name) for name in ("ProcessGroup", "tools_ros_env"))
        if (
            starts_processes
            or {"ros_env", "processes", "recorded_graph", "recorded_composed"} & fixtures
        ):
            item.add_marker(pytest.mark.graph)
            # under pytest-xdist (--dist loadgroup) the graph tests run one at a time on one
            # worker, beside the offline tests on the other. A module whose graphs all run in
            # lockstep sim time (deterministic, no wall-time claim) sets GRAPH_GROUP =
            # "graph_sim": its tests run one at a time too, but beside the real-time ones. The
            # shared recordings are there too: beside another lockstep graph a recorder can
            # lose commands
            item.add_marker(pytest.mark.xdist_group(getattr(module, "GRAPH_GROUP", "graph")))


def pytest_sessionfinish(session, exitstatus):
    """Release every domain this run still holds and remove the shared-memory files left."""
    for domain in list(_DOMAIN_LOCKS):
        release_domain(domain, session_end=True)
    # tests that call `fastdds shm clean` themselves; this process's own participants map port
    # 7000 … too (in-process nodes)
    remove_clean_tool_files(ignore=(os.getpid(),))
