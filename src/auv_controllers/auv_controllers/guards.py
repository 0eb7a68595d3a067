"""The depth autopilot behind its input guards, input watchdog and failsafe (no rclpy).

:class:`GuardedAutopilot` is the state machine the ``depth_autopilot`` node wires to its
topics and timer; it takes plain numbers (stamps and clock readings in ns) and hands its
results to a :class:`GuardOutputs` (the node publishes them, a test records them):

* odometry with non-finite values (in the measured fields), an unknown frame convention,
  a depth outside the envelope or |θ| > ``max_pitch`` is dropped and counted per field
  (the text before ':' of the reason); a zero (real time), negative, duplicate or
  out-of-order stamp, or one that jumped ahead by more than ``input_timeout`` while
  messages kept arriving, is dropped and counted (``header.stamp``); the very message taken
  last, again (a lockstep plant's resend), is counted as repeated and not answered again;
* no odometry arrived for ``input_timeout`` (arrival time on the node's clock) → every
  watchdog tick moves the command towards the failsafe plane (``neutral`` 0 rad, or
  ``surface``: ``surface_plane_angle``) within the vehicle's rate limit, ERROR; the next good
  message (any stamp) resumes from there, the reference model and state estimate re-started
  from it (the disturbance estimate is kept);
* no cage sample arrived for ``reference_timeout`` → hold the last cage depth
  (``reference_loss: hold``) or ``standoff_depth`` (``standoff``), WARN, until the cage
  gives an estimate again;
* lockstep (``sync``): an odometry is answered only once the cage sample of the same stamp
  is there (up to :data:`CAGE_QUEUE_LENGTH` samples are kept), whichever arrives first;
* engagement (the lifecycle node's active state, :meth:`GuardedAutopilot.engage` /
  :meth:`~GuardedAutopilot.disengage`): while disengaged, odometry and cage samples are still
  taken (freshness, the cage estimate) but no law runs and no command is sent, each step is
  answered with a hold (:meth:`GuardOutputs.publish_hold`, for a lockstep plant); engaging
  needs fresh odometry and a locked, fresh cage estimate (:meth:`~GuardedAutopilot.activation_refusal`)
  and starts the law afresh from the plane held; disengaging ramps the plane to exactly 0.0
  within the rate limit, one step per odometry (or watchdog tick when odometry stops), then
  sends nothing more.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from auv_controllers.autopilot import AutopilotOutput, DepthAutopilot
from auv_controllers.cage_predictor import CagePredictor
from auv_controllers.capture import CaptureCriterion, CaptureMonitor, CaptureStatus
from auv_controllers.parameters import GUARD_FIELDS
from auv_dynamics.actuator import limit_plane
from auv_dynamics.model import VehicleModel
from auv_dynamics.odometry import OdometryFields, state_from_fields
from auv_dynamics.states import State

CAGE_QUEUE_LENGTH = 64
"""Cage samples kept for stamp pairing under lockstep sim time."""
WATCHDOG_PERIOD = 0.05
"""s, period of the input watchdog (node clock); also the step of its rate-limited motion."""
REPORT_EVERY = 100
"""Steps between two refreshes of the key figures (and the internal-model log)."""


CAPTURE_RATE_TAU = 0.5
"""s: low-pass time constant of the capture go/no-go's rate error (d/dt of the depth error)."""


@dataclass(frozen=True)
class GuardConfig:
    """The input-guard and failsafe parameters (the ``GuardConfig.*`` rows of the node's schema).

    Attributes
    ----------
    input_timeout : float
        s without odometry before the failsafe.
    failsafe : str
        ``"neutral"`` (0 rad) or ``"surface"`` (``surface_plane_angle``).
    surface_plane_angle : float
        rad, the ``surface`` failsafe plane.
    reference_timeout : float
        s without a cage sample before the reference is held.
    reference_loss : str
        ``"hold"`` (the last cage depth) or ``"standoff"`` (``standoff_depth``).
    standoff_depth : float
        m, depth held while the cage is lost (``standoff``).
    depth_envelope_min, depth_envelope_max : float
        m, odometry depth outside [min, max] is dropped.
    max_pitch : float
        rad, odometry with a larger |θ| is dropped.
    plane_limit : float
        rad, the failsafe's angle limit (the parameter, never above the vehicle's).
    plane_rate_limit : float
        rad/s, the vehicle's plane rate limit (the failsafe's motion).
    sim_time : bool
        Sim time: a zero stamp is the first lockstep step, not an unstamped message.
    watchdog_period : float
        s between two :meth:`GuardedAutopilot.watchdog` calls.
    capture_tolerance, capture_rate_tolerance, capture_hold : float
        m, m/s and s: the capture go/no-go's criterion (:class:`CaptureCriterion`).
    """

    input_timeout: float = 0.5
    failsafe: str = "neutral"
    surface_plane_angle: float = -0.2
    reference_timeout: float = 2.0
    reference_loss: str = "hold"
    standoff_depth: float = 5.0
    depth_envelope_min: float = -5.0
    depth_envelope_max: float = 1000.0
    max_pitch: float = math.radians(60.0)
    plane_limit: float = 0.4
    plane_rate_limit: float = 1.0
    sim_time: bool = False
    watchdog_period: float = WATCHDOG_PERIOD
    capture_tolerance: float = 0.10
    capture_rate_tolerance: float = 0.10
    capture_hold: float = 10.0

    @property
    def capture(self) -> CaptureCriterion:
        """The go/no-go criterion of these values."""
        return CaptureCriterion(
            self.capture_tolerance, self.capture_rate_tolerance, self.capture_hold
        )

    @classmethod
    def from_parameters(
        cls, values: Mapping[str, Any], model: VehicleModel, sim_time: bool
    ) -> GuardConfig:
        """The config of the node's parameter values (``values``: name → value, all guard rows)."""
        fields = {field: values[name] for name, field in GUARD_FIELDS.items()}
        for name in (
            "input_timeout",
            "surface_plane_angle",
            "reference_timeout",
            "standoff_depth",
            "depth_envelope_min",
            "depth_envelope_max",
            "max_pitch",
            "capture_tolerance",
            "capture_rate_tolerance",
            "capture_hold",
        ):
            fields[name] = float(fields[name])
        fields["plane_limit"] = min(float(fields["plane_limit"]), model.plane_limit)
        return cls(
            **fields, plane_rate_limit=float(model.plane_rate_limit), sim_time=bool(sim_time)
        )

    @property
    def failsafe_plane(self) -> float:
        """rad, the plane the failsafe moves to."""
        return 0.0 if self.failsafe == "neutral" else self.surface_plane_angle


class GuardOutputs(Protocol):
    """Where :class:`GuardedAutopilot` sends its results (the node: topics, diagnostics, log)."""

    def publish_command(self, plane: float) -> None:
        """Send the plane command, rad."""

    def publish_capture(self, ready: bool) -> None:
        """``~/capture_ready`` changed (the node also repeats it at 1 Hz)."""

    def publish_estimate(self, t_ns: int, output: AutopilotOutput) -> None:
        """Send the state the law used at stamp ``t_ns``."""

    def report(self, level: str, message: str) -> None:
        """The status changed (OK, WARN, ERROR): publish it with the key figures."""

    def refresh(self) -> None:
        """Renew the key figures sent with the next status."""

    def log(self, level: str, message: str) -> None:
        """Log a rare event (``info`` or ``warn``) that is not a status change."""

    def publish_hold(self, t_ns: int) -> None:
        """Disengaged: the step stamped ``t_ns`` is answered without a command (plane held)."""


def fields_from_message(message: Any, measured: tuple[str, ...]) -> OdometryFields:
    """The contract's fields of a ``nav_msgs/Odometry`` (rclpy or decoded), read duck-typed.

    Fields of unmeasured states are not read (a driver may leave them NaN): the orientation
    is the identity without ``theta``, the heave and pitch rates 0 without ``w`` and ``q``.
    """
    p = message.pose.pose
    t = message.twist.twist
    orientation = (
        (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
        if "theta" in measured
        else (0.0, 0.0, 0.0, 1.0)
    )
    return OdometryFields(
        message.header.frame_id,
        message.child_frame_id,
        p.position.z,
        orientation,
        t.linear.x,
        t.linear.z if "w" in measured else 0.0,
        t.angular.y if "q" in measured else 0.0,
    )


class GuardedAutopilot:
    """:class:`DepthAutopilot` behind input guards, watchdog, reference health, lockstep queue.

    Parameters
    ----------
    autopilot : DepthAutopilot
        The law (its settings are read at every message: a parameter change applies at once).
    config : GuardConfig
        Guard parameters; replace the attribute to change them.
    outputs : GuardOutputs
        Receives commands, estimates, status changes and log lines.
    sync : bool
        Lockstep sim time: step only with the cage sample of the odometry's stamp.
    compute : callable, optional
        ``(t_ns, state) -> AutopilotOutput`` used instead of ``autopilot.compute`` (the node
        wraps it in trace points).
    engaged : bool
        Start engaged (commanding from the first odometry, the node's autostart) or not
        (the lifecycle node's inactive state: :meth:`engage` starts commanding).

    Attributes
    ----------
    level : str
        The last status reported (starts ``WARN``: waiting for odometry and cage).
    last_command : float
        rad, the last plane command sent.
    failsafe_active, reference_lost : bool
        The failsafe is commanding; the reference is held.
    dropped : Counter
        Dropped inputs by field (``"header.stamp"``, ``"pose.pose.position.z"``, ...).
    repeated_odometry : int
        Odometry messages equal to the one taken last (stamp and fields), ignored.
    steps, saturated_steps : int
        Commands computed, and of those limited.
    recovery_jump : float
        rad, command step at the last recovery from the failsafe.
    engaged : bool
        Commanding (the lifecycle node is active).
    disengaging : bool
        Disengaged, and the plane still ramping to 0 (a command per step until it is 0.0).
    """

    def __init__(
        self,
        autopilot: DepthAutopilot,
        config: GuardConfig,
        outputs: GuardOutputs,
        *,
        sync: bool = False,
        compute: Callable[[int, np.ndarray], AutopilotOutput] | None = None,
        engaged: bool = True,
    ) -> None:
        self.autopilot = autopilot
        self.engaged = engaged
        self.disengaging = False
        self._interval_s = config.watchdog_period
        """s, the last odometry stamp interval (the control period of a disengage ramp)."""
        self.config = config
        self.outputs = outputs
        self.sync = sync
        self._compute = compute or autopilot.compute
        self.level = "WARN"
        self.last_command = 0.0
        self.failsafe_active = False
        self.reference_lost = False
        self.dropped: Counter[str] = Counter()
        self.repeated_odometry = 0
        self.steps = 0
        self.saturated_steps = 0
        self.recovery_jump = 0.0
        self.last_error = 0.0
        """m, depth minus depth reference at the last step."""
        self.disturbance: dict[str, float] = {}
        """The last disturbance estimate, ``disturbance_<name>`` → plant units."""
        self.last_stamp_ns: int | None = None
        self._last_input: tuple[int, OdometryFields] | None = None
        self._last_arrival_ns: int | None = None
        self._cage_received_ns: int | None = None
        self._pending: tuple[int, list[float]] | None = None
        self._cage_queue: dict[int, tuple[float, float]] = {}
        self._reported_period: float | None = None
        self._reported_drops = 0
        self.capture_monitor = CaptureMonitor(config.capture)
        self._capture_error: tuple[int, float, float] | None = None
        """(stamp ns, depth error m, filtered rate error m/s) of the last step."""
        self.capture = CaptureStatus(False, 0.0, 0.0, 0.0, "no step yet")
        """The last go/no-go evaluation (``capture.ready`` is what ``capture_ready`` says)."""

    # -- status ---------------------------------------------------------------------------
    def report(self, level: str, message: str) -> None:
        """Report a status (and remember its level)."""
        self.level = level
        self.outputs.report(level, message)

    def drop(self, reason: str) -> None:
        """Count a dropped input under its field (the text before ':'); WARN on the first of a
        field, or when the status was OK."""
        key = reason.split(":", 1)[0]
        self.dropped[key] += 1
        if self.dropped[key] == 1 or self.level == "OK":
            self.report("WARN", f"dropped odometry: {reason}")

    # -- inputs ---------------------------------------------------------------------------
    def odometry(self, t_ns: int, fields: OdometryFields, now_ns: int) -> None:
        """An odometry message stamped ``t_ns`` arrived at ``now_ns`` (node clock, ns)."""
        try:
            state, _ = state_from_fields(fields)
        except ValueError as exc:
            self.drop(str(exc))
            return
        measured = self.autopilot.settings.measured_states
        if "w" not in measured:
            state[State.W] = math.nan
        if "q" not in measured:
            state[State.Q] = math.nan
        depth = state[State.Z]
        config = self.config
        low, high = config.depth_envelope_min, config.depth_envelope_max
        if not low <= depth <= high:
            self.drop(
                f"pose.pose.position.z: depth {depth:.3f} m outside the envelope [{low}, {high}] m"
            )
            return
        if "theta" in measured and abs(state[State.THETA]) > config.max_pitch:
            self.drop(
                f"pose.pose.orientation: |pitch| {math.degrees(abs(state[State.THETA])):.1f} deg "
                f"above max_pitch {math.degrees(config.max_pitch):.1f} deg"
            )
            return
        # t = 0 is legitimate under sim time (the plant's first lockstep step); in real time
        # a zero stamp means an unstamped message.
        if t_ns < 0 or (t_ns == 0 and not config.sim_time):
            self.drop("header.stamp: zero or negative (unstamped odometry)")
            return
        if self._last_input == (t_ns, fields):
            # the very message taken last, again: the lockstep plant re-sends a step still
            # unanswered after resend_period. A second command would be taken for the next step.
            self.repeated_odometry += 1
            return
        if self.last_stamp_ns is not None:
            if t_ns <= self.last_stamp_ns:
                self.drop(
                    "header.stamp: duplicate or out of order "
                    f"({(t_ns - self.last_stamp_ns) * 1e-9:+.3f} s)"
                )
                return
            jump = (t_ns - self.last_stamp_ns) * 1e-9
            if jump > config.input_timeout and not self.failsafe_active:
                self.drop(f"header.stamp: jumped {jump:.3f} s ahead while messages kept arriving")
                return
        if self.last_stamp_ns is not None:
            self._interval_s = (t_ns - self.last_stamp_ns) * 1e-9
        self._last_input = (t_ns, fields)
        self._last_arrival_ns = now_ns
        if self.sync:
            if t_ns in self._cage_queue:
                self._synchronized_step(t_ns, state, now_ns)
            else:
                self._pending = (t_ns, state)
            return
        self._step(t_ns, state, now_ns)

    def cage(self, t_ns: int, depth: float, rate: float, now_ns: int) -> None:
        """A cage sample (depth m, heave rate m/s, stamp ``t_ns``) arrived at ``now_ns``."""
        # the predictor takes depth-only samples (a non-finite rate is "not measured")
        depth_only = isinstance(self.autopilot.reference_estimator, CagePredictor)
        if not math.isfinite(depth) or not (depth_only or math.isfinite(rate)):
            self.drop("cage pose.pose.position.z/twist.twist.linear.z: not finite")
            return
        if self.sync:
            # lockstep: keep the sample until the odometry of the same stamp is there, so
            # the result never depends on which of the two arrives first
            self._cage_queue[t_ns] = (depth, rate)
            while len(self._cage_queue) > CAGE_QUEUE_LENGTH:
                self._cage_queue.pop(next(iter(self._cage_queue)))
            if self._pending is not None and self._pending[0] in self._cage_queue:
                (stamp, state), self._pending = self._pending, None
                self._synchronized_step(stamp, state, now_ns)
            return
        self._use_cage_sample(t_ns, depth, rate, now_ns)

    def watchdog(self, now_ns: int) -> None:
        """A watchdog tick (each ``watchdog_period``): failsafe once odometry is stale."""
        if self._last_arrival_ns is None:
            return
        age = now_ns - self._last_arrival_ns
        config = self.config
        if age <= config.input_timeout * 1e9:
            return
        if not self.engaged:
            if self.disengaging:  # odometry stopped mid-ramp: the watchdog finishes it
                self._ramp_step(config.watchdog_period)
            return
        target = config.failsafe_plane
        self.last_command = float(
            limit_plane(
                target,
                self.last_command,
                config.plane_limit,
                config.plane_rate_limit,
                config.watchdog_period,
            )
        )
        self.outputs.publish_command(self.last_command)
        if not self.failsafe_active:
            self.failsafe_active = True
            self.last_stamp_ns = None  # the next good message resumes, whatever its stamp
            self._pending = None
            self.capture_monitor.reset()
            self._capture_error = None
            self._set_capture(
                CaptureStatus(
                    False,
                    self.capture.depth_error,
                    self.capture.rate_error,
                    0.0,
                    "failsafe: no odometry",
                )
            )
            self.report(
                "ERROR",
                f"no odometry for {age * 1e-9:.2f} s: "
                f"failsafe {config.failsafe} ({target:+.3f} rad)",
            )

    # -- engagement (the lifecycle node's active state) -----------------------------------
    def cage_estimate_locked(self) -> bool:
        """The cage estimate is locked: the predictor's test passed (a dense record is used as it
        comes: locked once it has a sample); the latest-sample estimator once it has a sample."""
        estimator = self.autopilot.reference_estimator
        if isinstance(estimator, CagePredictor):
            return estimator.locked or (estimator.dense and estimator.has_sample)
        return estimator.has_sample

    def activation_refusal(self, now_ns: int) -> str | None:
        """Why the autopilot may not engage at ``now_ns`` (node clock, ns); None when it may.

        It may with odometry that arrived within ``input_timeout`` and a cage estimate that is
        locked, not held, with a sample that arrived within ``reference_timeout``.
        """
        config = self.config
        if self._last_arrival_ns is None:
            return "no odometry received yet"
        age = (now_ns - self._last_arrival_ns) * 1e-9
        if age > config.input_timeout:
            return (
                f"odometry stale: the last one arrived {age:.2f} s ago "
                f"(input_timeout {config.input_timeout:g} s)"
            )
        if self._cage_received_ns is None:
            return "no cage sample received yet"
        cage_age = (now_ns - self._cage_received_ns) * 1e-9
        if cage_age > config.reference_timeout:
            return (
                f"cage stale: the last sample arrived {cage_age:.2f} s ago "
                f"(reference_timeout {config.reference_timeout:g} s)"
            )
        estimator = self.autopilot.reference_estimator
        if estimator.holding:
            return "cage estimate held (reference lost), not yet re-captured"
        if not self.cage_estimate_locked():
            if isinstance(estimator, CagePredictor):
                return (
                    f"cage estimate not locked yet (model {estimator.kind}, innovation RMS "
                    f"{estimator.innovation_rms:.3f} m, limit "
                    f"{3 * estimator.depth_noise + 0.01:.3f} m)"
                )
            return "cage estimate not locked yet"
        return None

    def engage(self, from_plane: float | None) -> None:
        """Start commanding at the next odometry.

        ``from_plane`` (rad): the plane the vehicle holds (0 after a disengage ramp); the law,
        reference model and state estimate start afresh from it and from the next odometry
        (the disturbance estimate is kept), so the command moves off it within one rate-limit
        step (bumpless). None: start as built (the node's autostart, before any input).
        """
        if from_plane is not None:
            self.autopilot.reset(plane=float(from_plane))
            self.last_command = float(from_plane)
        self.engaged = True
        self.disengaging = False
        self.failsafe_active = False
        self.reference_lost = False
        self.capture_monitor.reset()
        self._capture_error = None

    def disengage(self) -> float:
        """Stop commanding: the plane ramps from the last command to exactly 0.0 within the rate
        limit (one command per odometry, or per watchdog tick without odometry), then nothing
        more is sent. Returns the ramp's length, s (0: the last command was 0.0 already)."""
        self.engaged = False
        self.disengaging = self.last_command != 0.0
        self.failsafe_active = False
        self._set_capture(
            CaptureStatus(
                False, self.capture.depth_error, self.capture.rate_error, 0.0, "disengaged"
            )
        )
        return abs(self.last_command) / self.config.plane_rate_limit

    def _ramp_step(self, dt: float) -> None:
        """One step of the disengage ramp (``dt`` s): towards 0 at the rate limit, 0.0 exactly last."""
        config = self.config
        self.last_command = float(
            limit_plane(0.0, self.last_command, config.plane_limit, config.plane_rate_limit, dt)
        )
        self.outputs.publish_command(self.last_command)
        if self.last_command == 0.0:
            self.disengaging = False
            self.outputs.log("info", "disengaged: plane command at 0.0 rad, no more commands")

    # -- the step -------------------------------------------------------------------------
    def _use_cage_sample(self, t_ns: int, depth: float, rate: float, now_ns: int) -> None:
        """Give a cage sample to the autopilot; a cage that was lost is back once it gives an
        estimate again, and the vehicle is captured onto it afresh (no jump onto a moving cage)."""
        if not self.autopilot.update_reference(t_ns, depth, rate, received_ns=now_ns):
            self.dropped["cage header.stamp"] += 1
            return
        self._cage_received_ns = now_ns
        if self.reference_lost and self.autopilot.has_reference:
            self.reference_lost = False
            self.autopilot.reset(plane=self.last_command, keep_estimate=True)
            self.report("OK", "cage reference back")

    def _synchronized_step(self, t_ns: int, state: list[float], now_ns: int) -> None:
        """Lockstep: apply the cage sample stamped ``t_ns`` (older ones are dropped), then step."""
        for stamp in [s for s in self._cage_queue if s < t_ns]:
            del self._cage_queue[stamp]
        depth, rate = self._cage_queue.pop(t_ns)
        self._use_cage_sample(t_ns, depth, rate, now_ns)
        self._step(t_ns, state, now_ns)

    def _step(self, t_ns: int, state: list[float], now_ns: int) -> None:
        if not self.engaged:
            self.last_stamp_ns = t_ns
            if self.disengaging:
                self._ramp_step(self._interval_s)
            else:
                self.outputs.publish_hold(t_ns)
            return
        recovering = self.failsafe_active
        if recovering:
            self.failsafe_active = False
            self.autopilot.reset(plane=self.last_command, keep_estimate=True)
        self._update_reference_health(state[State.Z], now_ns)
        output = self._compute(t_ns, np.asarray(state))
        command = float(output.plane)
        if not math.isfinite(command):  # never publish garbage: hold the last good command
            self.drop("command: computed plane not finite, holding the last one")
            self.autopilot.reset(plane=self.last_command)
            command = self.last_command
        if recovering:
            self.recovery_jump = command - self.last_command
            self.report(
                "OK", f"odometry back: tracking resumed (plane step {self.recovery_jump:+.4f} rad)"
            )
        self.last_command = command
        self.last_stamp_ns = t_ns
        self.outputs.publish_command(command)
        self.steps += 1
        self.saturated_steps += bool(output.saturated)
        self.last_error = float(state[State.Z] - output.reference.depth)
        self.outputs.publish_estimate(t_ns, output)
        self._update_capture(
            t_ns, np.asarray(state) if output.state is None else output.state, output
        )
        if output.disturbance is not None:
            self.disturbance = {
                f"disturbance_{name}": float(value)
                for name, value in zip(
                    self.autopilot.settings.disturbances,
                    np.ravel(output.disturbance),
                    strict=False,
                )
            }
        if self.steps % REPORT_EVERY == 1:
            self._report_internal_model()
            if self.level == "WARN" and not self.reference_lost and self.steps > 1:
                self.report("OK", f"tracking ({self.autopilot.mode})")
            else:
                self.outputs.refresh()

    def _update_capture(self, t_ns: int, state: np.ndarray, output: AutopilotOutput) -> None:
        """The go/no-go on the state the law used against its reference (cage + depth_offset).

        The rate error is the derivative of the depth error, low-passed over
        :data:`CAPTURE_RATE_TAU` s: model-free, so a biased heave-velocity estimate (w not
        measured, trim) does not bias it.
        """
        config = self.config
        if self.capture_monitor.criterion != config.capture:
            self.capture_monitor.criterion = config.capture
        estimator = self.autopilot.reference_estimator
        locked = self.cage_estimate_locked()
        fresh = not self.reference_lost and not estimator.holding
        error = float(np.ravel(state)[State.Z] - output.reference.depth)
        previous = self._capture_error
        if previous is None or t_ns <= previous[0]:
            rate_error = 0.0 if previous is None else previous[2]
        else:
            dt = (t_ns - previous[0]) * 1e-9
            raw = (error - previous[1]) / dt
            rate_error = previous[2] + dt / (CAPTURE_RATE_TAU + dt) * (raw - previous[2])
        self._capture_error = (t_ns, error, rate_error)
        status = self.capture_monitor.update(
            t_ns * 1e-9,
            error,
            rate_error,
            float(output.plane),
            config.plane_limit,
            locked,
            fresh,
        )
        self._set_capture(status)

    def _set_capture(self, status: CaptureStatus) -> None:
        changed = status.ready != self.capture.ready
        self.capture = status
        if changed:
            self.outputs.publish_capture(status.ready)

    def _report_internal_model(self) -> None:
        """Log when the internal model was (re)tuned or dropped for saturation (rare events)."""
        resonator = self.autopilot.resonator
        period = None if resonator is None else resonator.design.period
        if period != self._reported_period:
            self._reported_period = period
            if period is not None:
                source = (
                    "estimated from the cage"
                    if self.autopilot.settings.internal_model_auto
                    else "fixed"
                )
                self.outputs.log(
                    "info", f"internal model tuned to heave period {period:.3f} s ({source})"
                )
        dropped = self.autopilot.engagement.dropped
        if dropped != self._reported_drops:
            self._reported_drops = dropped
            hold = float(np.max(self.autopilot.engagement.hold))
            self.outputs.log(
                "warn",
                f"internal model dropped for {hold:.0f} s: plane limited > 25 % of the "
                "recent time (cage beyond the plane's authority?)",
            )
            self.report("WARN", "internal model dropped: plane saturating")

    def _update_reference_health(self, vehicle_depth: float, now_ns: int) -> None:
        estimator = self.autopilot.reference_estimator
        if estimator.holding:
            return
        config = self.config
        # fresh: a sample *arrived* within reference_timeout (a late cage is not a lost cage)
        received = self._cage_received_ns
        if (
            estimator.has_sample
            and received is not None
            and now_ns - received <= config.reference_timeout * 1e9
        ):
            return
        if config.reference_loss == "standoff":
            hold = config.standoff_depth
        elif estimator.has_sample:
            hold = float(estimator.depth)
        else:
            hold = float(vehicle_depth)
        estimator.hold(hold)
        self.reference_lost = True
        # odometry before the first cage sample (the cage node started later): nothing was lost
        why = (
            f"no cage reference for {config.reference_timeout} s"
            if estimator.has_sample
            else "no cage sample yet"
        )
        self.report("WARN", f"{why}: holding {hold:.2f} m")

    # -- key figures -------------------------------------------------------------------
    def figures(self) -> dict[str, object]:
        """Key figures of the diagnostics: command, error, counters, internal model, predictor."""
        autopilot = self.autopilot
        settings = autopilot.settings
        figures: dict[str, object] = {
            "engaged": self.engaged,
            "disengaging": self.disengaging,
            "mode": autopilot.mode,
            "feedforward": settings.feedforward,
            "plane_cmd_rad": self.last_command,
            "depth_error_m": self.last_error,
            "steps": self.steps,
            "saturated_fraction": self.saturated_steps / max(1, self.steps),
            "failsafe": self.failsafe_active,
            "reference_lost": self.reference_lost,
            "measured_states": ",".join(settings.measured_states),
            "recovery_jump_rad": self.recovery_jump,
            "repeated_odometry": self.repeated_odometry,
            "capture_ready": self.capture.ready,
            "capture_depth_error_m": round(self.capture.depth_error, 4),
            "capture_rate_error_mps": round(self.capture.rate_error, 4),
            "capture_held_s": round(self.capture.held, 2),
            "capture_reason": self.capture.reason,
        }
        if settings.uses_internal_model:
            period = (
                autopilot.heave_period
                if settings.internal_model_auto
                else settings.internal_model_period
            )
            figures["heave_period_s"] = "unknown" if period is None else round(float(period), 4)
            figures["internal_model_level"] = float(np.max(autopilot.internal_model_level))
            figures["internal_model_dropped"] = autopilot.engagement.dropped
        if isinstance(autopilot.reference_estimator, CagePredictor):
            figures.update(autopilot.reference_estimator.figures())
        figures.update(self.disturbance)
        figures.update(
            autopilot.mpc_figures()
        )  # solve times and fallbacks (empty before mode mpc)
        for reason, count in self.dropped.items():
            figures[f"dropped[{reason}]"] = count
        return figures
