"""The physical bound: the best RMS depth error any bounded plane history reaches on a periodic cage.

For a cage heave z_c(t) = A·sin(ωt) and the linear diving model (eq. 14), find the periodic
plane δ(t) with |δ| ≤ δ_max and |δ̇| ≤ δ̇_max that minimises the mean-square depth error over
one period in periodic steady state, (1/T)·∫₀ᵀ (z − z_c)² dt.  The depth's mean is free (z is an
integrator); δ's mean must be 0 (a constant plane makes the depth drift, z would not be periodic).

Two independent formulations, both solved by scipy's SLSQP (not the MPC's OSQP):

* :func:`periodic_bound` (the bound): δ piecewise linear between ``knots`` equally spaced knots,
  so the limits hold exactly at every instant (|δ_k| ≤ δ_max, |δ_{k+1} − δ_k| ≤ δ̇_max·T/N); the
  cost is exact by Parseval, the Fourier coefficients of a periodic piecewise-linear signal being
  DFT(δ)_n·sinc²(n/N)/N and the depth's G(jnω) times those (harmonics to ``harmonics_per_knot``·N).
  Its value is an achievable RMS; it decreases towards the infimum as the knots get finer.
* :func:`fourier_bound` (the check): δ a truncated Fourier series, the limits imposed at sample
  instants, the cost Σ|G(jnω)·δ_n − z_c,n|²: the frequency-domain least-squares form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse
from scipy.optimize import minimize

from auv_controllers.mpc import first_order_hold
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import State


@dataclass
class BoundResult:
    """The optimum over one period.

    Attributes
    ----------
    rms : float
        m, the RMS depth error in periodic steady state.
    times : ndarray
        s, instants over one period.
    plane : ndarray
        rad, the optimal plane at ``times``.
    exact_plane : float
        rad, the peak plane exact tracking would need (|A / G(jω)|).
    converged : bool
        SLSQP's success flag.
    """

    rms: float
    times: np.ndarray
    plane: np.ndarray
    exact_plane: float
    converged: bool


def depth_response(model: VehicleModel, omegas: np.ndarray) -> np.ndarray:
    """G(jω) = c_z·(jωI − A)⁻¹·B, the depth per unit plane (m/rad) at ``omegas`` (rad/s > 0)."""
    eye = np.eye(model.A.shape[0])
    return np.array(
        [np.linalg.solve(1j * w * eye - model.A, model.B)[State.Z] for w in np.atleast_1d(omegas)]
    )


def _harmonic_cost(depth: np.ndarray, amplitude: float) -> tuple[np.ndarray, np.ndarray]:
    """The real least-squares form (M, b) of the mean-square depth error, m², as ‖M·x − b‖².

    ``depth`` (harmonics, variables) is the depth phasor of harmonic n = 1, 2, … per unit of
    each variable; the cage A·sin(ωt) = (−jA/2)·e^{jωt} + c.c. is harmonic 1 alone, and the
    mean square of a real periodic error is 2·Σ_{n≥1} |e_n|².
    """
    target = np.zeros(depth.shape[0], complex)
    target[0] = -0.5j * amplitude
    cost_matrix = np.sqrt(2.0) * np.vstack([depth.real, depth.imag])
    cost_target = np.sqrt(2.0) * np.concatenate([target.real, target.imag])
    return cost_matrix, cost_target


def _limit_bounds(
    plane_rows: int, plane_limit: float, change_rows: int, change_limit: float
) -> np.ndarray:
    """Bounds of the limit rows |C·x| ≤ b: ``plane_rows`` of the plane (rad), then
    ``change_rows`` of its rate or of its change over a knot interval (``change_limit``)."""
    return np.concatenate([np.full(plane_rows, plane_limit), np.full(change_rows, change_limit)])


def _rms(cost_matrix: np.ndarray, cost_target: np.ndarray, solution: np.ndarray) -> float:
    """m, the RMS depth error ‖M·x − b‖ of ``solution``."""
    error = cost_matrix @ solution - cost_target
    return float(np.sqrt(max(error @ error, 0.0)))


def _solve(
    cost_matrix: np.ndarray,
    target: np.ndarray,
    constraint_matrix: np.ndarray,
    bounds: np.ndarray,
    equality: np.ndarray | None,
) -> tuple[np.ndarray, bool]:
    """min ‖M·x − b‖² s.t. |C·x| ≤ bounds (and E·x = 0) by SLSQP (its objective is the mean square, m²)."""
    hessian = cost_matrix.T @ cost_matrix
    linear = cost_matrix.T @ target
    offset = float(target @ target)
    c = constraint_matrix
    constraints = [
        {"type": "ineq", "fun": lambda x: bounds - c @ x, "jac": lambda x: -c},
        {"type": "ineq", "fun": lambda x: bounds + c @ x, "jac": lambda x: c},
    ]
    if equality is not None:
        constraints.append(
            {"type": "eq", "fun": lambda x: equality @ x, "jac": lambda x: equality}
        )
    result = minimize(
        lambda x: x @ hessian @ x - 2 * linear @ x + offset,
        np.zeros(cost_matrix.shape[1]),
        jac=lambda x: 2 * (hessian @ x - linear),
        constraints=constraints,
        method="SLSQP",
        options={"maxiter": 300, "ftol": 1e-12},
    )
    return result.x, bool(result.success)


def periodic_bound(
    model: VehicleModel,
    amplitude: float,
    period: float,
    plane_limit: float,
    plane_rate_limit: float,
    knots: int = 200,
    harmonics_per_knot: int = 4,
) -> BoundResult:
    """The bound over piecewise-linear periodic planes (see the module docstring).

    Parameters
    ----------
    model : VehicleModel
    amplitude, period : float
        m and s of the cage heave A·sin(2πt/T).
    plane_limit, plane_rate_limit : float
        rad and rad/s.
    knots : int
        Knots per period.
    harmonics_per_knot : int
        Harmonics kept in the cost, per knot.
    """
    omega = 2 * np.pi / period
    n = np.arange(1, harmonics_per_knot * knots + 1)
    times = np.arange(knots) * period / knots
    gain = depth_response(model, n * omega)
    coefficient = (np.exp(-1j * np.outer(n * omega, times)) / knots) * np.sinc(n / knots)[
        :, None
    ] ** 2
    depth = gain[:, None] * coefficient  # depth phasor of harmonic n per knot value, (n, knots)
    cost_matrix, cost_target = _harmonic_cost(depth, amplitude)
    difference = np.eye(knots) - np.roll(np.eye(knots), -1, axis=1)
    constraint_matrix = np.vstack([np.eye(knots), difference])
    bounds = _limit_bounds(knots, plane_limit, knots, plane_rate_limit * period / knots)
    plane, converged = _solve(
        cost_matrix, cost_target, constraint_matrix, bounds, np.ones((1, knots))
    )
    return BoundResult(
        _rms(cost_matrix, cost_target, plane),
        times,
        plane,
        float(amplitude / abs(gain[0])),
        converged,
    )


def fourier_bound(
    model: VehicleModel,
    amplitude: float,
    period: float,
    plane_limit: float,
    plane_rate_limit: float,
    harmonics: int = 40,
    samples: int = 600,
) -> BoundResult:
    """The bound over truncated Fourier series, limits at ``samples`` instants (the second method)."""
    omega = 2 * np.pi / period
    n = np.arange(1, harmonics + 1)
    times = np.arange(samples) * period / samples
    gain = depth_response(model, n * omega)
    cos, sin = np.cos(np.outer(times, n * omega)), np.sin(np.outer(times, n * omega))
    # δ = Σ a_n·cos + b_n·sin, phasor (a_n − j·b_n)/2
    phasor = np.hstack([np.diag(gain), -1j * np.diag(gain)]) / 2
    cost_matrix, cost_target = _harmonic_cost(phasor, amplitude)
    constraint_matrix = np.vstack(
        [np.hstack([cos, sin]), np.hstack([-sin * n * omega, cos * n * omega])]
    )
    bounds = _limit_bounds(samples, plane_limit, samples, plane_rate_limit)
    coefficients, converged = _solve(cost_matrix, cost_target, constraint_matrix, bounds, None)
    return BoundResult(
        _rms(cost_matrix, cost_target, coefficients),
        times,
        constraint_matrix[:samples] @ coefficients,
        float(amplitude / abs(gain[0])),
        converged,
    )


@dataclass
class RecordBoundResult:
    """The full-knowledge optimum over one record (:func:`record_bound`).

    Attributes
    ----------
    rms : float
        m, the RMS depth error over the scored window.
    times : ndarray
        s, the knot instants.
    plane : ndarray
        rad, the optimal plane at ``times`` (linear in between).
    error : ndarray
        m, z − r at ``times``.
    window : tuple of float
        s, the scored window.
    status : str
        OSQP's status.
    """

    rms: float
    times: np.ndarray
    plane: np.ndarray
    error: np.ndarray
    window: tuple[float, float]
    status: str


def record_bound(
    model: VehicleModel,
    times: np.ndarray,
    reference: np.ndarray,
    plane_limit: float,
    plane_rate_limit: float,
    window: tuple[float, float] | None = None,
    knot_step: float = 0.1,
    eps: float = 1e-7,
) -> RecordBoundResult:
    """The oracle of an irregular record: the best plane history knowing the whole cage ahead.

    A finite-horizon QP on the linear diving model (eq. 14): δ piecewise linear between knots
    ``knot_step`` apart (the dynamics discretized exactly per interval, first-order hold), so
    |δ_k| ≤ δ_max and |δ_{k+1} − δ_k| ≤ δ̇_max·h hold at every instant; the initial state is free
    (no causal controller, however it started, does better); the cost is the trapezoidal
    integral of (z − r)² over ``window``. Sparse form (states and planes as variables, the
    dynamics as equality rows), solved by OSQP with polishing.

    Parameters
    ----------
    model : VehicleModel
    times : ndarray
        s, instants of the record (increasing).
    reference : ndarray
        m, the depth reference at ``times`` (interpolated linearly onto the knots).
    plane_limit, plane_rate_limit : float
        rad and rad/s.
    window : (float, float) or None
        s, the scored window (None: the whole record).
    knot_step : float
        s, h.
    eps : float
        OSQP's absolute and relative tolerance.

    Raises
    ------
    ValueError
        If the record is shorter than two knots or the window is outside it.
    """
    times = np.asarray(times, float)
    reference = np.asarray(reference, float)
    if times.ndim != 1 or times.shape != reference.shape or times.size < 2:
        raise ValueError(
            f"record_bound: times and reference must be 1-D of one length >= 2, got "
            f"{times.shape} and {reference.shape}"
        )
    start, end = (times[0], times[-1]) if window is None else window
    if not (times[0] <= start < end <= times[-1] + 1e-9):
        raise ValueError(
            f"record_bound: window {window} must lie in the record [{times[0]}, {times[-1]}] s"
        )
    n = int(np.floor((times[-1] - times[0]) / knot_step + 1e-9)) + 1
    if n < 2:
        raise ValueError(f"record_bound: record shorter than one knot step {knot_step} s")
    knots = times[0] + np.arange(n) * knot_step
    offset = float(np.mean(reference))
    r = np.interp(knots, times, reference) - offset  # z's origin is free: better conditioning
    weights = np.zeros(n)
    scored = (knots >= start - 1e-9) & (knots <= end + 1e-9)
    weights[scored] = knot_step
    first, last = np.flatnonzero(scored)[[0, -1]]
    weights[first] *= 0.5
    weights[last] *= 0.5
    phi, gamma_a, gamma_b = first_order_hold(model.A, model.B, knot_step)
    ns = model.A.shape[0]
    select_z = sparse.csc_matrix(([1.0], ([0], [State.Z])), shape=(1, ns))
    z_rows = sparse.kron(sparse.eye(n), select_z, format="csc")  # (n, ns·n)
    hessian = sparse.block_diag(
        [2.0 * z_rows.T @ sparse.diags(weights) @ z_rows, sparse.csc_matrix((n, n))],
        format="csc",
    )
    linear = np.concatenate([-2.0 * z_rows.T @ (weights * r), np.zeros(n)])
    # x_{k+1} − Φ·x_k − Γ_a·δ_k − Γ_b·δ_{k+1} = 0
    shift = sparse.eye(n - 1, n, k=1)
    keep = sparse.eye(n - 1, n)
    dynamics = sparse.hstack(
        [
            sparse.kron(shift, sparse.eye(ns)) - sparse.kron(keep, sparse.csc_matrix(phi)),
            -sparse.kron(keep, sparse.csc_matrix(gamma_a[:, None]))
            - sparse.kron(shift, sparse.csc_matrix(gamma_b[:, None])),
        ]
    )
    limits = sparse.hstack(
        [sparse.csc_matrix((2 * n - 1, ns * n)), sparse.vstack([sparse.eye(n), shift - keep])]
    )
    constraints = sparse.vstack([dynamics, limits], format="csc")
    rows = ns * (n - 1)
    bound = _limit_bounds(n, plane_limit, n - 1, plane_rate_limit * knot_step)
    lower = np.concatenate([np.zeros(rows), -bound])
    upper = np.concatenate([np.zeros(rows), bound])
    solver = osqp.OSQP()
    solver.setup(
        sparse.triu(hessian, format="csc"),
        linear,
        constraints,
        lower,
        upper,
        verbose=False,
        eps_abs=eps,
        eps_rel=eps,
        max_iter=200_000,
        polishing=True,
        adaptive_rho=True,
    )
    result = solver.solve(raise_error=False)
    status = str(result.info.status)
    if result.x is None or not np.all(np.isfinite(result.x)):
        raise RuntimeError(f"record_bound: OSQP found no solution (status {status!r})")
    states = result.x[: ns * n].reshape(n, ns)
    plane = result.x[ns * n :]
    error = states[:, State.Z] - r
    rms = float(np.sqrt(weights @ error**2 / weights.sum()))
    return RecordBoundResult(rms, knots, plane, error, (float(start), float(end)), status)
