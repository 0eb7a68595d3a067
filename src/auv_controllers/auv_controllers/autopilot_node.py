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

It is a managed (lifecycle) node, ``rclpy.lifecycle.Node`` with the standard services
(``~/get_state``, ``~/change_state``, ``~/get_available_transitions``, ...) and
``~/transition_event`` (docs/interfaces.md, "Engaging and disengaging"):

* configure: read and check the vehicle and design files (a bad one: FAILURE, with the file,
  key and reason in the log and in /diagnostics); subscribe to the odometry and the cage;
* activate: only with fresh odometry and a locked, fresh cage estimate (else FAILURE, the
  reason logged); the law starts afresh from the plane held (bumpless);
* deactivate: the plane ramps to exactly 0.0 at the rate limit, one command per odometry,
  then nothing is published on the command topic until the next activation;
* inactive: the estimate of the cage keeps running, no command; under sim time each step is
  answered on ``/auv/plane_angle_hold`` instead, so a lockstep plant keeps stepping;
* ``autostart`` (default true): configure and activate in the constructor, engaged from the
  first odometry as before the lifecycle (the activation check is for an operator's request).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from rosbags.typesys.stores.ros2_jazzy import nav_msgs__msg__Odometry as DecodedOdometry
from std_msgs.msg import Bool, Float64

from auv_controllers.autopilot import AutopilotOutput, DepthAutopilot
from auv_controllers.cage_predictor import CONTROL_SWITCH_INTERVAL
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
    PLANE_HOLD_TOPIC,
    STATE_ESTIMATE_SUFFIX,
    WORLD_FRAME_NED,
)
from auv_ros.paths import default_config_dir
from auv_ros.publishing import is_heard, send
from auv_ros.qos import LATCHED_QOS, PUBLISH_QOS, subscription_qos
from auv_ros.ros_parameters import declare
from auv_ros.ros_shell import Diagnostics, set_result, spin_node

UNKNOWN_VARIANCE = 1e6
"""Covariance diagonal of the ~/state_estimate entries the filter does not estimate (x, y, roll, ...)."""


def stamp_ns(message: DecodedOdometry) -> int:
    """header.stamp in ns."""
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


class DepthAutopilotNode(LifecycleNode):
    """The autopilot node: a lifecycle node whose parameters, topics and timers drive a :class:`GuardedAutopilot`.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ``cli_args``).

    Raises
    ------
    ValueError
        At start with a bad vehicle or design file (the files give the other parameters'
        start values), or, with ``autostart``, when configure fails.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(AUTOPILOT_NODE, **kwargs)
        # the predictor's refits run on a thread: the control step must get the GIL back at once
        sys.setswitchinterval(CONTROL_SWITCH_INTERVAL)
        self._ready = False
        self._running = False  # configured: self.autopilot and self.guarded exist
        self._autostarting = False
        self._failure = ""
        # the configured node's subscriptions and timers (cleanup destroys them)
        self._subscriptions_in: list[Subscription] = []
        self._timers_in: list[Timer] = []
        self.add_on_set_parameters_callback(self._validate)
        files = [spec for spec in PARAMETERS if spec.name in FILE_PARAMETERS]
        declare(self, files)
        self.model = load_vehicle(self._vehicle_file())
        base = load_settings(self._design_file())
        declare(
            self,
            [spec for spec in PARAMETERS if spec not in files],
            start_values(self.model, base),
        )
        self._check_startup()

        self.command_pub = self.create_publisher(Float64, PLANE_COMMAND_TOPIC, PUBLISH_QOS)
        self.estimate_pub = self.create_publisher(
            Odometry, f"~/{STATE_ESTIMATE_SUFFIX}", PUBLISH_QOS
        )
        self.capture_pub = self.create_publisher(Bool, f"~/{CAPTURE_READY_SUFFIX}", LATCHED_QOS)
        # sim time: a disengaged autopilot answers each step here, so a lockstep plant steps on
        self.hold_pub = (
            self.create_publisher(Time, PLANE_HOLD_TOPIC, PUBLISH_QOS)
            if self.get_parameter("use_sim_time").value
            else None
        )
        self._hold = Time()
        self._capture = Bool()
        self.diagnostics = Diagnostics(self, "auv")
        self._command = Float64()
        self._estimate = Odometry()
        self._covariance_template = [UNKNOWN_VARIANCE if i % 7 == 0 else 0.0 for i in range(36)]
        self._estimate.header.frame_id = WORLD_FRAME_NED
        self._estimate.child_frame_id = BODY_FRAME_FRD
        self.add_post_set_parameters_callback(self._apply)
        self._ready = True
        self.publish_capture(False)
        if self.get_parameter("autostart").value:
            self._autostarting = True
            try:
                if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                    raise ValueError(f"{AUTOPILOT_NODE}: {self._failure}")
                self.trigger_activate()
            finally:
                self._autostarting = False
            self.guarded.report("WARN", "waiting for odometry and cage")
        else:
            self.diagnostics.update("OK", "unconfigured: configure, then activate to engage")

    def _vehicle_file(self) -> str:
        return self.get_parameter("vehicle_file").value or str(
            default_config_dir() / "vehicle.yaml"
        )

    def _design_file(self) -> str:
        return self.get_parameter("autopilot_file").value or str(
            default_config_dir() / "autopilot.yaml"
        )

    # -- lifecycle transitions ------------------------------------------------------------
    def _fail(self, transition: str, reason: str) -> TransitionCallbackReturn:
        """Log and report why ``transition`` failed; FAILURE (the state stays as it was)."""
        self._failure = f"{transition} failed: {reason}"
        self.get_logger().error(self._failure)
        self.diagnostics.update("ERROR" if transition == "configure" else "WARN", self._failure)
        return TransitionCallbackReturn.FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read and check the files, build the autopilot (disengaged), subscribe to its inputs."""
        try:
            model = load_vehicle(self._vehicle_file())
            base = load_settings(self._design_file())
            check_parameters(self._overlaid({}), model, "parameters")
            autopilot = DepthAutopilot(model, self._settings(base))
        except (ConfigError, ValueError, OSError) as exc:
            return self._fail("configure", str(exc))
        self.model, self.autopilot = model, autopilot
        compute = autopilot.compute
        if trace.ENABLED:

            def compute(t_ns: int, state: np.ndarray, law=autopilot.compute) -> AutopilotOutput:
                trace.mark("autopilot.law_in")
                output = law(t_ns, state)
                trace.mark("autopilot.law_out")
                return output

        # the state machine exists before any callback below can fire
        self.guarded = GuardedAutopilot(
            autopilot,
            self._guard_config(),
            self,
            sync=bool(self.get_parameter("reference_sync").value),
            compute=compute,
            engaged=False,
        )
        reliability = self.get_parameter("odometry_reliability").value
        # taken raw and decoded by rosbags (auv_ros.cdr): same topics, types and QoS, cheaper
        self._subscriptions_in = [
            create_decoded_subscription(
                self,
                Odometry,
                ODOMETRY_TOPIC,
                self._on_odometry,
                subscription_qos(reliability),
                self.guarded.drop,
            ),
            create_decoded_subscription(
                self,
                Odometry,
                CAGE_ODOMETRY_TOPIC,
                self._on_cage,
                subscription_qos(self.get_parameter("cage_reliability").value),
                self.guarded.drop,
            ),
        ]
        self._timers_in = [
            self.create_timer(WATCHDOG_PERIOD, self._watchdog),
            self.create_timer(CAPTURE_REPEAT_PERIOD, self._repeat_capture),
        ]
        self._running = True
        self.get_logger().info(
            f"configured: {self._vehicle_file()}, {self._design_file()} (mode {autopilot.mode}); "
            "inactive, not commanding"
        )
        if not self._autostarting:
            self.guarded.report("OK", "inactive: configured, not commanding")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Engage: only with fresh odometry and a locked cage estimate (autostart: at once)."""
        if not self._autostarting:
            refusal = self.guarded.activation_refusal(self.get_clock().now().nanoseconds)
            if refusal is not None:
                return self._fail("activate", refusal)
        # autostart: as built, before any input; else afresh from the plane held (bumpless)
        self.guarded.engage(None if self._autostarting else self.guarded.last_command)
        self.get_logger().info(
            f"activated: commanding {PLANE_COMMAND_TOPIC} (mode {self.autopilot.mode}, "
            f"from {self.guarded.last_command:+.4f} rad)"
        )
        if not self._autostarting:
            self.guarded.report("OK", f"engaged ({self.autopilot.mode})")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disengage: the plane ramps to 0.0 at the rate limit, one command per step, then silence."""
        plane = self.guarded.last_command
        ramp = self.guarded.disengage()
        self.get_logger().info(
            f"deactivated: plane {plane:+.4f} rad back to 0.0 at "
            f"{self.guarded.config.plane_rate_limit:g} rad/s ({ramp:.3f} s), then no command"
        )
        self.guarded.report("OK", "inactive: disengaged, not commanding")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Drop the inputs and the autopilot (configure builds them again from the files)."""
        self._release_inputs()
        self.diagnostics.update("OK", "unconfigured: configure, then activate to engage")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Finalize: disengaged first when active (the ramp to 0 runs while odometry comes)."""
        if self._running and self.guarded.engaged:
            self.guarded.disengage()
        elif self._running:
            self._release_inputs()
        return TransitionCallbackReturn.SUCCESS

    def _release_inputs(self) -> None:
        for subscription in self._subscriptions_in:
            self.destroy_subscription(subscription)
        for timer in self._timers_in:
            self.destroy_timer(timer)
        self._subscriptions_in, self._timers_in = [], []
        self._running = False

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

    def publish_hold(self, t_ns: int) -> None:
        """Sim time: ``/auv/plane_angle_hold`` (the stamp of the step answered without a command)."""
        if self.hold_pub is not None:
            self._hold.sec, self._hold.nanosec = divmod(int(t_ns), 1_000_000_000)
            self.hold_pub.publish(self._hold)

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
