"""Composition: the three nodes in one process (`auv launch --composed`, `auv compose`).

The composed graph must be the same graph: same truth as the offline simulation and,
bit for bit, as one process per node; stopped by a signal with exit 0; its death
reported; bad arguments named.
"""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from auv_bringup.composition import ComponentSpec, find_component, parse_components
from auv_cage_target.motions import SineMotion
from conftest import VENV_BIN
from graphutil import launch, rms_window
from test_graph_runtime import _alive, _children
from test_graph_tracking import offline, sine_args

AUV = str(VENV_BIN / "auv")
NOISE = ["-p", "auv_plant.noise_std_z:=0.01", "-p", "auv_plant.noise_std_q:=0.0005", "-p", "auv_plant.noise_seed:=3"]


# -- without ROS ------------------------------------------------------------------------
def test_parse_components_splits_per_node():
    specs = parse_components(["--node", "auv_dynamics", "plant", "--ros-args", "-p", "rate_hz:=50.0",
                              "--node", "auv_cage_target", "cage"])
    assert specs == [ComponentSpec("auv_dynamics", "plant", ["--ros-args", "-p", "rate_hz:=50.0"]),
                     ComponentSpec("auv_cage_target", "cage", [])]


@pytest.mark.parametrize("argv, problem", [
    ([], "no node given"),
    (["auv_dynamics", "plant"], "expected --node"),
    (["--node", "auv_dynamics"], "needs PACKAGE EXECUTABLE"),
    (["--node", "auv_dynamics", "--ros-args"], "needs PACKAGE EXECUTABLE"),
])
def test_parse_components_names_what_is_wrong(argv, problem):
    with pytest.raises(ValueError, match=problem):
        parse_components(argv)


def test_find_component_returns_the_node_classes():
    from auv_cage_target.node import CageTargetNode
    from auv_controllers.node import DepthAutopilotNode
    from auv_dynamics.node import PlantNode

    assert find_component("auv_dynamics", "plant") is PlantNode
    assert find_component("auv_controllers", "depth_autopilot") is DepthAutopilotNode
    assert find_component("auv_cage_target", "cage") is CageTargetNode
    with pytest.raises(ValueError, match=r"'auv' of package 'auv_bringup' is not a composable node"):
        find_component("auv_bringup", "auv")
    with pytest.raises(ValueError, match=r"composable: \['plant'\]"):
        find_component("auv_dynamics", "driver")
    with pytest.raises(ValueError, match="package 'no_such_pkg' is not installed"):
        find_component("no_such_pkg", "plant")


# -- the composed graph -----------------------------------------------------------------
def test_composed_graph_equals_offline_and_the_separate_processes(ros_env, tmp_path):
    composed = launch(ros_env, tmp_path, "--composed", "--sim-time", "--duration", "40", "--mode", "lq_servo",
                      *sine_args(1.0, 8.0), name="composed")
    assert composed.returncode == 0, composed.output[-3000:]
    assert "started composed" in composed.output
    t, depth = composed.truth[:, 0], composed.truth[:, 4]
    assert len(t) == 4001 and t[-1] == pytest.approx(40.0)
    reference = offline("lq_servo", SineMotion(10.0, 1.0, 8.0), 40.0, 10.0)
    np.testing.assert_allclose(depth, reference.state[:, 3], atol=1e-9, rtol=0)
    rms = rms_window(t, depth - SineMotion(10.0, 1.0, 8.0).sample(t).depth, 20.0, 40.0)
    assert rms <= 0.03, rms
    match = [line for line in composed.output.splitlines() if "lockstep 4000 steps" in line]
    assert match, composed.output[-2000:]
    print(match[0])

    # with noise and the SMC: one process per node gives the same truth, bit for bit
    runs = [launch(ros_env, tmp_path, *extra, "--sim-time", "--duration", "15", "--mode", "smc",
                   *sine_args(1.0, 8.0), *NOISE, name=f"noisy{i}") for i, extra in enumerate((["--composed"], []))]
    for run in runs:
        assert run.returncode == 0, run.output[-3000:]
    assert len(runs[0].truth) == 1501
    np.testing.assert_array_equal(runs[0].truth, runs[1].truth)


def cpus_allowed(pid: int) -> set[str]:
    """``Cpus_allowed_list`` of every thread of ``pid``."""
    out = set()
    for status in Path(f"/proc/{pid}/task").glob("*/status"):
        for line in status.read_text().splitlines():
            if line.startswith("Cpus_allowed_list:"):
                out.add(line.split(":", 1)[1].strip())
    return out


def test_composed_graph_stops_on_sigint_and_reports_its_death(ros_env, processes):
    started = processes.start([AUV, "launch", "--composed", "--cpu", "0"], ros_env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: [lines.append(line) for line in started.stdout], daemon=True)
    reader.start()
    # until every node reports OK (a fixed 6 s was too short for a pinned start on a loaded machine)
    deadline = time.monotonic() + 60.0
    ok = [f"[{node}]: diagnostic OK" for node in ("auv_plant", "depth_autopilot", "cage_target")]
    while not all(text in "".join(lines) for text in ok) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert started.poll() is None, "".join(lines)[-2000:]
    children = _children(started.pid)
    assert len(children) == 1, children  # one process holds the three nodes
    assert cpus_allowed(children[0]) == {"0"}  # every thread, rclpy's and Fast DDS's included
    sent = time.monotonic()
    os.kill(started.pid, signal.SIGINT)
    started.wait(timeout=15)
    assert time.monotonic() - sent < 5.0
    reader.join(timeout=5)
    output = "".join(lines)
    assert started.returncode == 0, output[-2000:]
    for text in ok:
        assert text in output, text
    time.sleep(0.2)
    assert not [pid for pid in children if _alive(pid)]

    dying = processes.start([AUV, "launch", "--composed"], ros_env)
    time.sleep(6.0)
    victim = _children(dying.pid)
    assert len(victim) == 1
    os.kill(victim[0], signal.SIGKILL)
    output, _ = dying.communicate(timeout=15)
    assert dying.returncode == 1
    assert "composed process of auv_plant, depth_autopilot, cage_target died (killed by SIGKILL)" in output, output


def test_compose_names_a_rejected_argument(ros_env):
    result = subprocess.run([AUV, "compose", "--node", "auv_cage_target", "cage",
                             "--node", "auv_dynamics", "plant", "--ros-args", "-p", "rate_hz:=5000.0"],
                            env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "error: auv_dynamics/plant:" in result.stderr and "rate_hz" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    result = subprocess.run([AUV, "compose", "--node", "auv_bringup", "auv"], env=ros_env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2
    assert "'auv' of package 'auv_bringup' is not a composable node" in result.stderr
    for extra, problem in ((["--cpu", "0"], "--cpu: only with --composed"),
                           (["--composed", "--cpu", "99"], "--cpu 99: not a CPU this process may run on")):
        result = subprocess.run([AUV, "launch", *extra], env=ros_env, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and problem in result.stderr, result.stderr
        assert "started" not in result.stdout


def test_recorder_holds_the_command_topic_until_it_has_the_started_nodes_topics():
    from types import SimpleNamespace

    from auv_bringup.launcher import recorder_hold

    specs = [SimpleNamespace(name=n) for n in ("auv_plant", "depth_autopilot", "cage_target")]
    assert recorder_hold(specs) == ["--hold", "/auv/plane_angle_cmd", "--hold-until", "/auv/odometry", "/clock",
                                    "/depth_autopilot/state_estimate", "/cage/odometry", "/cage/accel"]
    assert recorder_hold(specs[:2])[-1] == "/depth_autopilot/state_estimate"  # no cage started: not waited for
    assert recorder_hold([specs[0], specs[2]]) == []  # no autopilot: nobody publishes the command


def test_composed_lockstep_recording_is_complete_from_step_0(ros_env, tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "bag"
    run = launch(ros_env, tmp_path, "--composed", "--sim-time", "--duration", "5", "--record", str(bag))
    assert run.returncode == 0, run.output[-3000:]
    stamps: dict[str, set[int]] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            header = getattr(message, "header", None)
            if header is not None:
                stamps.setdefault(connection.topic, set()).add(header.stamp.sec * 10**9 + header.stamp.nanosec)
    for topic, count in (("/auv/odometry", 500), ("/depth_autopilot/state_estimate", 500),
                         ("/cage/odometry", 501), ("/cage/accel", 501)):
        assert stamps.get(topic) == {k * 10_000_000 for k in range(count)}, (topic, len(stamps.get(topic, ())))
