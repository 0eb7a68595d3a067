"""`auv bag record|info|play|reindex` against the stand-in publisher, read back with rosbags.

One recording session (module fixture) feeds most tests: the stand-in publishes at
100 Hz; three recorders run at once: ``-a`` (MCAP, stopped with SIGINT), explicit
topics (sqlite3, stopped with SIGTERM) and explicit topics (MCAP, SIGKILLed).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import threading

import numpy as _np
import rclpy
from conftest import VENV_BIN, ProcessGroup  # noqa: E402
from events import wait_until  # noqa: E402
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from standin_nodes import (
    auv,
    auv_cmd,
    depth,
    heave,
    pitch,
    pitch_rate,
    plane,  # noqa: E402
    start,
    start_standin,
    tools_ros_env,
)
from std_msgs.msg import Float64

RATE = 100.0
SHARE = VENV_BIN.parent / "share"


def read_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(bag timestamp ns, deserialized message)]} with rosbags' AnyReader."""
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
        types = {c.topic: c.msgtype for c in reader.connections}
    out["__types__"] = types  # type: ignore[assignment]
    return out


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bags")
    env = tools_ros_env()
    group = ProcessGroup()
    try:
        _, standin = start_standin(group, env, "publisher", "--late-after", "1.2")
        recs = {}
        for name, extra in [
            ("all", ["-a"]),
            ("sql", ["--storage", "sqlite3", "/auv/odometry", "/standin/best_effort"]),
            ("kill", ["/auv/odometry", "/cage/odometry"]),
        ]:
            recs[name] = start(
                group, env, *auv_cmd("bag", "record", "-o", str(tmp / name), *extra)
            )
        for proc, reader in recs.values():
            reader.wait_for("Recording to")
            reader.wait_for("Subscribed to topic '/auv/odometry'")
        recs["all"][1].wait_for("Subscribed to topic '/standin/late'")
        standin.wait_published(standin.published() + 300)  # 3 s of messages in every bag
        kill_ns = time.time_ns()
        os.kill(recs["kill"][0].pid, signal.SIGKILL)
        recs["kill"][0].wait(5)
        # a SIGKILLed participant leaves its Fast DDS shared-memory files: remove the zombies
        subprocess.run(
            [str(VENV_BIN / "fastdds"), "shm", "clean"], capture_output=True, timeout=10
        )
        survivor = tmp / "kill_at_kill"  # the killed bag as it was the instant after the kill
        shutil.copytree(tmp / "kill", survivor)
        standin.wait_published(standin.published() + 30)  # the others record on
        recs["all"][0].send_signal(signal.SIGINT)
        recs["sql"][0].send_signal(signal.SIGTERM)
        codes = {}
        for name in ("all", "sql"):
            try:
                codes[name] = recs[name][0].wait(10)
            except subprocess.TimeoutExpired:
                os.kill(
                    recs[name][0].pid, signal.SIGUSR1
                )  # the CLI dumps its stacks (faulthandler)
                try:
                    recs[name][1].wait_for("most recent call first", timeout=5.0)
                except AssertionError:
                    pass  # no dump: the output so far is all there is
                pytest.fail(
                    f"recorder {name} still running 10 s after the signal:\n{recs[name][1].text()[-6000:]}"
                )
        yield {
            "tmp": tmp,
            "env": env,
            "codes": codes,
            "kill_ns": kill_ns,
            "survivor": survivor,
            "logs": {n: r.text() for n, (_, r) in recs.items()},
        }
    finally:
        group.stop_all()


def test_recorders_exit_zero_after_sigint_and_sigterm(session):
    assert session["codes"] == {"all": 0, "sql": 0}, session["logs"]
    assert "Recording stopped" in session["logs"]["all"]
    assert "Recording stopped" in session["logs"]["sql"]


def _check_odometry(msgs: list[tuple[int, object]]) -> None:
    """Counts vs rate × duration, monotonic stamps, values = what the stand-in published."""
    stamps = np.array([s for s, _ in msgs], dtype=np.int64)
    assert np.all(np.diff(stamps) > 0), "bag timestamps not strictly increasing"
    ks = [int(m.pose.pose.position.x) for _, m in msgs]
    sent = np.array(
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in msgs], np.int64
    )
    # the stand-in keeps 100 Hz on average but catches up in bursts when the machine stalls it
    # (stamps = its clock at publish): count vs rate × duration, with 0.3 s of slack for a burst
    span_s = (sent[-1] - sent[0]) * 1e-9
    expected = RATE * span_s + 1
    assert abs(len(msgs) - expected) <= 0.02 * expected + 0.3 * RATE, (len(msgs), expected)
    # the bag's receive times cover the same stretch of time (a loaded recorder may lag at start)
    assert abs((stamps[-1] - stamps[0]) * 1e-9 - span_s) < 0.02 * span_s + 0.5
    assert ks == list(range(ks[0], ks[0] + len(ks))), "messages lost or reordered"
    for _, m in msgs:
        k = int(m.pose.pose.position.x)
        t = k / RATE
        assert m.header.frame_id == "odom_ned" and m.child_frame_id == "base_link_frd"
        assert m.pose.pose.position.z == depth(t)
        assert m.pose.pose.orientation.y == math.sin(pitch(t) / 2.0)
        assert m.pose.pose.orientation.w == math.cos(pitch(t) / 2.0)
        assert m.twist.twist.linear.z == heave(t)
        assert m.twist.twist.angular.y == pitch_rate(t)
        assert m.twist.twist.linear.x == 1.5
    # bag time (receive time) and header stamp (send time) agree within a few ms
    lag = np.array([s - (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) for s, m in msgs])
    assert np.median(lag) >= 0 and np.median(lag) < 20e6
    assert lag.max() < 1e9, f"a message reached the bag {lag.max() * 1e-9:.2f} s after it was sent"


def test_all_topics_bag_types_counts_values(session):
    bag = read_bag(session["tmp"] / "all")
    types = bag["__types__"]
    for topic, typ in {
        "/auv/odometry": "nav_msgs/msg/Odometry",
        "/cage/odometry": "nav_msgs/msg/Odometry",
        "/auv/plane_angle_cmd": "std_msgs/msg/Float64",
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
        "/standin/best_effort": "std_msgs/msg/Float64",
        "/standin/late": "std_msgs/msg/String",
    }.items():
        assert types[topic] == typ
    assert len(bag["/auv/odometry"]) > 250  # ≥ 2.5 s at 100 Hz
    _check_odometry(bag["/auv/odometry"])
    cage = bag["/cage/odometry"]
    assert all(m.pose.pose.position.z == 10.0 for _, m in cage)
    planes = {plane(k / RATE) for k in range(200_000)}
    assert all(m.data in planes for _, m in bag["/auv/plane_angle_cmd"])
    # the best-effort publisher was recorded (subscription matched its reliability)
    be = [int(m.data) for _, m in bag["/standin/best_effort"]]
    assert len(be) > 250 and be[-1] - be[0] + 1 >= 0.98 * len(be)
    # a topic that appeared after the recorder started was picked up
    late = bag["/standin/late"]
    assert len(late) > 50 and all(m.data.startswith("late ") for _, m in late)
    diag = bag["/diagnostics"]
    for _, m in diag:
        k = int(m.status[0].values[0].value)
        assert m.status[0].level == (k // 10) % 3


def test_metadata_yaml_has_rosbag2_jazzy_fields(session):
    meta = yaml.safe_load((session["tmp"] / "all" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    for key in (
        "relative_file_paths",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "files",
        "custom_data",
        "ros_distro",
    ):
        assert key in info, key
    assert (session["tmp"] / "all" / info["relative_file_paths"][0]).is_file()
    assert info["duration"]["nanoseconds"] > 2.5e9
    assert info["starting_time"]["nanoseconds_since_epoch"] > 1.6e18
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert info["message_count"] == sum(t["message_count"] for t in topics.values())
    assert info["files"][0]["message_count"] == info["message_count"]
    for name, entry in topics.items():
        md = entry["topic_metadata"]
        assert md["serialization_format"] == "cdr"
        pkg, _, typ = md["type"].split("/")
        expected_hash = json.loads((SHARE / pkg / "msg" / f"{typ}.json").read_text())[
            "type_hashes"
        ][0]["hash_string"]
        assert md["type_description_hash"] == expected_hash, name
        if name.startswith("/standin") or name.startswith("/auv") or name.startswith("/cage"):
            assert len(md["offered_qos_profiles"]) == 1, name
        for q in md["offered_qos_profiles"]:
            assert set(q) == {
                "history",
                "depth",
                "reliability",
                "durability",
                "deadline",
                "lifespan",
                "liveliness",
                "liveliness_lease_duration",
                "avoid_ros_namespace_conventions",
            }
            assert q["durability"] == "volatile" or name in ("/rosout", "/parameter_events")
    assert (
        topics["/standin/best_effort"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"]
        == "best_effort"
    )
    assert (
        topics["/auv/odometry"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"]
        == "reliable"
    )
    reader_counts = {
        t: len(v) for t, v in read_bag(session["tmp"] / "all").items() if t != "__types__"
    }
    for name, entry in topics.items():
        assert entry["message_count"] == reader_counts.get(name, 0)


def test_sqlite3_bag_after_sigterm(session):
    bag = read_bag(session["tmp"] / "sql")
    assert bag["__types__"] == {
        "/auv/odometry": "nav_msgs/msg/Odometry",
        "/standin/best_effort": "std_msgs/msg/Float64",
    }
    _check_odometry(bag["/auv/odometry"])
    info = yaml.safe_load((session["tmp"] / "sql" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["storage_identifier"] == "sqlite3"


def test_sigkill_leaves_a_readable_bag_missing_at_most_one_second(session):
    """No repair step: the MCAP file is complete after every checkpoint (0.5 s)."""
    bag = read_bag(session["survivor"])
    odom = bag["/auv/odometry"]
    _check_odometry(odom)
    assert len(odom) > 200
    lost_s = (session["kill_ns"] - odom[-1][0]) * 1e-9
    print(
        f"\nSIGKILL: {len(odom)} odometry messages survived, the last {lost_s:.3f} s before the kill lost"
    )
    assert 0.0 <= lost_s <= 1.0, lost_s
    assert len(bag["/cage/odometry"]) > 200
    # metadata.yaml (rewritten at each checkpoint) agrees with the file
    info = yaml.safe_load((session["survivor"] / "metadata.yaml").read_text())
    counts = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]
    }
    assert counts["/auv/odometry"] == len(odom)
    r = auv(session["env"], "bag", "info", str(session["survivor"]))
    assert r.returncode == 0, r.stderr
    assert f"Topic: /auv/odometry | Type: nav_msgs/msg/Odometry | Count: {len(odom)} |" in r.stdout


def test_reindex_repairs_a_torn_mcap(session, tmp_path):
    """A kill in the middle of a checkpoint write: file cut mid-way, no metadata.yaml."""
    torn = tmp_path / "torn"
    shutil.copytree(session["survivor"], torn)
    mcap = next(torn.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])
    (torn / "metadata.yaml").unlink()
    r = auv(session["env"], "bag", "info", str(torn))
    assert r.returncode == 1 and "reindex" in r.stderr
    r = auv(session["env"], "bag", "reindex", str(torn))
    assert r.returncode == 0, r.stderr
    bag = read_bag(torn)
    original = read_bag(session["survivor"])["/auv/odometry"]
    odom = bag["/auv/odometry"]
    assert 0.3 * len(original) < len(odom) < 0.7 * len(original)
    _check_odometry(odom)
    assert [s for s, _ in odom] == [s for s, _ in original[: len(odom)]]


def test_bag_info_lists_counts_and_duration(session):
    r = auv(session["env"], "bag", "info", str(session["tmp"] / "all"))
    assert r.returncode == 0, r.stderr
    meta = yaml.safe_load((session["tmp"] / "all" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert "Storage id:        mcap" in r.stdout
    assert f"Messages:          {meta['message_count']}" in r.stdout
    for t in meta["topics_with_message_count"]:
        md = t["topic_metadata"]
        assert (
            f"Topic: {md['name']} | Type: {md['type']} | Count: {t['message_count']} |" in r.stdout
        )
    bag = read_bag(session["tmp"] / "all")
    stamps = [s for t, v in bag.items() if t != "__types__" for s, _ in v]
    d = max(stamps) - min(stamps)
    assert f"Duration:          {d // 10**9}.{d % 10**9:09d}s" in r.stdout


def test_play_republishes_with_original_timing(session, processes, tmp_path):
    """Play the recorded odometry at rate 2 into a fresh domain and record it again."""
    env = tools_ros_env()
    rec, reader = start(
        processes,
        env,
        *auv_cmd(
            "bag",
            "record",
            "-o",
            str(tmp_path / "replay"),
            "/auv/odometry",
            "/standin/best_effort",
        ),
    )
    reader.wait_for("Recording to")
    t0 = time.monotonic()
    r = auv(
        env,
        "bag",
        "play",
        str(session["tmp"] / "all"),
        "--rate",
        "2",
        "--delay",
        "0.3",
        "--wait-for-subscribers",
        "15",
        "--topics",
        "/auv/odometry",
        "/standin/best_effort",
    )
    elapsed = time.monotonic() - t0
    assert r.returncode == 0, r.stderr  # the player waited for the recorder's acknowledgements
    rec.send_signal(signal.SIGINT)
    assert rec.wait(10) == 0
    original = read_bag(session["tmp"] / "all")
    replay = read_bag(tmp_path / "replay")
    orig_odom, new_odom = original["/auv/odometry"], replay["/auv/odometry"]
    assert len(new_odom) == len(orig_odom)
    assert [m.pose.pose.position.x for _, m in new_odom] == [
        m.pose.pose.position.x for _, m in orig_odom
    ]
    assert [m.pose.pose.position.z for _, m in new_odom] == [
        m.pose.pose.position.z for _, m in orig_odom
    ]
    assert [m.data for _, m in replay["/standin/best_effort"]] == [
        m.data for _, m in original["/standin/best_effort"]
    ][: len(replay["/standin/best_effort"])]
    span_orig = (orig_odom[-1][0] - orig_odom[0][0]) * 1e-9
    span_new = (new_odom[-1][0] - new_odom[0][0]) * 1e-9
    assert abs(span_new - span_orig / 2) < 0.05 * span_orig / 2 + 0.02, (span_new, span_orig)
    assert elapsed > 0.3 + span_orig / 2 * 0.95
    assert "/cage/odometry" not in replay


def test_recorder_stopped_with_a_backlog_still_writes_every_message(tmp_path):
    """A burst of 1900 reliable messages, all acknowledged by the recorder (so they sit in its
    subscription), then SIGINT at once: the recorder drains its queue before it closes the bag."""

    env = tools_ros_env()
    group = ProcessGroup()
    context = rclpy.Context()
    burst = (
        1900  # below the recorder subscription's depth (2000): none is overwritten in its queue
    )
    try:
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node("burst", context=context)
        publisher = node.create_publisher(
            Float64, "/burst", QoSProfile(depth=burst, reliability=ReliabilityPolicy.RELIABLE)
        )
        proc, reader = start(
            group, env, *auv_cmd("bag", "record", "-o", str(tmp_path / "burst"), "/burst")
        )
        reader.wait_for("Subscribed to topic '/burst'")
        wait_until(
            lambda: publisher.get_subscription_count() >= 1, "the recorder matched the burst"
        )
        for i in range(burst):
            publisher.publish(Float64(data=float(i)))
        assert publisher.wait_for_all_acked(Duration(seconds=10))
        proc.send_signal(signal.SIGINT)
        proc.wait(15)
        output = "\n".join(reader.lines)
        assert proc.returncode == 0, output
    finally:
        group.stop_all()
        rclpy.try_shutdown(context=context)
    values = [m.data for _, m in read_bag(tmp_path / "burst")["/burst"]]

    gaps = _np.flatnonzero(_np.diff(values) != 1)
    assert values == [float(i) for i in range(burst)], (
        len(values),
        values[:2],
        values[-2:],
        gaps[:5],
        output[-300:],
    )
    print(next((line for line in output.splitlines() if "Drained" in line), "nothing drained"))


def test_play_delivers_every_message_to_a_reliable_subscriber(session):
    """The player waits for its reliable subscribers' acknowledgements before it destroys its
    publishers, or a subscriber that is behind loses the last message. Four plays into one
    reliable subscriber, each received in full and in order."""

    bag = session["tmp"] / "all"
    expected = [m.pose.pose.position.x for _, m in read_bag(bag)["/auv/odometry"]]
    env = tools_ros_env()
    context = rclpy.Context()
    received: list[float] = []
    stop = threading.Event()
    thread = None
    try:
        rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node("play_counter", context=context)
        node.create_subscription(
            Odometry,
            "/auv/odometry",
            lambda m: received.append(m.pose.pose.position.x),
            QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=len(expected) + 10,
                reliability=ReliabilityPolicy.RELIABLE,
            ),
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def spin() -> None:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.05)

        thread = threading.Thread(target=spin, daemon=True)
        thread.start()
        counts = []
        for _ in range(4):
            r = auv(
                env,
                "bag",
                "play",
                str(bag),
                "--topics",
                "/auv/odometry",
                "--rate",
                "4",
                "--wait-for-subscribers",
                "15",
            )
            assert r.returncode == 0, r.stderr
            assert f"Played {len(expected)} messages" in r.stderr, r.stderr
            # every message was acknowledged: only the executor's take is left
            wait_until(lambda: len(received) >= len(expected), f"{len(expected)} messages taken")
            got = list(received)
            received.clear()
            counts.append(len(got))
            assert got == expected, (counts, len(expected), got[-3:], expected[-3:])
        print(f"\nplay into a reliable subscriber: {counts} of {len(expected)} messages")
    finally:
        stop.set()
        if thread is not None:
            thread.join(2)
        rclpy.try_shutdown(context=context)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_play_stops_cleanly_on_sigint_even_with_sigint_ignored(session, processes):
    """As a shell's background job (SIGINT ignored at start): SIGINT while the player waits for
    subscribers (before: exit 1, "publisher's context is invalid" traceback) and while it plays
    in a loop ends it with exit 0, no traceback."""
    env = tools_ros_env()
    bag = str(session["tmp"] / "all")
    waiting = processes.watch(
        auv_cmd("bag", "play", bag, "--wait-for-subscribers", "60"), env, preexec_fn=_ignore_sigint
    )
    looping = processes.watch(
        auv_cmd("bag", "play", bag, "--loop", "--topics", "/standin/best_effort"),
        env,
        preexec_fn=_ignore_sigint,
    )
    waiting.wait_for("Waiting up to 60 s for a subscriber")
    looping.wait_for(r"\(pass 2\)")  # the first pass played every message
    for proc in (waiting, looping):
        assert proc.poll() is None, proc.output
        proc.send_signal(signal.SIGINT)
    for name, proc in (("waiting", waiting), ("looping", looping)):
        code, output = proc.finish(timeout=10)
        assert code == 0 and "Traceback" not in output, (name, code, output[-2000:])
    assert "no subscriber" not in output
    played = int(output.rsplit("Played ", 1)[1].split()[0])
    assert played > 0, output
