"""`auv topic` against the stand-in publisher, and the YAML/CSV conversion of every graph type."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import ProcessGroup  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from standin_nodes import (
    LineReader,
    auv,
    auv_cmd,
    auv_many,
    depth,
    heave,
    pitch,  # noqa: E402
    pitch_rate,
    plane,
    start_standin,
    tools_ros_env,
)
from std_msgs.msg import Float64, UInt8MultiArray

from auv_bringup.tools import topic as topic_tool  # noqa: E402
from auv_bringup.tools.msgutil import (
    MessageTypeError,
    get_field,
    get_message_class,
    to_csv,
    to_yaml,
)
from auv_bringup.tools.topic import format_hz, hz_statistics

# ------------------------------------------------------ conversion, no ROS --


def _odometry():
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 500
    m.header.frame_id, m.child_frame_id = "odom_ned", "base_link_frd"
    m.pose.pose.position.z = 10.25
    m.pose.pose.orientation.y, m.pose.pose.orientation.w = math.sin(0.05), math.cos(0.05)
    m.pose.covariance[0] = 0.5
    m.twist.twist.linear.x, m.twist.twist.linear.z, m.twist.twist.angular.y = 1.5, -0.125, 0.01
    return m


def test_float64_yaml_is_ros2s():
    assert to_yaml(Float64(data=0.5)) + "---" == "data: 0.5\n---"
    assert to_csv(Float64(data=0.5)) == "0.5"


def test_odometry_yaml_layout_and_values():
    m = _odometry()
    text = to_yaml(m)
    lines = text.splitlines()
    assert lines[:5] == [
        "header:",
        "  stamp:",
        "    sec: 12",
        "    nanosec: 500",
        "  frame_id: odom_ned",
    ]
    assert (
        "  covariance:\n  - 0.5\n  - 0.0\n" in text
    )  # sequences as ros2 (PyYAML block) prints them
    assert "      z: 10.25" in lines
    back = yaml.safe_load(text)
    assert back["pose"]["pose"]["orientation"]["y"] == math.sin(0.05)
    assert back["twist"]["twist"]["angular"]["y"] == 0.01
    assert back["pose"]["covariance"] == [0.5] + [0.0] * 35
    assert len(back["twist"]["covariance"]) == 36
    csv = to_csv(m).split(",")
    # 2 stamp + frame + child + 7 pose + 36 cov + 6 twist + 36 cov
    assert len(csv) == 2 + 2 + 7 + 36 + 6 + 36
    assert csv[:4] == ["12", "500", "odom_ned", "base_link_frd"]
    assert float(csv[6]) == 10.25
    assert get_field(m, "pose.pose.position.z") == 10.25
    assert to_yaml(get_field(m, "pose.pose.position.z")) == "10.25\n"
    with pytest.raises(ValueError, match="no field 'nope'"):
        get_field(m, "pose.nope")


def test_graph_types_round_trip_through_yaml():
    """Every type of the graph: bytes as integers, arrays as lists, nested messages as mappings."""
    accel = AccelStamped()
    accel.header.frame_id = "cage_frd"
    accel.accel.linear.z = -0.75
    assert yaml.safe_load(to_yaml(accel)) == {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "cage_frd"},
        "accel": {
            "linear": {"x": 0.0, "y": 0.0, "z": -0.75},
            "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
        },
    }
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 3, 10_000_000
    assert to_yaml(clock) == "clock:\n  sec: 3\n  nanosec: 10000000\n"
    diag = DiagnosticArray(
        status=[
            DiagnosticStatus(
                level=DiagnosticStatus.ERROR,
                name="auv_plant: state",
                values=[KeyValue(key="z", value="1.0")],
            )
        ]
    )
    back = yaml.safe_load(to_yaml(diag))
    assert back["status"][0]["level"] == 2 and isinstance(back["status"][0]["level"], int)
    assert back["status"][0]["values"] == [{"key": "z", "value": "1.0"}]
    assert to_csv(diag) == "0,0,,2,auv_plant: state,,,z,1.0"
    # uint8[] (array.array) and long arrays: integers, truncated like ros2 at 128

    arr = UInt8MultiArray(data=list(range(200)))
    back = yaml.safe_load(to_yaml(arr))
    assert back["data"] == list(range(128)) + ["..."]
    assert yaml.safe_load(to_yaml(arr, truncate_length=None))["data"] == list(range(200))


def test_unknown_type_is_named():
    with pytest.raises(MessageTypeError, match="foo_msgs/msg/Bar"):
        get_message_class("foo_msgs/msg/Bar")
    with pytest.raises(MessageTypeError, match="std_msgs/msg/Nope"):
        get_message_class("std_msgs/msg/Nope")
    assert get_message_class("nav_msgs/Odometry").__name__ == "Odometry"


# -------------------------------------------------------- against the graph --


@pytest.fixture(scope="module")
def graph():
    env = tools_ros_env()
    group = ProcessGroup()
    try:
        start_standin(group, env, "publisher")
        yield env
    finally:
        group.stop_all()


def _docs(stdout: str) -> list:
    parts = stdout.split("---\n")
    assert parts[-1] == ""
    return [yaml.safe_load(p) for p in parts[:-1]]


def test_echo_list_info_hz(graph):
    """All verbs at once (each mostly waits for discovery), then each output checked."""
    (
        once,
        field,
        planes_out,
        best_effort,
        csv,
        diag_out,
        missing,
        bad_type,
        bad_field,
        listed,
        info_be,
        info_odom,
    ) = auv_many(
        graph,
        ("topic", "echo", "/auv/odometry", "--once"),
        ("topic", "echo", "/cage/odometry", "--count", "3", "--field", "pose.pose.position.x"),
        ("topic", "echo", "/auv/plane_angle_cmd", "--count", "2"),
        ("topic", "echo", "/standin/best_effort", "--count", "2"),
        ("topic", "echo", "/auv/odometry", "--once", "--csv"),
        ("topic", "echo", "/diagnostics", "--once"),
        ("topic", "echo", "/no/such/topic", "--timeout", "1"),
        ("topic", "echo", "/auv/odometry", "foo_msgs/msg/Bar"),
        ("topic", "echo", "/auv/odometry", "--once", "--field", "pose.nope"),
        ("topic", "list", "-t"),
        ("topic", "info", "/standin/best_effort"),
        ("topic", "info", "/auv/odometry"),
    )

    # echo --once: YAML, values equal to what the stand-in published for its k
    assert once.returncode == 0, once.stderr
    (msg,) = _docs(once.stdout)
    k = int(msg["pose"]["pose"]["position"]["x"])
    t = k / 100.0
    assert msg["header"]["frame_id"] == "odom_ned" and msg["child_frame_id"] == "base_link_frd"
    assert msg["pose"]["pose"]["position"]["z"] == depth(t)
    assert msg["pose"]["pose"]["orientation"]["y"] == math.sin(pitch(t) / 2)
    assert msg["twist"]["twist"]["linear"]["z"] == heave(t)
    assert msg["twist"]["twist"]["angular"]["y"] == pitch_rate(t)
    assert msg["pose"]["covariance"] == [0.0] * 36

    # --count with --field: just the values, '---' between them, consecutive k
    assert field.returncode == 0, field.stderr
    ks = [int(v) for v in _docs(field.stdout)]
    assert ks == [ks[0], ks[0] + 1, ks[0] + 2]
    planes = {plane(i / 100.0) for i in range(100_000)}
    values = [d["data"] for d in _docs(planes_out.stdout)]
    assert len(values) == 2 and all(v in planes for v in values)
    assert planes_out.stdout.startswith("data: ")

    # the best-effort publisher: echo matched its reliability from discovery
    assert best_effort.returncode == 0, best_effort.stderr
    a, b = [d["data"] for d in _docs(best_effort.stdout)]
    assert b == a + 1.0

    fields = csv.stdout.strip().split(",")
    assert fields[2:4] == ["odom_ned", "base_link_frd"] and len(fields) == 2 + 2 + 7 + 36 + 6 + 36
    assert float(fields[6]) == depth(int(float(fields[4])) / 100.0)

    (diag,) = _docs(diag_out.stdout)
    k = int(diag["status"][0]["values"][0]["value"])
    assert diag["status"][0]["level"] == (k // 10) % 3  # a byte, printed as an integer

    # errors: clear message, exit 1
    assert missing.returncode == 1
    assert "topic '/no/such/topic' does not appear to be published yet" in missing.stderr
    assert bad_type.returncode == 1 and "foo_msgs/msg/Bar" in bad_type.stderr
    assert bad_field.returncode == 1 and "pose.nope" in bad_field.stderr

    assert listed.returncode == 0
    for line in [
        "/auv/odometry [nav_msgs/msg/Odometry]",
        "/auv/plane_angle_cmd [std_msgs/msg/Float64]",
        "/cage/odometry [nav_msgs/msg/Odometry]",
        "/diagnostics [diagnostic_msgs/msg/DiagnosticArray]",
        "/standin/best_effort [std_msgs/msg/Float64]",
    ]:
        assert line in listed.stdout.splitlines(), listed.stdout

    assert info_be.returncode == 0, info_be.stderr
    assert info_be.stdout.startswith("Type: std_msgs/msg/Float64\n\nPublisher count: 1\n")
    assert "Node name: standin_publisher" in info_be.stdout
    assert "Reliability: BEST_EFFORT" in info_be.stdout
    assert (
        "Reliability: RELIABLE" in info_odom.stdout and "Durability: VOLATILE" in info_odom.stdout
    )

    # the live rate is wall time on a shared machine: the arithmetic is proved exactly offline
    # (test_hz_statistics_are_ros2s), here that hz receives the 100 Hz topic and says so
    (hz,) = auv_many(graph, ("topic", "hz", "/auv/odometry", "--duration", "2.0"))
    assert hz.returncode == 0, hz.stderr
    last = hz.stdout.strip().splitlines()[-2:]
    rate = float(last[0].split(":")[1])
    assert 50.0 < rate < 200.0, hz.stdout
    assert last[1].startswith("\tmin: ") and " std dev: " in last[1]
    window = int(last[1].rsplit("window: ", 1)[1])
    assert 20 <= window <= 2.0 * 100 * 1.05 + 1  # at most what 2 s of the publisher holds


def test_hz_statistics_are_ros2s():
    """Rate, min, max, population std dev and window of receive times, against numpy."""
    stamps = np.cumsum(np.random.default_rng(1).uniform(0.008, 0.012, 300))
    rate, low, high, std, window = hz_statistics(stamps.tolist())
    deltas = np.diff(stamps)
    assert rate == pytest.approx(1.0 / deltas.mean(), rel=1e-12)
    assert (low, high, window) == (deltas.min(), deltas.max(), 300)
    assert std == pytest.approx(deltas.std(), rel=1e-9)
    assert hz_statistics([1.0]) is None and hz_statistics([1.0, 1.0]) is None
    assert format_hz((100.0, 0.008, 0.012, 0.001, 300)).splitlines() == [
        "average rate: 100.000",
        "\tmin: 0.008s max: 0.012s std dev: 0.00100s window: 300",
    ]


STOP_BACKSTOP = 30.0
"""s: a tool still running this long after its stop signal is hung (it exits in ~1 s)."""


def native_stacks(pid: int) -> str:
    """Every thread's native and Python stack of process ``pid`` (``py-spy dump --native``):
    seen once in CI, a hang inside ``destroy_node`` whose Python stack alone says little."""
    spy = Path(sys.executable).with_name("py-spy")
    try:
        done = subprocess.run(
            [str(spy), "dump", "--native", "--pid", str(pid)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"py-spy failed: {exc}"
    return done.stdout + done.stderr


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_stop_signals_end_hz_and_echo_cleanly_even_with_sigint_ignored(graph, processes):
    """A shell starts a background job (``auv topic hz X &`` in a script) with SIGINT ignored,
    and Python keeps it so: rclpy's handler then shut the context down under the tool (exit 1,
    ``ExternalShutdownException`` traceback). Every verb must end with exit 0, no traceback,
    after printing what it has, on SIGINT or SIGTERM, whatever the initial SIGINT disposition."""
    cases = [
        ("hz", signal.SIGINT, True),
        ("echo", signal.SIGINT, True),
        ("hz", signal.SIGTERM, False),
        ("echo", signal.SIGTERM, True),
    ]
    running = []
    for verb, sig, ignored in cases:
        extra = ["--field", "header.stamp.sec"] if verb == "echo" else []
        proc = processes.start(
            auv_cmd("topic", verb, "/auv/odometry", *extra),
            graph,
            preexec_fn=_ignore_sigint if ignored else None,
        )
        running.append((verb, sig, ignored, proc, LineReader(proc)))
    for verb, _, _, _, reader in running:  # it receives messages: hz printed a rate, echo a value
        reader.wait_for("average rate:" if verb == "hz" else "---", timeout=30)
    for _, sig, _, proc, _ in running:
        proc.send_signal(sig)
    for verb, sig, ignored, proc, reader in running:
        case = f"{verb}, {sig.name}, SIGINT {'ignored' if ignored else 'default'}"
        try:  # the claim is a clean exit, not how fast it comes under load
            code = proc.wait(STOP_BACKSTOP)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGUSR1)  # the CLI's faulthandler: every thread's stack
            try:
                reader.wait_for("most recent call first", timeout=5)  # the dump, then kill
            except AssertionError:
                pass
            native = native_stacks(proc.pid)  # where the middleware's own threads are
            proc.kill()
            proc.wait()
            reader.wait_for("<EOF>")
            raise AssertionError(
                f"{case}: no exit {STOP_BACKSTOP} s after the signal; stacks:\n"
                f"{reader.text()[-6000:]}\nnative stacks (py-spy):\n{native[-8000:]}"
            ) from None
        reader.wait_for("<EOF>")
        output = reader.text()
        assert code == 0 and "Traceback" not in output, (case, code, output[-2000:])
        if verb == "hz":  # the statistics printed on the way out
            assert output.splitlines()[-3].startswith("average rate: "), (case, output[-500:])
        else:
            assert output.endswith("---\n<EOF>"), (case, output[-500:])


class _Clock:
    """A fake monotonic clock that ``sleep`` advances (no wall time passes)."""

    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float, step: float = 0.05) -> None:
        self.now += seconds


class _DiscoveringGraph:
    """What a fresh node sees of a graph that is still starting: the publisher at once, a
    subscriber only from ``subscriber_at`` s on (the clock's time since the start)."""

    def __init__(self, clock: _Clock, subscriber_at: float) -> None:
        self.clock, self.start, self.subscriber_at = clock, clock.now, subscriber_at

    def _endpoint(self, name: str, gid: int) -> SimpleNamespace:
        return SimpleNamespace(node_namespace="/", node_name=name, endpoint_gid=[gid])

    def _subscribed(self) -> bool:
        return self.clock.now - self.start >= self.subscriber_at

    def get_topic_names_and_types(self):
        return [("/auv/odometry", ["nav_msgs/msg/Odometry"])]

    def get_publishers_info_by_topic(self, topic):
        return [self._endpoint("standin_publisher", 1)]

    def get_subscriptions_info_by_topic(self, topic):
        return [self._endpoint("odom_listener", 2)] if self._subscribed() else []

    def get_node_names_and_namespaces(self):
        return [("standin_publisher", "/")] + (
            [("odom_listener", "/")] if self._subscribed() else []
        )


@pytest.mark.parametrize("subscriber_at", [0.0, 0.3, 0.45, 1.2])
def test_info_waits_until_discovery_settles(monkeypatch, subscriber_at):
    """``topic info``'s settle rule, on a graph still starting (offline, a fake clock): any
    change of the endpoints restarts the INFO_SETTLE (0.5 s) window, so a subscription that
    appears while it is discovering (0.3, 0.45 s, or 1.2 s after a change at 0.9 s) is counted,
    and the answer comes INFO_SETTLE after the last change (a fake clock, because on the live
    graph the timing is a race)."""
    clock = _Clock()
    monkeypatch.setattr(topic_tool.time, "monotonic", clock.monotonic)
    monkeypatch.setattr(
        topic_tool, "sleep", clock.sleep
    )  # topic imports it from rosutil at its top
    graph = _DiscoveringGraph(clock, subscriber_at)
    if (
        subscriber_at > topic_tool.INFO_SETTLE
    ):  # a node-list change before it keeps the window open
        original = graph.get_node_names_and_namespaces
        graph.get_node_names_and_namespaces = lambda: (
            original() + ([("starting", "/")] if 0.4 <= clock.now - graph.start < 0.9 else [])
        )
    types, pubs, subs = topic_tool.settled_endpoints(graph, "/auv/odometry", timeout=10.0)
    assert types == ["nav_msgs/msg/Odometry"] and len(pubs) == 1
    assert [s.node_name for s in subs] == ["odom_listener"]
    # seen at the first 50 ms poll after it, then INFO_SETTLE unchanged (plus float steps)
    answered = clock.now - graph.start
    assert (
        subscriber_at + topic_tool.INFO_SETTLE
        <= answered
        <= subscriber_at + topic_tool.INFO_SETTLE + 0.1 + 1e-9
    )


@pytest.mark.parametrize("qos_depth", [None, "5"])
def test_echo_keeps_what_arrives_while_the_tool_is_held_back(graph, qos_depth):
    """The echo stopped (SIGSTOP) for 0.5 s, about 50 messages at 100 Hz, as a loaded machine or
    a slow terminal holds it back: its default queue (100) keeps every one of them, a queue of
    5 does not (the reason for the default: docs/tools.md)."""
    extra = ("--qos-depth", qos_depth) if qos_depth else ()
    group = ProcessGroup()
    try:
        proc = group.start(
            auv_cmd(
                "topic",
                "echo",
                "/cage/odometry",
                "--count",
                "100",
                "--field",
                "pose.pose.position.x",
                *extra,
            ),
            graph,
            stderr=subprocess.PIPE,
        )
        first = proc.stdout.readline()  # the tool has its subscription and prints
        proc.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        proc.send_signal(signal.SIGCONT)
        rest = (
            proc.stdout.read()
        )  # through the same buffer as readline (communicate() bypasses it)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()
    finally:
        group.stop_all()
    ks = [int(v) for v in _docs(first + rest)]
    assert len(ks) == 100 and all(b > a for a, b in zip(ks, ks[1:]))
    lost = ks[-1] - ks[0] - 99
    if qos_depth is None:
        assert lost == 0, ks
    else:
        assert lost >= 20, ks  # ~50 arrived while stopped, 5 kept


def test_echo_rejects_a_bad_queue_depth():
    for value in ("0", "many"):
        r = auv(tools_ros_env(), "topic", "echo", "/auv/odometry", "--qos-depth", value)
        assert r.returncode == 2 and "--qos-depth must be" in r.stderr and value in r.stderr, (
            r.stderr
        )
