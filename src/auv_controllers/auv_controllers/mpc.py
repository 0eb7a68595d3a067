"""Constrained model-predictive depth control: the plane planned over a horizon, solved by OSQP.

:class:`PlanePlanner` plans the plane δ over ``horizon`` seconds on the linear diving model
(eq. 14, states [q, θ, w, z]) so that the depth follows the predicted cage, with the angle and
slew-rate limits as hard constraints.

Formulation (one vehicle, deviation coordinates x̃ = x̂ − x_t, δ̃ = δ − δ_t around the trim of
the estimated disturbances, so x̃̇ = A·x̃ + B·δ̃; z_t = 0):

* input: u₁ is the command of this step, held over the control step Δ (zero-order hold: what
  the actuator does); from Δ on δ is piecewise linear between knots δ₁ = u₁, δ₂, …, δ_N spaced
  ``knot_step`` h apart (first-order hold), so the rate limit between knots is exact and the
  angle limit at the knots holds in between;
* prediction: x_{j+1} = Φ·x_j + Γ_a·δ_j + Γ_b·δ_{j+1} (exact discretization of each interval);
  condensed: the depths at the knots are z = S_x·x̃₀ + S_p·δ_prev + M·u, u = (δ₁ … δ_N);
* cost: Σ_j h_j·(z_j − r_j)² + w_δ·Σ_j h_j·δ_j² + w_r·Σ_j h_j·((δ_j − δ_{j−1})/h_j)², with r_j
  the cage predictor's preview at the knots (under irregular seas the predictor's forecast, never
  the future truth) and h_j the interval ending at knot j;
* constraints: |δ_t + δ_j| ≤ δ_max and |δ_j − δ_{j−1}| ≤ δ̇_max·h_j (δ₀ the plane applied now).

Where no limit binds the QP's optimum is the unconstrained one, u* = −P⁻¹·q: it is computed first
(one matrix-vector product with the precomputed P⁻¹) and, when it satisfies every constraint, it
*is* the solution, exact (OSQP's answer would be exact only to its tolerance, which sets the
error floor within the plane's authority). Only a plan that would break a limit goes to OSQP.

Condensed, because the QP then has N variables and 2N constraint rows with a fixed Hessian and
constraint matrix (only q, l, u change per step: no refactorization); ``benchmarks/run.py
--only mpc`` times it against the sparse form (states as variables, 5N + 4 variables) on the
same problem. Warm start: the previous plan, shifted by one control step.

Plane effectiveness: the plan scales with the plane's gain g on the vehicle (truth B = g·B of the
model). :class:`PlaneGainEstimator` reads g from the disturbance estimate: a plane-effectiveness
error shows as a disturbance proportional to the applied plane, d̂ ≈ a₀ + a₁·δ; its trim plane
is c₁·δ with c₁ = 1 − g. Fitted by exponentially weighted least squares (``gain_time``) once
the plane is excited; the plan then uses the effective plane g·δ (variables scaled: only the
bounds change, no refactorization) and the trim of the intercept a₀, not of the lagging d̂
(which would feed the plane back into its own trim). Within ``GAIN_DEADBAND`` of 1 the planner
is the plain one (current d̂, g = 1).

A solve that fails (any status but solved / solved inaccurate, e.g. the iteration or time
limit) is counted and the previous plan is used, read at the current time (its next move); a
plan older than its horizon is not used: the caller falls back to the LQ servo (counted too).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse
from scipy.linalg import expm
from threadpoolctl import threadpool_limits

from auv_controllers.reference import zoh
from auv_dynamics.einsum import einsum
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import N_STATES, State

ACCEPTED_STATUS = ("solved", "solved inaccurate")
"""OSQP statuses whose solution is used (its first move is limited again by the actuator)."""
TIMING_WINDOW = 2000
"""Solves kept for the solve-time median and 99th percentile."""
GAIN_RANGE = (0.5, 2.0)
"""The plane gain g the planner accepts (the robustness study's box is 0.67–1.5)."""
GAIN_DEADBAND = 0.05
"""|g − 1| below which the planner plans on the model's plane (g = 1, the current d̂); full
adaptation from twice this, blended in between (continuous in g)."""
GAIN_EXCITATION = 0.1
"""Share of the plane limit the plane's standard deviation must exceed for g to be estimated."""


@dataclass(frozen=True)
class MpcSettings:
    """Horizon, weights and solver settings of the planner (``mpc:`` in the design file).

    Attributes
    ----------
    horizon : float
        s, the planning horizon.
    knot_step : float
        s, the spacing h of the plan's knots after the first control step.
    plane_weight : float
        w_δ, weight of δ̃² against the depth error² (m²/rad²).
    rate_weight : float
        w_r, weight of δ̇² against the depth error² (m²·s²/rad²).
    max_iter : int
        OSQP iteration limit (a solve that hits it falls back).
    time_limit : float
        s, OSQP's wall-time limit per solve (0: none): a late solve falls back.
    eps : float
        OSQP's absolute and relative tolerance.
    gain_time : float
        s, the memory of :class:`PlaneGainEstimator` (0: no plane-gain adaptation).
    """

    horizon: float = 10.0
    knot_step: float = 0.1
    plane_weight: float = 1e-6
    rate_weight: float = 1e-6
    max_iter: int = 200
    time_limit: float = 0.005
    eps: float = 1e-4
    gain_time: float = 20.0


class PlaneGainEstimator:
    """The plane's effectiveness g from the disturbance estimate, for a batch of vehicles.

    Exponentially weighted (time constant ``memory`` s) least squares of d̂ on [1, δ]:
    d̂ ≈ a₀ + a₁·δ (δ the applied plane, rad; d̂ the estimator's disturbances). The trim of a₁,
    c₁ = δ_t(a₁), is the share of the plane the model credits but the vehicle does not
    deliver: g = 1 − c₁.

    Parameters
    ----------
    trim : callable
        d̂ (…, m) → (x_t (…, 4), δ_t (…)): the estimator's trim.
    memory : float
        s.
    plane_limit : float
        rad (the excitation threshold is :data:`GAIN_EXCITATION` of it).
    """

    def __init__(self, trim, memory: float, plane_limit: float) -> None:
        self.trim = trim
        self.memory = float(memory)
        self.min_variance = (GAIN_EXCITATION * plane_limit) ** 2
        self.sums: tuple[np.ndarray, ...] | None = None

    def reset(self) -> None:
        self.sums = None

    def update(
        self, plane: np.ndarray, disturbance: np.ndarray, step: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(g (…), x_t (…, 4), δ_t (…)) after the pair (``plane`` (…) rad, ``disturbance`` (…, m)).

        Where g is within :data:`GAIN_DEADBAND` of 1 (or not yet excited) g is 1 and the trim the
        current d̂'s; from twice the deadband the intercept a₀'s; blended in between.
        """
        plane = np.asarray(plane, float)
        d = np.asarray(disturbance, float)
        a = min(1.0, step / self.memory)
        new = (np.ones_like(plane), plane, plane * plane, d, d * plane[..., None])
        if self.sums is None or self.sums[0].shape != plane.shape:
            self.sums = tuple(a * v for v in new)
        else:
            self.sums = tuple((1 - a) * s + a * v for s, v in zip(self.sums, new))
        n, sd, sdd, sy, syd = self.sums
        mean_d = sd / n
        variance = sdd / n - mean_d**2
        excited = variance > self.min_variance
        slope = np.where(
            excited[..., None],
            (syd / n[..., None] - mean_d[..., None] * sy / n[..., None])
            / np.where(excited, variance, 1.0)[..., None],
            0.0,
        )
        intercept = sy / n[..., None] - slope * mean_d[..., None]
        _, c1 = self.trim(slope)
        gain = np.clip(1.0 - c1, *GAIN_RANGE)
        blend = np.clip((np.abs(gain - 1.0) - GAIN_DEADBAND) / GAIN_DEADBAND, 0.0, 1.0)
        blend = np.where(excited, blend, 0.0)
        used = d + blend[..., None] * (intercept - d)
        trim_state, trim_plane = self.trim(used)
        return 1.0 + blend * (gain - 1.0), trim_state, trim_plane


def first_order_hold(
    a: np.ndarray, b: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ_a, Γ_b) of ẋ = A·x + b·δ over ``step`` s with δ linear from δ_a to δ_b (first-order hold).

    From ``expm`` of [[A, b, 0], [0, 0, 1/h], [0, 0, 0]]·h: x(h) = Φ·x + Γ₁·δ_a + Γ₂·(δ_b − δ_a).
    """
    n = a.shape[0]
    block = np.zeros((n + 2, n + 2))
    block[:n, :n] = a * step
    block[:n, n] = b * step
    block[n, n + 1] = 1.0
    phi = expm(block)
    gamma1, gamma2 = phi[:n, n], phi[:n, n + 1]
    return phi[:n, :n], gamma1 - gamma2, gamma2


@dataclass
class PlanePlan:
    """One solved plan: knot times (s after ``stamp_ns``) and plane angles (rad, absolute)."""

    stamp_ns: int
    times: np.ndarray
    planes: np.ndarray

    def at(self, stamp_ns: int) -> float | None:
        """The planned plane at ``stamp_ns`` (None past the plan's end: it is stale)."""
        age = (stamp_ns - self.stamp_ns) * 1e-9
        if age > self.times[-1] or age < 0:
            return None
        return float(
            np.interp(
                age,
                np.concatenate(([0.0], self.times)),
                np.concatenate(([self.planes[0]], self.planes)),
            )
        )


class CondensedProblem:
    """The condensed QP's fixed matrices: z = S_x·x₀ + S_p·δ₀ + M·u at the knots, P, A.

    Parameters
    ----------
    model : VehicleModel
    control_step : float
        s, Δ: the first interval (the command of this step, zero-order hold).
    settings : MpcSettings
    """

    def __init__(self, model: VehicleModel, control_step: float, settings: MpcSettings) -> None:
        h = settings.knot_step
        n_knots = 1 + max(1, int(round((settings.horizon - control_step) / h)))
        self.n = n_knots
        self.intervals = np.concatenate(([control_step], np.full(n_knots - 1, h)))
        self.times = np.cumsum(self.intervals)
        a, b = model.A, model.B
        phi0, gamma0 = zoh(a, b, int(round(control_step * 1e9)))
        phi, gamma_a, gamma_b = first_order_hold(a, b, h)
        # state at knot j as  X_x[j]·x0 + X_u[j]·u   (δ_prev does not act: u₁ is held over Δ)
        x_x = np.zeros((n_knots, N_STATES, N_STATES))
        x_u = np.zeros((n_knots, N_STATES, n_knots))
        x_x[0] = phi0
        x_u[0, :, 0] = gamma0
        for j in range(1, n_knots):
            x_x[j] = phi @ x_x[j - 1]
            x_u[j] = phi @ x_u[j - 1]
            x_u[j, :, j - 1] += gamma_a
            x_u[j, :, j] += gamma_b
        self.state_from_x0, self.state_from_u = x_x, x_u
        self.s_x = x_x[:, State.Z, :]
        self.m = x_u[:, State.Z, :]
        w = self.intervals
        diff = sparse.eye(n_knots, format="csc") - sparse.eye(n_knots, k=-1, format="csc")
        rate = settings.rate_weight * (diff.T @ sparse.diags(1.0 / w) @ diff).toarray()
        self.hessian = 2.0 * (
            einsum("ki,kj->ij", self.m, w[:, None] * self.m)
            + settings.plane_weight * np.diag(w)
            + rate
        )
        self.rate_weight_first = 2.0 * settings.rate_weight / w[0]
        """q's δ_prev term: the first difference (u₁ − δ_prev)² contributes −2·w_r/Δ·δ_prev·u₁."""
        self.constraints = sparse.vstack([sparse.eye(n_knots), diff], format="csc")
        # one BLAS thread: LAPACK's blocking by thread count would give another process (a Monte
        # Carlo worker limited to one thread) other bits, and run i would depend on where it ran
        with threadpool_limits(limits=1, user_api="blas"):
            self.inverse_hessian = np.linalg.inv(self.hessian)
        """P⁻¹, for the unconstrained optimum (P is symmetric positive definite)."""
        self.weighted_m = 2.0 * (w[:, None] * self.m).T

    def linear_term(self, x0: np.ndarray, previous: float, reference: np.ndarray) -> np.ndarray:
        """q of the QP for the deviation state ``x0``, the applied plane ``previous`` (rad, deviation)
        and the depth reference at the knots ``reference`` (m, deviation)."""
        # einsum, not BLAS: a threaded gemv sums in another order in a worker process with one
        # BLAS thread, and the plan of run i would then depend on where it ran
        q = einsum("ij,j->i", self.weighted_m, einsum("ij,j->i", self.s_x, x0) - reference)
        q[0] -= self.rate_weight_first * previous
        return q

    def unconstrained(self, q: np.ndarray) -> np.ndarray:
        """u* = −P⁻¹·q, the minimizer of ½·uᵀP·u + qᵀu without the constraints."""
        return -einsum("ij,j->i", self.inverse_hessian, q)

    def feasible(self, u: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
        """``lower`` ≤ A·u ≤ ``upper`` with OSQP's constraint matrix A (u and its first
        differences): ``u`` satisfies the constraints (False for a non-finite ``u``)."""
        rows = self.constraints @ u
        return bool(np.all(rows >= lower) and np.all(rows <= upper))


class PlanePlanner:
    """The constrained MPC of one vehicle: plans δ, keeps the plan, counts fallbacks and times.

    Parameters
    ----------
    model : VehicleModel
        Design model.
    control_step : float
        s, the nominal control step (the first interval of the plan).
    plane_limit, plane_rate_limit : float
        rad and rad/s, the hard limits.
    settings : MpcSettings
    """

    def __init__(
        self,
        model: VehicleModel,
        control_step: float,
        plane_limit: float,
        plane_rate_limit: float,
        settings: MpcSettings,
    ) -> None:
        self.settings = settings
        self.control_step = float(control_step)
        self.plane_limit = float(plane_limit)
        self.plane_rate_limit = float(plane_rate_limit)
        self.problem = CondensedProblem(model, control_step, settings)
        n = self.problem.n
        self.knot_times = self.problem.times
        self._rate_bound = plane_rate_limit * self.problem.intervals
        self._lower = np.empty(2 * n)
        self._upper = np.empty(2 * n)
        self._lower[n:], self._upper[n:] = -self._rate_bound, self._rate_bound
        self.solver = osqp.OSQP()
        self._lower[:n], self._upper[:n] = -plane_limit, plane_limit
        time_limit = (
            float(settings.time_limit) if settings.time_limit > 0 else 1e10
        )  # OSQP: > 0 required
        self.solver.setup(
            sparse.triu(self.problem.hessian, format="csc"),
            np.zeros(n),
            self.problem.constraints,
            self._lower.copy(),
            self._upper.copy(),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=settings.eps,
            eps_rel=settings.eps,
            max_iter=int(settings.max_iter),
            time_limit=time_limit,
            check_termination=5,
            adaptive_rho=True,
        )
        self.solve_times: deque[float] = deque(maxlen=TIMING_WINDOW)
        self.solves = 0
        self.unconstrained_solves = 0
        self.failures = 0
        self.plan_fallbacks = 0
        self.lq_fallbacks = 0
        self.fail_next = 0
        """Test hook: the next this many solves are treated as failed (the fallback path)."""
        self.plan: PlanePlan | None = None

    def reset(self) -> None:
        """Forget the plan (the counters and timings stay)."""
        self.plan = None

    def solve(
        self,
        stamp_ns: int,
        state: np.ndarray,
        previous: float,
        trim_plane: float,
        reference: np.ndarray,
        gain: float = 1.0,
    ) -> float | None:
        """The plane command (rad, absolute) for this step, or None when neither a solve nor the
        previous plan gives one (the caller's LQ servo then acts; counted in ``lq_fallbacks``).

        Parameters
        ----------
        stamp_ns : int
            Time of the state, ns.
        state : ndarray (4,)
            x̃₀ = x̂ − x_t, the deviation from the trim.
        previous : float
            rad, the plane applied over the last step (absolute).
        trim_plane : float
            rad, δ_t.
        reference : ndarray (N,)
            m, depth reference minus z_t at ``stamp_ns`` + :attr:`knot_times`.
        gain : float
            g, the plane's effectiveness on the vehicle against the model (the plan's variables
            are the effective planes g·δ − δ_t; ``trim_plane`` is then in effective units).
        """
        n = self.problem.n
        start = time.perf_counter()
        previous_dev = gain * previous - trim_plane
        q = self.problem.linear_term(state, previous_dev, reference)
        lower, upper = self._lower, self._upper
        lower[:n] = -gain * self.plane_limit - trim_plane
        upper[:n] = gain * self.plane_limit - trim_plane
        lower[n:], upper[n:] = -gain * self._rate_bound, gain * self._rate_bound
        lower[n] += previous_dev
        upper[n] += previous_dev
        self.solves += 1
        solution = self.problem.unconstrained(q)
        ok = self.problem.feasible(solution, lower, upper)  # then it is the QP's solution
        if ok:
            self.unconstrained_solves += 1
        else:
            solution, ok = self._solve_constrained(stamp_ns, q, lower, upper, gain, trim_plane)
        if self.fail_next > 0:
            self.fail_next -= 1
            ok = False
        self.solve_times.append(time.perf_counter() - start)
        if ok:
            planes = np.clip(
                (np.asarray(solution, dtype=float) + trim_plane) / gain,
                -self.plane_limit,
                self.plane_limit,
            )
            # the hard limits hold to OSQP's tolerance only: the first move is kept within them
            planes[0] = min(
                max(planes[0], previous - self._rate_bound[0]), previous + self._rate_bound[0]
            )
            self.plan = PlanePlan(int(stamp_ns), self.knot_times.copy(), planes)
            return float(planes[0])
        self.failures += 1
        if self.plan is not None:
            move = self.plan.at(int(stamp_ns) + int(round(self.control_step * 1e9)))
            if move is not None:
                self.plan_fallbacks += 1
                return move
        self.plan = None
        self.lq_fallbacks += 1
        return None

    def _solve_constrained(
        self,
        stamp_ns: int,
        q: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        gain: float,
        trim_plane: float,
    ) -> tuple[np.ndarray | None, bool]:
        """OSQP's solution (deviation planes, rad) warm-started from the last plan, and whether
        it is usable (an accepted status and finite)."""
        self.solver.update(q=q, l=lower, u=upper)
        if self.plan is not None:
            age = (stamp_ns - self.plan.stamp_ns) * 1e-9
            shifted = (
                gain * np.interp(self.knot_times + age, self.plan.times, self.plan.planes)
                - trim_plane
            )
            self.solver.warm_start(x=shifted)
        result = self.solver.solve(raise_error=False)
        solution = result.x
        ok = (
            result.info.status in ACCEPTED_STATUS
            and solution is not None
            and bool(np.all(np.isfinite(solution)))
        )
        return solution, ok

    def figures(self) -> dict[str, float | int]:
        """Solve-time statistics (ms, over the last :data:`TIMING_WINDOW` solves) and counters."""
        times = np.asarray(self.solve_times) * 1e3
        return {
            "mpc_solve_ms_median": round(float(np.median(times)), 4)
            if times.size
            else float("nan"),
            "mpc_solve_ms_p99": round(float(np.percentile(times, 99)), 4)
            if times.size
            else float("nan"),
            "mpc_solves": self.solves,
            "mpc_unconstrained_solves": self.unconstrained_solves,
            "mpc_solve_failures": self.failures,
            "mpc_fallback_plan": self.plan_fallbacks,
            "mpc_fallback_lq": self.lq_fallbacks,
        }
