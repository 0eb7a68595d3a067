"""The depth autopilot's step: reference, feedforward, law, bumpless switching, limits.

:class:`DepthAutopilot` is pure numpy (no rclpy).  The autopilot node calls
:meth:`DepthAutopilot.update_reference` for every cage sample and
:meth:`DepthAutopilot.compute` for every odometry; the offline simulation does the
same calls in the same order, so both give the same plane commands.

Partial sensing and disturbances (``settings.uses_estimator``): a
:class:`~auv_controllers.estimator.DivingEstimator` turns the measured subset into
x̂ and d̂ (predicting with the plane applied over the last interval, so it never winds up),
and both laws cancel d̂ at steady state:

* the trim (x_t, δ_t) with A·x_t + B·δ_t + E·d̂ = 0, z_t = 0, is added to the tracked
  reference: LQ δ = δ_ff + δ_t − G·(x̂ − x_ref − x_t);
* SMC additionally cancels d̂ in σ̇: δ = −(sᵀB)⁻¹·[sᵀ(A·x̂ + E·d̂) − sᵀẋ_ref + η·sat(σ/φ)],
  σ = sᵀ(x̂ − x_ref − x_t).

With all four states measured and no disturbance the estimator is not built and the
measurement goes to the laws unchanged (the paper's laws, bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_controllers.cage_predictor import CagePredictor
from auv_controllers.design import LqDesign, SmcDesign, design_lq, design_smc
from auv_controllers.estimator import DISTURBANCE_NAMES, DivingEstimator
from auv_controllers.governor import AuthorityGovernor
from auv_controllers.heave_period import HeavePeriodEstimator
from auv_controllers.internal_model import (
    Engagement,
    Resonator,
    ResonatorSurface,
    design_internal_model,
)
from auv_controllers.laws import lq_servo_law, sliding_variable, smc_law
from auv_controllers.mpc import PlaneGainEstimator, PlanePlanner
from auv_controllers.reference import (
    CageReferenceEstimator,
    FeasibleReference,
    ReferenceSignal,
    smoothstep,
)
from auv_controllers.settings import MODES, AutopilotSettings
from auv_dynamics.actuator import limit_plane
from auv_dynamics.einsum import einsum
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import State


@dataclass
class AutopilotOutput:
    """What one step computed (arrays of batch shape).

    Attributes
    ----------
    plane : ndarray
        The command δ, rad, within the limits.
    unlimited : ndarray
        The law's δ before the angle and rate limits, rad.
    reference : ReferenceSignal
        The depth reference used.
    reference_state : ndarray (..., 4)
        x_ref the law tracked.
    sigma : ndarray
        SMC sliding variable sᵀ(x − x_ref) (computed in both modes).
    saturated : ndarray of bool
        The angle or rate limit was active.
    state : ndarray (..., 4) or None
        The state the law used: x̂ of the estimator, or the measurement itself.
    disturbance : ndarray (..., n_d) or None
        d̂ in plant units, in the order of ``settings.disturbances`` (None without estimator).
    """

    plane: np.ndarray
    unlimited: np.ndarray
    reference: ReferenceSignal
    reference_state: np.ndarray
    sigma: np.ndarray
    saturated: np.ndarray
    state: np.ndarray | None = None
    disturbance: np.ndarray | None = None


PREVIEW_ANCHOR_TIME = 2.0
"""s: the MPC's preview is the predictor's model ahead plus the gap between the current reference
and the model now, fading with this time constant (the preview starts where the laws' reference is)."""
PREVIEW_EXTRAPOLATION = 0.5
"""s: without a model (cage estimator ``latest``, or before a fit) the preview extrapolates the
current reference with its rate this far, then holds."""
RESONATOR_PLANE_SHARE = 0.25
"""|K_ξ·ξ|, the internal-model resonator's own plane action, is kept within this share of the plane limit."""
PERIOD_RETUNE_TOLERANCE = 0.0005
"""With ``internal_model_auto``, the resonator is redesigned when the estimated heave period
moves by more than this share from the one it is tuned to (the estimate of a steady sine
wanders by ~1e-4; the resonator's notch, ζ_r = 0.005, is ±0.5 % wide)."""
PERIOD_KEEP_STATE = 0.05
"""... and keeps its state ξ across the redesign when the period moved by less than this share."""


class DepthAutopilot:
    """LQ servo, SMC or MPC depth autopilot tracking the cage, for one vehicle or a batch.

    Parameters
    ----------
    model : VehicleModel
        Design model (its plane limits are the physical ones).
    settings : AutopilotSettings
    nominal_step_ns : int
        Step assumed before two odometry stamps give the real one, ns.
    """

    def __init__(
        self, model: VehicleModel, settings: AutopilotSettings, nominal_step_ns: int = 10_000_000
    ) -> None:
        self.model = model
        self.nominal_step_ns = int(nominal_step_ns)
        self.lq: LqDesign = design_lq(model, settings.rho)
        self.smc: SmcDesign = design_smc(model, settings.smc_poles, settings.source)
        self.settings = settings
        self.reference_estimator = self._make_reference_estimator(settings)
        self.reference_model = self._make_reference_model()
        self.estimator = self._make_estimator(settings)
        self.period_estimator = HeavePeriodEstimator() if settings.internal_model_auto else None
        self.engagement = Engagement()
        self.governor = AuthorityGovernor() if settings.authority_governor != "off" else None
        self.resonator = self._make_resonator(settings)
        self.planners: list[PlanePlanner] = []
        """The MPC of each vehicle of the batch (built at the first ``mpc`` step)."""
        self.plane_gain: PlaneGainEstimator | None = None
        """The MPC's plane-gain fit (built at the first ``mpc`` step with disturbances)."""
        self.reset()

    def _make_resonator(
        self, settings: AutopilotSettings, period: float | None = None
    ) -> Resonator | None:
        """The internal-model resonator and its SMC surface at ``period`` s (default: the
        settings' fixed period; None when there is none, e.g. ``auto`` before an estimate)."""
        self.resonator_surface: ResonatorSurface | None = None
        if period is None:
            period = 0.0 if settings.internal_model_auto else settings.internal_model_period
        if period <= 0:
            return None
        try:
            design, self.resonator_surface = design_internal_model(
                self.model,
                settings.rho,
                settings.smc_poles,
                period,
                settings.internal_model_damping,
                settings.internal_model_weight,
            )
        except ValueError as exc:
            raise ConfigError(settings.source, "internal_model", str(exc)) from None
        return Resonator(design)

    @staticmethod
    def _make_reference_estimator(
        settings: AutopilotSettings,
    ) -> CageReferenceEstimator | CagePredictor:
        """The cage reference (``cage.estimator``): the predictor, or the latest sample extrapolated."""
        if settings.cage_estimator == "predictor":
            return CagePredictor(
                measured=settings.cage_measured,
                depth_noise=settings.cage_depth_noise,
                accel_filter_tau=settings.accel_filter_tau,
                fit_dense=settings.mode == "mpc",
                preview_horizon=settings.mpc.horizon,
            )
        return CageReferenceEstimator(settings.accel_filter_tau)

    def _make_estimator(self, settings: AutopilotSettings) -> DivingEstimator | None:
        if not settings.uses_estimator:
            return None
        index = [DISTURBANCE_NAMES.index(n) for n in settings.disturbances]
        return DivingEstimator(
            self.model,
            settings.measured_states,
            settings.disturbances,
            settings.noise_std,
            settings.process_noise,
            [settings.disturbance_walk[i] for i in index],
            [settings.disturbance_limit[i] for i in index],
            settings.source,
        )

    # -- configuration ---------------------------------------------------------------
    @property
    def plane_limit(self) -> float:
        """Command limit in use, rad: the settings' limit, never above the vehicle's."""
        limit = self.settings.plane_limit
        return self.model.plane_limit if limit is None else min(limit, self.model.plane_limit)

    @property
    def mode(self) -> str:
        """Active law: ``"lq_servo"``, ``"smc"`` or ``"mpc"``."""
        return self.settings.mode

    def _make_reference_model(self) -> FeasibleReference:
        s = self.settings
        return FeasibleReference(
            self.model,
            s.ff_bandwidth,
            s.ff_damping,
            s.ff_tracking_rho,
            s.ff_plane_share * self.plane_limit,
            s.ff_plane_share * self.model.plane_rate_limit,
        )

    def apply_settings(self, settings: AutopilotSettings) -> None:
        """Change settings while running; a mode change is bumpless (see :meth:`set_mode`)."""
        old = self.settings
        redesign = (settings.rho, settings.smc_poles) != (old.rho, old.smc_poles)
        if redesign:
            self.lq = design_lq(self.model, settings.rho)
            self.smc = design_smc(self.model, settings.smc_poles, settings.source)
        self.settings = settings.with_changes(mode=old.mode)
        keep_model = self.reference_model
        self.reference_model = self._make_reference_model()
        if keep_model.initialized:
            self.reference_model.reset(keep_model.state, keep_model.plane)
        if (settings.authority_governor == "off") != (old.authority_governor == "off"):
            self.governor = AuthorityGovernor() if settings.authority_governor != "off" else None
        if self.governor is not None:
            self.reference_model.budget = self.governor.budget
        if any(
            getattr(settings, k) != getattr(old, k)
            for k in ("cage_estimator", "cage_measured", "cage_depth_noise")
        ):
            self.reference_estimator = self._make_reference_estimator(
                settings
            )  # samples start afresh
        self.reference_estimator.accel_filter_tau = settings.accel_filter_tau
        estimation = (
            "measured_states",
            "disturbances",
            "noise_std",
            "process_noise",
            "disturbance_walk",
            "disturbance_limit",
        )
        if any(getattr(settings, k) != getattr(old, k) for k in estimation):
            self.estimator = self._make_estimator(settings)  # re-initialized at the next step
        if settings.internal_model_auto != old.internal_model_auto:
            self.period_estimator = (
                HeavePeriodEstimator() if settings.internal_model_auto else None
            )
        internal = (
            "internal_model_period",
            "internal_model_auto",
            "internal_model_damping",
            "internal_model_weight",
            "rho",
            "smc_poles",
        )
        if any(getattr(settings, k) != getattr(old, k) for k in internal):
            period = self.heave_period if settings.internal_model_auto else None
            self._replace_resonator(self._make_resonator(settings, period))
        if settings.mpc != old.mpc or settings.plane_limit != old.plane_limit:
            self.planners = []  # rebuilt at the next mpc step
            self.plane_gain = None
            if isinstance(self.reference_estimator, CagePredictor):
                self.reference_estimator.preview_horizon = settings.mpc.horizon
        if settings.mode != old.mode:
            self.set_mode(settings.mode)

    @property
    def heave_period(self) -> float | None:
        """s, the heave period estimated from the cage (``internal_model_auto``; None before one)."""
        return None if self.period_estimator is None else self.period_estimator.period

    @property
    def internal_model_level(self) -> np.ndarray:
        """λ, the share of the internal-model law in the command (0 without resonator)."""
        return self.engagement.level if self.resonator is not None else np.zeros(())

    def _replace_resonator(self, resonator: Resonator | None, keep_state: bool = False) -> None:
        """Swap the resonator (new period or settings); ξ restarts from 0 (or is kept,
        ``keep_state``) and, when the internal model was in use, the law's jump fades out
        like a mode switch."""
        old = self.resonator
        if old is not None and np.any(self.engagement.level > 0) and self.last_plane is not None:
            self._pending_switch = True
        if resonator is None:
            self.engagement.reset()
        elif keep_state and old is not None:
            resonator.state = old.state
        else:
            self._resonator_input = None
        self.resonator = resonator

    def _retune_to_estimate(self) -> None:
        """With ``internal_model_auto``: follow the estimated heave period."""
        period = self.heave_period
        current = None if self.resonator is None else self.resonator.design.period
        if period is None:
            return  # not periodic (yet): the engagement fades λ out, the resonator stays built
        if current is None or abs(period - current) > PERIOD_RETUNE_TOLERANCE * current:
            keep = current is not None and abs(period - current) < PERIOD_KEEP_STATE * current
            self._replace_resonator(self._make_resonator(self.settings, period), keep_state=keep)

    def set_mode(self, mode: str) -> None:
        """Switch law; the jump between the laws fades out over ``switch_blend_time``."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
        if mode == self.settings.mode:
            return
        self.settings = self.settings.with_changes(mode=mode)
        self._pending_switch = True
        if mode == "mpc" and isinstance(self.reference_estimator, CagePredictor):
            self.reference_estimator.fit_dense = True  # the preview needs a model of the cage

    def reset(
        self,
        plane: np.ndarray | float | None = None,
        keep_disturbance: bool = True,
        keep_estimate: bool = False,
    ) -> None:
        """Forget the past: the next step re-initializes the reference model and the estimator.

        ``plane`` (rad) is the plane angle the vehicle holds now (e.g. a failsafe angle):
        the next command starts from it, within one rate-limit step.
        ``keep_disturbance``: the estimator keeps d̂ (see :meth:`DivingEstimator.reset`).
        ``keep_estimate``: the estimator keeps its whole state and predicts over the gap with
        ``plane`` (an input outage or a cage re-capture: re-initializing the unmeasured heave
        rate as ż = 0 would throw away what the vehicle is doing, metres after a 1 s outage).
        """
        if getattr(self, "estimator", None) is not None and not keep_estimate:
            self.estimator.reset(keep_disturbance=keep_disturbance)
        self.last_stamp_ns: int | None = None
        self.last_plane: np.ndarray | None = (
            None if plane is None else np.asarray(plane, dtype=float)
        )
        self.reference_model.initialized = False
        self._capture_origin: tuple[int, np.ndarray, np.ndarray] | None = None
        self._now_ns = 0
        self._blend_offset = np.zeros(())
        self._blend_remaining = 0.0
        self._pending_switch = False
        self._last_law_output = np.zeros(())
        if getattr(self, "resonator", None) is not None:
            self.resonator.reset()
        self.engagement.reset()
        if getattr(self, "governor", None) is not None:
            self.governor.reset()
            self.reference_model.budget = self.governor.budget
        self._resonator_input: tuple[np.ndarray, np.ndarray] | None = None
        for planner in getattr(self, "planners", []):
            planner.reset()
        if getattr(self, "plane_gain", None) is not None:
            self.plane_gain.reset()

    # -- inputs ----------------------------------------------------------------------
    def update_reference(
        self,
        stamp_ns: int,
        depth: np.ndarray | float,
        rate: np.ndarray | float,
        received_ns: int | None = None,
    ) -> bool:
        """Take a cage sample (depth m, heave rate m/s, stamped ns at its measurement).

        ``received_ns``: its arrival time, ns (the predictor's latency figure; optional).
        With ``cage.estimator: predictor`` a late (out-of-order) sample is used too, and the heave
        rate may be NaN (not measured).  Returns True if the sample was used.
        """
        estimator = self.reference_estimator
        newest = estimator.stamp_ns
        if isinstance(estimator, CagePredictor):
            accepted = estimator.update(stamp_ns, depth, rate, received_ns)
        else:
            accepted = estimator.update(stamp_ns, depth, rate)
        if (
            accepted
            and (newest is None or stamp_ns > newest)
            and self.period_estimator is not None
        ):
            self.period_estimator.update(stamp_ns, float(np.mean(depth)))
        return accepted

    @property
    def has_reference(self) -> bool:
        """True once a cage sample arrived."""
        return self.reference_estimator.has_sample

    def compute(self, stamp_ns: int, state: np.ndarray) -> AutopilotOutput:
        """The plane command for the (estimated) vehicle state ``state`` at ``stamp_ns``.

        Parameters
        ----------
        stamp_ns : int
            Time of the state, ns; must increase from call to call.
        state : ndarray (..., 4)
            [q, θ, w, z] in NED/FRD, SI units.
        """
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            raise ValueError(
                f"stamp {stamp_ns} ns does not increase (last {self.last_stamp_ns} ns)"
            )
        step_ns = (
            self.nominal_step_ns if self.last_stamp_ns is None else stamp_ns - self.last_stamp_ns
        )
        self._now_ns = int(stamp_ns)
        step = step_ns * 1e-9
        state = np.asarray(state, dtype=float)
        measured_depth = state[
            ..., State.Z
        ]  # unbiased, unlike x̂ under model error: the resonator's input
        batch = state.shape[:-1]
        previous = np.zeros(batch) if self.last_plane is None else self.last_plane
        disturbance = None
        if self.estimator is not None:
            estimate = self.estimator.step(stamp_ns, state, previous)
            state = estimate[..., :4]
            disturbance = estimate[..., 4:]
        reference = self.reference_estimator.at(stamp_ns, self.settings.depth_offset)
        trim_state, trim_plane = np.zeros(()), np.zeros(())
        if disturbance is not None and disturbance.shape[-1]:
            trim_state, trim_plane = self.estimator.trim_for(disturbance)
            ref_state, ref_rate, plane_ff, tracked_depth = self._reference_trajectory(
                state - trim_state, reference, previous - trim_plane, step_ns
            )
            ref_state = ref_state + trim_state
            plane_ff = plane_ff + trim_plane
            ref_rate = ref_rate - einsum(
                "...j,ij->...i", disturbance, self.estimator.e
            )  # SMC: sᵀ(A·x̂ + E·d̂) − sᵀẋ_ref
        else:
            ref_state, ref_rate, plane_ff, tracked_depth = self._reference_trajectory(
                state, reference, previous, step_ns
            )

        if self.period_estimator is not None:
            self._retune_to_estimate()
        resonator = self.resonator
        use_resonator = False
        if resonator is not None:
            level = self.engagement.level
            use_resonator = bool(np.any(level > 0))
            depth = measured_depth if "z" in self.settings.measured_states else state[..., State.Z]
            depth_error = depth - tracked_depth
            if self._resonator_input is not None:
                error, frozen = self._resonator_input
                resonator.advance(
                    error, step_ns, frozen | (level <= 0), RESONATOR_PLANE_SHARE * self.plane_limit
                )
                if not use_resonator:
                    resonator.reset()
        # only the active law: at a switch the previous one is ``_last_law_output``
        if self.settings.mode == "lq_servo":
            law = lq_servo_law(state, ref_state, plane_ff, self.lq.gain)
            if use_resonator:
                augmented = (
                    lq_servo_law(state, ref_state, plane_ff, resonator.design.state_gain)
                    - resonator.feedback()
                )
        elif self.settings.mode == "mpc":
            use_resonator = False
            law = self._mpc_law(
                stamp_ns,
                state,
                previous,
                reference,
                trim_state,
                trim_plane,
                lq_servo_law(state, ref_state, plane_ff, self.lq.gain),
                disturbance,
                step,
            )
        else:
            law = smc_law(
                state,
                ref_state,
                ref_rate,
                self.smc,
                self.model.A,
                self.settings.smc_eta,
                self.settings.smc_boundary_layer,
            )
            if use_resonator:
                extra = resonator.sliding_terms(self.resonator_surface, depth_error)
                augmented = smc_law(
                    state,
                    ref_state,
                    ref_rate,
                    self.resonator_surface,
                    self.model.A,
                    self.settings.smc_eta,
                    self.settings.smc_boundary_layer,
                    extra,
                )
        if use_resonator:
            law = law + level * (augmented - law)
        if self._pending_switch and self.settings.mode == "mpc":
            self._pending_switch = (
                False  # the plan starts from the applied plane: bumpless as it is
            )
            self._blend_remaining = 0.0
        if self._pending_switch:
            self._blend_offset = self._last_law_output - law
            self._blend_remaining = self.settings.switch_blend_time
            self._pending_switch = False
        if self._blend_remaining > 0.0:
            law = law + self._blend_offset * (
                self._blend_remaining / self.settings.switch_blend_time
            )
            self._blend_remaining = max(0.0, self._blend_remaining - step)
        self._last_law_output = law
        plane = limit_plane(law, previous, self.plane_limit, self.model.plane_rate_limit, step)
        self.last_plane = plane
        self.last_stamp_ns = int(stamp_ns)
        at_limit = np.abs(plane) >= self.plane_limit * (1 - 1e-9)
        saturated = (np.abs(plane - law) > 1e-9) | at_limit
        governed = False
        if (
            self.governor is not None
        ):  # in LQ mode with "smc" it only recovers (bumpless after a switch)
            acting = self.settings.authority_governor == "always" or self.settings.mode == "smc"
            self.reference_model.budget = self.governor.update(at_limit & acting, step)
            governed = self.governor.active
        if resonator is not None:  # e_z held over the next step; frozen while the plane is limited
            self._resonator_input = (depth_error, saturated)
            wanted = not self.settings.internal_model_auto or self.heave_period is not None
            # the internal model wants the cage itself: not while the governor holds the reference back
            self.engagement.update(wanted & ~np.asarray(governed), saturated, step)
        return AutopilotOutput(
            plane,
            law,
            reference,
            ref_state,
            sliding_variable(state, ref_state, self.smc.surface),
            saturated,
            state,
            disturbance,
        )

    # -- mode: mpc ---------------------------------------------------------------------
    def planners_for(self, count: int) -> list[PlanePlanner]:
        """One :class:`PlanePlanner` per vehicle of the batch (built once, kept across steps)."""
        if len(self.planners) != count:
            step = self.nominal_step_ns * 1e-9
            self.planners = [
                PlanePlanner(
                    self.model,
                    step,
                    self.plane_limit,
                    self.model.plane_rate_limit,
                    self.settings.mpc,
                )
                for _ in range(count)
            ]
        return self.planners

    def _preview(self, stamp_ns: int, times: np.ndarray, reference: ReferenceSignal) -> np.ndarray:
        """m, the depth reference at ``stamp_ns`` + ``times`` (s): the predictor's model ahead
        (never the future truth), anchored on the current ``reference``, captured like the laws'."""
        estimator = self.reference_estimator
        offset = self.settings.depth_offset
        if (
            isinstance(estimator, CagePredictor)
            and estimator.model is not None
            and not estimator.holding
        ):
            depths = estimator.predict(
                stamp_ns, np.concatenate(([0.0], times)), limit=times[-1] + 1.0
            )[0]
            ahead, now = depths[1:], depths[0]
            depth = (
                ahead
                + offset
                + (np.asarray(reference.depth)[..., None] - offset - now)
                * np.exp(-times / PREVIEW_ANCHOR_TIME)
            )
        else:
            depth = np.asarray(reference.depth)[..., None] + np.asarray(reference.rate)[
                ..., None
            ] * np.minimum(times, PREVIEW_EXTRAPOLATION)
        return self._captured_depth(depth, times)

    def _captured_depth(self, depth: np.ndarray, ahead: np.ndarray) -> np.ndarray:
        """The capture blend of :meth:`_captured` applied to depths ``ahead`` s from now (…, N)."""
        duration = self.settings.capture_time
        if duration <= 0 or self._capture_origin is None:
            return depth
        start_ns, depth0, rate0 = self._capture_origin
        elapsed = (self._now_ns - start_ns) * 1e-9 + ahead
        tau = np.minimum(elapsed / duration, 1.0)
        decay = self.CAPTURE_RATE_DECAY
        origin = np.asarray(depth0)[..., None] + np.asarray(rate0)[..., None] * decay * (
            1.0 - np.exp(-elapsed / decay)
        )
        blend = smoothstep(tau)
        return origin + blend * (depth - origin)

    def _mpc_law(
        self,
        stamp_ns: int,
        state: np.ndarray,
        previous: np.ndarray,
        reference: ReferenceSignal,
        trim_state: np.ndarray,
        trim_plane: np.ndarray,
        lq_fallback: np.ndarray,
        disturbance: np.ndarray | None = None,
        step: float = 0.0,
    ) -> np.ndarray:
        """δ of ``mode: mpc`` for every vehicle; the LQ servo's where no plan gives one.

        With estimated disturbances and ``mpc.gain_time`` > 0 the plan uses the plane gain and
        the trim of :class:`~auv_controllers.mpc.PlaneGainEstimator` instead of the current trim.
        """
        batch = state.shape[:-1]
        gain = np.ones(batch)
        if disturbance is not None and disturbance.shape[-1] and self.settings.mpc.gain_time > 0:
            if self.plane_gain is None:
                self.plane_gain = PlaneGainEstimator(
                    lambda d: self.estimator.trim_for(d),
                    self.settings.mpc.gain_time,
                    self.plane_limit,
                )
            gain, trim_state, trim_plane = self.plane_gain.update(
                np.broadcast_to(previous, batch), disturbance, step
            )
        deviation = np.broadcast_to(state - trim_state, state.shape).reshape(-1, 4)
        count = deviation.shape[0]
        planners = self.planners_for(count)
        preview = self._preview(stamp_ns, planners[0].knot_times, reference)
        preview = np.broadcast_to(preview, batch + preview.shape[-1:]).reshape(count, -1)
        previous = np.broadcast_to(previous, batch).reshape(-1)
        trim = np.broadcast_to(trim_plane, batch).reshape(-1)
        gains = np.broadcast_to(gain, batch).reshape(-1)
        fallback = np.broadcast_to(lq_fallback, batch).reshape(-1)
        law = np.empty(count)
        for i, planner in enumerate(planners):
            move = planner.solve(
                stamp_ns,
                deviation[i],
                float(previous[i]),
                float(trim[i]),
                preview[i],
                float(gains[i]),
            )
            law[i] = fallback[i] if move is None else move
        return law.reshape(batch) if batch else law[0]

    def mpc_figures(self) -> dict[str, float | int]:
        """The MPC's solve times (ms: median and p99 over the recent solves of all vehicles) and
        counters (solves, failures, fallbacks to the last plan and to the LQ servo); empty before
        the first ``mpc`` step."""
        if not self.planners:
            return {}
        if len(self.planners) == 1:
            return self.planners[0].figures()
        times = np.concatenate([np.asarray(p.solve_times) for p in self.planners]) * 1e3
        figures: dict[str, float | int] = {
            "mpc_solve_ms_median": round(float(np.median(times)), 4),
            "mpc_solve_ms_p99": round(float(np.percentile(times, 99)), 4),
        }
        each = [p.figures() for p in self.planners]
        for key in each[0]:
            if key not in figures:  # the counters: summed over the vehicles
                figures[key] = int(sum(f[key] for f in each))
        return figures

    CAPTURE_RATE_DECAY = 1.5
    """s, time constant with which the vehicle's own depth rate at engagement fades out of the capture."""

    def _captured(self, reference: ReferenceSignal) -> ReferenceSignal:
        """The reference blended in from the vehicle's motion at engagement over ``capture_time``.

        The origin continues the vehicle's depth z₀ and depth rate ż₀ at engagement, the
        rate fading with :data:`CAPTURE_RATE_DECAY`: z_o = z₀ + ż₀·T_d·(1 − e^(−Δ/T_d)).
        The reference is z_c = z_o + s(τ)·(z_r − z_o), τ = Δ/T, s the quintic smoothstep
        10τ³ − 15τ⁴ + 6τ⁵ (zero slope and curvature at both ends), with exact first and
        second derivatives.  So the inverse starts from what the vehicle is doing (no jump
        onto a moving cage, no reversal of a vehicle already moving) and is the cage after T.
        """
        duration = self.settings.capture_time
        if duration <= 0 or self._capture_origin is None:
            return reference
        start_ns, depth0, rate0 = self._capture_origin
        elapsed = (self._now_ns - start_ns) * 1e-9
        tau = elapsed / duration
        if tau >= 1.0:
            self._capture_origin = None
            return reference
        decay = self.CAPTURE_RATE_DECAY
        fade = np.exp(-elapsed / decay)
        origin = depth0 + rate0 * decay * (1.0 - fade)
        origin_rate = rate0 * fade
        origin_accel = -rate0 * fade / decay
        blend = smoothstep(tau)
        blend_rate = 30 * tau**2 * (1 - tau) ** 2 / duration
        blend_accel = 60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2
        gap = reference.depth - origin
        gap_rate = reference.rate - origin_rate
        gap_accel = reference.acceleration - origin_accel
        return ReferenceSignal(
            origin + blend * gap,
            origin_rate + blend * gap_rate + blend_rate * gap,
            origin_accel + blend * gap_accel + 2 * blend_rate * gap_rate + blend_accel * gap,
        )

    def _reference_trajectory(
        self, state: np.ndarray, reference: ReferenceSignal, previous: np.ndarray, step_ns: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x_ref, ẋ_ref, δ_ff for this step and the depth they lead to (the cage, captured)."""
        if not self.settings.feedforward:
            ref_state = np.zeros(state.shape)
            ref_state[..., State.Z] = reference.depth
            ref_rate = np.zeros(state.shape)
            ref_rate[..., State.Z] = reference.rate
            return ref_state, ref_rate, np.zeros(state.shape[:-1]), reference.depth
        model = self.reference_model
        if not model.initialized:
            model.reset(state, previous)
            self._capture_origin = (
                self._now_ns,
                np.array(state[..., State.Z], dtype=float),
                np.asarray(einsum("...j,j->...", state, self.model.A[State.Z]), dtype=float),
            )
            step_ns = 0
        captured = self._captured(reference)
        ref_state, plane_ff = model.step(captured, step_ns)
        ref_rate = (
            einsum("...j,ij->...i", ref_state, self.model.A) + self.model.B * plane_ff[..., None]
        )
        return ref_state, ref_rate, plane_ff, captured.depth
