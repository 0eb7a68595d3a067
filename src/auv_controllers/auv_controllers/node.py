"""``auv_controllers depth_autopilot``: the depth autopilot as a ROS 2 node (``depth_autopilot``).

Subscribes ``/auv/odometry`` (vehicle, NED/FRD or ENU/FLU) and ``/cage/odometry`` (the
cage); publishes ``/auv/plane_angle_cmd`` (Float64, rad) once per odometry,
``~/state_estimate`` (nav_msgs/Odometry in odom_ned / base_link_frd: the state the law
used, with the filter's variances on the covariance diagonals) and ``/diagnostics``
(the disturbance estimate as the values ``disturbance_pitch_moment`` /
``disturbance_heave_force``).  The math is :class:`auv_controllers.autopilot.DepthAutopilot`; this
module only wires topics, parameters and timers to it, and guards its inputs:

* odometry with non-finite values (in the measured fields: with ``measured_states``
  without w, a NaN heave rate is fine), an unknown frame convention, a depth outside the
  envelope or |θ| > ``max_pitch`` is dropped and counted per field (WARN naming the
  field); a zero, duplicate, out-of-order stamp, or one that jumped ahead by more than
  ``input_timeout`` while messages kept arriving, is dropped and counted (``header.stamp``);
  rates and ages use the message stamps, the input watchdog the arrival time on the
  node's own clock (so a driver clock offset never fakes or hides a timeout);
* no odometry for ``input_timeout`` s → failsafe plane (``neutral`` 0 rad, or
  ``surface``: ``surface_plane_angle``), ERROR; fresh data (any stamp) resumes from the
  failsafe plane within the rate limit, with the reference model and the state estimate
  re-initialized from the new measurement (the disturbance estimate is kept);
* no cage sample for ``reference_timeout`` s → hold the last cage depth
  (``reference_loss: hold``) or ``standoff_depth`` (``standoff``), WARN.
"""
from __future__ import annotations

import math
from collections import Counter
from types import SimpleNamespace
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from auv_controllers.cage_predictor import CagePredictor
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.internal_model import design_internal_model
from auv_controllers.settings import AutopilotSettings, load_settings
from auv_dynamics import trace
from auv_dynamics.actuator import limit_plane
from auv_dynamics.cdr import create_decoded_subscription
from auv_dynamics.contract import (AUTOPILOT_NODE, BODY_FRAME_FRD, CAGE_ODOMETRY_TOPIC, ODOMETRY_TOPIC,
                                   PLANE_COMMAND_TOPIC, STATE_ESTIMATE_SUFFIX, WORLD_FRAME_NED)
from auv_dynamics.config_values import default_config_dir
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.odometry import OdometryFields, pitch_quaternion, state_from_fields
from auv_dynamics.qos import LOOP_QOS, PUBLISH_QOS, subscription_qos
from auv_dynamics.ros_shell import Diagnostics, float_descriptor, plain_descriptor, set_result, spin_node
from auv_dynamics.states import State

UNKNOWN_VARIANCE = 1e6
"""Covariance diagonal of the ~/state_estimate entries the filter does not estimate (x, y, roll, ...)."""

from auv_controllers.parameters import check_choices, check_parameters  # noqa: E402
from auv_controllers.parameters import disturbance_names as _names  # noqa: E402
CAGE_QUEUE_LENGTH = 64
"""Cage samples kept for stamp pairing under lockstep sim time."""
WATCHDOG_PERIOD = 0.05
"""s, period of the input watchdog (node clock)."""


def stamp_ns(message) -> int:
    """header.stamp in ns."""
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


class DepthAutopilotNode(Node):
    """The autopilot node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(AUTOPILOT_NODE, **kwargs)
        self._ready = False
        self.add_on_set_parameters_callback(self._validate)
        declare = self.declare_parameter
        declare("vehicle_file", "", plain_descriptor("vehicle YAML (empty: config/vehicle.yaml)", read_only=True))
        declare("autopilot_file", "", plain_descriptor("design YAML (empty: config/autopilot.yaml)", read_only=True))
        vehicle_file = self.get_parameter("vehicle_file").value or str(default_config_dir() / "vehicle.yaml")
        design_file = self.get_parameter("autopilot_file").value or str(default_config_dir() / "autopilot.yaml")
        self.model = load_vehicle(vehicle_file)
        base = load_settings(design_file)
        limit = self.model.plane_limit
        declare("mode", "lq_servo", plain_descriptor("control law: lq_servo, smc or mpc (bumpless switch at run time)"))
        declare("feedforward", True, plain_descriptor("track the feasible inverse of the cage motion; "
                                                      "false: the paper's laws exactly"))
        declare("depth_offset", 0.0, float_descriptor("track cage depth + this, m (negative: above)", -100.0, 100.0))
        declare("plane_limit", limit, float_descriptor(
            f"command limit, rad; never above the vehicle file's {limit} rad", 0.01, math.pi / 2))
        declare("lq_rho", base.rho, float_descriptor("LQ control weight rho", 1e-3, 1e6))
        declare("smc_eta", base.smc_eta, float_descriptor("SMC reaching gain eta, 1/s in sigma units", 0.0, 100.0))
        declare("smc_boundary_layer", base.smc_boundary_layer,
                float_descriptor("SMC boundary layer phi (> 0), sigma units", 1e-6, 100.0))
        declare("internal_model_period", base.internal_model_period, float_descriptor(
            "s, cage heave period of the internal-model resonator (0: off; docs/vehicle.md)", 0.0, 600.0))
        declare("internal_model_auto", base.internal_model_auto, plain_descriptor(
            "tune the internal model to the heave period estimated from the cage (internal_model_period ignored)"))
        declare("reference_sync", False, plain_descriptor(
            "lockstep sim time: compute only when the cage sample with the odometry's stamp arrived", read_only=True))
        declare("odometry_reliability", "reliable", plain_descriptor(
            "QoS reliability of the /auv/odometry subscription: reliable or best_effort", read_only=True))
        declare("input_timeout", 0.5, float_descriptor("s without odometry before the failsafe", 0.02, 60.0))
        declare("failsafe", "neutral", plain_descriptor("neutral (0 rad) or surface (surface_plane_angle)"))
        declare("surface_plane_angle", -0.2, float_descriptor(
            "failsafe 'surface' plane, rad; negative = nose-up with M_delta < 0", -math.pi / 2, math.pi / 2))
        declare("reference_timeout", 2.0, float_descriptor("s without a cage sample before holding", 0.05, 600.0))
        declare("reference_loss", "hold", plain_descriptor("hold (last cage depth) or standoff (standoff_depth)"))
        declare("standoff_depth", 5.0, float_descriptor("safe depth while the cage is lost, m", -10.0, 6000.0))
        declare("depth_envelope_min", -5.0, float_descriptor("odometry depth below this is rejected, m", -1e4, 1e4))
        declare("depth_envelope_max", 1000.0, float_descriptor("odometry depth above this is rejected, m", -1e4, 1e5))
        declare("max_pitch", math.radians(60.0), float_descriptor("|pitch| above this is rejected, rad", 0.01, math.pi / 2))
        declare("measured_states", list(base.measured_states), plain_descriptor(
            "states the vehicle measures, from [q, theta, w, z], z required; not all four (or a disturbance "
            "estimate): a Kalman filter supplies the rest (docs/vehicle.md)"))
        # an empty list cannot be typed by rclpy: declare the type, None means none
        declare("disturbances", list(base.disturbances) or Parameter.Type.STRING_ARRAY, plain_descriptor(
            "constant disturbances estimated and cancelled: pitch_moment, heave_force; unset/[none]: none"))
        declare("cage_measured", list(base.cage_measured), plain_descriptor(
            "cage fields used: [depth, rate] or [depth] (a non-finite rate is never used)", read_only=True))
        self._check_startup()

        self.autopilot = DepthAutopilot(self.model, self._settings(base))
        self.sync = bool(self.get_parameter("reference_sync").value)
        self.dropped: Counter[str] = Counter()
        self.repeated_odometry = 0
        """Odometry messages equal to the one taken last (stamp and fields), ignored."""
        self._last_input: tuple[int, OdometryFields] | None = None
        self.last_stamp_ns: int | None = None
        self.last_command = 0.0
        self.failsafe_active = False
        self.reference_lost = False
        self.steps = 0
        self.saturated_steps = 0
        self._pending: tuple[int, list[float]] | None = None
        self._cage_queue: dict[int, tuple[float, float]] = {}
        self._hold_depth: float | None = None
        self._last_error = 0.0
        self._last_arrival_ns: int | None = None
        self._cage_received_ns: int | None = None
        self._disturbance: dict[str, float] = {}
        self.recovery_jump = 0.0

        reliability = self.get_parameter("odometry_reliability").value
        self.command_pub = self.create_publisher(Float64, PLANE_COMMAND_TOPIC, PUBLISH_QOS)
        # taken raw and decoded by rosbags: same topics, types and QoS, 5x cheaper than rclpy's conversion
        create_decoded_subscription(self, Odometry, ODOMETRY_TOPIC, self._on_odometry, subscription_qos(reliability),
                                    self._drop)
        create_decoded_subscription(self, Odometry, CAGE_ODOMETRY_TOPIC, self._on_cage, LOOP_QOS, self._drop)
        self.estimate_pub = self.create_publisher(Odometry, f"~/{STATE_ESTIMATE_SUFFIX}", PUBLISH_QOS)
        self._estimate = Odometry()
        self._covariance_template = [UNKNOWN_VARIANCE if i % 7 == 0 else 0.0 for i in range(36)]
        self._estimate.header.frame_id = WORLD_FRAME_NED
        self._estimate.child_frame_id = BODY_FRAME_FRD
        self.create_timer(WATCHDOG_PERIOD, self._watchdog)
        self.diagnostics = Diagnostics(self, "auv")
        self._command = Float64()
        self.add_post_set_parameters_callback(self._apply)
        self.input_guards = self._read_guards()
        self._ready = True
        self.diagnostics.update("WARN", "waiting for odometry and cage", self._figures())

    # -- parameters ---------------------------------------------------------------------
    def _settings(self, base: AutopilotSettings) -> AutopilotSettings:
        p = lambda name: self.get_parameter(name).value  # noqa: E731
        return base.with_changes(mode=p("mode"), feedforward=bool(p("feedforward")),
                                 depth_offset=float(p("depth_offset")), plane_limit=float(p("plane_limit")),
                                 rho=float(p("lq_rho")), smc_eta=float(p("smc_eta")),
                                 smc_boundary_layer=float(p("smc_boundary_layer")),
                                 internal_model_period=float(p("internal_model_period")),
                                 internal_model_auto=bool(p("internal_model_auto")),
                                 measured_states=tuple(p("measured_states")),
                                 disturbances=_names(self._disturbance_parameter()),
                                 cage_measured=tuple(p("cage_measured")))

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
        names = ("plane_limit", "surface_plane_angle", "depth_envelope_min", "depth_envelope_max",
                 "measured_states")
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
                return set_result(None)  # the rest needs the vehicle, checked once loaded (_check_startup)
            check_parameters(self._overlaid(values), self.model, "parameters")
        except (ConfigError, ValueError) as exc:
            return set_result(str(exc))
        if not hasattr(self, "autopilot"):
            return set_result(None)
        try:
            candidate = self.autopilot.settings
            names = {"lq_rho": "rho", "smc_eta": "smc_eta", "smc_boundary_layer": "smc_boundary_layer",
                     "feedforward": "feedforward", "depth_offset": "depth_offset", "plane_limit": "plane_limit",
                     "internal_model_period": "internal_model_period", "internal_model_auto": "internal_model_auto"}
            changes = {names[k]: v for k, v in values.items() if k in names}
            if changes:
                candidate = candidate.with_changes(**changes)
                if candidate.internal_model_period > 0 and {"internal_model_period", "lq_rho"} & set(values):
                    design_internal_model(self.model, candidate.rho, candidate.smc_poles,
                                          candidate.internal_model_period, candidate.internal_model_damping,
                                          candidate.internal_model_weight)
        except (ConfigError, ValueError) as exc:
            return set_result(str(exc))
        return set_result(None)

    CHECKED = ("plane_limit", "surface_plane_angle", "depth_envelope_min", "depth_envelope_max", "input_timeout",
               "reference_timeout", "max_pitch", "standoff_depth")
    """Parameters whose consistency :func:`check_parameters` checks together."""

    def _overlaid(self, values: dict[str, Any]) -> dict[str, Any]:
        """The current values of the checked parameters with ``values`` on top."""
        merged = {name: self.get_parameter(name).value for name in self.CHECKED}
        merged.update(values)
        if "measured_states" in values or "disturbances" in values:
            merged.setdefault("measured_states", self.get_parameter("measured_states").value)
            if "disturbances" not in values:
                merged["disturbances"] = self._disturbance_parameter()
        return merged

    def _read_guards(self) -> SimpleNamespace:
        """The input-guard and failsafe parameters, read once per parameter change (not per message)."""
        p = lambda name: self.get_parameter(name).value  # noqa: E731
        return SimpleNamespace(
            depth_min=p("depth_envelope_min"), depth_max=p("depth_envelope_max"), max_pitch=p("max_pitch"),
            sim_time=bool(p("use_sim_time")), input_timeout_ns=p("input_timeout") * 1e9,
            reference_timeout=p("reference_timeout"), reference_loss=p("reference_loss"),
            standoff_depth=float(p("standoff_depth")), failsafe=p("failsafe"),
            surface_plane=float(p("surface_plane_angle")),
            plane_limit=min(p("plane_limit"), self.model.plane_limit))

    def _apply(self, parameters: list[Parameter]) -> None:
        if not self._ready:
            return
        self.input_guards = self._read_guards()
        names = {p.name for p in parameters}
        design = {"mode", "feedforward", "depth_offset", "plane_limit", "lq_rho", "smc_eta", "smc_boundary_layer",
                  "measured_states", "disturbances", "internal_model_period", "internal_model_auto"}
        if names & design:
            self.autopilot.apply_settings(self._settings(self.autopilot.settings))
            self.get_logger().info(f"applied {sorted(names & design)}; mode {self.autopilot.mode}")
            self.diagnostics.update(self.diagnostics.level, f"mode {self.autopilot.mode}", self._figures())

    # -- inputs -------------------------------------------------------------------------
    def _on_cage(self, message: Odometry) -> None:
        depth = message.pose.pose.position.z
        rate = message.twist.twist.linear.z
        # the predictor takes depth-only samples (a non-finite rate is "not measured")
        depth_only = isinstance(self.autopilot.reference_estimator, CagePredictor)
        if not math.isfinite(depth) or not (depth_only or math.isfinite(rate)):
            self._drop("cage pose.pose.position.z/twist.twist.linear.z: not finite")
            return
        t_ns = stamp_ns(message)
        if self.sync:
            # lockstep: keep the sample until the odometry of the same stamp is there, so
            # the result never depends on which of the two arrives first
            self._cage_queue[t_ns] = (depth, rate)
            while len(self._cage_queue) > CAGE_QUEUE_LENGTH:
                self._cage_queue.pop(next(iter(self._cage_queue)))
            if self._pending is not None and self._pending[0] in self._cage_queue:
                pending, self._pending = self._pending, None
                self._synchronized_step(*pending)
            return
        self._use_cage_sample(t_ns, depth, rate)

    def _use_cage_sample(self, t_ns: int, depth: float, rate: float) -> None:
        """Give a cage sample to the autopilot; a cage that was lost is back once it gives an
        estimate again, and the vehicle is captured onto it afresh (no jump onto a moving cage)."""
        received = self.get_clock().now().nanoseconds
        if not self.autopilot.update_reference(t_ns, depth, rate, received_ns=received):
            self.dropped["cage header.stamp"] += 1
            return
        self._cage_received_ns = received
        if self.reference_lost and self.autopilot.has_reference:
            self.reference_lost = False
            self.autopilot.reset(plane=self.last_command, keep_estimate=True)
            self.diagnostics.update("OK", "cage reference back", self._figures())

    def _synchronized_step(self, t_ns: int, state: list[float]) -> None:
        """Lockstep: apply the cage sample stamped ``t_ns`` (older ones are dropped), then step."""
        for stamp in [s for s in self._cage_queue if s < t_ns]:
            del self._cage_queue[stamp]
        depth, rate = self._cage_queue.pop(t_ns)
        self._use_cage_sample(t_ns, depth, rate)
        self._step(t_ns, state)

    def _on_odometry(self, message: Odometry) -> None:
        if trace.ENABLED:
            trace.mark("autopilot.odometry_in")
        p = message.pose.pose
        t = message.twist.twist
        measured = self.autopilot.settings.measured_states
        # fields of unmeasured states are not read (a driver may leave them NaN)
        orientation = ((p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
                       if "theta" in measured else (0.0, 0.0, 0.0, 1.0))
        fields = OdometryFields(message.header.frame_id, message.child_frame_id, p.position.z, orientation,
                                t.linear.x, t.linear.z if "w" in measured else 0.0,
                                t.angular.y if "q" in measured else 0.0)
        try:
            state, _ = state_from_fields(fields)
        except ValueError as exc:
            self._drop(str(exc))
            return
        if "w" not in measured:
            state[State.W] = math.nan
        if "q" not in measured:
            state[State.Q] = math.nan
        depth = state[State.Z]
        guards = self.input_guards
        low, high = guards.depth_min, guards.depth_max
        if not low <= depth <= high:
            self._drop(f"pose.pose.position.z: depth {depth:.3f} m outside the envelope [{low}, {high}] m")
            return
        if "theta" in measured and abs(state[State.THETA]) > guards.max_pitch:
            self._drop(f"pose.pose.orientation: |pitch| {math.degrees(abs(state[State.THETA])):.1f} deg "
                       f"above max_pitch {math.degrees(guards.max_pitch):.1f} deg")
            return
        t_ns = stamp_ns(message)
        # t = 0 is legitimate under sim time (the plant's first lockstep step); in real time
        # a zero stamp means an unstamped message.
        if t_ns < 0 or (t_ns == 0 and not guards.sim_time):
            self._drop("header.stamp: zero or negative (unstamped odometry)")
            return
        if self._last_input == (t_ns, fields):
            # the very message taken last, again: the lockstep plant re-sends a step still
            # unanswered after resend_period (a slow step). It was answered once; a second
            # command would be taken for the next step (Float64 has no stamp).
            self.repeated_odometry += 1
            return
        if self.last_stamp_ns is not None:
            if t_ns <= self.last_stamp_ns:
                self._drop(f"header.stamp: duplicate or out of order ({(t_ns - self.last_stamp_ns) * 1e-9:+.3f} s)")
                return
            jump = (t_ns - self.last_stamp_ns) * 1e-9
            if jump * 1e9 > guards.input_timeout_ns and not self.failsafe_active:
                self._drop(f"header.stamp: jumped {jump:.3f} s ahead while messages kept arriving")
                return
        self._last_input = (t_ns, fields)
        self._last_arrival_ns = self.get_clock().now().nanoseconds
        if self.sync:
            if t_ns in self._cage_queue:
                self._synchronized_step(t_ns, state)
            else:
                self._pending = (t_ns, state)
            return
        self._step(t_ns, state)

    def _drop(self, reason: str) -> None:
        """Count a dropped input under its field (the text before ':'), WARN naming it."""
        key = reason.split(":", 1)[0]
        self.dropped[key] += 1
        if self.dropped[key] == 1 or self.diagnostics.level == "OK":
            self.diagnostics.update("WARN", f"dropped odometry: {reason}", self._figures())

    # -- the step -----------------------------------------------------------------------
    def _step(self, t_ns: int, state: list[float]) -> None:
        recovering = self.failsafe_active
        if recovering:
            self.failsafe_active = False
            self.autopilot.reset(plane=self.last_command, keep_estimate=True)
        self._update_reference_health(t_ns, state[State.Z])
        if trace.ENABLED:
            trace.mark("autopilot.law_in")
        output = self.autopilot.compute(t_ns, np.asarray(state))
        if trace.ENABLED:
            trace.mark("autopilot.law_out")
        command = float(output.plane)
        if not math.isfinite(command):  # never publish garbage: hold the last good command
            self._drop("command: computed plane not finite, holding the last one")
            self.autopilot.reset(plane=self.last_command)
            command = self.last_command
        if recovering:
            self.recovery_jump = command - self.last_command
            self.diagnostics.update("OK", f"odometry back: tracking resumed (plane step {self.recovery_jump:+.4f} rad)",
                                    self._figures())
        self.last_command = command
        self.last_stamp_ns = t_ns
        self._command.data = command
        self.command_pub.publish(self._command)
        if trace.ENABLED:
            trace.mark("autopilot.command_sent")
        self.steps += 1
        self.saturated_steps += bool(output.saturated)
        self._last_error = float(state[State.Z] - output.reference.depth)
        self._publish_estimate(t_ns, output)
        if self.steps % 100 == 1:
            self._report_internal_model()
            if self.diagnostics.level == "WARN" and not self.reference_lost and self.steps > 1:
                self.diagnostics.update("OK", f"tracking ({self.autopilot.mode})", self._figures())
            else:
                self.diagnostics.set_values(self._figures())

    def _report_internal_model(self) -> None:
        """Log when the internal model was (re)tuned or dropped for saturation (rare events; read
        every 100 steps with the diagnostics, not per step)."""
        resonator = self.autopilot.resonator
        period = None if resonator is None else resonator.design.period
        if period != getattr(self, "_reported_period", None):
            self._reported_period = period
            if period is not None:
                source = "estimated from the cage" if self.autopilot.settings.internal_model_auto else "fixed"
                self.get_logger().info(f"internal model tuned to heave period {period:.3f} s ({source})")
        dropped = self.autopilot.engagement.dropped
        if dropped != getattr(self, "_reported_drops", 0):
            self._reported_drops = dropped
            hold = float(np.max(self.autopilot.engagement.hold))
            self.get_logger().warn(f"internal model dropped for {hold:.0f} s: plane limited > 25 % of the recent "
                                   "time (cage beyond the plane's authority?)")
            self.diagnostics.update("WARN", "internal model dropped: plane saturating", self._figures())

    def _update_reference_health(self, t_ns: int, vehicle_depth: float) -> None:
        estimator = self.autopilot.reference_estimator
        if estimator.holding:
            return
        guards = self.input_guards
        # fresh: a sample *arrived* within reference_timeout (a late cage is not a lost cage)
        received = self._cage_received_ns
        if (estimator.has_sample and received is not None
                and self.get_clock().now().nanoseconds - received <= guards.reference_timeout * 1e9):
            return
        if guards.reference_loss == "standoff":
            hold = guards.standoff_depth
        elif estimator.has_sample:
            hold = float(estimator.depth)
        else:
            hold = float(vehicle_depth)
        estimator.hold(hold)
        self.reference_lost = True
        # odometry before the first cage sample (the cage node started later): nothing was lost
        why = f"no cage reference for {guards.reference_timeout} s" if estimator.has_sample else "no cage sample yet"
        self.diagnostics.update("WARN", f"{why}: holding {hold:.2f} m", self._figures())

    def _publish_estimate(self, t_ns: int, output) -> None:
        """~/state_estimate: the state the law used (x̂, or the measurement), NED/FRD, with variances."""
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
        twist[14], twist[28] = float(variance[State.W]), float(variance[State.Q])  # heave, pitch rate
        m.pose.covariance, m.twist.covariance = pose, twist
        self.estimate_pub.publish(m)
        if output.disturbance is not None:
            self._disturbance = {f"disturbance_{name}": float(value) for name, value in
                                 zip(self.autopilot.settings.disturbances, np.ravel(output.disturbance))}

    def _watchdog(self) -> None:
        if self._last_arrival_ns is None:
            return
        age = self.get_clock().now().nanoseconds - self._last_arrival_ns
        guards = self.input_guards
        if age <= guards.input_timeout_ns:
            return
        target = 0.0 if guards.failsafe == "neutral" else guards.surface_plane
        self.last_command = float(limit_plane(target, self.last_command, guards.plane_limit,
                                              self.model.plane_rate_limit, WATCHDOG_PERIOD))
        self._command.data = self.last_command
        self.command_pub.publish(self._command)
        if not self.failsafe_active:
            self.failsafe_active = True
            self.last_stamp_ns = None  # the next good message resumes, whatever its stamp
            self._pending = None
            self.diagnostics.update("ERROR", f"no odometry for {age * 1e-9:.2f} s: failsafe "
                                    f"{guards.failsafe} ({target:+.3f} rad)", self._figures())

    def _figures(self) -> dict[str, object]:
        figures: dict[str, object] = {
            "mode": self.autopilot.mode if hasattr(self, "autopilot") else "",
            "feedforward": self.get_parameter("feedforward").value,
            "plane_cmd_rad": getattr(self, "last_command", 0.0),
            "depth_error_m": getattr(self, "_last_error", 0.0),
            "steps": getattr(self, "steps", 0),
            "saturated_fraction": getattr(self, "saturated_steps", 0) / max(1, getattr(self, "steps", 0)),
            "failsafe": getattr(self, "failsafe_active", False),
            "reference_lost": getattr(self, "reference_lost", False),
            "measured_states": ",".join(self.get_parameter("measured_states").value or []),
            "recovery_jump_rad": getattr(self, "recovery_jump", 0.0),
            "repeated_odometry": getattr(self, "repeated_odometry", 0),
        }
        if hasattr(self, "autopilot") and self.autopilot.settings.uses_internal_model:
            autopilot = self.autopilot
            period = autopilot.heave_period if autopilot.settings.internal_model_auto else (
                autopilot.settings.internal_model_period)
            figures["heave_period_s"] = "unknown" if period is None else round(float(period), 4)
            figures["internal_model_level"] = float(np.max(autopilot.internal_model_level))
            figures["internal_model_dropped"] = autopilot.engagement.dropped
        estimator = self.autopilot.reference_estimator if hasattr(self, "autopilot") else None
        if isinstance(estimator, CagePredictor):
            figures.update(estimator.figures())
        figures.update(getattr(self, "_disturbance", {}))
        if hasattr(self, "autopilot"):
            figures.update(self.autopilot.mpc_figures())  # solve times and fallbacks (empty before mode mpc)
        for reason, count in getattr(self, "dropped", {}).items():
            figures[f"dropped[{reason}]"] = count
        return figures


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run auv_controllers depth_autopilot``."""
    return spin_node(DepthAutopilotNode, args, executor_kind="events")


if __name__ == "__main__":
    raise SystemExit(main())
