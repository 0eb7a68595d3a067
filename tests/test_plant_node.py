"""The auv_plant node in-process (lockstep): a fresh rclpy Context, driven with spin_once.

The plant publishes step 0, advances one step per command, and its odometry is the
offline :class:`Plant` stepped with the same commands; a non-finite command is counted,
a bad parameter is refused with the reason.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
import rclpy
from conftest import CONFIG_DIR, next_domain_id
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.plant_node import PlantNode
from auv_ros.contract import ODOMETRY_TOPIC, PLANE_COMMAND_TOPIC
from auv_ros.qos import LOOP_QOS, PUBLISH_QOS

TIMEOUT_NS = 10_000_000_000
"""Longest wait for an event, ns of the node clock."""


class PlantGraph:
    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=next_domain_id())
        self.node = PlantNode(
            context=self.context,
            parameter_overrides=[
                Parameter("lockstep", value=True),
                Parameter("initial_depth", value=3.0),
                Parameter("resend_period", value=0.05),
            ],
        )
        self.probe = rclpy.create_node("plant_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in (self.node, self.probe):
            self.executor.add_node(node)
        self.odometry: list[Odometry] = []
        self.probe.create_subscription(Odometry, ODOMETRY_TOPIC, self.odometry.append, LOOP_QOS)
        self.command = self.probe.create_publisher(Float64, PLANE_COMMAND_TOPIC, PUBLISH_QOS)

    def spin_until(self, condition: Callable[[], bool]) -> bool:
        deadline = self.node.get_clock().now().nanoseconds + TIMEOUT_NS
        while not condition():
            if self.node.get_clock().now().nanoseconds > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def close(self) -> None:
        self.executor.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def stamps(messages: list[Odometry]) -> set[tuple[int, int]]:
    return {(m.header.stamp.sec, m.header.stamp.nanosec) for m in messages}


@pytest.fixture
def plant() -> Iterator[PlantGraph]:
    g = PlantGraph()
    yield g
    g.close()


def test_lockstep_steps_once_per_command_like_the_offline_plant(plant):
    assert plant.spin_until(lambda: len(plant.odometry) >= 1)  # step 0, once the probe subscribed
    assert plant.odometry[0].pose.pose.position.z == 3.0
    commands = [0.1, 0.2, -0.1, 0.0]
    offline = Plant(
        load_vehicle(CONFIG_DIR / "vehicle.yaml"),
        PlantSettings(initial_state=(0.0, 0.0, 0.0, 3.0)),
    )
    for k, delta in enumerate(commands, start=1):
        seen = stamps(plant.odometry)
        plant.command.publish(Float64(data=delta))
        assert plant.spin_until(lambda seen=seen: len(stamps(plant.odometry) - seen) == 1), k
        offline.step(delta)
        last = plant.odometry[-1]
        assert last.header.stamp.sec * 10**9 + last.header.stamp.nanosec == k * 10_000_000
        assert last.pose.pose.position.z == pytest.approx(float(offline.state[3]), abs=1e-12)
        assert last.twist.twist.angular.y == pytest.approx(float(offline.state[0]), abs=1e-12)


def test_non_finite_command_is_counted_and_bad_parameters_refused(plant):
    assert plant.spin_until(lambda: len(plant.odometry) >= 1)
    plant.command.publish(Float64(data=float("nan")))
    assert plant.spin_until(lambda: plant.node.bad_commands == 1)
    assert plant.node.plant.step_index == 0  # not applied, no step
    [result] = plant.node.set_parameters([Parameter("model", value="quadratic")])
    assert (
        not result.successful
        and result.reason == "model must be one of ['linear', 'nonlinear'], got 'quadratic'"
    )
    [result] = plant.node.set_parameters(
        [Parameter("noise_std_z", value=20.0)]
    )  # the schema's range
    assert not result.successful
    [result] = plant.node.set_parameters([Parameter("heave_force", value=5.0)])
    assert result.successful and plant.node.plant.settings.heave_force == 5.0
