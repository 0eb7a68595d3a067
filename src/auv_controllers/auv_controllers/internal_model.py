"""Internal model of the cage's heave: a resonator on the depth error at the heave frequency.

With the feedforward on, what is left of the depth error under model error is the
inverse's mistake, periodic at the cage's heave frequency ω.  By the internal-model
principle a feedback loop that contains a model of that signal, ξ̇ = A_r·ξ + b_r·e_z with

    A_r = [[0, 1], [−ω², −2ζ_r·ω]],   b_r = [0, 1],   e_z = z_measured − z_cage,

drives the error at ω to (nearly: ζ_r > 0 bounds the gain to keep the loop robust to a
wrong ω) zero for any truth the loop keeps stable.

* LQ servo: the gain comes from ``control.lqr`` on the plant augmented with the resonator,
  J = ∫ (z_e² + q_r·ω⁴·ξ₁² + q_r·ω²·ξ₂² + ρ·δ²) dt (ξ₁ ~ e/ω², ξ₂ ~ e/ω: both weighed
  like a depth error); the law uses K_x in place of G and adds −K_ξ·ξ.
* SMC: the sliding variable gains a resonator term, σ = s_xᵀ(x − x_ref) + s_rᵀ·ξ, the surface
  of the augmented system (:func:`design_resonator_surface`); the equivalent control cancels
  the derivative of the resonator term too.

ξ is integrated exactly (zero-order hold of e_z over the step, ``scipy.linalg.expm``) and
frozen while the plane is at a limit (conditional integration: no wind-up).  e_z is the
*measured* depth against the (captured) cage, not x̂ against the feasible reference: under
model error the Kalman filter's ẑ carries a bias at ω (it trusts the model), and the
reference chain's own lag is part of the error to remove (the residual either way:
docs/vehicle.md).

:class:`Engagement` fades the internal-model law in and out per run and drops it while
the plane saturates; the period can be estimated online
(:mod:`auv_controllers.heave_period`).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from auv_controllers.design import depth_output
from auv_controllers.reference import zoh
from auv_dynamics.einsum import einsum
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import State


@dataclass(frozen=True)
class ResonatorDesign:
    """The resonator and the gains acting on it.

    Attributes
    ----------
    period : float
        s, 2π/ω: the cage heave period the resonator is tuned to.
    damping : float
        ζ_r of the resonator (0 < ζ_r ≪ 1).
    weight : float
        q_r of the LQ cost on the resonator state.
    matrix : ndarray (2, 2)
        A_r.
    state_gain : ndarray (4,)
        K_x of the augmented LQ design (replaces the paper's G while the resonator is on).
    resonator_gain : ndarray (2,)
        K_ξ, rad per resonator unit.
    closed_loop_poles : ndarray
        Of the augmented LQ loop.
    """

    period: float
    damping: float
    weight: float
    matrix: np.ndarray
    state_gain: np.ndarray
    resonator_gain: np.ndarray
    closed_loop_poles: np.ndarray

    @property
    def frequency(self) -> float:
        """ω, rad/s."""
        return 2.0 * np.pi / self.period


def resonator_matrix(period: float, damping: float) -> np.ndarray:
    """A_r for ω = 2π/period."""
    omega = 2.0 * np.pi / period
    return np.array([[0.0, 1.0], [-(omega**2), -2.0 * damping * omega]])


def design_resonator(
    model: VehicleModel, rho: float, period: float, damping: float, weight: float
) -> ResonatorDesign:
    """LQ design of the plant augmented with the resonator (``control.lqr``)."""
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"internal model period must be > 0 s, got {period}")
    if not 0 < damping < 1:
        raise ValueError(f"internal model damping must be in (0, 1), got {damping}")
    if not weight > 0:
        raise ValueError(f"internal model weight must be > 0, got {weight}")
    a_r = resonator_matrix(period, damping)
    c = depth_output()
    a, b_vector = augmented_system(model, a_r)
    b = b_vector[:, None]
    q = np.zeros((6, 6))
    q[:4, :4] = np.outer(c, c)
    omega = 2.0 * np.pi / period
    q[4, 4] = weight * omega**4  # ξ₁ ~ e/ω²: weigh both resonator states like a depth error
    q[5, 5] = weight * omega**2
    gain, _, poles = control.lqr(a, b, q, np.array([[rho]]))
    gain = np.asarray(gain, float)[0]
    return ResonatorDesign(
        float(period), float(damping), float(weight), a_r, gain[:4], gain[4:], np.asarray(poles)
    )


RESONATOR_INPUT = np.array([0.0, 1.0])
"""b_r: the depth error drives ξ̇₂."""

SURFACE_POLE_SCALE = 0.5
"""The SMC surface's two resonator poles are SURFACE_POLE_SCALE·ω·(−1 ± j)/√2: slower than
the resonator itself, so the surface does not spend the plane-rate budget on it (tuned over
the ±20 % corners of tests/test_vehicle_profile.py: 0.35–0.5 best, 2 limits the rate
half the time, 4 is unstable)."""


@dataclass(frozen=True)
class ResonatorSurface:
    """Sliding surface of the plant augmented with the resonator.

    σ = s_xᵀ(x − x_ref) + s_rᵀ·ξ (``surface`` = s_x, ``surface_input_gain`` = s_xᵀB, the
    attributes :func:`~auv_controllers.laws.smc_law` reads), from ``control.place`` on the 6-state augmented system
    with the SMC's four poles (one at 0) and two more, :data:`SURFACE_POLE_SCALE`·ω·(−1 ± j)/√2
    (the resonator's modes damped at ζ = 0.71 on the surface).
    """

    surface: np.ndarray
    resonator_surface: np.ndarray
    surface_input_gain: float
    closed_loop_poles: np.ndarray


def augmented_system(model: VehicleModel, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A_aug, B_aug) of [x, ξ]: ẋ = A x + B δ, ξ̇ = A_r ξ + b_r·z."""
    a = np.zeros((6, 6))
    a[:4, :4] = model.A
    a[4:, 4:] = matrix
    a[5, :4] = depth_output()  # ξ̇₂ = −ω²ξ₁ − 2ζωξ₂ + e_z
    b = np.zeros(6)
    b[:4] = model.B
    return a, b


def design_resonator_surface(
    model: VehicleModel, smc_poles, period: float, damping: float
) -> ResonatorSurface:
    """The augmented sliding surface (raises ValueError if placement fails or s_xᵀB ≈ 0)."""
    a, b = augmented_system(model, resonator_matrix(period, damping))
    omega = 2.0 * np.pi / period
    extra = SURFACE_POLE_SCALE * omega * np.array([-1 + 1j, -1 - 1j]) / np.sqrt(2.0)
    poles = np.concatenate([np.asarray(smc_poles, complex), extra])
    gain = np.asarray(control.place(a, b[:, None], poles), float)[0]
    closed = a - np.outer(b, gain)
    values, left = np.linalg.eig(closed.T)
    surface = np.real(left[:, int(np.argmin(np.abs(values)))])
    surface = surface / np.linalg.norm(surface)
    if surface[State.W] < 0:
        surface = -surface
    s_b = float(surface[:4] @ model.B)
    if abs(s_b) < 1e-9:
        raise ValueError(f"internal model surface: s'B = {s_b:.3g}, the plane cannot move sigma")
    return ResonatorSurface(surface[:4], surface[4:], s_b, np.linalg.eigvals(closed))


def design_internal_model(
    model: VehicleModel, rho: float, smc_poles, period: float, damping: float, weight: float
) -> tuple[ResonatorDesign, ResonatorSurface]:
    """The LQ design and the SMC surface together (what the autopilot builds; raises ValueError)."""
    try:
        return (
            design_resonator(model, rho, period, damping, weight),
            design_resonator_surface(model, smc_poles, period, damping),
        )
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"internal model design failed: {exc}") from None


class Resonator:
    """ξ of one vehicle or a batch, advanced by the depth error held over each step."""

    def __init__(self, design: ResonatorDesign) -> None:
        self.design = design
        self.state = np.zeros(2)

    def reset(self) -> None:
        """ξ = 0 (engagement, recovery from a failsafe)."""
        self.state = np.zeros(2)

    def advance(
        self,
        depth_error: np.ndarray,
        step_ns: int,
        frozen: np.ndarray | bool,
        plane_cap: float = np.inf,
    ) -> None:
        """ξ ← Φ_r·ξ + Γ_r·e_z over ``step_ns``; runs where ``frozen`` keep their ξ.

        ``plane_cap`` (rad): ξ is scaled back so that |K_ξ·ξ| never exceeds it (a resonator
        that cannot be obeyed, e.g. a cage motion beyond the plane's authority, must not
        store energy the loop then pays for).
        """
        phi, gamma = zoh(self.design.matrix, RESONATOR_INPUT, step_ns)
        error = np.asarray(depth_error, float)
        new = (
            einsum("...j,ij->...i", np.broadcast_to(self.state, error.shape + (2,)), phi)
            + gamma * error[..., None]
        )
        new = np.where(np.asarray(frozen)[..., None], np.broadcast_to(self.state, new.shape), new)
        if np.isfinite(plane_cap):
            action = np.abs(einsum("...j,j->...", new, self.design.resonator_gain))
            scale = np.minimum(1.0, plane_cap / np.maximum(action, 1e-300))
            new = new * scale[..., None]
        self.state = new

    def feedback(self) -> np.ndarray:
        """K_ξ·ξ, rad (batch shape)."""
        return einsum("...j,j->...", self.state, self.design.resonator_gain)

    def sliding_terms(
        self, surface: ResonatorSurface, depth_error: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(s_rᵀ·ξ, s_rᵀ·ξ̇) with ξ̇ = A_r·ξ + b_r·e_z: the resonator's part of σ and σ̇."""
        s_r = surface.resonator_surface
        sigma = einsum("...j,j->...", self.state, s_r)
        rate = einsum("...j,j->...", self.state, s_r @ self.design.matrix) + s_r[1] * np.asarray(
            depth_error
        )
        return sigma, rate


ENGAGE_TIME = 10.0
"""s, the internal-model law fades in over this time (engagement, a new period estimate)."""
DISENGAGE_TIME = 2.0
"""s, and fades out over this time (the plane saturating, the cage no longer periodic)."""
SATURATION_TIME_CONSTANT = 10.0
"""s, time constant of the saturated-time average the authority check reads."""
SATURATION_LIMIT = 0.25
"""The internal model is dropped when the plane was limited more than this share of the recent time."""
DISENGAGED_HOLD = 120.0
"""s, how long a run whose internal model was dropped for saturation first stays without it;
every further drop doubles the hold (a cage persistently beyond the plane's authority is not
retried every two minutes: each retry costs a burst of error), up to :data:`MAX_HOLD`."""
MAX_HOLD = 3600.0
"""s, the longest hold."""
ENGAGE_SATURATION = 0.05
"""The internal model (re-)engages only while the plane was limited less than this share of
the recent time: a cage the vehicle cannot follow with the plain law is not worth a retry."""
FORGIVE_TIME = 300.0
"""s fully engaged without a drop after which the hold starts again from DISENGAGED_HOLD."""


class Engagement:
    """How much of the internal-model law each run uses, λ ∈ [0, 1], and the authority check.

    δ = δ_plain + λ·(δ_im − δ_plain): λ ramps towards 1 over :data:`ENGAGE_TIME` while the
    internal model is wanted, towards 0 over :data:`DISENGAGE_TIME` otherwise, so switching
    it on or off never jumps the plane.  A cage beyond the plane's authority (the true
    vehicle cannot follow it) is where the augmented loop's stiffer gain limit-cycles: when
    the plane was limited more than :data:`SATURATION_LIMIT` of the recent time
    (exponential average, :data:`SATURATION_TIME_CONSTANT`), the run drops the internal
    model for :data:`DISENGAGED_HOLD` and then tries again (each further drop doubling the hold)
    once the plane has had a margin again (saturated less than :data:`ENGAGE_SATURATION`,
    which also holds for the first engagement).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """λ = 0, no saturation history, no hold (engagement, recovery from a failsafe)."""
        self.level = np.zeros(())
        self.saturation = np.zeros(())
        self.hold = np.zeros(())
        self.next_hold = np.full((), DISENGAGED_HOLD)
        self.engaged_time = np.zeros(())
        self.dropped = 0
        """Times a run dropped the internal model for saturation (summed over the batch)."""

    def update(self, wanted: bool | np.ndarray, saturated: np.ndarray, step: float) -> np.ndarray:
        """Advance by ``step`` s after a step whose plane was ``saturated``; returns λ for the next step."""
        saturated = np.asarray(saturated, dtype=float)
        engaged = self.level > 0
        weight = min(1.0, step / SATURATION_TIME_CONSTANT)
        self.saturation = self.saturation + weight * (saturated - self.saturation)
        overloaded = engaged & (self.saturation > SATURATION_LIMIT) & (self.hold <= 0)
        self.dropped += int(np.count_nonzero(overloaded))
        self.hold = np.where(overloaded, self.next_hold, np.maximum(self.hold - step, 0.0))
        self.engaged_time = np.where(self.level >= 1.0, self.engaged_time + step, 0.0)
        self.next_hold = np.where(
            overloaded,
            np.minimum(2.0 * self.next_hold, MAX_HOLD),
            np.where(self.engaged_time >= FORGIVE_TIME, DISENGAGED_HOLD, self.next_hold),
        )
        target = wanted & (self.hold <= 0) & (engaged | (self.saturation < ENGAGE_SATURATION))
        rise = np.minimum(self.level + step / ENGAGE_TIME, 1.0)
        fall = np.maximum(self.level - step / DISENGAGE_TIME, 0.0)
        self.level = np.where(target, rise, fall)
        return self.level
