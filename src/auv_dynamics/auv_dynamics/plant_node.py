"""``auv_dynamics plant``: the simulated vehicle as a ROS 2 node (``auv_plant``).

Publishes ``/auv/odometry`` (measured state, NED/FRD), subscribes ``/auv/plane_angle_cmd``.
Two ways of stepping (see docs/interfaces.md, "Time"):

* real time (``lockstep: false``): a wall timer at ``rate_hz`` steps the model by
  exactly 1/rate_hz with the latest command, then publishes, stamped start + k/rate_hz;
  after a stall it runs the steps that are due at once (the simulated time stays locked to
  the wall clock), counted as ``late_steps`` in /diagnostics;
* lockstep sim time (``lockstep: true``): the node owns ``/clock``; it publishes
  the odometry of step k, then ``/clock`` = its stamp, and advances to k+1 only when the command
  for it arrives, or a hold stamped t_k on ``/auv/plane_angle_hold`` (an autopilot that is not
  active answers so: the plane held, the clock runs on).  Until the first command it re-sends step 0 every ``resend_period``
  s (wall), so start-up order does not matter.
"""

from __future__ import annotations

import math
import time
from typing import Any

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Float64 as DecodedFloat64
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.odometry import fields_from_state
from auv_dynamics.parameter_schema import by_name
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.plant_parameters import NOISE_NAMES, PARAMETERS, parse_start_gate, plant_settings
from auv_ros import trace
from auv_ros.cdr import CdrTemplate, create_decoded_subscription
from auv_ros.contract import (
    BODY_FRAME_FRD,
    CLOCK_TOPIC,
    ODOMETRY_TOPIC,
    PLANE_COMMAND_TOPIC,
    PLANE_HOLD_TOPIC,
    PLANT_NODE,
    WORLD_FRAME_NED,
)
from auv_ros.paths import default_config_dir
from auv_ros.publishing import send
from auv_ros.qos import CLOCK_QOS, LOOP_QOS, PUBLISH_QOS
from auv_ros.ros_parameters import array_value, declare, values
from auv_ros.ros_shell import Diagnostics, set_result, spin_node

MODEL_CHOICES = by_name(PARAMETERS)["model"].choices
ODOMETRY_FIELDS = {
    "header.stamp.sec": "i",
    "header.stamp.nanosec": "I",
    "pose.pose.position.z": "d",
    "pose.pose.orientation.x": "d",
    "pose.pose.orientation.y": "d",
    "pose.pose.orientation.z": "d",
    "pose.pose.orientation.w": "d",
    "twist.twist.linear.x": "d",
    "twist.twist.linear.z": "d",
    "twist.twist.angular.y": "d",
}
"""The /auv/odometry fields set per step (:class:`auv_ros.cdr.CdrTemplate`); the others stay 0."""
MAX_CATCH_UP = 0.5
"""s: a real-time plant further behind than this skips ahead instead of catching up."""


def default_vehicle_file() -> str:
    """config/vehicle.yaml (see :func:`auv_ros.paths.default_config_dir`)."""
    return str(default_config_dir() / "vehicle.yaml")


class PlantNode(Node):
    """The vehicle simulation node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(PLANT_NODE, **kwargs)
        self.add_on_set_parameters_callback(self._validate)
        declare(self, PARAMETERS)

        vehicle_file = self.get_parameter("vehicle_file").value or default_vehicle_file()
        self.model = load_vehicle(vehicle_file)
        self.rate_hz = float(self.get_parameter("rate_hz").value)
        self.lockstep = bool(self.get_parameter("lockstep").value)
        self.end_time = float(self.get_parameter("end_time").value)
        self.plant = Plant(self.model, self._plant_settings())
        self.command = 0.0
        self.bad_commands = 0
        self.late_steps = 0  # real time: steps run late, at once, after a stall
        self.skipped_steps = 0  # real time: steps skipped when more than MAX_CATCH_UP behind
        self.finished = False

        self.odometry_pub = self.create_publisher(Odometry, ODOMETRY_TOPIC, PUBLISH_QOS)
        create_decoded_subscription(
            self, Float64, PLANE_COMMAND_TOPIC, self._on_command, LOOP_QOS, self._on_bad_command
        )
        self.diagnostics = Diagnostics(self, "auv")
        fixed = Odometry()
        fixed.header.frame_id, fixed.child_frame_id = WORLD_FRAME_NED, BODY_FRAME_FRD
        self._odometry_cdr = CdrTemplate(fixed, ODOMETRY_FIELDS)
        self._stamp = (0, 0)  # header.stamp (sec, nanosec) of the last odometry
        self._odometry_bytes = b""  # the last odometry as sent (re-sent by _resend)
        self._truth_log = None
        if self.get_parameter("truth_log").value:
            self._truth_log = open(self.get_parameter("truth_log").value, "w", buffering=1 << 16)
            self._truth_log.write("t,q,theta,w,z,delta,stamp\n")
        self._latency_log = None
        self._published_at_ns: int | None = None  # steady clock, the last odometry's publish call
        if self.get_parameter("latency_log").value:
            self._latency_log = open(
                self.get_parameter("latency_log").value, "w", buffering=1 << 16
            )
            self._latency_log.write("stamp_s,latency_s\n")
        if self.lockstep:
            self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
            self._clock_cdr = CdrTemplate(Clock(), {"clock.sec": "i", "clock.nanosec": "I"})
            self._clock_bytes = b""
            self._awaiting = True
            self._last_publish = 0.0
            self._started = False
            self._start_gate = parse_start_gate(array_value(self, "start_gate"))
            self.create_subscription(Time, PLANE_HOLD_TOPIC, self._on_hold, LOOP_QOS)
            self.create_timer(float(self.get_parameter("resend_period").value), self._resend)
        else:
            self._period_ns = int(round(1e9 / self.rate_hz))
            self._start_stamp_ns = self.get_clock().now().nanoseconds  # stamp of step 0
            self._start_monotonic_ns = time.monotonic_ns()
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
            self._publish_step()
        self.add_post_set_parameters_callback(self._apply)
        self.diagnostics.update(
            "OK",
            "running (lockstep sim time)" if self.lockstep else "running (real time)",
            self._figures(),
        )

    # -- parameters ---------------------------------------------------------------------
    def _plant_settings(self) -> PlantSettings:
        return plant_settings(values(self, PARAMETERS))

    def _validate(self, parameters: list[Parameter]):
        for parameter in parameters:
            if parameter.name == "model" and parameter.value not in MODEL_CHOICES:
                return set_result(
                    f"model must be one of {list(MODEL_CHOICES)}, got {parameter.value!r}"
                )
            if parameter.name == "rate_hz" and hasattr(self, "plant"):
                return set_result(
                    "rate_hz is fixed once the plant runs (restart the node to change it)"
                )
            if parameter.name == "start_gate":
                try:
                    parse_start_gate(parameter.value or ())
                except ValueError as exc:
                    return set_result(str(exc))
            if parameter.name == "vehicle_file" and parameter.value:
                try:
                    load_vehicle(parameter.value)
                except ConfigError as exc:
                    return set_result(str(exc))
        return set_result(None)

    def _apply(self, parameters: list[Parameter]) -> None:
        names = {p.name for p in parameters}
        if names & {"model", "heave_force", "pitch_moment", *NOISE_NAMES, "noise_seed"}:
            state, plane, index = (
                self.plant.state.copy(),
                self.plant.plane.copy(),
                self.plant.step_index,
            )
            self.plant = Plant(self.model, self._plant_settings())
            self.plant.state, self.plant.plane, self.plant.step_index = state, plane, index
            self.get_logger().info(f"plant settings changed: {sorted(names)}")

    # -- stepping -----------------------------------------------------------------------
    def _ignore_command(self, what: str) -> None:
        """Count a command that is not applied; WARN naming it."""
        self.bad_commands += 1
        self.diagnostics.update(
            "WARN", f"{what} ignored ({self.bad_commands} so far)", self._figures()
        )

    def _on_bad_command(self, reason: str) -> None:
        self._ignore_command(f"plane command ({reason})")

    def _on_command(self, message: DecodedFloat64) -> None:
        """A plane command, decoded by rosbags (see :mod:`auv_ros.cdr`)."""
        if trace.ENABLED:
            trace.mark("plant.command_in")
        if self._published_at_ns is not None:
            latency_ns = time.perf_counter_ns() - self._published_at_ns
            self._published_at_ns = None
            if self._latency_log is not None:
                sec, nanosec = self._stamp
                self._latency_log.write(f"{sec + nanosec * 1e-9:.9f},{latency_ns * 1e-9:.9f}\n")
        value = message.data
        if not math.isfinite(value):
            self._ignore_command("non-finite plane command")
            return
        self.command = value
        if self.lockstep and self._awaiting and self._started and not self.finished:
            self._advance()
            self._publish_step()

    def _on_hold(self, message: Time) -> None:
        """Lockstep: the step published last answered without a command: step on holding it."""
        if message.sec * 1_000_000_000 + message.nanosec != self.plant.time_ns:
            return  # not the step awaited (a re-sent step answered twice)
        if self._awaiting and self._started and not self.finished:
            self._advance()
            self._publish_step()

    def _on_timer(self) -> None:
        """Real time: run every step that is due (catching up after a stall), each stamped with its time.

        The simulated time stays locked to the wall clock: step k is due at start + k/rate_hz.
        A timer that fires late (the OS or VM stalled the process) runs the missed steps at
        once instead of losing them (each still advances exactly 1/rate_hz with the latest
        command); more than :data:`MAX_CATCH_UP` s behind, the plant skips ahead (WARN).
        """
        elapsed = time.monotonic_ns() - self._start_monotonic_ns
        due = elapsed // self._period_ns - self.plant.step_index
        if due < 1:  # (a tick a hair early: the step is not due yet; the next tick takes it)
            return
        if due > MAX_CATCH_UP * self.rate_hz:
            skipped = int(due) - 1
            self.skipped_steps += skipped
            self._start_monotonic_ns += skipped * self._period_ns
            self._start_stamp_ns += skipped * self._period_ns
            self.diagnostics.update(
                "WARN",
                f"fell {skipped} steps behind real time: skipped them "
                f"({self.skipped_steps} so far)",
                self._figures(),
            )
            due = 1
        for _ in range(int(due)):
            self._advance()
            self._publish_step()
        if due > 1:
            self.late_steps += int(due) - 1

    def _advance(self) -> None:
        self.plant.step(self.command)

    def _publish_step(self) -> None:
        t_ns = self.plant.time_ns
        # the time the state is valid at; real time: step k at start + k·period (wall clock)
        stamp_ns = (
            t_ns
            if self.lockstep
            else self._start_stamp_ns + self.plant.step_index * self._period_ns
        )
        if self._truth_log is not None:
            q, theta, w, z = (float(v) for v in self.plant.state)
            self._truth_log.write(
                f"{t_ns * 1e-9:.9f},{q!r},{theta!r},{w!r},{z!r},{float(self.plant.plane)!r},"
                f"{stamp_ns * 1e-9:.9f}\n"
            )
        if self.lockstep and self.end_time > 0 and t_ns * 1e-9 >= self.end_time - 1e-12:
            self._finish()
            return
        measured = self.plant.measure()
        fields = fields_from_state(measured, self.model.forward_speed)
        if self.lockstep:
            self._awaiting = True
            self._last_publish = time.monotonic()
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        self._stamp = (sec, nanosec)
        self._odometry_bytes = self._odometry_cdr.pack(
            sec,
            nanosec,
            fields.position_z,
            *fields.orientation,
            fields.linear_x,
            fields.linear_z,
            fields.angular_y,
        )
        if trace.ENABLED:
            trace.mark("plant.odometry_out")
        self._published_at_ns = time.perf_counter_ns()
        self.odometry_pub.publish(self._odometry_bytes)
        if trace.ENABLED:
            trace.mark("plant.odometry_sent")
        if self.lockstep:
            # odometry first: it is what the autopilot waits for; /clock (the cage and the
            # time sources) follows, off the loop's critical path
            self._clock_bytes = self._clock_cdr.pack(sec, nanosec)
            send(self.clock_pub, self._clock_bytes)
        if self.plant.step_index % max(1, int(self.rate_hz)) == 0:
            self.diagnostics.set_values(self._figures())

    def _resend(self) -> None:
        """Lockstep: start once the subscribers are there; re-publish an unanswered step."""
        if not self._started:
            others = (
                self.count_subscribers(PLANE_COMMAND_TOPIC) - 1
            )  # this node's own subscription
            if (
                self.odometry_pub.get_subscription_count()
                >= self.get_parameter("min_subscribers").value
                and others >= self.get_parameter("min_command_subscribers").value
                and all(self.count_subscribers(t) >= n for t, n in self._start_gate.items())
            ):
                self._started = True
                self._wall_start = time.monotonic()
                self._publish_step()
            return
        if self.finished or time.monotonic() - self._last_publish < 0.5 * float(
            self.get_parameter("resend_period").value
        ):
            return
        self.odometry_pub.publish(self._odometry_bytes)
        self.clock_pub.publish(self._clock_bytes)
        self._last_publish = time.monotonic()

    def _finish(self) -> None:
        self.finished = True
        if self._truth_log is not None:
            self._truth_log.flush()
        self.diagnostics.update(
            "OK", f"finished at t = {self.plant.time_ns * 1e-9:.3f} s", self._figures()
        )
        wall = time.monotonic() - getattr(self, "_wall_start", time.monotonic())
        steps = self.plant.step_index
        self.get_logger().info(
            f"end_time {self.end_time} s reached: stopping; lockstep {steps} steps in "
            f"{wall:.3f} s wall = {steps / max(wall, 1e-9):.0f} steps/s, "
            f"{self.plant.time_ns * 1e-9 / max(wall, 1e-9):.1f}x real time"
        )

    def _figures(self) -> dict[str, object]:
        figures = {
            "t": self.plant.time_ns * 1e-9,
            "depth_m": float(self.plant.depth),
            "plane_rad": float(self.plant.plane),
            "model": self.get_parameter("model").value,
            "bad_commands": self.bad_commands,
        }
        if not self.lockstep:
            figures.update(late_steps=self.late_steps, skipped_steps=self.skipped_steps)
        return figures

    def destroy_node(self) -> None:
        for log in (self._truth_log, self._latency_log):
            if log is not None:
                log.close()
        self._truth_log = self._latency_log = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run auv_dynamics plant`` / ``auv run auv_dynamics plant``."""
    return spin_node(PlantNode, args, executor_kind="events")


if __name__ == "__main__":
    raise SystemExit(main())
