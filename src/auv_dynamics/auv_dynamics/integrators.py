"""Integrators kept apart from the model: exact ZOH for the linear model, RK4 otherwise."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from auv_dynamics.dynamics import DivingParams, _matvec

Derivative = Callable[[float, np.ndarray, np.ndarray, DivingParams], np.ndarray]


@dataclass(frozen=True)
class ZeroOrderHold:
    """Exact discretization of ẋ = A x + B δ + MM⁻¹ d for a held δ over one step h.

    ``x[k+1] = Ad x[k] + Bd δ[k] + dd`` with ``[Ad Bd] = expm([[A, B], [0, 0]]·h)``
    (the matrix-exponential form of ``scipy.signal.cont2discrete(method='zoh')``,
    batched over leading axes).
    """

    state_matrix: np.ndarray
    input_vector: np.ndarray
    disturbance_offset: np.ndarray
    step: float

    @classmethod
    def from_params(cls, params: DivingParams, step: float) -> ZeroOrderHold:
        """Discretize with time step ``step`` (s) every model in ``params``."""
        a = np.matmul(params.mass_inverse, params.system_matrix)
        b = _matvec(params.mass_inverse, params.input_matrix)
        d = _matvec(params.mass_inverse, params.disturbance)
        batch = a.shape[:-2]
        block = np.zeros(batch + (6, 6))
        block[..., :4, :4] = a * step
        block[..., :4, 4] = b * step
        block[..., :4, 5] = d * step
        phi = expm(block)
        return cls(phi[..., :4, :4], phi[..., :4, 4], phi[..., :4, 5], float(step))

    def advance(self, x: np.ndarray, u: np.ndarray | float) -> np.ndarray:
        """State one step later, the plane held at ``u`` (rad) over the step."""
        u = np.asarray(u, dtype=float)
        # One vehicle or a batch: the same operations in the same order (einsum, then the sums),
        # so run i of a batch equals the single run bit for bit.
        out = _matvec(self.state_matrix, x)
        if out.ndim == 2:  # a batch: sum in place (no temporaries of (N, 4))
            out += self.input_vector * u[..., None]
            out += self.disturbance_offset
            return out
        return out + self.input_vector * u[..., None] + self.disturbance_offset


def rk4_step(
    f: Derivative,
    t: float,
    x: np.ndarray,
    u: np.ndarray | float,
    params: DivingParams,
    step: float,
) -> np.ndarray:
    """One classical fixed-step Runge–Kutta-4 step of ``f`` with ``u`` held over the step."""
    k1 = f(t, x, u, params)
    k2 = f(t + step / 2, x + step / 2 * k1, u, params)
    k3 = f(t + step / 2, x + step / 2 * k2, u, params)
    k4 = f(t + step, x + step * k3, u, params)
    return x + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
