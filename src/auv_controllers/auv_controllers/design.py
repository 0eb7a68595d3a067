"""Controller designs computed from the vehicle file with python-control (no hand-rolled solvers).

* LQ: ``control.lqr`` with J = ∫ (z² + ρ·δ²) dt, so Q = cᵀc with c = e_z and R = ρ.
* Pole placement: ``control.place(A, B, poles)`` with one pole at 0 for the sliding surface.
* Sliding surface: the normalized left null eigenvector s of A − B·k, sᵀ(A − B·k) = 0 (eq. 21).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from auv_dynamics.errors import ConfigError
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import N_STATES, State


@dataclass(frozen=True)
class LqDesign:
    """LQR design for the LQ servo.

    Attributes
    ----------
    rho : float
        Control weight of J = ∫ (z² + ρ·δ²) dt.
    gain : ndarray, shape (4,)
        G, rad per state unit, δ = −G·x (+ g_z·r for the servo).
    closed_loop_poles : ndarray of complex
        Eigenvalues of A − B·G.
    """

    rho: float
    gain: np.ndarray
    closed_loop_poles: np.ndarray


@dataclass(frozen=True)
class SmcDesign:
    """Sliding-mode design.

    Attributes
    ----------
    poles : ndarray of complex
        Poles placed with ``control.place`` (one at 0).
    gain : ndarray, shape (4,)
        k with eig(A − B·k) = poles; k = (sᵀB)⁻¹·sᵀA (eq. 21).
    surface : ndarray, shape (4,)
        s, unit norm, sign chosen with s_w > 0 (the paper's sign).
    surface_input_gain : float
        sᵀB, must be far from 0 (it divides the law).
    closed_loop_poles : ndarray of complex
        Eigenvalues of A − B·k.
    """

    poles: np.ndarray
    gain: np.ndarray
    surface: np.ndarray
    surface_input_gain: float
    closed_loop_poles: np.ndarray


def depth_output() -> np.ndarray:
    """c = e_z: the depth row vector."""
    c = np.zeros(N_STATES)
    c[State.Z] = 1.0
    return c


def design_lq(model: VehicleModel, rho: float) -> LqDesign:
    """LQR gain for J = ∫ (z² + ρ δ²) dt with ``control.lqr``."""
    if not np.isfinite(rho) or rho <= 0:
        raise ValueError(f"rho must be > 0, got {rho}")
    c = depth_output()
    gain, _, poles = control.lqr(model.A, model.B[:, None], np.outer(c, c), np.array([[rho]]))
    return LqDesign(float(rho), np.asarray(gain, float)[0], np.asarray(poles))


def design_smc(
    model: VehicleModel, poles: Sequence[complex], source: str = "<design>"
) -> SmcDesign:
    """Pole placement with one pole at 0 and the sliding surface from it.

    Raises
    ------
    ConfigError
        If no pole is at 0, the poles are not a conjugate set, or sᵀB ≈ 0.
    """
    poles = np.asarray(poles, dtype=complex)
    if poles.shape != (N_STATES,):
        raise ConfigError(
            source,
            "smc.poles",
            f"need {N_STATES} poles, got {poles.shape[0] if poles.ndim else 0}",
        )
    if not np.any(np.abs(poles) < 1e-12):
        raise ConfigError(source, "smc.poles", "one pole must be at 0 (the sliding direction)")
    if not np.allclose(np.sort_complex(poles), np.sort_complex(poles.conj())):
        raise ConfigError(source, "smc.poles", "complex poles must come in conjugate pairs")
    if np.any(poles.real > 1e-12):
        raise ConfigError(source, "smc.poles", "poles must not be in the right half plane")
    try:
        gain = np.asarray(control.place(model.A, model.B[:, None], poles), float)[0]
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ConfigError(source, "smc.poles", f"place() failed: {exc}") from None
    closed = model.A - np.outer(model.B, gain)
    values, left_vectors = np.linalg.eig(closed.T)
    index = int(np.argmin(np.abs(values)))
    surface = np.real(left_vectors[:, index])
    surface = surface / np.linalg.norm(surface)
    if surface[State.W] < 0:
        surface = -surface
    s_b = float(surface @ model.B)
    if abs(s_b) < 1e-9:
        raise ConfigError(
            source, "smc.poles", f"s'B = {s_b:.3g}: the plane cannot move the sliding variable"
        )
    return SmcDesign(poles, gain, surface, s_b, np.linalg.eigvals(closed))


def transmission_zeros(model: VehicleModel) -> np.ndarray:
    """Zeros of the δ → z transfer function."""
    system = control.ss(model.A, model.B[:, None], depth_output()[None, :], [[0.0]])
    return np.asarray(control.zeros(system) if hasattr(control, "zeros") else system.zeros())


def required_plane(model: VehicleModel, amplitude: float, period: float) -> float:
    """Plane amplitude (rad) the vehicle ``model`` needs to heave ``amplitude`` m at ``period`` s.

    Perfect tracking of a sinusoidal cage in steady state: |δ| = amplitude / |G_zδ(jω)|,
    G_zδ the depth-per-plane transfer function of the (linear) model, evaluated with
    ``control.ss(...)(jω)``.  Above the plane limit no controller can follow the cage.
    """
    if not (amplitude >= 0 and period > 0):
        raise ValueError(f"need amplitude >= 0 m and period > 0 s, got {amplitude}, {period}")
    system = control.ss(model.A, model.B[:, None], depth_output()[None, :], 0.0)
    gain = abs(complex(np.squeeze(system(2j * np.pi / period))))
    return float(amplitude / gain) if gain > 0 else float("inf")


def required_planes(models: Sequence[VehicleModel], amplitude: float, period: float) -> np.ndarray:
    """:func:`required_plane` of every model at once (rad): |G_zδ(jω)| = |c·(jωI − A)⁻¹·B| by a
    batched complex solve (one call for a whole Monte-Carlo set, not a loop over the models)."""
    if not (amplitude >= 0 and period > 0):
        raise ValueError(f"need amplitude >= 0 m and period > 0 s, got {amplitude}, {period}")
    a = np.stack([np.asarray(m.A, float) for m in models])
    b = np.stack([np.asarray(m.B, float) for m in models])
    s = 2j * np.pi / period
    response = np.linalg.solve(s * np.eye(a.shape[-1]) - a, b[..., None].astype(complex))[..., 0]
    gain = np.abs(response @ depth_output())
    with np.errstate(divide="ignore"):
        return np.where(gain > 0, amplitude / gain, np.inf)
