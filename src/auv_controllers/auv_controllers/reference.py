"""From cage samples to the state trajectory the vehicle should follow.

Two parts, both pure and vectorised over a leading batch axis:

* :class:`CageReferenceEstimator` turns timestamped cage samples (depth, heave rate:
  what a real cage's sensors give) into z_r, ż_r and an estimate of z̈_r (the slope of a
  local fit of the heave rate), extrapolated to the time of the vehicle's odometry.
* :class:`ReferenceModel` is a copy of the diving model driven by a plane angle δ_i
  chosen so that its depth follows z_r (input–output inversion: the δ → z path has
  relative degree 2 and stable zeros at −6.1 and −12.7 rad/s, so the internal dynamics
  stay bounded).  It is not limited: (x_i, δ_i) is the exact inverse of the reference.
* :class:`FeasibleReference` is a second copy of the model that follows (x_i, δ_i) with
  δ_m = δ_i + K_m·(x_i − x_m), K_m a slow LQR gain, δ_m limited in angle and rate.  So
  (x_m, δ_m) is a trajectory the vehicle can fly: equal to the exact inverse when that
  is feasible, the best this saturated tracker gets when it is not (a 2 m, 8 s heave
  needs 0.58 rad).  The feedback laws track (x_m, δ_m), so the plane never winds up.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import control
import numpy as np
from scipy.linalg import expm

from auv_dynamics.actuator import limit_plane
from auv_dynamics.einsum import einsum
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import State


@dataclass
class ReferenceSignal:
    """Depth reference and its first two derivatives (m, m/s, m/s²), each of batch shape."""

    depth: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray


class HeldDepth:
    """The hold every cage estimator has: a fixed depth replaces the cage until the next sample."""

    held_depth: np.ndarray | None = None

    @property
    def holding(self) -> bool:
        """True while a held depth replaces the cage."""
        return self.held_depth is not None

    def hold(self, depth: np.ndarray | float) -> None:
        """Replace the reference by a fixed ``depth`` (m) until the next cage sample."""
        self.held_depth = np.asarray(depth, dtype=float)

    def held(self, depth_offset: float) -> ReferenceSignal:
        """The held depth (+ ``depth_offset`` m), at rest."""
        zero = np.zeros_like(self.held_depth)
        return ReferenceSignal(self.held_depth + depth_offset, zero, zero)


class CageReferenceEstimator(HeldDepth):
    """Holds the latest cage sample and estimates the cage's heave acceleration.

    The acceleration is the slope, at the newest sample, of a quadratic least-squares fit of
    the heave rate over the samples stamped within the last :data:`FIT_SPAN` ·
    ``accel_filter_tau`` (at least the last three). Unlike a first-order filter of the raw
    difference it has no lag on a smooth heave, and with the same τ it passes less rate noise
    (docs/cage.md "What it does"). When the fit has more than three samples its curvature (the
    jerk) extrapolates too, so a record delivered late keeps rate and acceleration current
    (held, the acceleration of a 100 ms-old sample of a 9 s heave is off by 7 % of its
    amplitude); three samples only interpolate, and their curvature is not used.

    Parameters
    ----------
    accel_filter_tau : float
        s, sets the span of the fit (:data:`FIT_SPAN` · τ); 0 uses the raw difference of the
        last two rates.
    max_extrapolation : float
        s, a sample older (or newer) than this is held, not extrapolated further.
    """

    FIT_SPAN = 4.0
    """The rate fit spans this many ``accel_filter_tau`` of stamps."""
    WEIGHT_CACHE = 64
    """Sample-age patterns whose fit weights are kept (a regular record needs one)."""

    def __init__(self, accel_filter_tau: float, max_extrapolation: float = 0.5) -> None:
        self.accel_filter_tau = float(accel_filter_tau)
        self.max_extrapolation = float(max_extrapolation)
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self.stamp_ns: int | None = None
        self.held_depth: np.ndarray | None = None
        self.depth = np.zeros(())
        self.rate = np.zeros(())
        self.acceleration = np.zeros(())
        self.jerk = np.zeros(())
        """m/s³, the fit's d²(rate)/dt² (0 with three samples or fewer)."""
        self._rates: deque[tuple[int, np.ndarray]] = deque()
        self._weights: dict[tuple[int, ...], tuple[float, ...]] = {}

    @property
    def has_sample(self) -> bool:
        """True once a cage sample arrived."""
        return self.stamp_ns is not None

    def update(self, stamp_ns: int, depth: np.ndarray | float, rate: np.ndarray | float) -> bool:
        """Take a cage sample stamped ``stamp_ns``; older or duplicate stamps are ignored.

        Returns True if the sample was used.
        """
        depth = np.asarray(depth, dtype=float)
        rate = np.asarray(rate, dtype=float)
        if self.stamp_ns is not None and stamp_ns <= self.stamp_ns:
            return False
        rates = self._rates
        rates.append((int(stamp_ns), rate))
        oldest = stamp_ns - self.FIT_SPAN * self.accel_filter_tau * 1e9
        while len(rates) > 3 and rates[0][0] < oldest:
            rates.popleft()
        self.acceleration, self.jerk = self._rate_derivatives()
        self.stamp_ns, self.depth, self.rate = int(stamp_ns), depth, rate
        self.held_depth = None
        return True

    def _rate_derivatives(self) -> tuple[np.ndarray, np.ndarray]:
        """m/s² and m/s³: d(rate)/dt and d²(rate)/dt² at the newest sample, from the rates held
        (see the class docstring)."""
        rates = self._rates
        newest_ns, newest = rates[-1]
        zero = np.zeros_like(newest)
        if len(rates) == 1:
            return zero, zero
        if len(rates) == 2 or self.accel_filter_tau == 0.0:
            before_ns, before = rates[-2]
            return (newest - before) / ((newest_ns - before_ns) * 1e-9), zero
        slope_weights, curvature_weights = self._fit_weights(
            tuple(stamp - newest_ns for stamp, _ in rates)
        )
        # one vehicle on plain floats (fast); summed in order, so a batch's run i is the single run
        values = [float(r) if newest.ndim == 0 else r for _, r in rates]
        slope, curvature = slope_weights[0] * values[0], curvature_weights[0] * values[0]
        for slope_weight, curvature_weight, value in zip(
            slope_weights[1:], curvature_weights[1:], values[1:]
        ):
            slope = slope + slope_weight * value
            curvature = curvature + curvature_weight * value
        jerk = np.asarray(2.0 * curvature) if len(rates) > 3 else zero
        return np.asarray(slope), jerk

    def _fit_weights(
        self, ages_ns: tuple[int, ...]
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The fit's slope and curvature (½·d²/dt²) at the newest sample are Σ weights·rate; the
        weights depend only on the samples' ages, so a regular record reuses them."""
        weights = self._weights.get(ages_ns)
        if weights is None:
            powers = np.vander(np.array(ages_ns) * 1e-9, 3, increasing=True)  # 1, τ, τ²
            rows = np.linalg.solve(
                powers.T @ powers, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
            )
            combined = powers @ rows
            weights = (
                tuple(float(w) for w in combined[:, 0]),
                tuple(float(w) for w in combined[:, 1]),
            )
            if len(self._weights) >= self.WEIGHT_CACHE:
                self._weights.clear()
            self._weights[ages_ns] = weights
        return weights

    def at(self, stamp_ns: int, depth_offset: float = 0.0) -> ReferenceSignal:
        """The reference at ``stamp_ns``: the last sample, extrapolated with rate, acceleration
        and jerk, forwards or backwards (at most ``max_extrapolation`` s either way).

        Backwards too: in real time the newest sample can be stamped after the odometry it
        serves (the cage's timer ran while the odometry was on its way), and taking it as it is
        would put the reference that much ahead of the vehicle's time."""
        if self.held_depth is not None:
            return self.held(depth_offset)
        if self.stamp_ns is None:
            raise RuntimeError("no cage sample yet")
        limit = self.max_extrapolation
        age = min(max((stamp_ns - self.stamp_ns) * 1e-9, -limit), limit)
        acceleration = self.acceleration + self.jerk * age
        rate = self.rate + (self.acceleration + 0.5 * self.jerk * age) * age
        depth = (
            self.depth
            + depth_offset
            + (self.rate + (0.5 * self.acceleration + self.jerk * age / 6.0) * age) * age
        )
        return ReferenceSignal(depth, rate, acceleration + 0.0 * depth)


def smoothstep(tau: float | np.ndarray) -> float | np.ndarray:
    """The quintic smoothstep s(τ) = τ³(10 − 15τ + 6τ²) of ``tau`` in [0, 1] (float or array):
    0 to 1 with zero first and second derivatives at both ends; the capture blend, the
    predictor's model blends and the Monte-Carlo kernel's capture terms all use this one."""
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


DISCRETIZATION_QUANTUM_NS = 10_000
"""Steps are rounded to 10 µs before discretizing, so real-time stamp jitter hits the cache
(a scipy expm per step would cost milliseconds; the rounding error is ≤ 5 µs per step).
Lockstep steps (multiples of 10 µs) are exact."""


def quantize_step(step_ns: int) -> int:
    """``step_ns`` rounded to :data:`DISCRETIZATION_QUANTUM_NS` (at least one quantum)."""
    return max(
        DISCRETIZATION_QUANTUM_NS,
        int(round(step_ns / DISCRETIZATION_QUANTUM_NS)) * DISCRETIZATION_QUANTUM_NS,
    )


@lru_cache(maxsize=2048)
def _zoh(a_bytes: bytes, b_bytes: bytes, n: int, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.frombuffer(a_bytes).reshape(n, n)
    b = np.frombuffer(b_bytes)
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a * step_ns * 1e-9
    block[:n, n] = b * step_ns * 1e-9
    phi = expm(block)
    return phi[:n, :n], phi[:n, n]


def zoh(a: np.ndarray, b: np.ndarray, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (A_d, b_d) of ẋ = A·x + b·u over ``step_ns`` (quantized, cached; do not modify).

    ``expm([[A, b], [0, 0]]·h)``, the matrix-exponential form of
    ``scipy.signal.cont2discrete(method='zoh')``; shared by the reference model, the
    estimator and the internal-model resonator.
    """
    a = np.ascontiguousarray(a, dtype=float)
    return _zoh(
        a.tobytes(),
        np.ascontiguousarray(b, dtype=float).tobytes(),
        a.shape[0],
        quantize_step(step_ns),
    )


def discretize(model: VehicleModel, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (Ad, Bd) of the nominal model for a step of ``step_ns`` (cached)."""
    return zoh(model.A, model.B, step_ns)


DISCRETE_MEMO_SIZE = 64
"""Steps a reference model keeps discretized before it starts its memo afresh."""


def _zoh_step(
    state: np.ndarray, plane: np.ndarray | float, ad: np.ndarray, bd: np.ndarray
) -> np.ndarray:
    """Ad·x + Bd·δ over leading batch axes (a new array; the sum in place, no (N, 4) temporary)."""
    out = einsum("...j,ij->...i", state, ad)
    out += bd * np.asarray(plane)[..., None]
    return out


class ReferenceModel:
    """The nominal diving model, driven so that its depth follows the reference.

    δ_m = (v − c·A²·x_m) / (c·A·B), with
    v = z̈_r + k_v·(ż_cmd − ż_m), ż_cmd = ż_r + sat(k_p·(z_r − z_m), ±max_depth_rate),
    k_p = ω/(2ζ), k_v = 2ζω (so that, unsaturated, e = z_r − z_m obeys
    ë + 2ζω ė + ω² e = 0), then δ_m is limited in angle and rate.

    Parameters
    ----------
    model : VehicleModel
        The design model.
    bandwidth, damping : float
        ω (rad/s) and ζ of the depth-error dynamics.
    plane_limit, plane_rate_limit : float
        Limits for δ_m (rad, rad/s): a share of the autopilot's limits.
    max_depth_rate : float
        m/s.
    """

    def __init__(
        self,
        model: VehicleModel,
        bandwidth: float,
        damping: float,
        plane_limit: float = np.inf,
        plane_rate_limit: float = np.inf,
        max_depth_rate: float = np.inf,
    ) -> None:
        self.model = model
        c = np.zeros(4)
        c[State.Z] = 1.0
        self._c_a = c @ model.A
        self._c_a2 = self._c_a @ model.A
        self._c_ab = float(self._c_a @ model.B)
        self.position_gain = bandwidth / (2.0 * damping)
        self.rate_gain = 2.0 * damping * bandwidth
        self.plane_limit = plane_limit
        self.plane_rate_limit = plane_rate_limit
        self.max_depth_rate = max_depth_rate
        self.state = np.zeros(4)
        self.plane = np.zeros(())
        self.initialized = False
        self._discrete: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def discrete(self, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd) of the model over ``step_ns`` (:func:`discretize`, memoized per instance).

        A dict lookup instead of the shared cache's hashing of the matrices: this runs
        every step.  Bounded by :data:`DISCRETE_MEMO_SIZE` (real-time jitter gives new steps).
        """
        pair = self._discrete.get(step_ns)
        if pair is None:
            if len(self._discrete) >= DISCRETE_MEMO_SIZE:
                self._discrete.clear()
            pair = self._discrete[step_ns] = discretize(self.model, step_ns)
        return pair

    def reset(self, state: np.ndarray, plane: np.ndarray | float = 0.0) -> None:
        """Start the model at ``state`` (…, 4) with plane ``plane`` (rad)."""
        self.state = np.array(state, dtype=float)
        self.plane = np.zeros(self.state.shape[:-1]) + np.asarray(plane, float)
        self.initialized = True

    def plane_for(self, reference: ReferenceSignal, step: float) -> np.ndarray:
        """δ_m for the current model state, limited (does not advance the model)."""
        z_m = self.state[..., State.Z]
        z_rate_m = einsum("...j,j->...", self.state, self._c_a)
        error = reference.depth - z_m
        rate_command = self.position_gain * error
        if self.max_depth_rate < np.inf:  # clipping at ±inf changes nothing, NaN included
            rate_command = np.clip(rate_command, -self.max_depth_rate, self.max_depth_rate)
        rate_command = reference.rate + rate_command
        accel = reference.acceleration + self.rate_gain * (rate_command - z_rate_m)
        wanted = (accel - einsum("...j,j->...", self.state, self._c_a2)) / self._c_ab
        return limit_plane(wanted, self.plane, self.plane_limit, self.plane_rate_limit, step)

    def advance(self, plane: np.ndarray, step_ns: int) -> None:
        """Hold ``plane`` over the next step of ``step_ns`` ns (exact ZOH of the nominal model)."""
        self.state = _zoh_step(self.state, plane, *self.discrete(step_ns))
        self.plane = np.asarray(plane, dtype=float)


class FeasibleReference:
    """The trajectory (x_m, δ_m) the autopilot tracks: the inverse, made feasible.

    Parameters
    ----------
    model : VehicleModel
        Design model.
    bandwidth, damping : float
        Of the inverse's depth-error dynamics (see :class:`ReferenceModel`).
    tracking_rho : float
        ρ_m of the LQR J = ∫ (z_e² + ρ_m·δ_e²) dt that gives K_m (the slow tracker; large
        ρ_m keeps it well behaved in saturation).
    plane_limit, plane_rate_limit : float
        Limits of δ_m, rad and rad/s.
    """

    def __init__(
        self,
        model: VehicleModel,
        bandwidth: float,
        damping: float,
        tracking_rho: float,
        plane_limit: float,
        plane_rate_limit: float,
    ) -> None:
        self.model = model
        self.inverse = ReferenceModel(model, bandwidth, damping)
        q = np.zeros((4, 4))
        q[State.Z, State.Z] = 1.0
        gain, _, _ = control.lqr(model.A, model.B[:, None], q, np.array([[tracking_rho]]))
        self.tracking_gain = np.asarray(gain, float)[0]
        self.plane_limit = plane_limit
        self.plane_rate_limit = plane_rate_limit
        self.budget: np.ndarray | float = 1.0
        """Share of ``plane_limit`` δ_m may use now (the authority governor's g; per run)."""
        self.state = np.zeros(4)
        self.plane = np.zeros(())
        self.initialized = False

    def reset(self, state: np.ndarray, plane: np.ndarray | float = 0.0) -> None:
        """Start both copies at ``state`` with plane ``plane``."""
        self.inverse.reset(state, plane)
        self.state = np.array(state, dtype=float)
        self.plane = np.zeros(self.state.shape[:-1]) + np.asarray(plane, float)
        self.initialized = True

    def step(self, reference: ReferenceSignal, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Advance both copies by ``step_ns`` (planes held), then compute this step's planes.

        Call with ``step_ns = 0`` on the first step after :meth:`reset`.
        Returns (x_m, δ_m) for the current time.
        """
        if step_ns > 0:
            self.inverse.advance(self.inverse.plane, step_ns)
            self.state = _zoh_step(self.state, self.plane, *self.inverse.discrete(step_ns))
        step = (step_ns if step_ns > 0 else 10_000_000) * 1e-9
        plane_inverse = self.inverse.plane_for(reference, step)
        self.inverse.plane = plane_inverse
        wanted = plane_inverse + einsum(
            "...j,j->...", self.inverse.state - self.state, self.tracking_gain
        )
        self.plane = limit_plane(
            wanted, self.plane, self.plane_limit * self.budget, self.plane_rate_limit, step
        )
        return self.state, self.plane
