"""Derivative functions ``f(t, x, u, params) -> ẋ`` of the diving model (no integrator here).

Both functions accept a leading batch dimension: ``x`` of shape ``(..., 4)``,
``u`` of shape ``(...)``, and parameters whose arrays broadcast against them
(one model for all, or one per run as in a Monte-Carlo batch).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from auv_dynamics.einsum import einsum
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import State


@dataclass(frozen=True)
class DivingParams:
    """Arrays of one or many diving models, ready for vectorised derivatives.

    Attributes
    ----------
    mass_inverse : ndarray, shape (..., 4, 4)
        MM⁻¹.
    system_matrix : ndarray, shape (..., 4, 4)
        AA.
    input_matrix : ndarray, shape (..., 4)
        BB.
    disturbance : ndarray, shape (..., 4)
        Constant generalized force added to the right-hand side of MM·ẋ, in the rows'
        own units: ``[pitch moment, 0, heave force, 0]`` (residual buoyancy and trim).
    forward_speed : ndarray, shape (...)
        U0, m/s.
    """

    mass_inverse: np.ndarray
    system_matrix: np.ndarray
    input_matrix: np.ndarray
    disturbance: np.ndarray
    forward_speed: np.ndarray

    @classmethod
    def from_models(
        cls,
        models: VehicleModel | Sequence[VehicleModel],
        heave_force: float | np.ndarray = 0.0,
        pitch_moment: float | np.ndarray = 0.0,
    ) -> DivingParams:
        """Stack one model or a sequence of models (batch axis first)."""
        single = isinstance(models, VehicleModel)
        group = [models] if single else list(models)
        mass_inverse = np.stack([m.mass_matrix_inverse for m in group])
        system = np.stack([m.system_matrix for m in group])
        inputs = np.stack([m.input_matrix for m in group])
        speed = np.array([m.forward_speed for m in group])
        disturbance = np.zeros((len(group), 4))
        disturbance[:, State.Q] = pitch_moment
        disturbance[:, State.W] = heave_force
        if single:
            mass_inverse, system, inputs, speed, disturbance = (
                mass_inverse[0],
                system[0],
                inputs[0],
                speed[0],
                disturbance[0],
            )
        return cls(mass_inverse, system, inputs, disturbance, speed)


def _matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``matrix @ vector`` over leading batch axes (matrix (..., n, n), vector (..., n))."""
    # einsum (no BLAS): the same summation order for one vehicle and for a batch, so run i of
    # a batch equals the single run bit for bit; cheaper than matmul on (N, 4, 4) @ (N, 4, 1).
    return einsum("...ij,...j->...i", matrix, vector)


def linear_derivative(
    t: float, x: np.ndarray, u: np.ndarray | float, params: DivingParams
) -> np.ndarray:
    """ẋ = MM⁻¹(AA·x + BB·δ + d): the linearized model of eq. (14).

    Parameters
    ----------
    t : float
        Time, s (unused: the model is time invariant).
    x : ndarray, shape (..., 4)
        State [q (rad/s), θ (rad), w (m/s), z (m)].
    u : float or ndarray, shape (...)
        Plane angle δ, rad.
    params : DivingParams

    Returns
    -------
    ndarray, shape (..., 4)
    """
    u = np.asarray(u, dtype=float)
    rhs = (
        _matvec(params.system_matrix, x) + params.input_matrix * u[..., None] + params.disturbance
    )
    return _matvec(params.mass_inverse, rhs)


def nonlinear_derivative(
    t: float, x: np.ndarray, u: np.ndarray | float, params: DivingParams
) -> np.ndarray:
    """The same model with the large-angle terms of eq. (11) and (13).

    The restoring moment is ``(z_B·B − z_G·W)·sin θ`` instead of ``·θ`` and the depth
    kinematics ``ż = w·cos θ − U0·sin θ`` instead of ``w − U0·θ``.
    """
    u = np.asarray(u, dtype=float)
    theta = x[..., State.THETA]
    rhs = (
        _matvec(params.system_matrix, x) + params.input_matrix * u[..., None] + params.disturbance
    )
    restoring = params.system_matrix[..., State.Q, State.THETA]
    rhs[..., State.Q] += restoring * (np.sin(theta) - theta)
    rhs[..., State.Z] = x[..., State.W] * np.cos(theta) - params.forward_speed * np.sin(theta)
    return _matvec(params.mass_inverse, rhs)
