"""``auv foxglove`` and its layout, checked with Foxglove's own reference client.

The graph test runs one lockstep scenario with a bag recorder and the bridge beside it;
Foxglove's reference client ``@foxglove/ws-protocol`` (``tests/foxglove_client/client.js``,
with Foxglove's ROS 2 message parser and CDR reader) connects, checks the channels, subscribes
to the two odometry topics, decodes them, and the depths it got must equal the bag's, the
plant's truth log and the cage's closed-form sine at the same stamps. The layout's user
scripts (TypeScript) run in node on hand-made events against closed-form answers.
Client tests skip where the machine has no ``node``; they fail where it has one but
``make setup`` did not install ``tests/node_modules``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from graphutil import AUV, SINE_1M_8S, read_bag
from rosbags.highlevel import AnyReader
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Nodetype

from auv_bringup.cmd_foxglove import (
    DEFAULT_PORT,
    LOOPBACK,
    add_arguments,
    bind_address,
    check_arguments,
)
from auv_bringup.launcher import add_arguments as launch_arguments
from auv_bringup.launcher import foxglove_command
from auv_bringup.tools.foxglove_bridge import SubscriberCount, ros2msg_schema, served
from auv_bringup.tools.foxglove_layout import (
    CAPTURE_READY_TOPIC,
    DEPTH_ERROR_TOPIC,
    PLANE_LIMITS_TOPIC,
    LayoutSettings,
    build_layout,
    layout_json,
    settings_from_config,
)
from auv_dynamics.model import load_vehicle
from auv_ros.contract import AUTOPILOT_NODE, TOPIC_TYPES

TESTS = Path(__file__).resolve().parent
CLIENT = TESTS / "foxglove_client" / "client.js"
RUN_SCRIPT = TESTS / "foxglove_client" / "run_script.js"
NODE = shutil.which("node")
SHARE = Path(sys.prefix) / "share"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
LAYOUT_FILE = CONFIG_DIR / "foxglove_layout.json"
SERVED_TYPES = {
    **TOPIC_TYPES,
    f"/{AUTOPILOT_NODE}/state_estimate": "nav_msgs/msg/Odometry",
    CAPTURE_READY_TOPIC: "std_msgs/msg/Bool",
}
"""The types the layout's topics carry."""


def need_client() -> str:
    """``node``, with the pinned client installed; skip without node, fail without the install."""
    if NODE is None:
        pytest.skip("no node on this machine (Foxglove's reference client runs in node)")
    assert (TESTS / "node_modules" / ".installed").exists(), (
        "tests/node_modules is missing: run `make setup` (npm ci of tests/package-lock.json)"
    )
    return NODE


# ------------------------------------------------------------------ bridge core --
def test_bridge_binds_loopback_unless_exposed():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    default = parser.parse_args([])
    assert (
        (default.port, bind_address(default.expose))
        == (DEFAULT_PORT, LOOPBACK)
        == (8765, "127.0.0.1")
    )
    assert bind_address(parser.parse_args(["--expose"]).expose) == "0.0.0.0"
    assert bind_address(parser.parse_args(["--expose", "192.0.2.7"]).expose) == "192.0.2.7"
    with pytest.raises(ValueError, match="--port: 70000"):
        check_arguments(parser.parse_args(["--port", "70000"]))
    with pytest.raises(ValueError, match="--polling-interval"):
        check_arguments(parser.parse_args(["--polling-interval", "0"]))


def test_launch_starts_the_bridge_on_request():
    parser = argparse.ArgumentParser()
    launch_arguments(parser)
    assert parser.parse_args([]).foxglove is None
    assert parser.parse_args(["--foxglove"]).foxglove == 8765
    assert parser.parse_args(["--foxglove", "9001"]).foxglove == 9001
    command = foxglove_command(9001, sim_time=True)
    assert command[0].endswith("/bin/auv") and command[1:] == [
        "foxglove",
        "--port",
        "9001",
        "--use-sim-time",
    ]
    assert foxglove_command(8765, sim_time=False)[1:] == ["foxglove", "--port", "8765"]


def test_served_topics():
    assert served("/auv/odometry", None, include_hidden=False)
    assert not served("/_auv_bag_record/x", None, include_hidden=False)
    assert served("/_auv_bag_record/x", None, include_hidden=True)
    assert served("/cage/odometry", {"/cage/odometry"}, include_hidden=False)
    assert not served("/auv/odometry", {"/cage/odometry"}, include_hidden=False)


def test_subscriber_count_follows_the_clients():
    counts = SubscriberCount()
    assert counts.wanted() == set() and not counts.changed()
    counts.add(3, client_id=1)
    counts.add(3, client_id=2)
    counts.add(4, client_id=1)
    assert counts.changed() and not counts.changed()  # reported once
    counts.remove(3, client_id=1)
    assert counts.wanted() == {3, 4}  # client 2 still watches channel 3
    counts.remove(3, client_id=2)
    counts.remove(4, client_id=1)
    assert counts.changed() and counts.wanted() == set()


PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


def msg_fields(msgtype: str) -> list[tuple[str, str]]:
    """(type, name) lines of the installed .msg file of ``pkg/msg/Type``, comments and constants left out."""
    package, _, name = msgtype.split("/")
    out = []
    for line in (SHARE / package / "msg" / f"{name}.msg").read_text().splitlines():
        words = line.split("#", 1)[0].split()
        if len(words) >= 2 and "=" not in words[1] and "=" not in "".join(words[:2]):
            out.append((words[0], words[1]))
    return out


def qualified(ftype: str, package: str) -> tuple[str, str | None]:
    """(``ftype`` with a same-package message type named ``package/Type``, that ``pkg/Type`` or None)."""
    base = re.sub(r"(\[[^\]]*\]|<=\d+)+$", "", ftype)
    if base in PRIMITIVES:
        return ftype, None
    full = base if "/" in base else f"{package}/{base}"
    return full + ftype[len(base) :], full


def msg_dependencies(msgtype: str) -> set[str]:
    """Every ``pkg/Type`` the .msg files of ``msgtype`` use, transitively (read from the files)."""
    found: set[str] = set()
    pending = [msgtype]
    while pending:
        current = pending.pop()
        for ftype, _ in msg_fields(current):
            _, full = qualified(ftype, current.split("/")[0])
            if full is not None and full not in found:
                found.add(full)
                pending.append(full.replace("/", "/msg/"))
    return found


@pytest.mark.parametrize(
    "msgtype",
    [
        "nav_msgs/msg/Odometry",
        "diagnostic_msgs/msg/DiagnosticArray",
        "std_msgs/msg/Float64",
        "geometry_msgs/msg/AccelStamped",
    ],
)
def test_schema_is_the_msg_text_with_every_dependency(msgtype):
    blocks = ros2msg_schema(TYPESTORE, msgtype).decode().split("=" * 80 + "\n")
    first = [tuple(line.split()[:2]) for line in blocks[0].splitlines() if line.strip()]
    package = msgtype.split("/")[0]
    assert first == [(qualified(ftype, package)[0], name) for ftype, name in msg_fields(msgtype)]
    named = {block.splitlines()[0].removeprefix("MSG: ") for block in blocks[1:]}
    assert named == msg_dependencies(msgtype)


# ----------------------------------------------------------------------- layout --
def test_layout_file_is_the_one_built_from_the_config():
    assert LAYOUT_FILE.read_text() == layout_json(settings_from_config(CONFIG_DIR)), (
        "src/auv_bringup/config/foxglove_layout.json is stale: auv foxglove --write-layout src/auv_bringup/config/foxglove_layout.json"
    )


def test_layout_plane_limit_is_the_autopilot_limit(tmp_path):
    vehicle = load_vehicle(CONFIG_DIR / "vehicle.yaml")
    params = yaml.safe_load((CONFIG_DIR / "depth_autopilot.yaml").read_text())[AUTOPILOT_NODE][
        "ros__parameters"
    ]
    expected = min(vehicle.plane_limit, params["plane_limit"])
    gauge = json.loads(LAYOUT_FILE.read_text())["configById"]["Gauge!plane"]
    assert (gauge["minValue"], gauge["maxValue"]) == (-expected, expected) == (-0.4, 0.4)
    # a tighter autopilot limit and an offset in another configuration directory
    config = tmp_path / "config"
    shutil.copytree(CONFIG_DIR, config)
    text = (config / "depth_autopilot.yaml").read_text()
    text = text.replace("plane_limit: 0.4 ", "plane_limit: 0.3 ").replace(
        "depth_offset: 0.0 ", "depth_offset: -1.5 "
    )
    (config / "depth_autopilot.yaml").write_text(text)
    assert settings_from_config(config) == LayoutSettings(plane_limit=0.3, depth_offset=-1.5)
    plane = build_layout(settings_from_config(config))["configById"]["Plot!plane"]
    assert plane["minYValue"] == pytest.approx(-0.345) and plane["maxYValue"] == pytest.approx(
        0.345
    )


def layout_paths(layout: dict) -> list[str]:
    """Every message path of the layout's panels (plot series, indicator, gauge)."""
    paths = []
    for config in layout["configById"].values():
        paths += [series["value"] for series in config.get("paths", [])]
        if "path" in config:
            paths.append(config["path"])
    return paths


def field_type(msgtype: str, fields: list[str]) -> str:
    """The primitive type at ``fields`` inside ``msgtype`` (rosbags' field definitions)."""
    for i, name in enumerate(fields):
        kind, detail = dict(TYPESTORE.fielddefs[msgtype][1])[name]
        if kind == Nodetype.NAME:
            msgtype = detail
        else:
            assert kind == Nodetype.BASE and i == len(fields) - 1, (
                f"{name} of {msgtype} is not a leaf"
            )
            return detail[0]
    raise AssertionError(f"{'.'.join(fields)} of {msgtype} is a message, not a value")


def test_layout_paths_are_numeric_fields_of_the_topics():
    layout = json.loads(LAYOUT_FILE.read_text())
    scripts = {DEPTH_ERROR_TOPIC, PLANE_LIMITS_TOPIC}
    ros_paths = [
        p for p in layout_paths(layout) if not any(p.startswith(s + ".") for s in scripts)
    ]
    assert len(ros_paths) == 4
    for path in ros_paths:
        topic, *fields = path.split(".")
        assert field_type(SERVED_TYPES[topic], fields) in {"float64", "bool"}, path
    topics = {c["topicToRender"] for c in layout["configById"].values() if "topicToRender" in c}
    assert topics == {"/diagnostics"}


def run_script(source: str, events: list[dict]) -> dict:
    """The user script ``source`` run in node on ``events`` (tests/foxglove_client/run_script.js)."""
    done = subprocess.run(
        [need_client(), str(RUN_SCRIPT)],
        input=json.dumps({"source": source, "events": events}),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=TESTS,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def odometry(t_ns: int, z: float) -> dict:
    sec, nanosec = divmod(t_ns, 1_000_000_000)
    return {
        "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": "odom_ned"},
        "pose": {"pose": {"position": {"x": 0.0, "y": 0.0, "z": z}}},
    }


def test_depth_error_script_pairs_the_samples_of_one_stamp():
    layout = build_layout(LayoutSettings(plane_limit=0.4, depth_offset=-1.5))
    source = layout["userNodes"]["depth_error"]["sourceCode"]
    stamps = [0, 10_000_000, 20_000_000, 1_030_000_000]
    vehicle = {t: 10.0 + 0.3 * k for k, t in enumerate(stamps)}
    cage = {t: 11.0 - 0.1 * k for k, t in enumerate(stamps)}
    # arrival order of a recorded lockstep run: the cage's sample sent ahead comes first
    events = [
        {"topic": "/cage/odometry", "message": odometry(stamps[0], cage[stamps[0]])},
        {"topic": "/auv/odometry", "message": odometry(stamps[0], vehicle[stamps[0]])},
    ]
    for previous, t in zip(stamps, stamps[1:]):
        events += [
            {"topic": "/cage/odometry", "message": odometry(t, cage[t])},
            {"topic": "/auv/odometry", "message": odometry(t, vehicle[t])},
        ]
    events.insert(3, events.pop(2))  # ... and once the vehicle before the cage
    out = run_script(source, events)
    assert (
        out["inputs"] == ["/auv/odometry", "/cage/odometry"] and out["output"] == DEPTH_ERROR_TOPIC
    )
    results = [r for r in out["results"] if r is not None]
    assert len(results) == len(stamps) == len(out["results"]) // 2
    for result, t in zip(results, stamps):
        stamp = result["header"]["stamp"]
        assert stamp["sec"] * 1_000_000_000 + stamp["nanosec"] == t
        assert result["error_m"] == pytest.approx(vehicle[t] - (cage[t] - 1.5), abs=1e-12)
        assert result["reference_depth_m"] == pytest.approx(cage[t] - 1.5, abs=1e-12)


def test_plane_limits_script_draws_the_limits():
    source = build_layout(LayoutSettings(plane_limit=0.3, depth_offset=0.0))["userNodes"][
        "plane_limits"
    ]["sourceCode"]
    values = [0.0, 0.1, -0.3, 0.3, 0.2999]
    out = run_script(
        source, [{"topic": "/auv/plane_angle_cmd", "message": {"data": v}} for v in values]
    )
    assert out["output"] == PLANE_LIMITS_TOPIC
    assert [r["delta_rad"] for r in out["results"]] == values
    assert {(r["lower_rad"], r["upper_rad"]) for r in out["results"]} == {(-0.3, 0.3)}
    assert [r["saturated"] for r in out["results"]] == [False, False, True, True, False]


REFUSING_SERVER = TESTS / "foxglove_client" / "refusing_server.js"


def test_client_subscribes_again_when_refused_as_unknown(processes, ros_env):
    """foxglove-sdk's race (advertise before the channel is recorded) answered by the client:
    a server that refuses the first subscription as "Unknown channel ID" still delivers."""
    node = need_client()
    server = processes.watch([node, str(REFUSING_SERVER)], ros_env, cwd=TESTS)
    port = server.wait_for(r"^listening (\d+)$").group(1)
    client = processes.watch(
        [node, str(CLIENT), f"ws://127.0.0.1:{port}", "*"], ros_env, cwd=TESTS
    )
    code, output = client.finish()
    summary = json.loads(output.strip().splitlines()[-1])
    assert code == 0 and summary["errors"] == [], output[-2000:]
    assert summary["statuses"] == [{"level": 2, "message": "Unknown channel ID: 7"}]
    assert summary["resubscribed"] == 1
    assert summary["counts"]["/x"] == {"count": 3, "first_log_ns": 1, "last_log_ns": 3}
    assert server.finish()[0] == 0


# --------------------------------------------------------------- the graph test --
DURATION = 10.0


def assert_only_refused_subscriptions(summary: dict) -> None:
    """The server sent no status but foxglove-sdk's "Unknown channel ID" for a subscription
    that came right after the channel's advertisement (its race, docs/foxglove.md), and the
    client subscribed again after each."""
    refused = [
        s for s in summary["statuses"] if re.fullmatch(r"Unknown channel ID: \d+", s["message"])
    ]
    assert refused == summary["statuses"] and len(refused) == summary["resubscribed"], summary[
        "statuses"
    ]


def test_reference_client_sees_the_lockstep_run(ros_env, tmp_path, processes):
    """One lockstep run, recorded, served; the reference client's depths equal the bag's and the truth."""
    node = need_client()
    bag, truth_file = tmp_path / "bag", tmp_path / "truth.csv"
    # the plant waits for 3 readers of /auv/odometry and of /cage/odometry: the autopilot, the
    # recorder and the bridge, which subscribes once the client does: it sees the run from step 0
    launch = processes.watch(
        [
            AUV,
            "launch",
            "--sim-time",
            "--duration",
            f"{DURATION:g}",
            "--record",
            str(bag),
            "--foxglove",
            "0",
            *SINE_1M_8S,
            "-p",
            f"auv_plant.truth_log:={truth_file}",
            "-p",
            "auv_plant.min_subscribers:=3",
            "-p",
            "auv_plant.start_gate:=[/cage/odometry=3]",
        ],
        ros_env,
    )
    url = launch.wait_for(
        r"\[foxglove\] Foxglove bridge listening on (ws://127\.0\.0\.1:\d+) \(sim time\)"
    ).group(1)
    client = processes.watch(
        [node, str(CLIENT), url, "/cage/odometry", "/auv/odometry"],
        ros_env,
        cwd=TESTS,
    )
    client.wait_for(r'"event":"subscribed"')
    code, output = launch.finish()
    assert code == 0, output[-3000:]
    client_code, client_output = client.finish()
    assert client_code == 0, client_output[-3000:]
    events = [json.loads(line) for line in client_output.splitlines() if line.startswith("{")]
    summary = events[-1]
    assert summary["event"] == "summary" and summary["errors"] == [], client_output[-2000:]
    assert_only_refused_subscriptions(summary)

    # channels: every contract topic, CDR with its ros2msg schema
    advertised = {
        c["topic"]: c for e in events if e["event"] == "advertised" for c in e["channels"]
    }
    for topic, msgtype in SERVED_TYPES.items():
        assert advertised[topic] == {
            "topic": topic,
            "encoding": "cdr",
            "schemaName": msgtype,
            "schemaEncoding": "ros2msg",
        }, topic
    info = summary["serverInfo"]
    assert info["capabilities"] == ["time"] and info["supportedEncodings"] == ["cdr"]
    # the bridge subscribed to what the client watches, and to nothing else
    subscribed = set(re.findall(r"\[foxglove\] Subscribed to '([^']+)'", output))
    assert subscribed == {"/auv/odometry", "/cage/odometry"}

    # the bag (auv bag record): rosbag2 in MCAP, each topic CDR with the ros2msg schema the bridge serves
    assert (
        yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
            "storage_identifier"
        ]
        == "mcap"
    )
    with AnyReader([bag]) as reader:
        for connection in reader.connections:
            if connection.topic in advertised:
                assert connection.ext.serialization_format == "cdr"
                assert connection.msgdef.format == MessageDefinitionFormat.MSG
                assert connection.msgdef.data.encode() == ros2msg_schema(
                    TYPESTORE, connection.msgtype
                )
    truth = np.loadtxt(truth_file, delimiter=",", skiprows=1, ndmin=2)
    recorded = read_bag(bag)
    for topic in ("/auv/odometry", "/cage/odometry"):
        got = summary["received"][topic]
        stamps = np.asarray(got["stamp_ns"], dtype=np.int64)
        depth = dict(zip(stamps.tolist(), got["z"]))  # the plant re-sends step 0 until answered
        in_bag = {
            m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec: m.pose.pose.position.z
            for _, m in recorded[topic]
        }
        assert depth == in_bag, topic  # the same stamps and bit-equal depths
        log = np.asarray(got["log_ns"], dtype=np.int64)
        assert np.all((log >= 0) & (log <= DURATION * 1e9))  # log time = sim time (/clock)
        if topic == "/auv/odometry":
            assert len(depth) == int(
                DURATION * 100
            )  # steps 0 … 999 (the step at end_time is not sent)
            truth_depth = dict(
                zip(np.round(truth[:, 0] * 1e9).astype(np.int64).tolist(), truth[:, 4])
            )
            assert all(depth[t] == truth_depth[t] for t in depth)  # noise-free: odometry = truth
        else:
            assert min(depth) == 0 and len(depth) >= int(DURATION * 100)  # from step 0 on
            t_s = np.asarray(sorted(depth)) * 1e-9
            expected = 10.0 + 1.0 * np.sin(2.0 * np.pi * t_s / 8.0)  # the cage's sine, closed form
            np.testing.assert_allclose(
                [depth[t] for t in sorted(depth)], expected, rtol=0, atol=1e-12
            )
    times = np.asarray(summary["times"], dtype=np.int64)
    assert len(times) > 0 and np.all(np.diff(times) >= 0) and 0 < times[-1] <= DURATION * 1e9
    assert math.isclose(times[-1], (DURATION - 0.01) * 1e9, abs_tol=0.5e9)


def test_a_taken_port_is_an_error(ros_env, processes):
    first = processes.watch([AUV, "foxglove", "--port", "0"], ros_env)
    port = first.wait_for(r"listening on ws://127\.0\.0\.1:(\d+)$").group(1)
    second = processes.watch([AUV, "foxglove", "--port", port], ros_env)
    code, output = second.finish()
    assert code == 1 and f"cannot serve on 127.0.0.1:{port}" in output, output[-2000:]
    first.send_signal(2)
    code, output = first.finish()
    assert code == 0 and "forwarded 0 messages" in output, output[-2000:]


def test_real_time_bridge_logs_wall_time(ros_env, processes):
    """Without sim time: no time capability, and each message's log time is the wall clock at receipt."""
    node = need_client()
    launch = processes.watch([AUV, "launch", "--foxglove", "0", *SINE_1M_8S], ros_env)
    url = launch.wait_for(
        r"\[foxglove\] Foxglove bridge listening on (ws://127\.0\.0\.1:\d+)$"
    ).group(1)
    before_ns = time.time_ns()
    client = processes.watch(
        [node, str(CLIENT), url, "/cage/odometry", "/auv/odometry"],
        ros_env,
        cwd=TESTS,
    )
    client.wait_for(r'"event":"received"')  # 100 messages on each topic, then stop the graph
    launch.send_signal(signal.SIGINT)
    code, output = launch.finish()
    after_ns = time.time_ns()
    assert code == 0, output[-3000:]
    client_code, client_output = client.finish()
    summary = json.loads(client_output.strip().splitlines()[-1])
    assert client_code == 0 and summary["errors"] == [], client_output[-2000:]
    assert_only_refused_subscriptions(summary)
    assert summary["serverInfo"]["capabilities"] == [] and summary["times"] == []
    for topic in ("/auv/odometry", "/cage/odometry"):
        got = summary["received"][topic]
        assert len(got["z"]) >= 100, topic
        log = np.asarray(got["log_ns"], dtype=np.int64)
        stamps = np.asarray(got["stamp_ns"], dtype=np.int64)
        assert before_ns <= log.min() and log.max() <= after_ns
        # received within a few periods of the plant's stamp (the plant's clock is the wall clock)
        assert np.median(log - stamps) < 50e6
