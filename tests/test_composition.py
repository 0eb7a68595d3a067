"""Composition: the three nodes in one process (`auv launch --composed`, `auv compose`).

The composed graph must be the same graph: same truth as the offline simulation and,
bit for bit, as one process per node; stopped by a signal with exit 0; its death
reported; bad arguments named.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import VENV_BIN
from events import wait_until
from graphutil import NOISE, NOISE_SEED
from test_graph_runtime import _alive, _children
from test_graph_tracking import MODEL, SETTINGS

from auv_bringup.composition import ComponentSpec, find_component, parse_components
from auv_bringup.launcher import NODE_STOP, recorder_hold
from auv_cage_target.cage_node import CageTargetNode
from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot_node import DepthAutopilotNode
from auv_dynamics.plant import PlantSettings
from auv_dynamics.plant_node import PlantNode
from auv_sim.simulation import Scenario, simulate

GRAPH_GROUP = "graph_sim"
"""Its recordings run in lockstep sim time, beside the real-time group (tests/conftest.py)."""
AUV = str(VENV_BIN / "auv")
OK_LINES = [f"[{node}]: diagnostic OK" for node in ("auv_plant", "depth_autopilot", "cage_target")]


# -- without ROS ------------------------------------------------------------------------
def test_parse_components_splits_per_node():
    specs = parse_components(
        [
            "--node",
            "auv_dynamics",
            "plant",
            "--ros-args",
            "-p",
            "rate_hz:=50.0",
            "--node",
            "auv_cage_target",
            "cage",
        ]
    )
    assert specs == [
        ComponentSpec("auv_dynamics", "plant", ["--ros-args", "-p", "rate_hz:=50.0"]),
        ComponentSpec("auv_cage_target", "cage", []),
    ]


@pytest.mark.parametrize(
    "argv, problem",
    [
        ([], "no node given"),
        (["auv_dynamics", "plant"], "expected --node"),
        (["--node", "auv_dynamics"], "needs PACKAGE EXECUTABLE"),
        (["--node", "auv_dynamics", "--ros-args"], "needs PACKAGE EXECUTABLE"),
    ],
)
def test_parse_components_names_what_is_wrong(argv, problem):
    with pytest.raises(ValueError, match=problem):
        parse_components(argv)


def test_find_component_returns_the_node_classes():
    assert find_component("auv_dynamics", "plant") is PlantNode
    assert find_component("auv_controllers", "depth_autopilot") is DepthAutopilotNode
    assert find_component("auv_cage_target", "cage") is CageTargetNode
    with pytest.raises(
        ValueError, match=r"'auv' of package 'auv_bringup' is not a composable node"
    ):
        find_component("auv_bringup", "auv")
    with pytest.raises(ValueError, match=r"composable: \['plant'\]"):
        find_component("auv_dynamics", "driver")
    with pytest.raises(ValueError, match="package 'no_such_pkg' is not installed"):
        find_component("no_such_pkg", "plant")


# -- the composed graph -----------------------------------------------------------------
def test_composed_graph_equals_offline(recorded_composed):
    """Composed, SMC, seeded sensor noise: the offline simulation of the same scenario, hence
    also the separate processes (which equal it, test_graph_tracking)."""
    truth, output = recorded_composed.run.truth, recorded_composed.run.output
    assert re.search(r"started (recorder, )?composed \(", output), output[-2000:]
    assert len(truth) == 1501 and truth[-1, 0] == pytest.approx(15.0)
    plant = PlantSettings(
        initial_state=(0.0, 0.0, 0.0, 10.0), noise_std=NOISE, noise_seed=NOISE_SEED
    )
    reference = simulate(
        Scenario(
            MODEL, SETTINGS.with_changes(mode="smc"), SineMotion(10.0, 1.0, 8.0), 15.0, plant=plant
        )
    )
    np.testing.assert_allclose(truth[:, 1:5], reference.state, atol=1e-9, rtol=0)
    np.testing.assert_allclose(truth[1:, 5], reference.plane[:-1], atol=1e-9, rtol=0)
    match = [line for line in output.splitlines() if "lockstep 1500 steps" in line]
    assert match, output[-2000:]
    print(match[0])


def cpus_allowed(pid: int) -> set[str]:
    """``Cpus_allowed_list`` of every thread of ``pid``."""
    out = set()
    for status in Path(f"/proc/{pid}/task").glob("*/status"):
        for line in status.read_text().splitlines():
            if line.startswith("Cpus_allowed_list:"):
                out.add(line.split(":", 1)[1].strip())
    return out


def test_composed_graph_stops_on_sigint_and_reports_its_death(ros_env, processes):
    started = processes.watch([AUV, "launch", "--composed", "--cpu", "0"], ros_env)
    for text in OK_LINES:  # every node up and reporting OK
        started.wait_for(re.escape(text))
    assert started.poll() is None, started.output[-2000:]
    children = _children(started.pid)
    assert len(children) == 1, children  # one process holds the three nodes
    assert cpus_allowed(children[0]) == {"0"}  # every thread, rclpy's and Fast DDS's included
    sent = time.monotonic()
    os.kill(started.pid, signal.SIGINT)
    code, output = started.finish()
    assert (
        time.monotonic() - sent < NODE_STOP[1] + 1.0
    )  # the runner's SIGKILL bound, and its shm clean
    assert code == 0, output[-2000:]
    wait_until(lambda: not [pid for pid in children if _alive(pid)], "the composed process reaped")

    dying = processes.watch([AUV, "launch", "--composed"], ros_env)
    for text in OK_LINES:
        dying.wait_for(re.escape(text))
    victim = _children(dying.pid)
    assert len(victim) == 1
    os.kill(victim[0], signal.SIGKILL)
    code, output = dying.finish()
    assert code == 1
    assert (
        "composed process of auv_plant, depth_autopilot, cage_target died (killed by SIGKILL)"
        in output
    ), output


def test_compose_names_a_rejected_argument(ros_env):
    result = subprocess.run(
        [
            AUV,
            "compose",
            "--node",
            "auv_cage_target",
            "cage",
            "--node",
            "auv_dynamics",
            "plant",
            "--ros-args",
            "-p",
            "rate_hz:=5000.0",
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    assert "error: auv_dynamics/plant:" in result.stderr and "rate_hz" in result.stderr, (
        result.stderr
    )
    assert "Traceback" not in result.stderr
    result = subprocess.run(
        [AUV, "compose", "--node", "auv_bringup", "auv"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "'auv' of package 'auv_bringup' is not a composable node" in result.stderr
    for extra, problem in (
        (["--cpu", "0"], "--cpu: only with --composed"),
        (["--composed", "--cpu", "99"], "--cpu 99: not a CPU this process may run on"),
    ):
        result = subprocess.run(
            [AUV, "launch", *extra], env=ros_env, capture_output=True, text=True, timeout=60
        )
        assert result.returncode == 2 and problem in result.stderr, result.stderr
        assert "started" not in result.stdout


def test_recorder_holds_the_command_topic_until_it_has_the_started_nodes_topics():
    specs = [SimpleNamespace(name=n) for n in ("auv_plant", "depth_autopilot", "cage_target")]
    assert recorder_hold(specs) == [
        "--hold",
        "/auv/plane_angle_cmd",
        "--hold-until",
        "/auv/odometry",
        "/clock",
        "/depth_autopilot/state_estimate",
        "/cage/odometry",
        "/cage/accel",
    ]
    assert (
        recorder_hold(specs[:2])[-1] == "/depth_autopilot/state_estimate"
    )  # no cage started: not waited for
    assert recorder_hold([specs[0], specs[2]]) == []  # no autopilot: nobody publishes the command


def test_composed_lockstep_recording_is_complete_from_step_0(recorded_composed):
    stamps: dict[str, set[int]] = {}
    for topic, messages in recorded_composed.messages.items():
        for _, message in messages if topic != "_types" else ():
            header = getattr(message, "header", None)
            if header is not None:
                stamps.setdefault(topic, set()).add(
                    header.stamp.sec * 10**9 + header.stamp.nanosec
                )
    for topic, count in (
        ("/auv/odometry", 1500),
        ("/depth_autopilot/state_estimate", 1500),
        ("/cage/odometry", 1501),
        ("/cage/accel", 1501),
    ):
        assert stamps.get(topic) == {k * 10_000_000 for k in range(count)}, (
            topic,
            len(stamps.get(topic, ())),
        )
