"""The depth_autopilot node in-process: a fresh rclpy Context per test, driven with spin_once.

No subprocess: the node and a probe node share one Context on a locked ROS domain. The
probe publishes odometry and cage samples and collects the commands and diagnostics; the
first command is compared with the core (:class:`DepthAutopilot`) fed the same numbers.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import rclpy
import yaml
from conftest import CONFIG_DIR, next_domain_id
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, Float64

from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.autopilot_node import DepthAutopilotNode
from auv_controllers.cage_predictor import CONTROL_SWITCH_INTERVAL
from auv_controllers.parameters import PARAMETERS, settings_changes
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.odometry import pitch_quaternion
from auv_ros.contract import (
    AUTOPILOT_NODE,
    CAGE_ODOMETRY_TOPIC,
    CAPTURE_READY_TOPIC,
    DIAGNOSTICS_TOPIC,
    ODOMETRY_TOPIC,
    PLANE_COMMAND_TOPIC,
)
from auv_ros.qos import DIAGNOSTICS_QOS, LATCHED_QOS, LOOP_QOS, PUBLISH_QOS

TIMEOUT = 10.0
"""s, longest wait for an event (discovery, a message) before the test fails."""


class Graph:
    """The autopilot node and a probe node in one fresh Context and executor."""

    def __init__(self, overrides: list[Parameter]) -> None:
        self.default_switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(0.005)  # Python's default, whatever a test before set
        self.context = Context()
        rclpy.init(context=self.context, domain_id=next_domain_id())
        self.node = DepthAutopilotNode(context=self.context, parameter_overrides=overrides)
        self.probe = rclpy.create_node("autopilot_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.commands: list[float] = []
        self.statuses: list = []
        self.odometry = self.probe.create_publisher(Odometry, ODOMETRY_TOPIC, PUBLISH_QOS)
        self.cage = self.probe.create_publisher(Odometry, CAGE_ODOMETRY_TOPIC, PUBLISH_QOS)
        self.probe.create_subscription(
            Float64, PLANE_COMMAND_TOPIC, lambda m: self.commands.append(m.data), LOOP_QOS
        )
        self.probe.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, DIAGNOSTICS_QOS
        )

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        self.statuses += [s for s in message.status if s.name == AUTOPILOT_NODE]

    def spin_until(self, condition: Callable[[], bool], timeout: float = TIMEOUT) -> bool:
        deadline = self.node.get_clock().now().nanoseconds + timeout * 1e9
        while not condition():
            if self.node.get_clock().now().nanoseconds > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def connected(self) -> bool:
        return (
            self.odometry.get_subscription_count() >= 1
            and self.cage.get_subscription_count() >= 1
            and self.node.command_pub.get_subscription_count() >= 1
        )

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def close(self) -> None:
        self.executor.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        sys.setswitchinterval(self.default_switch_interval)  # the node set it for its process


@pytest.fixture
def graph(request) -> Iterator[Graph]:
    overrides = getattr(request, "param", [Parameter("input_timeout", value=0.3)])
    g = Graph(overrides)
    yield g
    g.close()


def odometry(
    t_ns: int, depth: float, theta: float = 0.0, w: float = 0.0, q: float = 0.0
) -> Odometry:
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id, m.child_frame_id = "odom_ned", "base_link_frd"
    m.pose.pose.position.z = float(depth)
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = pitch_quaternion(theta)
    m.twist.twist.linear.x = 1.5
    m.twist.twist.linear.z = float(w)
    m.twist.twist.angular.y = float(q)
    return m


def cage(t_ns: int, depth: float, rate: float = 0.0) -> Odometry:
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.header.frame_id, m.child_frame_id = "odom_ned", "cage_frd"
    m.pose.pose.position.z = float(depth)
    m.twist.twist.linear.z = float(rate)
    return m


def test_parameters_are_the_schema_with_its_descriptors(graph):
    node = graph.node
    assert sys.getswitchinterval() == pytest.approx(CONTROL_SWITCH_INTERVAL)  # set by the node
    names = set(node.list_parameters([], 10).names)
    assert names == {spec.name for spec in PARAMETERS} | {
        "use_sim_time",
        "start_type_description_service",
    }
    timeout = node.describe_parameter("input_timeout")
    assert (
        timeout.floating_point_range[0].from_value,
        timeout.floating_point_range[0].to_value,
    ) == (0.02, 60.0)
    assert "[s]" in timeout.description
    assert node.describe_parameter("reference_sync").read_only
    assert "neutral" in node.describe_parameter("failsafe").additional_constraints
    # start values from the design and vehicle files (default_from)
    design = load_settings(CONFIG_DIR / "autopilot.yaml")
    assert node.get_parameter("lq_rho").value == design.rho
    assert node.get_parameter("measured_states").value == list(design.measured_states)
    assert (
        node.get_parameter("plane_limit").value
        == load_vehicle(CONFIG_DIR / "vehicle.yaml").plane_limit
    )
    assert node.get_parameter("input_timeout").value == 0.3  # the override


@pytest.fixture
def latest_design(tmp_path) -> str:
    """The default design with the latest-sample cage estimate (the predictor's first sample
    depends on its arrival time; this one only on the stamp)."""
    design = yaml.safe_load((CONFIG_DIR / "autopilot.yaml").read_text())
    design["cage"]["estimator"] = "latest"
    path = tmp_path / "autopilot_latest.yaml"
    path.write_text(yaml.safe_dump(design))
    return str(path)


def test_odometry_and_cage_give_the_command_of_the_core(latest_design):
    graph = Graph([Parameter("autopilot_file", value=latest_design)])
    try:
        check_command_of_the_core(graph)
    finally:
        graph.close()


def check_command_of_the_core(graph: Graph) -> None:
    assert graph.spin_until(graph.connected)
    t0 = graph.now_ns()
    graph.cage.publish(cage(t0, 10.0))
    assert graph.spin_until(lambda: graph.node.autopilot.has_reference)
    graph.odometry.publish(odometry(t0, 8.0, theta=0.02, q=0.01))
    assert graph.spin_until(lambda: len(graph.commands) == 1)
    # the core alone, with the node's settings, fed the same sample and state
    core = DepthAutopilot(graph.node.model, graph.node.autopilot.settings)
    core.update_reference(t0, 10.0, 0.0, received_ns=t0)
    expected = float(core.compute(t0, np.array([0.01, 0.02, 0.0, 8.0])).plane)
    assert graph.commands[0] == pytest.approx(expected, abs=1e-12)
    assert (
        0.0 < graph.commands[0] <= graph.node.get_parameter("plane_limit").value
    )  # 2 m above: pitch down
    assert graph.node.guarded.steps == 1 and not graph.node.guarded.dropped


def test_a_bad_parameter_is_rejected_with_its_reason_and_a_good_one_applied(graph):
    node = graph.node
    [result] = node.set_parameters([Parameter("plane_limit", value=0.5)])
    assert not result.successful and "above the vehicle file's physical limit" in result.reason
    [result] = node.set_parameters([Parameter("failsafe", value="explode")])
    assert (
        not result.successful and "failsafe must be one of ['neutral', 'surface']" in result.reason
    )
    [result] = node.set_parameters(
        [Parameter("input_timeout", value=100.0)]
    )  # the descriptor's range
    assert not result.successful and node.get_parameter("input_timeout").value == 0.3
    [result] = node.set_parameters([Parameter("reference_sync", value=True)])  # read-only
    assert not result.successful
    results = node.set_parameters(
        [Parameter("mode", value="smc"), Parameter("lq_rho", value=50.0)]
    )
    assert all(r.successful for r in results), results
    assert node.autopilot.mode == "smc" and node.autopilot.settings.rho == 50.0
    assert node.autopilot.settings == load_settings(CONFIG_DIR / "autopilot.yaml").with_changes(
        **settings_changes(
            {
                spec.name: node.get_parameter(spec.name).value
                for spec in PARAMETERS
                if spec.name != "disturbances"
            }
        ),
        disturbances=node.autopilot.settings.disturbances,
    )
    [result] = node.set_parameters([Parameter("failsafe", value="surface")])
    assert result.successful and node.guarded.config.failsafe == "surface"


def test_diagnostics_report_tracking_then_the_failsafe(graph):
    assert graph.spin_until(graph.connected)
    assert graph.spin_until(
        lambda: any(s.message == "waiting for odometry and cage" for s in graph.statuses)
    )
    t0 = graph.now_ns()
    for k in range(5):  # 10 ms apart in stamp, sent as fast as they are answered
        t = t0 + k * 10_000_000
        graph.cage.publish(cage(t, 10.0))
        graph.odometry.publish(odometry(t, 10.0))
        assert graph.spin_until(lambda n=k + 1: len(graph.commands) == n)
    # no more odometry: the watchdog (node clock) fails safe after input_timeout 0.3 s
    assert graph.spin_until(
        lambda: any(s.level == b"\x02" or s.level == 2 for s in graph.statuses)
    )
    error = next(s for s in graph.statuses if s.level in (b"\x02", 2))
    assert error.message.startswith("no odometry for ") and error.message.endswith(
        "failsafe neutral (+0.000 rad)"
    )
    values = {v.key: v.value for v in error.values}
    assert values["failsafe"] == "True" and values["steps"] == "5"
    assert len(graph.commands) > 5  # the failsafe publishes every watchdog period


def test_capture_ready_is_latched_and_repeated(graph):
    """A subscriber that joins late still gets ``~/capture_ready`` (transient local, reliable),
    false before any step, and again at the 1 Hz repeat."""
    received: list[bool] = []
    graph.probe.create_subscription(
        Bool, CAPTURE_READY_TOPIC, lambda m: received.append(m.data), LATCHED_QOS
    )
    assert graph.spin_until(lambda: len(received) >= 1)
    assert received[0] is False
    assert graph.spin_until(lambda: len(received) >= 2)  # the repeat (node clock, 1 s)
    assert set(received) == {False}
