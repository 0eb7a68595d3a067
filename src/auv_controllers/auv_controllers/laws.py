"""The two control laws, as pure functions of the state and the reference trajectory.

Both are written about a reference state x_ref (with its derivative ẋ_ref) and a
reference plane δ_ff:

* LQ servo (eq. 22–23): δ = δ_ff − G·(x − x_ref).  With x_ref = [0, 0, 0, r] and
  δ_ff = 0 this is the paper's δ = −G·x + g_z·r.
* SMC (eq. 17, 24): σ = sᵀ(x − x_ref),
  δ = −(sᵀB)⁻¹·[sᵀA·x − sᵀẋ_ref + η·sat(σ/φ)], the boundary layer φ > 0 replacing
  sign(σ) so the plane does not chatter.

Shapes: x, x_ref, ẋ_ref (..., 4); the result has shape (...).
"""

from __future__ import annotations

import numpy as np

from auv_controllers.design import SmcDesign
from auv_dynamics.einsum import einsum


def lq_servo_law(
    x: np.ndarray, x_ref: np.ndarray, plane_ff: np.ndarray | float, gain: np.ndarray
) -> np.ndarray:
    """δ = δ_ff − G·(x − x_ref), rad."""
    return plane_ff - einsum("...j,j->...", x - x_ref, gain)


def sliding_variable(x: np.ndarray, x_ref: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """σ = sᵀ(x − x_ref)."""
    return einsum("...j,j->...", x - x_ref, surface)


def smc_law(
    x: np.ndarray,
    x_ref: np.ndarray,
    x_ref_rate: np.ndarray,
    design: SmcDesign,
    state_matrix: np.ndarray,
    eta: float,
    boundary_layer: float,
    extra: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """δ = −(sᵀB)⁻¹·[sᵀA·x − sᵀẋ_ref + η·sat(σ/φ)], rad (unlimited).

    ``design`` may be any object with ``surface`` (s) and ``surface_input_gain`` (sᵀB).
    ``extra`` = (σ_e, σ̇_e): a further term of σ whose derivative does not depend on δ
    (the internal-model resonator), added to σ and cancelled in σ̇.
    """
    if boundary_layer <= 0:
        raise ValueError(f"boundary layer phi must be > 0, got {boundary_layer}")
    s = design.surface
    sigma = sliding_variable(x, x_ref, s)
    drift = einsum("...j,j->...", x, s @ state_matrix) - einsum("...j,j->...", x_ref_rate, s)
    if extra is not None:
        sigma = sigma + extra[0]
        drift = drift + extra[1]
    switching = eta * np.clip(sigma / boundary_layer, -1.0, 1.0)
    return -(drift + switching) / design.surface_input_gain
