"""Heave and pitch of the launch ship in regular waves, and the heave of its crane tip (no rclpy).

Closed-form response amplitude operators of a homogeneously loaded box-shaped
hull after Jensen, Mansour & Olsen (2004) [Jensen2004]; the same expressions as
NetSSE's ``heaveCF`` / ``pitchCF`` (Mounet & Nielsen, DTU).

Frames and signs (the seakeeping convention of [Faltinsen1990] §7): x forward
from midships, z **up**; heave ξ3 up positive; pitch ξ5 positive **bow down**
(right-handed about a port-pointing y).  The vertical motion of a point at
longitudinal position x is then ``ξ3 − x·ξ5`` ([Faltinsen1990] eq. 7.1).  Waves
travel at heading β relative to the ship's course (β = 180° head seas) with the
elevation ``ζ(x, t) = Re[a·exp(i(ωe t − k x cos β))]`` in the ship's frame.

The complex RAOs returned here are per unit wave amplitude and referred to the
wave elevation at midships:

* heave ``H3 = η·F`` is real: the Froude–Krylov force on the box is the integral of
  the elevation over its length, which for the symmetric box is in phase (or, for
  waves shorter than the hull, in antiphase) with the elevation at midships;
* pitch ``H5 = i·sign(cos β)·η·G`` (rad/m): the moment is the first moment of the
  elevation, 90° out of phase, with the sign that makes the hull follow the wave
  slope in long waves (``H5 → i·k·cos β``, i.e. ``ξ5 = −∂ζ/∂x``).

[Jensen2004] give amplitudes with the resonance factor η taken real (they neglect
the phase lag of the heave/pitch resonance); so do we.

References
----------
.. [Jensen2004] J. J. Jensen, A. E. Mansour, A. S. Olsen, "Estimation of ship motions
   using closed-form expressions", *Ocean Engineering* 31(1), 61–85, 2004,
   doi:10.1016/S0029-8018(03)00108-2.
.. [Faltinsen1990] O. M. Faltinsen, *Sea Loads on Ships and Offshore Structures*,
   Cambridge University Press, 1990.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_cage_target.spectrum import GRAVITY

_SMALL_WAVENUMBER = 1e-9
"""rad/m, floor on k (the closed forms divide by k)."""
_SMALL_ALPHA = 1e-6
"""Floor on |α| = |ωe/ω| (the damping term divides by α³)."""


@dataclass(frozen=True)
class BoxHull:
    """Main dimensions of the launch ship, treated as a box-like hull.

    The defaults are a 75 m offshore support vessel (typical of ships that launch
    and recover AUVs and ROV cages: L ≈ 70–90 m, B ≈ 16–20 m, T ≈ 5–7 m, Cb ≈ 0.65–0.75).

    Attributes
    ----------
    length : float
        Length between perpendiculars L, m.
    beam : float
        Breadth B, m.
    draft : float
        Draught T, m.
    block_coefficient : float
        Cb; [Jensen2004] use the beam ``B·Cb`` of the equivalent box.
    """

    length: float = 75.0
    beam: float = 17.0
    draft: float = 6.0
    block_coefficient: float = 0.7


def heave_pitch_rao(
    omega: np.ndarray | float, hull: BoxHull, speed: float = 0.0, heading: float = np.pi
) -> tuple[np.ndarray, np.ndarray]:
    """Complex heave and pitch RAOs of a box-like hull ([Jensen2004], vertical motions).

    With ``k = ω²/g``, ``ke = |k cos β|``, ``Fn = U/√(gL)``, ``α = 1 − Fn·√(kL)·cos β``
    (``= ωe/ω``), ``Bc = B·Cb``, ``A = 2 sin(k α² Bc/2)·exp(−k α² T)``,
    ``κ = exp(−k T)``, ``f = √((1 − kT)² + (A²/(k Bc α³))²)``,
    ``η = 1/√((1 − 2 k T α²)² + (A²/(k Bc α²))²)`` and ``u = ke L/2``:

    * ``F = κ·f·sin(u)/u``                           (heave excitation, m/m)
    * ``G = κ·f·(6/(u² L))·(sin u − u cos u)``       (pitch excitation, rad/m)
    * ``H3 = η·F``, ``H5 = i·sign(cos β)·η·G``.

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency (absolute), rad/s, > 0.
    hull : BoxHull
        The ship's main dimensions.
    speed : float
        Ship speed U, m/s (≥ 0).
    heading : float
        Wave heading β, rad (π = head seas).

    Returns
    -------
    tuple of ndarray
        ``(H3, H5)``: heave (m per m of wave amplitude, up positive) and pitch
        (rad per m, bow down positive), complex, with ``omega``'s shape.
    """
    omega = np.asarray(omega, dtype=float)
    length, beam_c, draft = hull.length, hull.beam * hull.block_coefficient, hull.draft
    cos_b = float(np.cos(heading))
    if abs(cos_b) < 1e-12:
        cos_b = 0.0
    k = np.maximum(omega**2 / GRAVITY, _SMALL_WAVENUMBER)
    froude = speed / np.sqrt(GRAVITY * length)
    alpha = 1.0 - froude * np.sqrt(k * length) * cos_b
    alpha = np.where(np.abs(alpha) < _SMALL_ALPHA, _SMALL_ALPHA, alpha)
    ke = np.abs(k * cos_b)
    a_term = 2.0 * np.sin(k * alpha**2 * beam_c / 2.0) * np.exp(-k * alpha**2 * draft)
    kappa = np.exp(-k * draft)
    f = np.sqrt((1.0 - k * draft) ** 2 + (a_term**2 / (k * beam_c * alpha**3)) ** 2)
    eta = 1.0 / np.sqrt(
        (1.0 - 2.0 * k * draft * alpha**2) ** 2 + (a_term**2 / (k * beam_c * alpha**2)) ** 2
    )
    u = ke * length / 2.0
    heave_shape = np.sinc(u / np.pi)  # sin(u)/u, 1 at u = 0
    small = u < 1e-3
    u_safe = np.where(small, 1.0, u)
    pitch_shape = np.where(
        small,
        (6.0 / length) * (u / 3.0 - u**3 / 30.0),
        (6.0 / (u_safe**2 * length)) * (np.sin(u_safe) - u_safe * np.cos(u_safe)),
    )
    h3 = (eta * kappa * f * heave_shape).astype(complex)
    h5 = 1j * np.sign(cos_b) * eta * kappa * f * pitch_shape
    return h3, h5


def tip_heave_rao(
    omega: np.ndarray | float,
    hull: BoxHull,
    speed: float = 0.0,
    heading: float = np.pi,
    lever_arm: float = 0.0,
) -> np.ndarray:
    """Complex RAO of the crane / A-frame tip's vertical motion: ``H3 − x·H5``.

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency (absolute), rad/s.
    hull : BoxHull
        The ship's main dimensions.
    speed : float
        Ship speed U, m/s.
    heading : float
        Wave heading β, rad (π = head seas).
    lever_arm : float
        Longitudinal position x of the tip from midships, m, forward positive
        (a stern A-frame is at about ``−L/2``; a midships crane or moonpool at 0).

    Returns
    -------
    ndarray
        Tip heave (up positive) per m of wave amplitude at midships, complex.
    """
    h3, h5 = heave_pitch_rao(omega, hull, speed, heading)
    return h3 - lever_arm * h5
