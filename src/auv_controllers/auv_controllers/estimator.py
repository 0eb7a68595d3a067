"""State and disturbance estimation for partial sensing (pure numpy/scipy/python-control, no rclpy).

A real vehicle measures depth z, pitch θ and pitch rate q; the heave velocity w often
is not measured, and residual buoyancy or trim act as constant disturbances that the
paper's laws turn into a steady depth error.  :class:`DivingEstimator` is a discrete
steady-state Kalman filter on the diving model (eq. 14) augmented with constant
(random-walk) generalized disturbances::

    MM·ẋ = AA·x + BB·δ + Σ_j e_j·d_j          ḋ_j = white noise

``d`` is in the plant's own units (:class:`auv_dynamics.dynamics.DivingParams`):
``pitch_moment`` adds to the pitch-moment row, ``heave_force`` to the heave-force row of
MM·ẋ, so the continuous augmented model is ``[ẋ; ḋ] = [[A, E], [0, 0]]·[x; d] + [B; 0]·δ``
with ``E = MM⁻¹·[e_j]``.

Discretization and gain
-----------------------
The model is discretized exactly (zero-order hold of the applied plane, matrix
exponential) for the real interval between two odometry stamps.  The Kalman gain is the
steady-state one of ``control.dlqe`` for that interval rounded to 1 ms (cached), so the
filter is a fixed linear map per step and works on any leading batch axis (the
Monte-Carlo engine runs (N, 4) batches).

Noise model (tuning, documented in config/autopilot.yaml ``estimator:``)
------------------------------------------------------------------------
* measurement noise R = diag(noise_std²) of the measured states (sensor white noise);
* process noise on the two dynamic rows, q̇ and ẇ (``process_noise``: rad/s² and m/s²
  per √Hz, i.e. the model error per unit time), a small one on the kinematic rows θ̇, ż
  (1 % of those) to keep the Riccati equation well conditioned;
* random walk of each disturbance (``disturbance_walk``, its units per √s): how fast
  buoyancy or trim may change; larger = faster but noisier disturbance estimate.

Observability
-------------
The choice of measured states and estimated disturbances is checked with the rank of
the observability matrix of the augmented pair (A_a, C_a).  Measuring only z observes
the four states and one disturbance, not two (rank 5 of 6); such a choice is rejected.

Step order (one odometry)
-------------------------
predict from the last posterior with the plane the actuator applied over the interval
(the limited command: so the disturbance estimate never winds up when the plane
saturates; it sees what the vehicle really got), then update with the measured subset.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from auv_controllers.reference import zoh
from auv_dynamics.einsum import einsum
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import N_STATES, STATE_NAMES, State

DISTURBANCE_NAMES: tuple[str, ...] = ("pitch_moment", "heave_force")
"""Disturbances the filter may estimate, in the plant's units (rows of MM·ẋ)."""
_DISTURBANCE_ROW = {"pitch_moment": State.Q, "heave_force": State.W}
KINEMATIC_PROCESS_SHARE = 0.01
"""Process-noise std of the kinematic rows (θ̇, ż) as a share of the dynamic rows'."""
GAIN_RESOLUTION_NS = 1_000_000
"""The Kalman gain is computed for the step rounded to this (1 ms) and cached."""


def measured_indices(measured: Sequence[str], source: str = "<estimator>") -> tuple[int, ...]:
    """State indices of the measured names, in state order.

    Raises
    ------
    ConfigError
        Unknown or duplicate names, or depth ``z`` missing.
    """
    names = list(measured)
    for name in names:
        if name not in STATE_NAMES:
            raise ConfigError(
                source,
                "measured_states",
                f"unknown state {name!r}; expected names from {list(STATE_NAMES)}",
            )
    if len(set(names)) != len(names):
        raise ConfigError(source, "measured_states", f"duplicate names in {names}")
    if "z" not in names:
        raise ConfigError(
            source, "measured_states", "depth 'z' must be measured (it is what is controlled)"
        )
    return tuple(sorted(STATE_NAMES.index(n) for n in names))


def disturbance_matrix(
    model: VehicleModel, disturbances: Sequence[str], source: str = "<estimator>"
) -> np.ndarray:
    """E = MM⁻¹·[e_j] (4, n_d): the state derivative per unit of each disturbance."""
    columns = []
    for name in disturbances:
        if name not in DISTURBANCE_NAMES:
            raise ConfigError(
                source,
                "disturbances",
                f"unknown disturbance {name!r}; expected names from {list(DISTURBANCE_NAMES)}",
            )
        columns.append(model.mass_matrix_inverse[:, _DISTURBANCE_ROW[name]])
    if len(set(disturbances)) != len(disturbances):
        raise ConfigError(source, "disturbances", f"duplicate names in {list(disturbances)}")
    return np.column_stack(columns) if columns else np.zeros((N_STATES, 0))


def augmented_model(model: VehicleModel, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A_a, B_a) of [x; d]."""
    n_d = e.shape[1]
    a = np.zeros((N_STATES + n_d, N_STATES + n_d))
    a[:N_STATES, :N_STATES] = model.A
    a[:N_STATES, N_STATES:] = e
    b = np.zeros(N_STATES + n_d)
    b[:N_STATES] = model.B
    return a, b


def observability_rank(a: np.ndarray, c: np.ndarray) -> int:
    """Rank of [C; C·A; …; C·Aⁿ⁻¹]."""
    n = a.shape[0]
    blocks = [c]
    for _ in range(n - 1):
        blocks.append(blocks[-1] @ a)
    matrix = np.vstack(blocks)
    return int(np.linalg.matrix_rank(matrix, tol=1e-9 * max(1.0, np.abs(matrix).max())))


def check_observable(
    model: VehicleModel,
    measured: Sequence[str],
    disturbances: Sequence[str],
    source: str = "<estimator>",
) -> None:
    """Raise ConfigError if the states and disturbances are not observable from the measured set."""
    index = measured_indices(measured, source)
    e = disturbance_matrix(model, disturbances, source)
    a, _ = augmented_model(model, e)
    c = np.eye(a.shape[0])[list(index)]
    rank = observability_rank(a, c)
    if rank < a.shape[0]:
        raise ConfigError(
            source,
            "measured_states",
            f"measuring {list(measured)} does not observe the state "
            f"and disturbances {list(disturbances)} (observability rank {rank} < {a.shape[0]}); "
            "measure more states or estimate fewer disturbances",
        )


def trim_matrix(model: VehicleModel, e: np.ndarray) -> np.ndarray:
    """T (5, n_d): the trim [q, θ, w, z, δ] that holds depth against a unit of each disturbance.

    Solves A·x + B·δ + E·d = 0 with z = 0 (depth is free at equilibrium: A has no z
    column), so [q, θ, w, δ] = −[A_{:, q θ w} | B]⁻¹·E·d.
    """
    if np.any(np.abs(model.A[:, State.Z]) > 1e-12):
        raise ValueError("the model's A depends on depth: no depth-free trim")
    m = np.column_stack([model.A[:, : State.Z], model.B])
    solution = -np.linalg.solve(m, e)  # rows: q, θ, w, δ
    trim = np.zeros((N_STATES + 1, e.shape[1]))
    trim[: State.Z] = solution[:3]
    trim[N_STATES] = solution[3]
    return trim


class DivingEstimator:
    """Steady-state Kalman filter of [q, θ, w, z] and constant disturbances from a measured subset.

    Parameters
    ----------
    model : VehicleModel
        Design model.
    measured : sequence of str
        Measured state names (``STATE_NAMES``), z required.
    disturbances : sequence of str
        Disturbances to estimate, from :data:`DISTURBANCE_NAMES` (may be empty).
    noise_std : sequence of 4 floats
        Sensor noise std of [q (rad/s), θ (rad), w (m/s), z (m)] (only the measured ones are used), > 0.
    process_noise : (float, float)
        Process noise std density of q̇ (rad/s²·√s) and ẇ (m/s²·√s), > 0.
    disturbance_walk : sequence of float
        Random-walk std density of each disturbance (its units per √s), > 0, one per disturbance.
    disturbance_limit : sequence of float
        |d̂_j| is clamped to this (plant units), > 0, one per disturbance.
    source : str
        For error messages.

    Raises
    ------
    ConfigError
        Unknown names, z not measured, unobservable choice, non-positive noise levels.
    """

    def __init__(
        self,
        model: VehicleModel,
        measured: Sequence[str],
        disturbances: Sequence[str] = (),
        noise_std: Sequence[float] = (0.002, 0.002, 0.02, 0.02),
        process_noise: Sequence[float] = (0.01, 0.05),
        disturbance_walk: Sequence[float] | None = None,
        disturbance_limit: Sequence[float] | None = None,
        source: str = "<estimator>",
    ) -> None:
        self.model = model
        self.measured = measured_indices(measured, source)
        self.disturbances = tuple(disturbances)
        check_observable(model, measured, disturbances, source)
        n_d = len(self.disturbances)
        self.n_disturbances = n_d
        self.e = disturbance_matrix(model, self.disturbances, source)
        self.a, self.b = augmented_model(model, self.e)
        self.n = self.a.shape[0]
        self.c = np.eye(self.n)[list(self.measured)]
        noise_std = np.asarray(noise_std, float)
        if (
            noise_std.shape != (N_STATES,)
            or np.any(~np.isfinite(noise_std))
            or np.any(noise_std[list(self.measured)] <= 0)
        ):
            raise ConfigError(
                source,
                "estimator.noise_std",
                f"need 4 finite values, > 0 for the measured states, got {noise_std.tolist()}",
            )
        self.noise_std = noise_std
        process = np.asarray(process_noise, float)
        if process.shape != (2,) or np.any(~np.isfinite(process)) or np.any(process <= 0):
            raise ConfigError(
                source, "estimator.process_noise", f"need 2 values > 0, got {process.tolist()}"
            )
        self.process_noise = process
        walk = (
            np.full(n_d, 1.0) if disturbance_walk is None else np.asarray(disturbance_walk, float)
        )
        limit = (
            np.full(n_d, np.inf)
            if disturbance_limit is None
            else np.asarray(disturbance_limit, float)
        )
        for key, values in (
            ("estimator.disturbance_walk", walk),
            ("estimator.disturbance_limit", limit),
        ):
            if values.shape != (n_d,) or np.any(np.isnan(values)) or np.any(values <= 0):
                raise ConfigError(
                    source,
                    key,
                    f"need {n_d} values > 0 (one per disturbance), got {values.tolist()}",
                )
        self.disturbance_walk = walk
        self.disturbance_limit = limit
        self.trim = trim_matrix(model, self.e)
        self.reset()

    # -- design --------------------------------------------------------------------------
    def _process_density(self) -> np.ndarray:
        q = np.zeros(self.n)
        q[State.Q], q[State.W] = self.process_noise
        q[State.THETA] = KINEMATIC_PROCESS_SHARE * self.process_noise[0]
        q[State.Z] = KINEMATIC_PROCESS_SHARE * self.process_noise[1]
        q[N_STATES:] = self.disturbance_walk
        return q**2

    def discretize(self, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """ZOH (A_d, B_d) of the augmented model over ``step_ns`` ns (cached)."""
        return zoh(self.a, self.b, step_ns)

    def gain(self, step_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Steady-state (K, posterior covariance P⁺) for a step of ``step_ns`` (rounded to 1 ms, cached).

        ``control.dlqe`` gives the a-priori covariance P⁻ of the DARE for
        x[k+1] = A_d·x + w (Q_d = Q·h, a white density sampled over h) and y = C·x + v (R);
        the filter (current-estimate) gain is K = P⁻Cᵀ(C·P⁻Cᵀ + R)⁻¹, P⁺ = (I − K·C)·P⁻.
        """
        key = max(1, int(round(step_ns / GAIN_RESOLUTION_NS)))
        if key not in self._gains:
            h = key * GAIN_RESOLUTION_NS
            ad, _ = self.discretize(h)
            qd = np.diag(self._process_density() * h * 1e-9)
            r = np.diag(self.noise_std[list(self.measured)] ** 2)
            _, prior, _ = control.dlqe(ad, np.eye(self.n), self.c, qd, r)
            prior = np.asarray(prior, float)
            k = prior @ self.c.T @ np.linalg.inv(self.c @ prior @ self.c.T + r)
            posterior = (np.eye(self.n) - k @ self.c) @ prior
            self._gains[key] = (k, 0.5 * (posterior + posterior.T))
        return self._gains[key]

    # -- running -------------------------------------------------------------------------
    def reset(self, keep_disturbance: bool = False) -> None:
        """Forget the state; the next :meth:`step` re-initializes from its measurement.

        ``keep_disturbance``: keep d̂ (buoyancy and trim do not change during an input
        outage, and no update happens without data, so d̂ cannot wind up meanwhile; keeping
        it avoids re-learning the trim, i.e. a plane jump of the trim angle).
        """
        if not hasattr(self, "_gains"):
            self._gains: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        kept = getattr(self, "estimate", None) if keep_disturbance else None
        self.estimate: np.ndarray | None = None
        self._kept_disturbance = None if kept is None else kept[..., N_STATES:].copy()
        self.last_stamp_ns: int | None = None
        self.covariance = self.gain(10_000_000)[1]

    @property
    def initialized(self) -> bool:
        """True after the first measurement since :meth:`reset`."""
        return self.estimate is not None

    def _initial(self, measured: np.ndarray) -> np.ndarray:
        estimate = np.zeros(measured.shape[:-1] + (self.n,))
        for i in self.measured:
            estimate[..., i] = measured[..., i]
        if State.W not in self.measured and State.THETA in self.measured:
            estimate[..., State.W] = self.model.forward_speed * measured[..., State.THETA]  # ż ≈ 0
        if self._kept_disturbance is not None:
            estimate[..., N_STATES:] = self._kept_disturbance
        return estimate

    def step(
        self, stamp_ns: int, measured: np.ndarray, applied_plane: np.ndarray | float
    ) -> np.ndarray:
        """Predict over the interval since the last stamp with ``applied_plane``, update with ``measured``.

        Parameters
        ----------
        stamp_ns : int
            Time of the measurement, ns (must increase).
        measured : ndarray (..., 4)
            [q, θ, w, z]; only the measured entries are read (the others may be anything, even NaN).
        applied_plane : float or ndarray (...)
            The plane held over the interval that just ended, rad.

        Returns
        -------
        ndarray (..., 4 + n_d)
            Posterior [q̂, θ̂, ŵ, ẑ, d̂…].
        """
        measured = np.asarray(measured, dtype=float)
        if self.estimate is None:
            self.estimate = self._initial(measured)
            self.last_stamp_ns = int(stamp_ns)
            return self.estimate
        step_ns = int(stamp_ns) - self.last_stamp_ns
        if step_ns <= 0:
            raise ValueError(
                f"stamp {stamp_ns} ns does not increase (last {self.last_stamp_ns} ns)"
            )
        ad, bd = self.discretize(step_ns)
        k, self.covariance = self.gain(step_ns)
        prior = (
            einsum("...j,ij->...i", self.estimate, ad)
            + bd * np.asarray(applied_plane, dtype=float)[..., None]
        )
        # C order: indexing the last axis with a list gives a batch column-major strides, and
        # einsum then sums in another order than for one vehicle (run i ≠ the single run by ~1 ulp)
        innovation = np.ascontiguousarray(
            measured[..., list(self.measured)] - prior[..., list(self.measured)]
        )
        posterior = prior + einsum("...j,ij->...i", innovation, k)
        if self.n_disturbances:
            posterior[..., N_STATES:] = np.clip(
                posterior[..., N_STATES:], -self.disturbance_limit, self.disturbance_limit
            )
        self.estimate = posterior
        self.last_stamp_ns = int(stamp_ns)
        return posterior

    @property
    def state(self) -> np.ndarray:
        """Posterior [q̂, θ̂, ŵ, ẑ] (..., 4)."""
        if self.estimate is None:
            raise RuntimeError("no measurement yet")
        return self.estimate[..., :N_STATES]

    @property
    def disturbance(self) -> np.ndarray:
        """Posterior d̂ (..., n_d), plant units, in the order of ``disturbances``."""
        if self.estimate is None:
            raise RuntimeError("no measurement yet")
        return self.estimate[..., N_STATES:]

    def trim_for(self, disturbance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_trim (..., 4), δ_trim (...)): the equilibrium offset that cancels ``disturbance`` at constant depth."""
        offset = einsum("...j,ij->...i", np.asarray(disturbance, float), self.trim)
        return offset[..., :N_STATES], offset[..., N_STATES]
