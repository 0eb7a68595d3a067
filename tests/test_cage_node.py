"""The cage_target node as a real separate process: what it publishes, and what it refuses."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable

import pytest
import rclpy
from builtin_interfaces.msg import Time
from conftest import VENV_BIN
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from auv_cage_target.cage_node import CageTargetNode
from auv_cage_target.motions import SineMotion, make_motion
from auv_ros.contract import CAGE_ACCEL_TOPIC, CAGE_ODOMETRY_TOPIC, CLOCK_TOPIC
from auv_ros.qos import CLOCK_QOS, LOOP_QOS

CAGE = str(VENV_BIN / "cage")


class Probe:
    """A node in a fresh Context on the child's domain that collects the cage's messages."""

    def __init__(self, env: dict[str, str]) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("cage_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.odometry: list[Odometry] = []
        self.accel: list[AccelStamped] = []
        self.cage: CageTargetNode | None = None
        self.odometry_subscription = self.node.create_subscription(
            Odometry, CAGE_ODOMETRY_TOPIC, self.odometry.append, LOOP_QOS
        )
        self.accel_subscription = self.node.create_subscription(
            AccelStamped, CAGE_ACCEL_TOPIC, self.accel.append, LOOP_QOS
        )

    def spin_until(
        self, condition: Callable[[], bool], timeout: float, proc: subprocess.Popen | None = None
    ) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f"node exited {proc.returncode}: {proc.stdout.read()}")
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def start_node(self, overrides: list[Parameter]):
        """The cage node in this Context and executor; a /clock publisher both of its readers
        (its own subscription and its time source's) have matched: returned."""
        self.cage = CageTargetNode(context=self.context, parameter_overrides=overrides)
        self.executor.add_node(self.cage)
        clock = self.node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        assert self.spin_until(
            lambda: (
                clock.get_subscription_count() >= 2
                and self.cage._clock_subscription.get_publisher_count() >= 1
                and self.odometry_subscription.get_publisher_count() >= 1
            ),
            15.0,
        )
        return clock

    def close(self) -> None:
        self.executor.shutdown()
        if self.cage is not None:
            self.cage.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe(ros_env):
    p = Probe(ros_env)
    yield p
    p.close()


def _seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(
        name=name,
        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)),
    )


def _integer(name: str, value: int) -> ParameterMsg:
    return ParameterMsg(
        name=name,
        value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=int(value)),
    )


def test_real_time_sine_matches_sine_motion_at_the_stamps(ros_env, processes, probe):
    proc = processes.start(
        [
            CAGE,
            "--ros-args",
            "-p",
            "motion:=sine",
            "-p",
            "depth:=12.0",
            "-p",
            "heave_amplitude:=0.7",
            "-p",
            "heave_period:=5.0",
            "-p",
            "publish_rate_hz:=50.0",
        ],
        env=ros_env,
    )
    assert probe.spin_until(
        lambda: len(probe.odometry) >= 25 and len(probe.accel) >= 25, 15.0, proc
    )
    expected = SineMotion(12.0, 0.7, 5.0)
    for message in probe.odometry:
        t = _seconds(message.header.stamp)
        sample = expected.sample(t)
        assert message.header.frame_id == "odom_ned"
        assert message.child_frame_id == "cage_frd"
        assert message.pose.pose.orientation.w == 1.0
        assert message.pose.pose.position.z == pytest.approx(float(sample.depth), abs=1e-9)
        assert message.twist.twist.linear.z == pytest.approx(float(sample.heave_rate), abs=1e-9)
    for message in probe.accel:
        sample = expected.sample(_seconds(message.header.stamp))
        assert message.accel.linear.z == pytest.approx(float(sample.heave_acceleration), abs=1e-9)
    stamps = [_seconds(m.header.stamp) for m in probe.odometry]
    assert abs(stamps[-1] - time.time()) < 5.0  # absolute (wall) clock time
    assert 0.01 < (stamps[-1] - stamps[0]) / (len(stamps) - 1) < 0.04  # about 50 Hz


def test_sim_time_one_sample_per_clock_message_with_its_stamp(probe):
    """In-process: the node in the probe's Context, driven by the probe's /clock."""
    params = {"motion": "sea_state", "sea_state": 5, "seed": 3, "depth": 20.0}
    clock = probe.start_node(
        [
            Parameter("use_sim_time", value=True),
            Parameter("motion", value="sea_state"),
            Parameter("sea_state", value=5),
            Parameter("seed", value=3),
            Parameter("depth", value=20.0),
            Parameter("lookahead_steps", value=0),
        ]
    )
    ticks = [Time(sec=0, nanosec=10_000_000 * i) for i in range(1, 61)]
    ticks.insert(30, Time(sec=0, nanosec=ticks[29].nanosec))  # a resend of the same time
    ticks += [Time(sec=123, nanosec=456_789_000)]
    for n, tick in enumerate(ticks, start=1):  # lockstep, as the plant does
        clock.publish(Clock(clock=tick))
        assert probe.spin_until(lambda: len(probe.odometry) >= n and len(probe.accel) >= n, 5.0)
    probe.spin_until(lambda: False, 0.3)  # nothing more may arrive
    assert [(_seconds(m.header.stamp)) for m in probe.odometry] == [_seconds(t) for t in ticks]
    assert [(_seconds(m.header.stamp)) for m in probe.accel] == [_seconds(t) for t in ticks]
    motion = make_motion(params, "test")
    for message, accel in zip(probe.odometry, probe.accel):
        sample = motion.sample(_seconds(message.header.stamp))
        assert message.pose.pose.position.z == pytest.approx(float(sample.depth), abs=1e-9)
        assert message.twist.twist.linear.z == pytest.approx(float(sample.heave_rate), abs=1e-9)
        assert accel.accel.linear.z == pytest.approx(float(sample.heave_acceleration), abs=1e-9)
    depths = [m.pose.pose.position.z for m in probe.odometry]
    assert max(depths) - min(depths) > 1e-3  # it does move


def test_time_origin_start_replays_a_record_from_its_beginning(probe, tmp_path):
    """``time_origin: start``: the record's t = 0 at the first whole second of the clock from
    the first sample (13 s for a first /clock of 12.3 s), not at clock 0, where this clock is
    past the record's end. A replay passes through its knots: the CSV's own depths."""
    record = tmp_path / "record.csv"
    depths = [10.0, 10.4, 10.9, 10.2, 9.6, 9.9]
    record.write_text("t,depth\n" + "".join(f"{0.5 * i},{d}\n" for i, d in enumerate(depths)))
    clock = probe.start_node(
        [
            Parameter("use_sim_time", value=True),
            Parameter("motion", value="replay"),
            Parameter("replay_file", value=str(record)),
            Parameter("time_origin", value="start"),
            Parameter("lookahead_steps", value=0),
        ]
    )
    ticks = [(12, 300_000_000), (13, 0), (13, 500_000_000), (14, 500_000_000), (20, 0)]
    for n, (sec, nanosec) in enumerate(ticks, start=1):
        clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        assert probe.spin_until(lambda: len(probe.odometry) >= n, 5.0)
    assert [(m.header.stamp.sec, m.header.stamp.nanosec) for m in probe.odometry] == ticks
    received = [m.pose.pose.position.z for m in probe.odometry]
    # before t = 0 the first depth is held, after the record's end the last one
    assert received == pytest.approx(
        [depths[0], depths[0], depths[1], depths[3], depths[-1]], abs=1e-12
    )


def test_sim_time_lookahead_sends_the_next_step_once_the_clock_steps_evenly(probe):
    """lookahead_steps 1 (the default): after two equal clock steps h, /clock t also brings the
    sample of t + h, which is not sent again; a resend or an irregular step sends nothing ahead.
    In-process, as the test above."""
    clock = probe.start_node([Parameter("use_sim_time", value=True)])
    ms = 1_000_000
    ticks = [
        10 * ms,
        20 * ms,
        30 * ms,
        40 * ms,
        50 * ms,
        60 * ms,
        60 * ms,
        70 * ms,
        80 * ms,
        123_456_789_000,
    ]
    # what each tick must bring (ns), written out by hand from the rule above
    answers = [
        [10 * ms],
        [20 * ms],
        [30 * ms, 40 * ms],
        [50 * ms],
        [60 * ms],
        [70 * ms],
        [60 * ms],
        [70 * ms],
        [80 * ms, 90 * ms],
        [123_456_789_000],
    ]
    expected: list[int] = []
    for tick, answer in zip(ticks, answers):
        clock.publish(Clock(clock=Time(sec=tick // 10**9, nanosec=tick % 10**9)))
        expected += answer
        # the sample ahead is there before the next /clock goes out
        assert probe.spin_until(
            lambda: len(probe.odometry) >= len(expected) and len(probe.accel) >= len(expected),
            5.0,
        )
    probe.spin_until(lambda: False, 0.3)  # nothing more may arrive
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in probe.odometry]
    assert stamps == expected
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in probe.accel] == expected
    motion = make_motion({"motion": "sine"}, "test")
    for message in probe.odometry:
        sample = motion.sample(_seconds(message.header.stamp))
        assert message.pose.pose.position.z == pytest.approx(float(sample.depth), abs=1e-9)
        assert message.twist.twist.linear.z == pytest.approx(float(sample.heave_rate), abs=1e-9)


@pytest.mark.parametrize(
    "args,name",
    [
        (["-p", "heave_period:=-1.0"], "heave_period"),
        (["-p", "depth:=10"], "depth"),  # an int for a double
        (["-p", "sea_state:=1"], "sea_state"),
        (["-p", "motion:=replay"], "replay_file"),  # a rule between parameters
    ],
)
def test_bad_command_line_parameter_exits_non_zero_naming_it(ros_env, processes, args, name):
    proc = processes.start([CAGE, "--ros-args", *args], env=ros_env)
    output, _ = proc.communicate(timeout=20)
    assert proc.returncode != 0
    assert f"'{name}'" in output, output


def test_runtime_bad_value_is_rejected_and_good_value_applied(ros_env, processes, probe):
    proc = processes.start(
        [
            CAGE,
            "--ros-args",
            "-p",
            "motion:=sine",
            "-p",
            "heave_amplitude:=1.0",
            "-p",
            "publish_rate_hz:=50.0",
        ],
        env=ros_env,
    )
    client = probe.node.create_client(SetParameters, "/cage_target/set_parameters")
    assert probe.spin_until(client.service_is_ready, 15.0, proc)

    def call(*parameters: ParameterMsg):
        future = client.call_async(SetParameters.Request(parameters=list(parameters)))
        assert probe.spin_until(future.done, 5.0, proc)
        return future.result().results

    (bad,) = call(_double("heave_period", -1.0))
    assert not bad.successful and "heave_period" in bad.reason
    (bad,) = call(_integer("sea_state", 1))
    assert not bad.successful and "sea_state" in bad.reason
    (bad,) = call(_double("lever_arm", -90.0))  # within its range, beyond the 75 m ship
    assert not bad.successful and "lever_arm" in bad.reason and "ship_length" in bad.reason
    (good,) = call(_double("heave_amplitude", 0.25))
    assert good.successful
    # the node applied the value before it answered: every sample stamped after the answer
    # came has it (samples still queued from before may arrive later, with the old one)
    answered = time.time()
    applied = lambda: [m for m in probe.odometry if _seconds(m.header.stamp) > answered]  # noqa: E731
    assert probe.spin_until(lambda: len(applied()) >= 5, 5.0, proc)
    expected = SineMotion(10.0, 0.25, 8.0)  # the other values are still the defaults
    for message in applied():
        depth = float(expected.sample(_seconds(message.header.stamp)).depth)
        assert message.pose.pose.position.z == pytest.approx(depth, abs=1e-9)
