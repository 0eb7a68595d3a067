"""`auv report`: figures and summary.json from a recorded bag and from a CSV; the metrics module.

The summary's numbers are recomputed here with numpy straight from the bag
messages (and, for the depth error, from the stand-in's closed-form depth).
"""

from __future__ import annotations

import json
import math
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warnings

from conftest import ProcessGroup  # noqa: E402
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore
from standin_nodes import auv, auv_cmd, depth, start, start_standin, tools_ros_env  # noqa: E402

from auv_bringup.tools.figures import plot_phase
from auv_bringup.tools.report import format_table, load_bag, make_report
from auv_sim.metrics import (
    depth_error_metrics,
    hold,
    plane_metrics,
    rms,
    run_summary,
    topic_stats,
)

SETTLE = 1.0
LIMIT = 0.4


# ------------------------------------------------------- metrics, no ROS --
def test_metrics_closed_form():
    t = np.arange(0.0, 10.0, 0.01)  # 1000 samples
    z_ref = np.full_like(t, 5.0)
    z = z_ref + np.where(t < 2.0, 1.0, 0.1 * np.sin(2 * np.pi * t))
    m = depth_error_metrics(t, z, z_ref, settle=2.0)
    assert m["samples_after_settle"] == 800
    assert m["rms_depth_error_m"] == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
    assert m["peak_depth_error_m"] == pytest.approx(0.1, rel=1e-3)
    assert math.isnan(depth_error_metrics(t, z, z_ref, settle=20.0)["rms_depth_error_m"])
    delta = np.where(t < 2.5, 0.4, 0.0)  # saturated (0.4 ≥ 0.999·0.4) for 2.5 s of 9.99
    p = plane_metrics(t, delta, limit=0.4)
    assert p["saturation_fraction"] == pytest.approx(2.5 / 9.99, abs=1e-9)
    assert p["plane_rms_rad"] == pytest.approx(0.4 * math.sqrt(0.25), rel=1e-9)
    # one step of 0.4 rad in 0.01 s among 999 intervals
    assert p["plane_rate_rms_rad_s"] == pytest.approx(math.sqrt((0.4 / 0.01) ** 2 / 999), rel=1e-6)
    assert plane_metrics(t, np.full_like(t, 0.3996), 0.4)["saturation_fraction"] == 1.0
    assert plane_metrics(t, np.full_like(t, 0.3995), 0.4)["saturation_fraction"] == 0.0
    with pytest.raises(ValueError):
        plane_metrics(t, delta, limit=0.0)
    s = topic_stats([0.0, 0.1, 0.2, 0.5])
    assert s == {
        "count": 4,
        "rate_hz": pytest.approx(6.0),
        "max_gap_s": pytest.approx(0.3),
        "duration_s": 0.5,
    }
    assert list(hold([1.0, 2.0], [10.0, 20.0], [0.5, 1.0, 1.5, 2.5], before=0.0)) == [
        0,
        10,
        10,
        20,
    ]
    assert rms([3.0, -3.0]) == 3.0
    summary = run_summary(t, z, z_ref, delta, settle=2.0, topics={"/a": [0.0, 1.0]})
    assert summary["topics"]["/a"]["count"] == 2 and summary["samples"] == 1000


def test_report_from_csv(tmp_path):
    t = np.arange(0.0, 5.0, 0.01)
    z_ref = 3.0 + 0.0 * t
    z = z_ref + 0.2 * np.exp(-t)
    cols = {
        "t": t,
        "q": 0.01 * np.sin(t),
        "theta": 0.02 * np.cos(t),
        "w": -0.2 * np.exp(-t),
        "z": z,
        "z_ref": z_ref,
        "delta": np.clip(np.sin(3 * t), -LIMIT, LIMIT),
    }
    csv = tmp_path / "sim.csv"
    np.savetxt(
        csv,
        np.column_stack(list(cols.values())),
        delimiter=",",
        header=",".join(cols),
        comments="",
    )
    r = auv(tools_ros_env(), "report", str(csv), "-o", str(tmp_path / "rep"), "--settle", "2")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    e = (z - z_ref)[t >= 2.0]
    assert summary["rms_depth_error_m"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
    assert summary["peak_depth_error_m"] == pytest.approx(0.2 * math.exp(-2.0), rel=1e-9)
    for name in ("paper_stack.png", "phase.png", "tracking_error.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 10_000
    assert "RMS depth error after 2 s [m]" in r.stdout


# ------------------------------------------------------------ from a bag --
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    env = tools_ros_env()
    group = ProcessGroup()
    try:
        _, standin = start_standin(group, env, "publisher")
        rec, reader = start(group, env, *auv_cmd("bag", "record", "-o", str(tmp / "run"), "-a"))
        reader.wait_for("Subscribed to topic '/auv/plane_angle_cmd'")
        standin.wait_published(standin.published() + 300)  # 3 s of the 100 Hz stand-in
        rec.send_signal(signal.SIGINT)
        assert rec.wait(10) == 0
    finally:
        group.stop_all()
    return tmp / "run"


def _bag_messages(bag: Path):
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def test_report_from_bag_numbers_recomputed(recorded, tmp_path):
    out = tmp_path / "report"
    r = auv(
        tools_ros_env(),
        "report",
        str(recorded),
        "-o",
        str(out),
        "--settle",
        str(SETTLE),
        "--plane-limit",
        str(LIMIT),
    )
    assert r.returncode == 0, r.stderr
    for name in ("paper_stack.png", "phase.png", "tracking_error.png"):
        assert (out / name).stat().st_size > 20_000, name
    summary = json.loads((out / "summary.json").read_text())
    bag = _bag_messages(recorded)

    odom = sorted(
        bag["/auv/odometry"], key=lambda sm: (sm[1].header.stamp.sec, sm[1].header.stamp.nanosec)
    )
    t_ns = np.array(
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in odom], dtype=np.int64
    )
    t = (t_ns - t_ns[0]) * 1e-9
    # the stand-in's cage is at 10 m, its depth is depth(k / 100): the error in closed form
    e = np.array([depth(m.pose.pose.position.x / 100.0) - 10.0 for _, m in odom])
    after = t >= SETTLE
    assert summary["samples_after_settle"] == int(after.sum())
    assert summary["rms_depth_error_m"] == pytest.approx(np.sqrt(np.mean(e[after] ** 2)), rel=1e-9)
    assert summary["peak_depth_error_m"] == pytest.approx(np.max(np.abs(e[after])), rel=1e-9)
    assert summary["settle_s"] == SETTLE

    # δ: the last plane command received (bag time) at or before each odometry message
    plane = bag["/auv/plane_angle_cmd"]
    delta = []
    j = -1
    for stamp, _ in odom:
        while j + 1 < len(plane) and plane[j + 1][0] <= stamp:
            j += 1
        delta.append(plane[j][1].data if j >= 0 else np.nan)
    delta = np.array(delta)
    ok = np.isfinite(delta)
    d, td = delta[ok], t[ok]
    assert summary["plane_rms_rad"] == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-9)
    dt = np.diff(td)
    sat = np.abs(d[:-1]) >= 0.999 * LIMIT
    assert summary["saturation_fraction"] == pytest.approx(dt[sat].sum() / dt.sum(), rel=1e-9)
    assert summary["plane_rate_rms_rad_s"] == pytest.approx(
        np.sqrt(np.mean((np.diff(d)[dt > 0] / dt[dt > 0]) ** 2)), rel=1e-9
    )
    # and roughly what the stand-in's clipped sine gives over the same stretch
    direct = np.array([m.data for _, m in plane])
    assert summary["plane_rms_rad"] == pytest.approx(np.sqrt(np.mean(direct**2)), abs=0.02)

    for topic in ("/auv/odometry", "/cage/odometry", "/auv/plane_angle_cmd", "/diagnostics"):
        stamps = np.array([s for s, _ in bag[topic]], dtype=np.int64)
        stamps = (stamps - stamps[0]) * 1e-9
        st = summary["topics"][topic]
        assert st["count"] == len(stamps)
        assert st["rate_hz"] == pytest.approx(
            (len(stamps) - 1) / (stamps[-1] - stamps[0]), rel=1e-6
        )
        assert st["max_gap_s"] == pytest.approx(np.max(np.diff(stamps)), rel=1e-6, abs=1e-6)
    for topic in (
        "/auv/odometry",
        "/cage/odometry",
    ):  # stamped: the largest gap between header stamps too
        header = np.sort(
            [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in bag[topic]]
        )
        assert summary["topics"][topic]["stamp_max_gap_s"] == pytest.approx(
            np.max(np.diff(header)) * 1e-9, abs=1e-9
        )
    assert "stamp_max_gap_s" not in summary["topics"]["/diagnostics"]
    # bag time is the recorder's receive time: a loaded clean-clone run read 105.2 Hz (a stall's
    # backlog taken in a burst shortens the span); the tool's own arithmetic is checked exactly above
    assert summary["topics"]["/auv/odometry"]["rate_hz"] == pytest.approx(100.0, rel=0.15)
    assert summary["topics"]["/diagnostics"]["rate_hz"] == pytest.approx(10.0, rel=0.1)
    assert f"RMS depth error after {SETTLE:g} s [m]" in r.stdout
    assert "/auv/odometry" in r.stdout and str(out) in r.stdout


def test_report_depth_offset_and_errors(recorded, tmp_path):
    r = auv(
        tools_ros_env(),
        "report",
        str(recorded),
        "-o",
        str(tmp_path / "r"),
        "--settle",
        "0",
        "--depth-offset",
        "-0.5",
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    bag = _bag_messages(recorded)
    e = np.array([m.pose.pose.position.z - 9.5 for _, m in bag["/auv/odometry"]])
    assert summary["peak_depth_error_m"] == pytest.approx(np.max(np.abs(e)), rel=1e-9)
    r = auv(tools_ros_env(), "report", str(tmp_path / "nothing"), "-o", str(tmp_path / "x"))
    assert r.returncode == 1 and "no such bag directory or CSV file" in r.stderr


def _synthetic_types():
    """The Jazzy typestore, an Odometry factory (stamp ns, depth m) and Float64, for bags written here."""
    store = get_typestore(Stores.ROS2_JAZZY)
    Odometry, Float64 = store.types["nav_msgs/msg/Odometry"], store.types["std_msgs/msg/Float64"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    geo = {
        name: store.types[f"geometry_msgs/msg/{name}"]
        for name in (
            "PoseWithCovariance",
            "Pose",
            "Point",
            "Quaternion",
            "TwistWithCovariance",
            "Twist",
            "Vector3",
        )
    }

    def odometry(stamp_ns: int, z: float):
        pose = geo["Pose"](
            position=geo["Point"](x=0.0, y=0.0, z=z),
            orientation=geo["Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        twist = geo["Twist"](
            linear=geo["Vector3"](x=0.0, y=0.0, z=0.0), angular=geo["Vector3"](x=0.0, y=0.0, z=0.0)
        )
        return Odometry(
            header=Header(
                stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="odom_ned"
            ),
            child_frame_id="base_link_frd",
            pose=geo["PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=geo["TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )

    return store, odometry, Float64


def test_a_repeated_stamp_counts_once_in_the_report(tmp_path):
    """A bag holding one odometry twice (the lockstep plant's re-send of a slow step): the
    report keeps the first copy, says so, and its phase plot's de/dt stays finite (both
    copies would give a zero interval, a division by zero in np.gradient)."""

    store, odometry, Float64 = _synthetic_types()

    bag = tmp_path / "bag"
    steps, repeated_step = 300, 120
    with Writer(bag, version=9) as writer:
        odom = writer.add_connection("/auv/odometry", "nav_msgs/msg/Odometry", typestore=store)
        cage = writer.add_connection("/cage/odometry", "nav_msgs/msg/Odometry", typestore=store)
        plane = writer.add_connection(
            "/auv/plane_angle_cmd", "std_msgs/msg/Float64", typestore=store
        )
        rx = 1_000_000_000
        for k in range(steps):
            stamp = k * 10_000_000
            copies = 2 if k == repeated_step else 1
            for _ in range(copies):
                rx += 1_000_000
                writer.write(
                    odom,
                    rx,
                    store.serialize_cdr(
                        odometry(stamp, 10.0 + 0.1 * np.sin(k / 30)), "nav_msgs/msg/Odometry"
                    ),
                )
            writer.write(
                cage, rx, store.serialize_cdr(odometry(stamp, 10.0), "nav_msgs/msg/Odometry")
            )
            writer.write(
                plane, rx + 1, store.serialize_cdr(Float64(data=0.01 * k), "std_msgs/msg/Float64")
            )
    run = load_bag(bag)
    assert len(run["t"]) == steps and np.all(np.diff(run["t"]) > 0)
    assert run["repeated_stamps"] == {"/auv/odometry": 1, "/cage/odometry": 0}
    np.testing.assert_allclose(run["z"], 10.0 + 0.1 * np.sin(np.arange(steps) / 30), atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a division by zero in de/dt would raise here
        summary = make_report(bag, tmp_path / "report", settle=0.5)
    assert summary["samples"] == steps
    assert summary["topics"]["/auv/odometry"]["repeated_stamps"] == 1
    assert (
        summary["topics"]["/auv/odometry"]["count"] == steps + 1
    )  # the bag's own count, copies included
    assert "/auv/odometry: 1 message(s) with a stamp already seen" in format_table(summary)

    with warnings.catch_warnings():  # a CSV with a repeated time: left out of de/dt, no warning
        warnings.simplefilter("error")
        assert plot_phase(
            [0.0, 0.01, 0.01, 0.02], [0.0, 1.0, 1.0, 2.0], tmp_path / "phase.png"
        ).exists()


@pytest.mark.parametrize("with_clock", [True, False])
def test_lockstep_plane_commands_pair_with_their_step_whatever_the_receive_order(
    tmp_path, with_clock, capsys
):
    """A lockstep bag whose recorder took the command queue in blocks behind the odometry
    (a lagging recorder's EventsExecutor, which skews the plane RMS): with /clock in the
    bag the report pairs command k with step k + 1, as the plant applied it, and the plane
    metrics equal the commands' own; without /clock (a real-time bag) it keeps the receive
    order, whose figures here are recomputed the receive-order way."""

    store, odometry, Float64 = _synthetic_types()
    steps, block, dt = 1000, 40, 0.01
    k = np.arange(steps)
    commands = np.clip(
        0.3 * np.sin(k / 25.0) + 0.1 * np.where(k % 2, 1.0, -1.0), -0.4, 0.4
    )  # chattering
    bag = tmp_path / "bag"
    order = []  # the recorder's receive order: ('o', k) and ('c', k) events
    with Writer(bag, version=9) as writer:
        odom = writer.add_connection("/auv/odometry", "nav_msgs/msg/Odometry", typestore=store)
        cage = writer.add_connection("/cage/odometry", "nav_msgs/msg/Odometry", typestore=store)
        plane = writer.add_connection(
            "/auv/plane_angle_cmd", "std_msgs/msg/Float64", typestore=store
        )
        clock = (
            writer.add_connection("/clock", "rosgraph_msgs/msg/Clock", typestore=store)
            if with_clock
            else None
        )
        Clock, Time = (
            store.types["rosgraph_msgs/msg/Clock"],
            store.types["builtin_interfaces/msg/Time"],
        )
        rx = 10**9
        for first in range(0, steps, block):
            late = (
                first // block
            ) % 5 == 2  # 5 blocks of 40: odometries first, then their commands
            for j in range(first, min(first + block, steps)):
                rx += 10_000
                writer.write(
                    odom,
                    rx,
                    store.serialize_cdr(odometry(j * 10_000_000, 10.0), "nav_msgs/msg/Odometry"),
                )
                writer.write(
                    cage,
                    rx,
                    store.serialize_cdr(odometry(j * 10_000_000, 10.0), "nav_msgs/msg/Odometry"),
                )
                if clock is not None:
                    stamp = Time(sec=j // 100, nanosec=(j % 100) * 10_000_000)
                    writer.write(
                        clock,
                        rx,
                        store.serialize_cdr(Clock(clock=stamp), "rosgraph_msgs/msg/Clock"),
                    )
                order.append(("o", j))
                if not late:
                    rx += 10_000
                    writer.write(
                        plane,
                        rx,
                        store.serialize_cdr(
                            Float64(data=float(commands[j])), "std_msgs/msg/Float64"
                        ),
                    )
                    order.append(("c", j))
            for j in range(first, min(first + block, steps)) if late else ():
                rx += 10_000
                writer.write(
                    plane,
                    rx,
                    store.serialize_cdr(Float64(data=float(commands[j])), "std_msgs/msg/Float64"),
                )
                order.append(("c", j))
    summary = make_report(bag, tmp_path / "report", settle=0.5)
    assert "warning" not in capsys.readouterr().err
    if with_clock:
        held = commands[:-1]  # step k + 1 holds command k; the last answer is never applied
        assert summary["plane_alignment"] == {
            "method": "lockstep",
            "lag": 0,
            "differs_from_receive_order": 5 * (block - 1),
        }
    else:
        last, held_list = None, []
        for kind, j in order:
            if kind == "c":
                last = commands[j]
            elif last is not None:
                held_list.append(last)
        held = np.array(held_list)
        assert summary["plane_alignment"] == {"method": "receive_order"}
    assert summary["plane_rms_rad"] == pytest.approx(np.sqrt(np.mean(held**2)), rel=1e-12)
    assert summary["plane_rate_rms_rad_s"] == pytest.approx(
        np.sqrt(np.mean((np.diff(held) / dt) ** 2)), rel=1e-9
    )
    rate_true = np.sqrt(np.mean((np.diff(commands[:-1]) / dt) ** 2))
    if with_clock:
        assert summary["plane_rate_rms_rad_s"] == pytest.approx(rate_true, rel=1e-9)
    else:  # what the lockstep pairing mends: the receive order's stale blocks hide the chattering there
        assert summary["plane_rate_rms_rad_s"] < 0.95 * rate_true


def test_a_sim_time_bag_that_lost_commands_is_paired_in_receive_order_with_a_warning(
    tmp_path, capsys
):
    """/clock recorded but 50 commands missing of 200 steps: not one command per step, so the
    count cannot pair them; the receive order is used and the report says why."""

    store, odometry, Float64 = _synthetic_types()
    Clock, Time = (
        store.types["rosgraph_msgs/msg/Clock"],
        store.types["builtin_interfaces/msg/Time"],
    )
    bag = tmp_path / "bag"
    with Writer(bag, version=9) as writer:
        odom = writer.add_connection("/auv/odometry", "nav_msgs/msg/Odometry", typestore=store)
        plane = writer.add_connection(
            "/auv/plane_angle_cmd", "std_msgs/msg/Float64", typestore=store
        )
        clock = writer.add_connection("/clock", "rosgraph_msgs/msg/Clock", typestore=store)
        rx = 10**9
        for j in range(200):
            rx += 10_000
            writer.write(
                clock,
                rx,
                store.serialize_cdr(
                    Clock(clock=Time(sec=0, nanosec=j * 1_000_000)), "rosgraph_msgs/msg/Clock"
                ),
            )
            writer.write(
                odom,
                rx,
                store.serialize_cdr(odometry(j * 1_000_000, 10.0), "nav_msgs/msg/Odometry"),
            )
            if not 100 <= j < 150:
                writer.write(
                    plane,
                    rx + 1,
                    store.serialize_cdr(Float64(data=float(j)), "std_msgs/msg/Float64"),
                )
    run = load_bag(bag)
    err = capsys.readouterr().err
    assert "holds 150 messages for 200 /auv/odometry steps" in err and "receive order" in err
    assert run["plane_alignment"] == {"method": "receive_order"}
    expected = [np.nan] + [
        float(min(j - 1, 99)) if j <= 150 else float(j - 1) for j in range(1, 200)
    ]
    np.testing.assert_array_equal(run["delta"], expected)
