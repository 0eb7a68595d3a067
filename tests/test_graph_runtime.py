"""The graph at run time: bumpless mode switch through the parameter service, runner
shutdown (Ctrl-C / SIGTERM / --duration) and dead-node handling."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
import rclpy
import yaml
from conftest import CONFIG_DIR, VENV_BIN
from events import file_rows, wait_until
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_client import GraphClient

from auv_bringup.launcher import NODE_STOP

AUV = str(VENV_BIN / "auv")


def test_runtime_mode_switch_is_bumpless(ros_env, tmp_path, processes):
    vehicle = yaml.safe_load((CONFIG_DIR / "vehicle.yaml").read_text())
    vehicle["input_matrix"][0] *= 0.9  # the truth's planes are 10 % weaker: the laws then differ
    truth_vehicle = tmp_path / "truth_vehicle.yaml"
    truth_vehicle.write_text(yaml.safe_dump(vehicle))
    truth = tmp_path / "truth.csv"
    # no --duration: the graph runs until stopped, however fast the lockstep loop goes
    launch = processes.watch(
        [
            AUV,
            "launch",
            "--sim-time",
            "--mode",
            "lq_servo",
            "-p",
            f"auv_plant.truth_log:={truth}",
            "-p",
            f"auv_plant.vehicle_file:={truth_vehicle}",
            "-p",
            "cage_target.motion:=sine",
            "-p",
            "auv_plant.initial_depth:=10.0",
        ],
        ros_env,
    )
    wait_until(
        lambda: file_rows(truth) > 1000, f"1000 rows in {truth.name}"
    )  # tracking, capture done
    with GraphClient(int(ros_env["ROS_DOMAIN_ID"])) as client:
        ok, reason = client.set_parameter("depth_autopilot", "mode", "smc")
        assert ok, reason
        switched = file_rows(truth)
        bad, reason = client.set_parameter("depth_autopilot", "mode", "pid")
        assert not bad and "mode must be one of" in reason
    launch.wait_for(re.escape("applied ['mode']; mode smc"))
    wait_until(
        lambda: file_rows(truth) > switched + 500, "5 s after the switch"
    )  # the blend is 1 s
    launch.send_signal(signal.SIGINT)
    code, output = launch.finish()
    assert code == 0, output[-3000:]
    lines = truth.read_text().splitlines()[1:]
    plane = np.array([float(line.split(",")[5]) for line in lines if line.count(",") == 6])
    assert len(plane) > switched + 500
    assert (
        np.abs(np.diff(plane)).max() <= 1.0 * 0.01 + 1e-12
    )  # never more than one rate-limit step


NODES = ("auv_plant", "depth_autopilot", "cage_target")


def _start_and_wait_up(ros_env, processes, *extra):
    """``auv launch`` with every node past its start (each logged its first diagnostic)."""
    launch = processes.watch([AUV, "launch", *extra], ros_env)
    for node in NODES:
        launch.wait_for(rf"\[{node}\]: diagnostic (OK|WARN)")
    return launch


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_runner_stops_cleanly_on_signal(ros_env, processes, signum):
    launch = _start_and_wait_up(ros_env, processes)
    assert launch.poll() is None
    children = _children(launch.pid)
    assert len(children) >= 3
    sent = time.monotonic()
    os.kill(launch.pid, signum)
    code, output = launch.finish()
    assert (
        time.monotonic() - sent < NODE_STOP[1] + 1.0
    )  # the runner's SIGKILL bound, and its shm clean
    assert code == 0, output[-2000:]
    wait_until(lambda: not [pid for pid in children if _alive(pid)], "every node reaped")


def test_runner_reports_a_dead_node(ros_env, processes):
    launch = _start_and_wait_up(ros_env, processes)
    victims = [pid for pid in _children(launch.pid) if b"cage" in _cmdline(pid)]
    assert victims
    others = [pid for pid in _children(launch.pid) if pid not in victims]
    killed = time.monotonic()
    os.kill(victims[0], signal.SIGKILL)
    code, output = launch.finish()
    assert (
        time.monotonic() - killed < 2.0 + NODE_STOP[1] + 1.0
    )  # reported at once, the others stopped
    assert code == 1
    assert "node 'cage_target' died (killed by SIGKILL)" in output
    assert not [pid for pid in others if _alive(pid)]


def test_runner_duration_and_bad_config(ros_env, tmp_path):
    result = subprocess.run(
        [AUV, "launch", "--duration", "4"], env=ros_env, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stdout[-2000:]
    assert "duration 4.0 s reached" in result.stdout
    config = tmp_path / "config"
    config.mkdir()
    for name in (
        "graph.yaml",
        "plant.yaml",
        "depth_autopilot.yaml",
        "cage.yaml",
        "autopilot.yaml",
        "autopilot_paper.yaml",
    ):
        (config / name).write_text((CONFIG_DIR / name).read_text())
    vehicle = yaml.safe_load((CONFIG_DIR / "vehicle.yaml").read_text())
    vehicle["system_matrix"][0][0] = "fast"
    (config / "vehicle.yaml").write_text(yaml.safe_dump(vehicle))
    result = subprocess.run(
        [AUV, "launch", "--config-dir", str(config)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode != 0
    assert "vehicle.yaml" in result.stderr and "'system_matrix'" in result.stderr
    assert "started" not in result.stdout  # no node was started


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as handle:
            return handle.read()
    except OSError:
        return b""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().split()[2] != "Z"
    except OSError:
        return False


def test_real_time_plant_catches_up_after_a_stall(processes, ros_env):
    """SIGSTOP the real-time plant for 0.3 s: no step is lost, every stamp is start + k/100 s,
    the stalled steps go out at once after SIGCONT, and the plant is back on the wall clock."""

    plant = processes.start(
        [AUV, "run", "auv_dynamics", "plant", "--ros-args", "-p", "rate_hz:=100.0"], ros_env
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    received: list[tuple[int, float]] = []
    try:
        node = rclpy.create_node("test_stall_listener", context=context)
        node.create_subscription(
            Odometry,
            "/auv/odometry",
            lambda m: received.append(
                (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, time.time())
            ),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
        )
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def spin_for(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)

        deadline = time.monotonic() + 30
        while not received and time.monotonic() < deadline:
            spin_for(0.1)
        assert received, "no odometry from the plant"
        spin_for(1.0)
        # from 0.5 s before the stall on: a start-up under load may have made the plant skip
        # ahead (more than MAX_CATCH_UP behind, by design), which is not this test's claim
        before = max(0, len(received) - 50)
        os.kill(plant.pid, signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(plant.pid, signal.SIGCONT)
        spin_for(1.5)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    received = received[before:]
    stamps = np.array([s for s, _ in received], dtype=np.int64)
    lag = np.array([a - s * 1e-9 for s, a in received])
    steps = np.diff(stamps)
    assert np.all(steps == 10_000_000), (
        f"stamp steps {sorted(set(steps.tolist()))[:5]} ns: a step was lost"
    )
    print(
        f"stall: {len(stamps)} steps, max arrival lag {lag.max():.3f} s, final lag {lag[-20:].mean() * 1e3:.1f} ms"
    )
    assert lag.max() > 0.2  # the stalled steps went out late, at once
    assert abs(np.median(lag[-20:])) < 0.05  # and the plant is back on the wall clock
