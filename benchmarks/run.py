"""Benchmarks of the depth autopilot (not tests: CI does not run them; `make bench` does).

Sections (each can be skipped with --skip NAME):

* ``mc``: Monte-Carlo speed as same-run ratios (:mod:`mc_bench`, issue 21): the compiled step
  kernel against a per-run loop of ``control.forced_response`` on the same closed loop (target
  ≥ 100×), the numpy step code and 2-worker LocalClusters (processes; threads) beside it, a loop of ``solve_ivp``
  per step (same autopilot), and the whole command ``auv montecarlo --runs 20000`` (start-up and
  summary included; 3 rounds interleaved with the baseline, and with ``--workers 1``) against the
  same loop's time per run (target ≥ 80×).
* ``scaling``: Monte-Carlo wall time against N (10 → 100 000) and the horizon, in one process and
  on a 2-worker Dask cluster (``dask scheduler`` + 2 ``dask worker`` processes):
  ``benchmarks/mc_growth.png``.
* ``lockstep``: real-time factor of the three-node graph under ``auv launch --sim-time`` at
  50, 100, 200, 500 Hz (the plant reports its stepping time from its first step to end_time:
  no start-up), the middleware's floor (:mod:`pingpong`: the round trips/s of a bare
  Odometry → Float64 exchange between two processes, the ceiling of any lockstep loop of
  these messages), the loop's critical path segment by segment (:mod:`critical_path`: trace
  points in the plant and the autopilot, ``AUV_TRACE_FILE``), and where the time goes: a py-spy profile of all three nodes
  (:mod:`profile_graph`, shares of busy time per node). The same for the composed graph
  (``--composed``: the three nodes in one process, :mod:`auv_bringup.composition`): per-rate
  rows, 5 interleaved runs of one process per node / composed / composed with ``--cpu 0``,
  and its critical path.
* ``realtime``: the graph in real time at 100 and 200 Hz. Latency is the plant's own
  measurement (``latency_log``): steady clock from its odometry publish call to the first
  command arriving after it; "seen by a 4th process": this process subscribes to
  /auv/odometry and /auv/plane_angle_cmd, latency = command arrival − the latest odometry
  stamp. Missed steps = odometry stamp gaps > 1.5 periods (the plant skipped ahead); late
  steps = odometry arriving here > 1 period after its stamp (the plant caught up after a
  stall); unanswered steps = odometry with no command before the next one; timer jitter =
  std / max of the arrival lag around its median;
  CPU % and RSS of every node from /proc; then the same with ``--composed``.
* ``foxglove``: what the Foxglove bridge costs (:mod:`foxglove_cost`): interleaved 100 Hz
  lockstep runs alone, with ``--foxglove`` and no client, and with Foxglove's reference
  client subscribed to every channel: RTF, the bridge's CPU %, each channel's rate.
* ``mpc``: issue 18 (:mod:`mpc_bench`): the MPC's RMS beside the bound and LQ/SMC, its solve
  times at 100 Hz, and the condensed QP against the sparse one.
* ``mpc_sea``: issue 18 (:mod:`mpc_sea`): the MPC and the LQ servo on sea states 3–5 (own and
  2 Hz / 0.5 s-late foreign cage, 600 s, 3 seeds) beside the oracle of each record, and in the
  ±20 % model-error corners beside LQ and SMC (~25 min CPU).

Writes ``--out`` (results.json) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Iterator
from importlib.metadata import version
from pathlib import Path

import numpy as np
import rclpy
from benchenv import VENV_BIN, _domain, ros_env
from critical_path import analyze, read_traces
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from foxglove_cost import bench_foxglove as cost
from mc_bench import bench_mc, bench_scaling
from mc_bench import markdown_rows as mc_markdown_rows
from mpc_bench import bench_mpc, markdown_rows
from mpc_sea import bench_mpc_sea
from mpc_sea import markdown_rows as mpc_sea_rows
from nav_msgs.msg import Odometry
from profile_graph import find_py_spy, profile_lockstep
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from startup_bench import bench_startup
from startup_bench import markdown_rows as startup_rows
from std_msgs.msg import Float64

from auv_bringup.procfs import child_processes
from auv_ros.contract import AUTOPILOT_NODE, DIAGNOSTICS_TOPIC, PLANT_NODE
from auv_ros.qos import DIAGNOSTICS_QOS, LOOP_QOS

REPO = Path(__file__).resolve().parents[1]
SECTIONS = ("mc", "scaling", "lockstep", "realtime", "foxglove", "mpc", "startup", "mpc_sea")
LOCKSTEP_RATIO_TARGET = 0.6
"""Issue 21: lockstep RTF at 100 Hz (one process per node) ≥ 0.6 × the same run's ping-pong ceiling."""
LATENCY_TARGET_MS = {"median": 1.0, "p99": 2.0}
"""Issue 21: 100 Hz real time, one process per node: latency median and p99, ms (and no missed step)."""
COMPOSED = ("--composed",)
"""``auv launch`` argument: the three nodes in one process (``auv compose``)."""
PINNED = ("--cpu", "0")
"""... and that process pinned to CPU 0 (``auv compose --cpu``)."""


# -- machine ----------------------------------------------------------------------------
def machine() -> dict:
    cpu = "unknown"
    try:
        match = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text())
        cpu = match.group(1).strip() if match else cpu
    except OSError:
        pass
    versions = {}
    for name in ("numpy", "scipy", "control", "rclpy"):
        try:
            versions[name] = version(name)
        except Exception:  # noqa: BLE001 - a missing package is reported as such
            versions[name] = "not installed"
    load = os.getloadavg()
    return {
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": versions,
        "load_average_at_start": load[0],
        "yardstick": yardstick(),
    }


def yardstick() -> dict:
    """Single-core speed, to compare results taken on different machines.

    ``python_us``: ``sum(range(1000))``; ``numpy_us``: one ``(1000, 4) @ (4,)`` product, the
    size of a Monte-Carlo step's operations (best of 5 timeit repeats, µs). The machines
    compared so far are in benchmarks/README.md.
    """

    def best_us(statement: str, setup: str, number: int) -> float:
        return min(timeit.repeat(statement, setup, repeat=5, number=number)) / number * 1e6

    return {
        "python_us": best_us("sum(range(1000))", "", 2000),
        "numpy_us": best_us(
            "a @ c", "import numpy as np; a = np.ones((1000, 4)); c = np.ones(4)", 2000
        ),
    }


# -- ROS graph ---------------------------------------------------------------------------
def _stop_group(proc: subprocess.Popen, grace: float) -> None:
    """SIGINT to the process group of ``proc``; SIGKILL if it is not gone after ``grace`` s."""
    if proc.poll() is None:
        os.killpg(proc.pid, 2)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.wait(5)


def _launch_realtime(
    rate: float, run_for: float, latency_log: Path, env: dict, extra: tuple[str, ...] = ()
) -> subprocess.Popen:
    """``auv launch`` in real time at ``rate`` Hz for ``run_for`` s, in its own process group.

    The plant writes its odometry → command latency to ``latency_log`` (CSV: wall time s,
    latency s); ``extra`` are more ``auv launch`` arguments.
    """
    command = [
        str(VENV_BIN / "auv"),
        "launch",
        "--duration",
        repr(run_for),
        "-p",
        f"auv_plant.rate_hz:={float(rate)!r}",
        "-p",
        f"auv_plant.latency_log:={latency_log}",
        *extra,
    ]
    return subprocess.Popen(
        command,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


@contextlib.contextmanager
def _probe_node(name: str, env: dict) -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    """A node of this process on the graph's domain, in its own context, added to an executor."""
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _latency_rows(latency_log: Path, window: tuple[float, float]) -> np.ndarray:
    """The rows (wall time s, latency s) of the plant's latency log inside ``window`` (wall s)."""
    rows = (
        np.loadtxt(latency_log, delimiter=",", skiprows=1, ndmin=2)
        if latency_log.exists()
        else np.zeros((0, 2))
    )
    return rows[(rows[:, 0] >= window[0]) & (rows[:, 0] < window[1])] if rows.size else rows


def _lockstep_row(rate: float, sim_s: float, wall: float, steps: int) -> dict:
    """One lockstep run: RTF and steps per wall second from the plant's stepping time."""
    return {
        "rate_hz": rate,
        "sim_s": sim_s,
        "wall_s": wall,
        "rtf": sim_s / max(wall, 1e-9),
        "steps": steps,
        "steps_per_wall_s": steps / max(wall, 1e-9),
    }


def launch_lockstep(
    rate: float, duration: float, env: dict, extra: tuple[str, ...] = ()
) -> tuple[float, int]:
    """Wall time of ``auv launch --sim-time --duration`` and the truth-log line count."""
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "truth.csv"
        command = [
            str(VENV_BIN / "auv"),
            "launch",
            "--sim-time",
            "--duration",
            repr(duration),
            "-p",
            f"auv_plant.rate_hz:={float(rate)!r}",
            "-p",
            f"auv_plant.truth_log:={log}",
            *extra,
        ]
        start = time.perf_counter()
        proc = subprocess.Popen(
            command,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        try:
            output, _ = proc.communicate(timeout=max(60.0, 10.0 + 5.0 * duration))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            output, _ = proc.communicate()
            raise RuntimeError(
                f"auv launch --sim-time did not finish (lockstep stalled):\n{output[-2000:]}"
            )
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise RuntimeError(f"auv launch failed ({proc.returncode}):\n{output[-2000:]}")
        steps = max(0, len(log.read_text().splitlines()) - 1) if log.exists() else 0
        # the plant reports its own stepping time (first step to end_time), free of start-up
        match = re.search(r"lockstep (\d+) steps in ([0-9.]+) s wall", output)
        if match:
            return float(match.group(2)), int(match.group(1))
    return wall, steps


def middleware_floor(env: dict, round_trips: int, period: float = 0.0) -> dict:
    """Two-process Odometry → Float64 ping-pong with no work (:mod:`pingpong`): the loop's ceiling.

    ``period`` > 0: paced, one ping per ``period`` s, each round trip timed (median / p99 / max µs).
    """
    script = str(Path(__file__).with_name("pingpong.py"))
    paced = ["--period", repr(period)] if period > 0 else []
    pong = subprocess.Popen(
        [sys.executable, script, "pong"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        done = subprocess.run(
            [sys.executable, script, "ping", "--round-trips", str(round_trips), *paced],
            env=env,
            capture_output=True,
            text=True,
            timeout=120 + 1.5 * round_trips * period,
        )
    finally:
        _stop_group(pong, 10.0)
    if done.returncode != 0 or not done.stdout.strip():
        raise RuntimeError(f"pingpong failed ({done.returncode}): {done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if not paced:
        result["rtf_ceiling_at_100_hz"] = result["round_trips_per_s"] / 100.0
    return result


def trace_critical_path(
    env: dict, duration: float, rate: float = 100.0, extra: tuple[str, ...] = ()
) -> dict:
    """A lockstep run with the nodes' trace points on (``AUV_TRACE_FILE``), analysed by :mod:`critical_path`."""
    with tempfile.TemporaryDirectory() as tmp:
        prefix = str(Path(tmp) / "trace")
        launch_lockstep(rate, duration, dict(env, AUV_TRACE_FILE=prefix), extra)
        events, files = read_traces(prefix)
    return {
        **analyze(events),
        "rate_hz": rate,
        "sim_s": duration,
        "trace_files": files,
        "points": len(events),
    }


def bench_lockstep(quick: bool) -> dict:
    env = ros_env(_domain())
    rates = (100.0,) if quick else (50.0, 100.0, 200.0, 500.0)
    long = 2.0 if quick else 30.0
    out = []
    for rate in rates:
        # the plant's own report: wall time from its first step to end_time (no start-up, no shutdown)
        out.append(_lockstep_row(rate, long, *launch_lockstep(rate, long, env)))
    composed = [
        {"rate_hz": rate, **_lockstep_row(rate, long, *launch_lockstep(rate, long, env, COMPOSED))}
        for rate in rates
    ]
    # one process per node against the composed graph, interleaved (the VM's speed drifts)
    # ... and a ping-pong in each round: the ceiling of the same minutes (issue 21's ratio)
    composed_ab = []
    floor = []
    for _ in range(1 if quick else 5):
        floor.append(middleware_floor(env, 300 if quick else 5000))
        for extra in ((), COMPOSED, COMPOSED + PINNED):
            row = _lockstep_row(100.0, long, *launch_lockstep(100.0, long, env, extra))
            composed_ab.append({"composed": bool(extra), "pinned": PINNED[0] in extra, **row})

    py_spy = find_py_spy(VENV_BIN)
    if py_spy is None:
        profile = {"error": "py-spy not installed (make setup installs it from requirements.txt)"}
    else:
        profile = profile_lockstep(
            str(VENV_BIN / "auv"), py_spy, env, duration=3.0 if quick else 20.0
        )
    # the cage back in the critical path (answering /clock only), interleaved with the default
    without = []
    for _ in range(1 if quick else 3):
        for extra in ((), ("-p", "cage_target.lookahead_steps:=0")):
            row = _lockstep_row(100.0, long, *launch_lockstep(100.0, long, env, extra))
            without.append({"lookahead_steps": 0 if extra else 1, **row})
    critical = trace_critical_path(env, 2.0 if quick else 30.0)
    critical_composed = trace_critical_path(env, 2.0 if quick else 30.0, extra=COMPOSED)
    best_floor = max(floor, key=lambda r: r["round_trips_per_s"])
    ceilings = [r["rtf_ceiling_at_100_hz"] for r in floor]
    ratio = {
        "ceiling_median": float(np.median(ceilings)),
        "target": LOCKSTEP_RATIO_TARGET,
        "rounds": len(floor),
        "messages_per_step": critical["messages_per_step"],
        "messages_per_step_by_topic": critical["messages_per_step_by_topic"],
        "note": "median RTF at 100 Hz of each layout's composed_ab runs over the median ceiling "
        "(ping-pong round trips/s / 100) of the ping-pongs run between them; messages per step "
        "counted in the traced run (critical_path, one process per node)",
    }
    for key, one_process in (("per_node", False), ("composed", True)):
        rtf = float(np.median([r["rtf"] for r in composed_ab if r["composed"] == one_process]))
        value = rtf / ratio["ceiling_median"]
        ratio[key] = {"rtf_median": rtf, "ratio": value, "met": value >= LOCKSTEP_RATIO_TARGET}
    return {
        "ratio": ratio,
        "middleware_floors": floor,
        "runs": out,
        "profile": profile,
        "middleware_floor": best_floor,
        "lookahead_ab": without,
        "critical_path": critical,
        "composed_runs": composed,
        "composed_ab": composed_ab,
        "critical_path_composed": critical_composed,
        "composed_note": "auv launch --composed: the same three nodes and arguments in one process and one "
        "EventsExecutor (auv compose); composed_ab alternates one process per node, composed, and "
        "composed pinned to CPU 0 (--cpu 0)",
        "lookahead_ab_note": "100 Hz, alternating cage lookahead_steps 1 (default) and 0 (the cage answers "
        "/clock only and sits in the loop's critical path)",
        "middleware_floor_note": "best of the ping-pongs interleaved with composed_ab: Odometry -> "
        "Float64 between two processes, no work (benchmarks/pingpong.py), the project's QoS and "
        "EventsExecutor",
    }


def _proc_stats(pid: int) -> tuple[float, int]:
    """(user + system CPU seconds, RSS bytes) of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu = (int(fields[11]) + int(fields[12])) / ticks
    rss = 0
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            rss = int(line.split()[1]) * 1024
    return cpu, rss


def _node_pids(launcher_pid: int) -> dict[str, int]:
    """Children of the launcher, by executable name (a node is ``python <prefix>/lib/<pkg>/<exe>``;
    the one process of ``--composed`` is ``python <prefix>/bin/auv compose ...``)."""

    pids = {}
    for pid, argv in child_processes(launcher_pid).items():
        offset = 1 if len(argv) > 1 and argv[0].endswith("python") else 0
        name = Path(argv[offset]).name
        if name == "auv" and argv[offset + 1 : offset + 2] == ["compose"]:
            name = "composed (plant + depth_autopilot + cage)"
        pids[name] = pid
    return pids


def _stats_ms(values: np.ndarray) -> dict:
    """median / p99 / max of latencies in ms (None when empty)."""
    if not values.size:
        return {"median": None, "p99": None, "max": None}
    return {
        "median": float(np.median(values)),
        "p99": float(np.percentile(values, 99)),
        "max": float(values.max()),
    }


def _jitter_ms(lag: np.ndarray) -> dict:
    """std and max |lag − median(lag)| in ms."""
    if not lag.size:
        return {"std": None, "max_abs": None}
    centred = lag - np.median(lag)
    return {"std": float(np.std(centred) * 1e3), "max_abs": float(np.max(np.abs(centred)) * 1e3)}


def _unanswered(published: np.ndarray, answered: np.ndarray) -> int:
    """Odometry stamps (s) with no command before the next odometry (not in the plant's log)."""
    if not published.size:
        return 0
    inner = (
        published[(published >= answered.min()) & (published <= answered.max())]
        if answered.size
        else published
    )
    return int(
        np.setdiff1d(
            np.round(inner * 1e6).astype(np.int64), np.round(answered * 1e6).astype(np.int64)
        ).size
    )


def bench_realtime_rate(
    rate: float, duration: float, env: dict, extra: tuple[str, ...] = ()
) -> dict:
    """The graph in real time (``extra``: more ``auv launch`` arguments); this process measures
    odometry → command latency."""
    latency_dir = tempfile.TemporaryDirectory()
    latency_log = Path(latency_dir.name) / "latency.csv"
    proc = _launch_realtime(rate, duration + 6.0, latency_log, env, extra)
    odometry_stamps: list[float] = []
    latencies: list[float] = []
    last = [None]

    arrival_lag: list[float] = []

    def on_odometry(msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        odometry_stamps.append(stamp)
        arrival_lag.append(time.time() - stamp)
        last[0] = stamp

    def on_command(_msg):
        if last[0] is not None:
            latencies.append(time.time() - last[0])

    try:
        with _probe_node("bench_latency", env) as (node, executor):
            node.create_subscription(Odometry, "/auv/odometry", on_odometry, LOOP_QOS)
            node.create_subscription(Float64, "/auv/plane_angle_cmd", on_command, LOOP_QOS)
            deadline = time.monotonic() + 30.0
            while not odometry_stamps and time.monotonic() < deadline:  # wait for the graph
                executor.spin_once(timeout_sec=0.05)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:  # warm-up
                executor.spin_once(timeout_sec=0.05)
            odometry_stamps.clear()
            latencies.clear()
            arrival_lag.clear()
            pids = _node_pids(proc.pid)
            before = {name: _proc_stats(pid) for name, pid in pids.items()}
            wall0 = time.monotonic()
            window = (time.time(), time.time() + duration)
            while time.monotonic() - wall0 < duration:
                executor.spin_once(timeout_sec=0.05)
            elapsed = time.monotonic() - wall0
            after = {
                name: _proc_stats(pid)
                for name, pid in pids.items()
                if Path(f"/proc/{pid}").exists()
            }
    finally:
        _stop_group(proc, 15.0)
    # the plant's own measurement (steady clock, publish call → first command after it)
    rows = _latency_rows(latency_log, window)
    latency_dir.cleanup()
    plant_lat = rows[:, 1] * 1e3 if rows.size else np.zeros(0)
    stamps = np.array(odometry_stamps)
    period = 1.0 / rate
    gaps = np.diff(stamps) if stamps.size > 1 else np.zeros(0)
    missed = (
        int(np.sum(np.maximum(0, np.round(gaps / period) - 1)[gaps > 1.5 * period]))
        if gaps.size
        else 0
    )
    lat = np.array(latencies) * 1e3
    nodes = {
        name: {
            "cpu_percent": 100.0 * (after[name][0] - before[name][0]) / elapsed,
            "rss_mb": after[name][1] / 2**20,
        }
        for name in after
    }
    return {
        "rate_hz": rate,
        "composed": bool(extra),
        "duration_s": elapsed,
        "odometry_messages": int(stamps.size),
        "commands": int(lat.size),
        "expected_steps": int(round(elapsed * rate)),
        "latency_ms": _stats_ms(plant_lat),
        "latency_note": "at the plant: steady clock from the odometry's publish call to the first command "
        "arriving after it (auv_plant latency_log)",
        "answered_steps": int(plant_lat.size),
        "latency_ms_seen_by_a_fourth_process": _stats_ms(lat),
        "missed_steps": missed,
        "late_steps": int(np.sum(np.array(arrival_lag) > period)),
        "late_note": "odometry that reached this process more than one period after its stamp (the plant "
        "catches up after a stall: such steps are late, not missed)",
        "unanswered_steps": _unanswered(stamps, rows[:, 0] if rows.size else np.zeros(0)),
        "timer_jitter_ms": _jitter_ms(np.array(arrival_lag)),
        "timer_jitter_note": "std / max of (arrival here - stamp) minus its median: the plant stamps step k "
        "at start + k/rate, so this is how late the steps really went out",
        "nodes": nodes,
    }


def bench_realtime_target(rate: float, duration: float, env: dict) -> dict:
    """Issue 21's latency run: one process per node in real time, nothing else on the loop topics.

    Latency is the plant's own (``latency_log``, steady clock, odometry publish call → first
    command after it); this process subscribes to /diagnostics only (1 Hz), for the plant's
    ``skipped_steps`` (steps it never ran: missed) and ``late_steps``.  Unanswered steps are
    the gaps in the plant's log (a step whose command came after the next step went out).
    """
    with tempfile.TemporaryDirectory() as tmp:
        latency_log = Path(tmp) / "latency.csv"
        # stopped below once the window is over
        proc = _launch_realtime(rate, duration + 60.0, latency_log, env)
        plant_values: dict[str, str] = {}
        tracking = [False]

        def on_diagnostics(msg) -> None:
            for status in msg.status:
                if status.name == PLANT_NODE:
                    plant_values.update({kv.key: kv.value for kv in status.values})
                if status.name == AUTOPILOT_NODE and status.level == DiagnosticStatus.OK:
                    tracking[0] = True  # OK: the loop runs (odometry and cage in)

        try:
            with _probe_node("bench_latency_target", env) as (node, executor):
                node.create_subscription(
                    DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics, DIAGNOSTICS_QOS
                )
                deadline = time.monotonic() + 60.0
                while not (tracking[0] and "late_steps" in plant_values):
                    executor.spin_once(timeout_sec=0.05)
                    if time.monotonic() > deadline:
                        raise RuntimeError(
                            "realtime target run: the autopilot never reported tracking"
                        )
                end = time.monotonic() + 2.0  # warm-up
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                window = (time.time(), time.time() + duration)
                before = dict(plant_values)
                end = time.monotonic() + duration + 2.5  # + the next 1 Hz status after the window
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
        finally:
            _stop_group(proc, 15.0)
        rows = _latency_rows(latency_log, window)
    latency = rows[:, 1] * 1e3 if rows.size else np.zeros(0)
    period = 1.0 / rate
    gaps = np.round(np.diff(rows[:, 0]) / period) - 1 if rows.shape[0] > 1 else np.zeros(0)

    def delta(key: str) -> int | None:
        if key not in plant_values or key not in before:
            return None
        return int(plant_values[key]) - int(before[key])

    stats = _stats_ms(latency)
    skipped = delta("skipped_steps")
    return {
        "rate_hz": rate,
        "duration_s": duration,
        "answered_steps": int(latency.size),
        "latency_ms": stats,
        "missed_steps": skipped,
        "late_steps": delta("late_steps"),
        "unanswered_steps": int(np.sum(np.maximum(gaps, 0))) - (skipped or 0),
        "targets_ms": LATENCY_TARGET_MS,
        "met": bool(
            stats["median"] is not None
            and stats["median"] <= LATENCY_TARGET_MS["median"]
            and stats["p99"] <= LATENCY_TARGET_MS["p99"]
            and skipped == 0
        ),
        "note": "missed = steps the plant skipped (more than 0.5 s behind), late = run late after "
        "a stall, both from the plant's /diagnostics over the window (± 1 s); unanswered = gaps "
        "in the plant's latency log",
    }


def bench_realtime(quick: bool) -> dict:
    env = ros_env(_domain() + 1)
    rates = (100.0,) if quick else (100.0, 200.0)
    duration = 3.0 if quick else 60.0
    # issue 21's target: the per-node graph alone, between two paced ping-pongs (same minutes)
    paced = [middleware_floor(env, 100 if quick else 2000, period=0.01)]
    target = bench_realtime_target(100.0, duration, env)
    paced.append(middleware_floor(env, 100 if quick else 2000, period=0.01))
    target["pingpong_round_trip_us"] = paced
    if target["latency_ms"]["median"] is not None:
        bare = float(np.mean([x["round_trip_us"]["median"] for x in paced])) / 1e3
        target["latency_median_over_pingpong_median"] = target["latency_ms"]["median"] / bare
    target["pingpong_note"] = (
        "benchmarks/pingpong.py --period 0.01 before and after: the bare middleware's round trip "
        "at 100 Hz with both processes idle between pings, as the graph's are"
    )
    runs = [bench_realtime_rate(rate, duration, env) for rate in rates]
    runs += [bench_realtime_rate(rate, duration, env, COMPOSED) for rate in rates]
    return {
        "target_run": target,
        "runs": runs,
        "targets": "median <= 1 ms, p99 <= 2 ms, no missed steps at 100 Hz",
    }


# -- report ------------------------------------------------------------------------------
def bench_foxglove(quick: bool) -> dict:
    return cost(str(VENV_BIN / "auv"), ros_env(_domain()), quick)


def _spread(rows: list[float]) -> str:
    """``(N runs, interleaved) | min–max steps/s (median M`` of interleaved lockstep runs (row left open)."""
    return (
        f"({len(rows)} runs, interleaved) | {min(rows):.0f}–{max(rows):.0f} steps/s "
        f"(median {float(np.median(rows)):.0f}"
    )


def _critical_path_rows(
    critical: dict | None, segment_label: str, step_label: str, with_sum: bool
) -> list[str]:
    """Table rows of one traced run (:func:`trace_critical_path`): each segment, then the step."""
    if not critical:
        return []
    rows = [
        f"| {segment_label}: {label} | median {row['median_us']:.0f} µs (p90 {row['p90_us']:.0f}) | |"
        for label, row in critical["segments"].items()
        if row["median_us"] is not None
    ]
    step = critical["step"]["median_us"]
    if step is not None:
        tail = f"; path medians sum {critical['path_median_sum_us']:.0f} µs" if with_sum else ""
        rows.append(f"| {step_label}: one step (traced) | median {step:.0f} µs{tail} | |")
    return rows


def markdown(results: dict) -> str:
    lines = []
    m = results["machine"]
    lines.append(
        f"Machine: {m['nproc']} × {m['cpu']}, Python {m['python']}, "
        + ", ".join(f"{k} {v}" for k, v in m["packages"].items())
        + f"; load average at start {m['load_average_at_start']:.2f}"
        + (
            f"; yardstick: sum(range(1000)) {m['yardstick']['python_us']:.1f} µs, "
            f"(1000, 4) @ (4,) {m['yardstick']['numpy_us']:.1f} µs."
            if "yardstick" in m
            else "."
        )
    )
    lines.append("")
    lines.append("| benchmark | result | target |")
    lines.append("|---|---|---|")
    lines += mc_markdown_rows(results)
    if "lockstep" in results and "ratio" in results["lockstep"]:
        r = results["lockstep"]["ratio"]
        for key, label in (("per_node", "one process per node"), ("composed", "composed")):
            row = r[key]
            lines.append(
                f"| **lockstep 100 Hz, {label}, vs the same run's ping-pong ceiling** "
                f"({r['rounds']} rounds) | RTF {row['rtf_median']:.1f}× / ceiling "
                f"{r['ceiling_median']:.1f}× = **{row['ratio']:.2f}** "
                f"({'met' if row['met'] else 'not met'}) | ≥ {r['target']:g} |"
            )
        if r.get("messages_per_step") is not None:
            topics = ", ".join(f"{t} {n:.2f}" for t, n in r["messages_per_step_by_topic"].items())
            lines.append(
                f"| lockstep messages per step (traced run) | {r['messages_per_step']:.2f}: {topics} | |"
            )
    if "realtime" in results and "target_run" in results["realtime"]:
        r = results["realtime"]["target_run"]
        lat = r["latency_ms"]
        fmt = lambda v: "—" if v is None else f"{v:.2f}"  # noqa: E731
        pp = [
            f"{x['round_trip_us']['median'] / 1e3:.2f} / {x['round_trip_us']['p99'] / 1e3:.2f}"
            for x in r["pingpong_round_trip_us"]
        ]
        lines.append(
            f"| **real time 100 Hz, one process per node, nothing else on the loop: latency median / "
            f"p99** | **{fmt(lat['median'])} / {fmt(lat['p99'])} ms** (max {fmt(lat['max'])}) "
            f"({'met' if r['met'] else 'not met'}) | ≤ 1 / ≤ 2 ms |"
        )
        lines.append(
            f"| same: missed / late / unanswered steps in {r['duration_s']:.0f} s | "
            f"{r['missed_steps']} / {r['late_steps']} / {r['unanswered_steps']} | 0 missed |"
        )
        over = r.get("latency_median_over_pingpong_median")
        lines.append(
            f"| same run: bare ping-pong round trip at 100 Hz, median / p99 (before, after) | "
            f"{'; '.join(pp)} ms"
            + (f" (graph median = {over:.2f}× the ping-pong's)" if over else "")
            + " | |"
        )
    if "lockstep" in results:
        for row in results["lockstep"]["runs"]:
            lines.append(
                f"| graph lockstep RTF at {row['rate_hz']:g} Hz | {row['rtf']:.1f}× "
                f"({row['steps_per_wall_s']:.0f} steps/s) | ≥ 20× at 100 Hz |"
            )
        for row in results["lockstep"].get("composed_runs", []):
            lines.append(
                f"| graph lockstep RTF at {row['rate_hz']:g} Hz, composed (one process) | {row['rtf']:.1f}× "
                f"({row['steps_per_wall_s']:.0f} steps/s) | ≥ 20× at 100 Hz |"
            )
        cab = results["lockstep"].get("composed_ab", [])
        for flag, pinned, label in (
            (False, False, "one process per node"),
            (True, False, "composed"),
            (True, True, "composed, --cpu 0"),
        ):
            rows = [
                r["steps_per_wall_s"]
                for r in cab
                if r["composed"] == flag and r.get("pinned", False) == pinned
            ]
            if rows:
                lines.append(
                    f"| lockstep 100 Hz, {label} {_spread(rows)}, {float(np.median(rows)) / 100:.1f}×) "
                    "| ≥ 20× |"
                )
        ab = results["lockstep"].get("lookahead_ab", [])
        for k in (1, 0):
            rows = [r["steps_per_wall_s"] for r in ab if r["lookahead_steps"] == k]
            if rows:
                lines.append(f"| lockstep 100 Hz, cage lookahead_steps {k} {_spread(rows)}) | |")
        lines += _critical_path_rows(
            results["lockstep"].get("critical_path"),
            "lockstep 100 Hz critical path",
            "lockstep 100 Hz",
            with_sum=True,
        )
        lines += _critical_path_rows(
            results["lockstep"].get("critical_path_composed"),
            "composed, critical path",
            "composed",
            with_sum=False,
        )
        floor = results["lockstep"].get("middleware_floor")
        if floor and "rtf_ceiling_at_100_hz" in floor:
            lines.append(
                f"| middleware floor: 2-process Odometry → Float64 ping-pong, no work | "
                f"{floor['round_trips_per_s']:.0f} round trips/s ({floor['round_trip_us']:.0f} µs) = "
                f"RTF ceiling {floor['rtf_ceiling_at_100_hz']:.0f}× at 100 Hz | |"
            )
        profile = results["lockstep"].get("profile", {})
        for node, row in profile.get("nodes", {}).items():
            shares = ", ".join(
                f"{k} {100 * v:.0f} %" for k, v in row["share"].items() if v >= 0.005
            )
            lines.append(f"| lockstep profile, {node} (share of busy time) | {shares} | |")
    if "realtime" in results:
        for row in results["realtime"]["runs"]:
            rate_label = f"{row['rate_hz']:g} Hz" + (", composed" if row.get("composed") else "")
            row = dict(row, rate_hz=rate_label)
            lat = row["latency_ms"]
            fmt = lambda v: "—" if v is None else f"{v:.2f}"  # noqa: E731
            lines.append(
                f"| real time {row['rate_hz']}: latency median / p99 / max | {fmt(lat['median'])} / "
                f"{fmt(lat['p99'])} / {fmt(lat['max'])} ms | ≤ 1 / ≤ 2 ms |"
            )
            ext = row["latency_ms_seen_by_a_fourth_process"]
            lines.append(
                f"| real time {row['rate_hz']}: same, seen by a 4th process | {fmt(ext['median'])} / "
                f"{fmt(ext['p99'])} / {fmt(ext['max'])} ms | |"
            )
            lines.append(
                f"| real time {row['rate_hz']}: missed / late / unanswered steps in "
                f"{row['duration_s']:.0f} s; jitter std / max | {row['missed_steps']} / "
                f"{row.get('late_steps', '—')} / {row['unanswered_steps']}; "
                f"{fmt(row['timer_jitter_ms']['std'])} / {fmt(row['timer_jitter_ms']['max_abs'])} ms "
                f"| 0 at 100 Hz |"
            )
            for name, n in row["nodes"].items():
                lines.append(
                    f"| real time {row['rate_hz']}: {name} | {n['cpu_percent']:.1f} % CPU, "
                    f"{n['rss_mb']:.0f} MB RSS | |"
                )
    if "foxglove" in results and "median" in results["foxglove"]:
        median = results["foxglove"]["median"]
        for setup, label in (
            ("none", "alone"),
            ("idle", "with --foxglove, no client"),
            ("client", "with --foxglove and a client on every channel"),
        ):
            row = median[setup]
            cpu = (
                f", bridge {row['bridge_cpu_percent']:.0f} % CPU"
                if "bridge_cpu_percent" in row
                else ""
            )
            lines.append(
                f"| lockstep RTF at 100 Hz, {label} | {row['rtf']:.1f}× "
                f"({row['rtf_range'][0]:.1f}–{row['rtf_range'][1]:.1f}){cpu} | |"
            )
    if "mpc" in results:
        lines += markdown_rows(results["mpc"])
    if "startup" in results:
        lines += startup_rows(results["startup"])
    if "mpc_sea" in results:
        lines += mpc_sea_rows(results["mpc_sea"])
    return "\n".join(lines)


def merged(previous: dict, results: dict) -> dict:
    """``previous`` (an earlier results.json) with the sections of ``results`` replacing its
    own; each replaced section's machine, load and time go to ``machine_<name>_run``, so that
    figures from different runs stay told apart."""
    out = dict(previous)
    for name in results["sections"]:
        if name in results:
            out[name] = results[name]
            out[f"machine_{name}_run"] = {
                **results["machine"],
                "run": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                "quick": results["quick"],
            }
    out["sections"] = sorted(set(previous.get("sections", [])) | set(results["sections"]))
    return out


def previous_results(path: Path) -> dict:
    """The results.json ``--merge`` keeps; a clear error naming the file if it is not one."""
    if not path.exists():
        return {}
    try:
        previous = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise SystemExit(f"run.py --merge: {path} is not JSON ({error})") from None
    if not isinstance(previous, dict):
        raise SystemExit(f"run.py --merge: {path} holds no results object")
    return previous


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results.json"))
    parser.add_argument(
        "--quick", action="store_true", help="tiny sizes (the smoke test): seconds, not minutes"
    )
    parser.add_argument("--skip", nargs="*", default=[], choices=SECTIONS)
    parser.add_argument("--only", nargs="*", choices=SECTIONS)
    parser.add_argument(
        "--merge",
        action="store_true",
        help="keep --out's other sections (a re-run of some sections beside an earlier run)",
    )
    args = parser.parse_args(argv)
    sections = [s for s in (args.only or SECTIONS) if s not in args.skip]
    results: dict = {"machine": machine(), "quick": args.quick, "sections": sections}
    runners = {
        "mc": bench_mc,
        "scaling": bench_scaling,
        "lockstep": bench_lockstep,
        "realtime": bench_realtime,
        "foxglove": bench_foxglove,
        "mpc": lambda quick: bench_mpc(REPO, quick),
        "startup": bench_startup,
        "mpc_sea": bench_mpc_sea,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    previous = previous_results(out) if args.merge else None
    for name in sections:
        start = time.perf_counter()
        print(f"benchmark {name} ...", file=sys.stderr, flush=True)
        results[name] = runners[name](args.quick)
        results[name]["bench_wall_s"] = time.perf_counter() - start
        # written after every section: a later section's failure keeps the figures so far
        written = results if previous is None else merged(previous, results)
        out.write_text(json.dumps(written, indent=2) + "\n")
    print(markdown(results))
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
