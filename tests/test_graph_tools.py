"""The tools against the real graph: a recorded lockstep run read back with rosbags,
the report's numbers recomputed from the bag, echo / hz / param round trips on live nodes."""

from __future__ import annotations

import json
import subprocess
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR, VENV_BIN

from auv_cage_target.motions import SineMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim.simulation import Scenario, simulate

GRAPH_GROUP = "graph_sim"
"""Its recordings run in lockstep sim time, beside the real-time group (tests/conftest.py)."""
AUV = str(VENV_BIN / "auv")
GRAPH_TOPICS = {
    "/auv/odometry": "nav_msgs/msg/Odometry",
    "/auv/plane_angle_cmd": "std_msgs/msg/Float64",
    "/cage/odometry": "nav_msgs/msg/Odometry",
    "/cage/accel": "geometry_msgs/msg/AccelStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/depth_autopilot/state_estimate": "nav_msgs/msg/Odometry",
}


@pytest.fixture(scope="module")
def recorded(recorded_graph):
    """The session's recorded 60 s SMC run (conftest ``recorded_graph``)."""
    return recorded_graph.bag, recorded_graph.run, recorded_graph.messages


def test_bag_has_every_graph_topic_with_its_type_and_rate(recorded):
    bag, run, messages = recorded
    types = messages["_types"]
    for topic, msgtype in GRAPH_TOPICS.items():
        assert types.get(topic) == msgtype, topic
    steps = 6000  # 60 s at 100 Hz; the plant stops at t = 60 s before publishing it
    # complete from step 0: the recorder subscribes to the command topic (which the plant waits
    # for) only once it holds every other graph topic (auv launch passes --hold/--hold-until)
    assert len(messages["/auv/plane_angle_cmd"]) == steps
    for topic, count in (
        ("/auv/odometry", steps),
        ("/depth_autopilot/state_estimate", steps),
        ("/cage/odometry", steps + 1),
        ("/cage/accel", steps + 1),
    ):  # the cage's sample 60 s ahead
        stamps = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in messages[topic]}
        assert stamps == {k * 10_000_000 for k in range(count)}, (topic, len(stamps))
    clock = {m.clock.sec * 10**9 + m.clock.nanosec for _, m in messages["/clock"]}
    assert clock == {k * 10_000_000 for k in range(steps)}
    for topic in GRAPH_TOPICS:
        stamps = np.array([t for t, _ in messages[topic]])
        assert np.all(np.diff(stamps) >= 0), f"{topic}: bag timestamps not monotonic"
    header = np.array(
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in messages["/auv/odometry"]]
    )
    assert np.all(np.diff(header) >= 0)  # a re-sent step 0 (lockstep start-up) may appear twice
    assert len(np.unique(header)) == steps


def test_bag_values_equal_what_the_nodes_published(recorded):
    _, run, messages = recorded
    truth = (
        run.truth
    )  # t, q, theta, w, z, delta, stamp (delta of row k: the plane held over step k-1 -> k)
    by_time = {round(t * 100): row for t, *row in truth}
    odometry = messages["/auv/odometry"]
    for _, m in odometry:
        k = round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) * 100)
        q, theta, w, z = by_time[k][:4]
        assert (
            m.pose.pose.position.z == z
            and m.twist.twist.linear.z == w
            and m.twist.twist.angular.y == q
        )
        assert 2 * np.arctan2(
            m.pose.pose.orientation.y, m.pose.pose.orientation.w
        ) == pytest.approx(theta, abs=1e-15)
        assert (m.header.frame_id, m.child_frame_id) == ("odom_ned", "base_link_frd")
    commands = np.array([m.data for _, m in messages["/auv/plane_angle_cmd"]])
    applied = truth[1:, 5]
    np.testing.assert_array_equal(commands, applied)  # every command, applied as sent
    cage = messages["/cage/odometry"]
    t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in cage])
    np.testing.assert_allclose(
        [m.pose.pose.position.z for _, m in cage], 10.0 + np.sin(2 * np.pi * t / 8.0), atol=1e-12
    )


def test_metadata_has_rosbag2_jazzy_fields(recorded):
    bag, _, _ = recorded
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    for key in (
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "relative_file_paths",
        "files",
        "compression_format",
        "compression_mode",
        "custom_data",
        "ros_distro",
    ):
        assert key in info, key
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    odometry = topics["/auv/odometry"]["topic_metadata"]
    assert (
        odometry["type"] == "nav_msgs/msg/Odometry" and odometry["serialization_format"] == "cdr"
    )
    assert odometry["type_description_hash"].startswith("RIHS01_")
    assert "offered_qos_profiles" in odometry
    assert (
        sum(t["message_count"] for t in info["topics_with_message_count"]) == info["message_count"]
    )


def test_report_numbers_recomputed_from_the_bag(recorded, tmp_path):
    bag, _, messages = recorded
    result = subprocess.run(
        [AUV, "report", str(bag), "-o", str(tmp_path), "--settle", "10"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in ("paper_stack.png", "phase.png", "tracking_error.png"):
        assert (tmp_path / name).stat().st_size > 20_000, name
    # independent: vehicle depth at each odometry stamp minus the cage depth at the same stamp
    cage = {
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m.pose.pose.position.z
        for _, m in messages["/cage/odometry"]
    }
    errors = []
    for _, m in messages["/auv/odometry"]:
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        if stamp >= 10 * 10**9 and stamp in cage:
            errors.append(m.pose.pose.position.z - cage[stamp])
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert summary["rms_depth_error_m"] == pytest.approx(rms, rel=0.05, abs=2e-4)
    # step k + 1 holds command k (the last answer is never applied), whatever order the recorder
    # took the two topics in (a lagging recorder takes one topic's queue ahead)
    held = np.array([m.data for _, m in messages["/auv/plane_angle_cmd"]])[:-1]
    assert (
        summary["plane_alignment"]["method"] == "lockstep"
        and summary["plane_alignment"]["lag"] == 0
    )
    assert summary["plane_rms_rad"] == pytest.approx(float(np.sqrt(np.mean(held**2))), rel=1e-9)
    assert summary["plane_rate_rms_rad_s"] == pytest.approx(
        float(np.sqrt(np.mean((np.diff(held) / 0.01) ** 2))), rel=1e-6
    )


def run_tools(env, *commands: tuple[str, ...], timeout=60.0) -> list[subprocess.CompletedProcess]:
    """Run several ``auv`` commands at once (each mostly waits for discovery); results in order."""

    def one(args):
        if (
            args[0] == "param"
        ):  # discovery of a fresh tool node can take seconds on a loaded machine
            args = (*args, "--timeout", "20")
        return subprocess.run(
            [AUV, *args], env=env, capture_output=True, text=True, timeout=timeout
        )

    with ThreadPoolExecutor(max_workers=len(commands)) as pool:
        return list(pool.map(one, commands))


def test_echo_hz_and_param_round_trips_on_the_live_graph(ros_env, processes):
    graph = processes.watch([AUV, "launch", "-p", "cage_target.motion:=sine"], ros_env)
    graph.wait_for(r"\[depth_autopilot\]: diagnostic OK")  # commanding (tracking or cage back)
    once, field, hz, mode, listed = run_tools(
        ros_env,
        ("topic", "echo", "/auv/plane_angle_cmd", "--once", "--timeout", "10"),
        ("topic", "echo", "/cage/odometry", "--field", "pose.pose.position.z", "--count", "3"),
        ("topic", "hz", "/auv/odometry", "--duration", "2"),
        ("param", "get", "depth_autopilot", "mode"),
        ("param", "list", "depth_autopilot"),
    )
    assert once.returncode == 0, once.stderr
    assert once.stdout.startswith("data: ") and once.stdout.rstrip().endswith("---")
    assert abs(float(once.stdout.split()[1])) <= 0.4
    depths = [float(line) for line in field.stdout.split() if line != "---"]
    assert len(depths) == 3 and all(9.0 - 1e-9 <= d <= 11.0 + 1e-9 for d in depths)
    # the live rate is wall time on a shared machine; hz's arithmetic is proved offline
    rates = [
        float(line.split()[-1])
        for line in hz.stdout.splitlines()
        if line.startswith("average rate")
    ]
    assert rates and 50.0 < rates[-1] < 200.0, hz.stdout
    assert mode.stdout.strip() == "String value is: lq_servo"
    for name in ("mode", "feedforward", "plane_limit", "depth_offset", "input_timeout"):
        assert name in listed.stdout
    ok, converted, refused = run_tools(
        ros_env,
        ("param", "set", "/depth_autopilot", "mode", "smc"),
        ("param", "set", "depth_autopilot", "depth_offset", "1"),  # an int for a double
        ("param", "set", "depth_autopilot", "plane_limit", "0.6"),
    )
    assert ok.returncode == 0 and "Set parameter successful" in ok.stdout
    assert converted.returncode == 0, converted.stdout + converted.stderr
    assert (
        refused.returncode == 1
        and "above the vehicle file's physical limit" in refused.stdout + refused.stderr
    )
    mode, offset = run_tools(
        ros_env,
        ("param", "get", "depth_autopilot", "mode"),
        ("param", "get", "depth_autopilot", "depth_offset"),
    )
    assert mode.stdout.strip() == "String value is: smc"
    assert offset.stdout.strip() == "Double value is: 1.0"
    assert graph.poll() is None  # nothing of this disturbed the graph


def test_recorded_smc_run_equals_the_offline_simulation(recorded_graph):
    """The session's recorded 60 s SMC run on the 1 m / 8 s sine (its bag serves the tool tests)."""
    truth = recorded_graph.run.truth
    assert len(truth) == 6001
    reference = simulate(
        Scenario(
            load_vehicle(CONFIG_DIR / "vehicle.yaml"),
            load_settings(CONFIG_DIR / "autopilot.yaml").with_changes(mode="smc"),
            SineMotion(10.0, 1.0, 8.0),
            60.0,
            plant=PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)),
        )
    )
    np.testing.assert_allclose(truth[:, 1:5], reference.state, atol=1e-9, rtol=0)
    np.testing.assert_allclose(truth[1:, 5], reference.plane[:-1], atol=1e-9, rtol=0)
