"""The graph at run time: bumpless mode switch through the parameter service, runner
shutdown (Ctrl-C / SIGTERM / --duration) and dead-node handling."""
from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
import yaml

from conftest import CONFIG_DIR, VENV_BIN

AUV = str(VENV_BIN / "auv")


def set_parameter(domain_id: int, node: str, name: str, value: str, timeout: float = 10.0) -> tuple[bool, str]:
    """Set a string parameter through the standard SetParameters service."""
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        client_node = rclpy.create_node("test_param_client", context=context)
        client = client_node.create_client(SetParameters, f"/{node}/set_parameters")
        assert client.wait_for_service(timeout_sec=timeout), f"/{node}/set_parameters not available"
        request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=value))])
        future = client.call_async(request)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(client_node)
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        result = future.result().results[0]
        client_node.destroy_node()
        return result.successful, result.reason
    finally:
        rclpy.try_shutdown(context=context)


def wait_rows(path, rows: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > rows * 60:
            return
        time.sleep(0.2)
    raise AssertionError(f"{path} did not grow to {rows} rows")


def test_runtime_mode_switch_is_bumpless(ros_env, tmp_path, processes):
    vehicle = yaml.safe_load((CONFIG_DIR / "vehicle.yaml").read_text())
    vehicle["input_matrix"][0] *= 0.9  # the truth's planes are 10 % weaker: the laws then differ
    truth_vehicle = tmp_path / "truth_vehicle.yaml"
    truth_vehicle.write_text(yaml.safe_dump(vehicle))
    truth = tmp_path / "truth.csv"
    launch = processes.start([AUV, "launch", "--sim-time", "--duration", "60", "--mode", "lq_servo",
                              "-p", f"auv_plant.truth_log:={truth}", "-p", f"auv_plant.vehicle_file:={truth_vehicle}",
                              "-p", "cage_target.motion:=sine", "-p", "auv_plant.initial_depth:=10.0"], ros_env)
    wait_rows(truth, 1500)
    ok, reason = set_parameter(int(ros_env["ROS_DOMAIN_ID"]), "depth_autopilot", "mode", "smc")
    assert ok, reason
    bad, reason = set_parameter(int(ros_env["ROS_DOMAIN_ID"]), "depth_autopilot", "mode", "pid")
    assert not bad and "mode must be one of" in reason
    output, _ = launch.communicate(timeout=120)
    assert launch.returncode == 0, output[-3000:]
    assert "applied ['mode']; mode smc" in output
    data = np.loadtxt(truth, delimiter=",", skiprows=1)
    plane = data[:, 5]
    assert len(plane) == 6001
    assert np.abs(np.diff(plane)).max() <= 1.0 * 0.01 + 1e-12  # never more than one rate-limit step


def _start(ros_env, processes, *extra):
    return processes.start([AUV, "launch", *extra], ros_env)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_runner_stops_cleanly_on_signal(ros_env, processes, signum):
    launch = _start(ros_env, processes)
    time.sleep(6.0)
    assert launch.poll() is None
    children = _children(launch.pid)
    assert len(children) >= 3
    sent = time.monotonic()
    os.kill(launch.pid, signum)
    output, _ = launch.communicate(timeout=15)
    assert time.monotonic() - sent < 5.0
    assert launch.returncode == 0, output[-2000:]
    time.sleep(0.2)
    assert not [pid for pid in children if _alive(pid)]


def test_runner_reports_a_dead_node(ros_env, processes):
    launch = _start(ros_env, processes)
    time.sleep(6.0)
    victims = [pid for pid in _children(launch.pid) if b"cage" in _cmdline(pid)]
    assert victims
    others = [pid for pid in _children(launch.pid) if pid not in victims]
    killed = time.monotonic()
    os.kill(victims[0], signal.SIGKILL)
    output, _ = launch.communicate(timeout=15)
    assert time.monotonic() - killed < 2.0 + 5.0  # reported at once, the others then stop within 5 s
    assert launch.returncode == 1
    assert "node 'cage_target' died (killed by SIGKILL)" in output
    assert not [pid for pid in others if _alive(pid)]


def test_runner_duration_and_bad_config(ros_env, tmp_path):
    result = subprocess.run([AUV, "launch", "--duration", "4"], env=ros_env, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stdout[-2000:]
    assert "duration 4.0 s reached" in result.stdout
    config = tmp_path / "config"
    config.mkdir()
    for name in ("graph.yaml", "plant.yaml", "depth_autopilot.yaml", "cage.yaml", "autopilot.yaml"):
        (config / name).write_text((CONFIG_DIR / name).read_text())
    vehicle = yaml.safe_load((CONFIG_DIR / "vehicle.yaml").read_text())
    vehicle["system_matrix"][0][0] = "fast"
    (config / "vehicle.yaml").write_text(yaml.safe_dump(vehicle))
    started = time.monotonic()
    result = subprocess.run([AUV, "launch", "--config-dir", str(config)], env=ros_env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode != 0
    assert "vehicle.yaml" in result.stderr and "'system_matrix'" in result.stderr
    assert "started" not in result.stdout  # no node was started
    assert time.monotonic() - started < 10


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
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    plant = processes.start([AUV, "run", "auv_dynamics", "plant", "--ros-args", "-p", "rate_hz:=100.0"], ros_env)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    received: list[tuple[int, float]] = []
    try:
        node = rclpy.create_node("test_stall_listener", context=context)
        node.create_subscription(Odometry, "/auv/odometry", lambda m: received.append(
            (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, time.time())),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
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
        os.kill(plant.pid, signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(plant.pid, signal.SIGCONT)
        spin_for(1.5)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    stamps = np.array([s for s, _ in received], dtype=np.int64)
    lag = np.array([a - s * 1e-9 for s, a in received])
    steps = np.diff(stamps)
    assert np.all(steps == 10_000_000), f"stamp steps {sorted(set(steps.tolist()))[:5]} ns: a step was lost"
    print(f"stall: {len(stamps)} steps, max arrival lag {lag.max():.3f} s, final lag {lag[-20:].mean() * 1e3:.1f} ms")
    assert lag.max() > 0.2  # the stalled steps went out late, at once
    assert abs(np.median(lag[-20:])) < 0.05  # and the plant is back on the wall clock
