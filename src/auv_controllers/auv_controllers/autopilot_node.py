"""``auv_controllers depth_autopilot``: the depth autopilot as a ROS 2 node (``depth_autopilot``).

Subscribes ``/auv/odometry`` (vehicle, NED/FRD or ENU/FLU) and ``/cage/odometry`` (the
cage); publishes ``/auv/plane_angle_cmd`` (Float64, rad) once per odometry,
``~/state_estimate`` (nav_msgs/Odometry in odom_ned / base_link_frd: the state the law
used, with the filter's variances on the covariance diagonals) and ``/diagnostics``
(the disturbance estimate as the values ``disturbance_pitch_moment`` /
``disturbance_heave_force``).  The math is :class:`auv_controllers.autopilot.DepthAutopilot`,
the input guards, watchdog, failsafe and reference-loss handling are
:class:`auv_controllers.guards.GuardedAutopilot` (no rclpy); this module only wires
parameters (the schema :data:`auv_controllers.parameters.PARAMETERS`), topics and the
watchdog timer to them.  Message stamps give rates and ages; the watchdog uses the arrival
time on the node's own clock (so a driver clock offset never fakes or hides a timeout).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.typesys.stores.ros2_jazzy import nav_msgs__msg__Odometry as DecodedOdometry
from std_msgs.msg import Bool, Float64

from auv_controllers.autopilot import AutopilotOutput, DepthAutopilot
from auv_controllers.guards import (
    WATCHDOG_PERIOD,
    GuardConfig,
    GuardedAutopilot,
    fields_from_message,
)
from auv_controllers.internal_model import design_internal_model
from auv_controllers.parameters import (
    FILE_PARAMETERS,
    GUARD_FIELDS,
    PARAMETERS,
    SETTINGS_FIELDS,
    check_choices,
    check_parameters,
    settings_changes,
    start_values,
)
from auv_controllers.settings import AutopilotSettings, load_settings
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.odometry import pitch_quaternion
from auv_dynamics.states import State
from auv_ros import trace
from auv_ros.cdr import create_decoded_subscription
from auv_ros.contract import (
    AUTOPILOT_NODE,
    BODY_FRAME_FRD,
    CAGE_ODOMETRY_TOPIC,
    CAPTURE_READY_SUFFIX,
    CAPTURE_REPEAT_PERIOD,
    ODOMETRY_TOPIC,
    PLANE_COMMAND_TOPIC,
    STATE_ESTIMATE_SUFFIX,
    WORLD_FRAME_NED,
)
from auv_ros.paths import default_config_dir
from auv_ros.publishing import is_heard, send
from auv_ros.qos import LATCHED_QOS, LOOP_QOS, PUBLISH_QOS, subscription_qos
from auv_ros.ros_parameters import declare
from auv_ros.ros_shell import Diagnostics, set_result, spin_node

UNKNOWN_VARIANCE = 1e6
"""Covariance diagonal of the ~/state_estimate entries the filter does not estimate (x, y, roll, ...)."""


def stamp_ns(message: DecodedOdometry) -> int:
    """header.stamp in ns."""
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


class DepthAutopilotNode(Node):
    """The autopilot node: parameters, topics and timer wired to a :class:`GuardedAutopilot`.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ``cli_args``).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(AUTOPILOT_NODE, **kwargs)
        self._ready = False
        self._running = False
        self.add_on_set_parameters_callback(self._validate)
        files = [spec for spec in PARAMETERS if spec.name in FILE_PARAMETERS]
        declare(self, files)
        vehicle_file = self.get_parameter("vehicle_file").value or str(
            default_config_dir() / "vehicle.yaml"
        )
        design_file = self.get_parameter("autopilot_file").value or str(
            default_config_dir() / "autopilot.yaml"
        )
        self.model = load_vehicle(vehicle_file)
        base = load_settings(design_file)
        declare(
            self,
            [spec for spec in PARAMETERS if spec not in files],
            start_values(self.model, base),
        )
        self._check_startup()

        self.autopilot = DepthAutopilot(self.model, self._settings(base))
        compute = self.autopilot.compute
        if trace.ENABLED:

            def compute(
                t_ns: int, state: np.ndarray, law=self.autopilot.compute
            ) -> AutopilotOutput:
                trace.mark("autopilot.law_in")
                output = law(t_ns, state)
                trace.mark("autopilot.law_out")
                return output

        # the state machine exists before any callback below can fire
        self.guarded = GuardedAutopilot(
            self.autopilot,
            self._guard_config(),
            self,
            sync=bool(self.get_parameter("reference_sync").value),
            compute=compute,
        )
        self.command_pub = self.create_publisher(Float64, PLANE_COMMAND_TOPIC, PUBLISH_QOS)
        self.estimate_pub = self.create_publisher(
            Odometry, f"~/{STATE_ESTIMATE_SUFFIX}", PUBLISH_QOS
        )
        self.capture_pub = self.create_publisher(Bool, f"~/{CAPTURE_READY_SUFFIX}", LATCHED_QOS)
        self._capture = Bool()
        self.diagnostics = Diagnostics(self, "auv")
        self._command = Float64()
        self._estimate = Odometry()
        self._covariance_template = [UNKNOWN_VARIANCE if i % 7 == 0 else 0.0 for i in range(36)]
        self._estimate.header.frame_id = WORLD_FRAME_NED
        self._estimate.child_frame_id = BODY_FRAME_FRD
        reliability = self.get_parameter("odometry_reliability").value
        # taken raw and decoded by rosbags: same topics, types and QoS, 5x cheaper than rclpy's conversion
        create_decoded_subscription(
            self,
            Odometry,
            ODOMETRY_TOPIC,
            self._on_odometry,
            subscription_qos(reliability),
            self.guarded.drop,
        )
        create_decoded_subscription(
            self, Odometry, CAGE_ODOMETRY_TOPIC, self._on_cage, LOOP_QOS, self.guarded.drop
        )
        self.create_timer(WATCHDOG_PERIOD, self._watchdog)
        self.create_timer(CAPTURE_REPEAT_PERIOD, self._repeat_capture)
        self.add_post_set_parameters_callback(self._apply)
        self._ready = self._running = True
        self.publish_capture(False)
        self.guarded.report("WARN", "waiting for odometry and cage")

    # -- parameters ---------------------------------------------------------------------
    def _values(self, names: Any) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in names}

    def _settings(self, base: AutopilotSettings) -> AutopilotSettings:
        values = self._values(name for name in SETTINGS_FIELDS if name != "disturbances")
        values["disturbances"] = self._disturbance_parameter()
        return base.with_changes(**settings_changes(values))

    def _guard_config(self) -> GuardConfig:
        """The input-guard and failsafe parameters, read once per parameter change (not per message)."""
        return GuardConfig.from_parameters(
            self._values(GUARD_FIELDS), self.model, bool(self.get_parameter("use_sim_time").value)
        )

    def _disturbance_parameter(self) -> list[str] | None:
        """``disturbances`` (declared without a value when the design file has none)."""
        if not self.has_parameter("disturbances"):
            return None
        try:
            return self.get_parameter("disturbances").value
        except ParameterUninitializedException:
            return None

    def _check_startup(self) -> None:
        """The consistency checks of :meth:`_validate` on the start-up values (raise: the node exits 1)."""
        names = (
            "plane_limit",
            "surface_plane_angle",
            "depth_envelope_min",
            "depth_envelope_max",
            "measured_states",
        )
        self._ready = True
        try:
            result = self._validate([self.get_parameter(n) for n in names])
        finally:
            self._ready = False
        if not result.successful:
            raise ValueError(f"{AUTOPILOT_NODE}: bad parameters: {result.reason}")

    def _validate(self, parameters: list[Parameter]):
        values = {p.name: p.value for p in parameters}
        try:
            check_choices(values, "parameters")
            if not self._ready:
                return set_result(
                    None
                )  # the rest needs the vehicle, checked once loaded (_check_startup)
            check_parameters(self._overlaid(values), self.model, "parameters")
            if not self._running:
                return set_result(None)
            changes = settings_changes(values)
            if changes:
                candidate = self.autopilot.settings.with_changes(**changes)
                if candidate.internal_model_period > 0 and {
                    "internal_model_period",
                    "lq_rho",
                } & set(values):
                    design_internal_model(
                        self.model,
                        candidate.rho,
                        candidate.smc_poles,
                        candidate.internal_model_period,
                        candidate.internal_model_damping,
                        candidate.internal_model_weight,
                    )
        except (ConfigError, ValueError) as exc:
            return set_result(str(exc))
        return set_result(None)

    CHECKED = (
        "plane_limit",
        "surface_plane_angle",
        "depth_envelope_min",
        "depth_envelope_max",
        "input_timeout",
        "reference_timeout",
        "max_pitch",
        "standoff_depth",
    )
    """Parameters whose consistency :func:`check_parameters` checks together."""

    def _overlaid(self, values: dict[str, Any]) -> dict[str, Any]:
        """The current values of the checked parameters with ``values`` on top."""
        merged = self._values(self.CHECKED)
        merged.update(values)
        if "measured_states" in values or "disturbances" in values:
            merged.setdefault("measured_states", self.get_parameter("measured_states").value)
            if "disturbances" not in values:
                merged["disturbances"] = self._disturbance_parameter()
        return merged

    def _apply(self, parameters: list[Parameter]) -> None:
        if not self._running:
            return
        self.guarded.config = self._guard_config()
        names = {p.name for p in parameters} & SETTINGS_FIELDS.keys()
        if names:
            self.autopilot.apply_settings(self._settings(self.autopilot.settings))
            self.get_logger().info(f"applied {sorted(names)}; mode {self.autopilot.mode}")
            self.guarded.report(self.guarded.level, f"mode {self.autopilot.mode}")

    # -- inputs (rosbags-decoded messages, see auv_ros.cdr) ----------------------------
    def _on_cage(self, message: DecodedOdometry) -> None:
        self.guarded.cage(
            stamp_ns(message),
            message.pose.pose.position.z,
            message.twist.twist.linear.z,
            self.get_clock().now().nanoseconds,
        )

    def _on_odometry(self, message: DecodedOdometry) -> None:
        if trace.ENABLED:
            trace.mark("autopilot.odometry_in")
        fields = fields_from_message(message, self.autopilot.settings.measured_states)
        self.guarded.odometry(stamp_ns(message), fields, self.get_clock().now().nanoseconds)

    def _watchdog(self) -> None:
        self.guarded.watchdog(self.get_clock().now().nanoseconds)

    def _repeat_capture(self) -> None:
        self.capture_pub.publish(self._capture)

    # -- GuardOutputs: what the state machine sends ---------------------------------------
    def publish_command(self, plane: float) -> None:
        """``/auv/plane_angle_cmd``."""
        self._command.data = plane
        self.command_pub.publish(self._command)
        if trace.ENABLED:
            trace.mark("autopilot.command_sent")

    def publish_capture(self, ready: bool) -> None:
        """``~/capture_ready`` (reliable, transient local): on change here, at 1 Hz by the timer."""
        self._capture.data = bool(ready)
        self.capture_pub.publish(self._capture)

    def publish_estimate(self, t_ns: int, output: AutopilotOutput) -> None:
        """~/state_estimate: the state the law used (x̂, or the measurement), NED/FRD, with variances."""
        if not is_heard(self.estimate_pub):  # nobody subscribes: neither built nor sent
            return
        x = output.state
        m = self._estimate
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        m.pose.pose.position.z = float(x[State.Z])
        qx, qy, qz, qw = pitch_quaternion(float(x[State.THETA]))
        m.pose.pose.orientation.x, m.pose.pose.orientation.y = qx, qy
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = qz, qw
        m.twist.twist.linear.x = float(self.model.forward_speed)
        m.twist.twist.linear.z = float(x[State.W])
        m.twist.twist.angular.y = float(x[State.Q])
        estimator = self.autopilot.estimator
        if estimator is not None:
            variance = np.diag(estimator.covariance)[:4]
        else:
            variance = np.asarray(self.autopilot.settings.noise_std, float) ** 2
        pose, twist = list(self._covariance_template), list(self._covariance_template)
        pose[14], pose[28] = float(variance[State.Z]), float(variance[State.THETA])  # z, pitch
        twist[14], twist[28] = (
            float(variance[State.W]),
            float(variance[State.Q]),
        )  # heave, pitch rate
        m.pose.covariance, m.twist.covariance = pose, twist
        send(self.estimate_pub, m)

    def report(self, level: str, message: str) -> None:
        """/diagnostics: a new status with the key figures."""
        self.diagnostics.update(level, message, self._figures())

    def refresh(self) -> None:
        """/diagnostics: new key figures for the next publication."""
        self.diagnostics.set_values(self._figures())

    def log(self, level: str, message: str) -> None:
        """The node's logger (``info`` or ``warn``)."""
        if level == "info":
            self.get_logger().info(message)
        else:
            self.get_logger().warn(message)

    def _figures(self) -> dict[str, object]:
        return self.guarded.figures()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run auv_controllers depth_autopilot``."""
    return spin_node(DepthAutopilotNode, args, executor_kind="events")


if __name__ == "__main__":
    raise SystemExit(main())
