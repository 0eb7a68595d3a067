"""Wave spectra of a sea state, deep-water wave kinematics and encounter frequency (no rclpy).

Every spectrum here is a one-sided wave-elevation spectrum in angular frequency,
``S(ω)`` in m²·s/rad, normalised so that its zeroth moment is ``m0 = Hs²/16``
(significant wave height ``Hs = 4·√m0``).

References
----------
.. [Faltinsen1990] O. M. Faltinsen, *Sea Loads on Ships and Offshore Structures*,
   Cambridge University Press, 1990: §2.2 (the ITTC / Pierson–Moskowitz spectrum
   from ``Hs`` and the modal period ``T0``) and Table 2.3 (North Atlantic sea states).
.. [Hasselmann1973] K. Hasselmann et al., "Measurements of wind-wave growth and swell
   decay during the Joint North Sea Wave Project (JONSWAP)", *Dtsch. Hydrogr. Z.*
   A8(12), 1973.
.. [DNV2010] DNV-RP-C205, *Environmental Conditions and Environmental Loads*, 2010,
   §3.5.5 (JONSWAP form: spectral width σ = 0.07 / 0.09, normalisation).
.. [Fossen2011] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion
   Control*, Wiley, 2011, §8.1–8.2 (encounter frequency, deep-water dispersion).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

GRAVITY = 9.81
"""m/s², acceleration of gravity (the value of [Faltinsen1990] and Jensen et al. 2004)."""

SPECTRA: tuple[str, ...] = ("ittc", "jonswap")
"""Names accepted by :func:`wave_spectrum`."""

SEA_STATES: dict[int, tuple[float, float]] = {
    2: (0.30, 7.5),
    3: (0.88, 7.5),
    4: (1.88, 8.8),
    5: (3.25, 9.7),
}
"""Sea state number → (significant wave height Hs in m, modal period T0 in s).

North Atlantic, [Faltinsen1990] Table 2.3 (most probable modal period of each state).
"""


def sea_state_parameters(sea_state: int) -> tuple[float, float]:
    """Significant wave height and modal period of a tabulated sea state.

    Parameters
    ----------
    sea_state : int
        Sea state number, one of the keys of :data:`SEA_STATES` (2–5).

    Returns
    -------
    tuple of float
        ``(Hs, T0)``: significant wave height (m) and modal period (s).

    Raises
    ------
    KeyError
        If the sea state is not tabulated.
    """
    if sea_state not in SEA_STATES:
        raise KeyError(f"sea state {sea_state} is not tabulated; known: {sorted(SEA_STATES)}")
    return SEA_STATES[sea_state]


def pierson_moskowitz(omega: np.ndarray | float, hs: float, t0: float) -> np.ndarray:
    """ITTC / modified Pierson–Moskowitz spectrum ``S(ω) = A ω⁻⁵ exp(−B ω⁻⁴)``.

    ``A = 487·Hs²/T0⁴`` and ``B = 1949/T0⁴`` ([Faltinsen1990] §2.2); these are
    ``A = (5/16)·Hs²·ωp⁴`` and ``B = (5/4)·ωp⁴`` with ``ωp = 2π/T0``, so the peak is
    at ``ωp`` and ``m0 = A/(4B) = Hs²/16`` (to the 3-digit rounding of 487 and 1949).

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency, rad/s (``ω ≤ 0`` gives 0).
    hs : float
        Significant wave height, m.
    t0 : float
        Modal (peak) period, s.

    Returns
    -------
    ndarray
        Spectral density, m²·s/rad, with ``omega``'s shape.
    """
    omega = np.asarray(omega, dtype=float)
    a = 487.0 * hs**2 / t0**4
    b = 1949.0 / t0**4
    safe = np.where(omega > 0.0, omega, 1.0)
    return np.where(omega > 0.0, a * safe**-5 * np.exp(-b * safe**-4), 0.0)


def _peak_shape(omega: np.ndarray, omega_p: float, gamma: float) -> np.ndarray:
    """``γ^r`` with ``r = exp(−(ω−ωp)²/(2σ²ωp²))``, σ = 0.07 below the peak, 0.09 above."""
    sigma = np.where(omega <= omega_p, 0.07, 0.09)
    return gamma ** np.exp(-((omega - omega_p) ** 2) / (2.0 * sigma**2 * omega_p**2))


@lru_cache(maxsize=64)
def jonswap_normalisation(gamma: float) -> float:
    """Factor that gives the JONSWAP spectrum the zeroth moment ``Hs²/16``.

    ``∫ S_PM·γ^r dω / ∫ S_PM dω`` computed numerically (it depends on γ only); it is
    ``1/Aγ`` with ``Aγ ≈ 1 − 0.287·ln γ`` the approximation of [DNV2010] §3.5.5.

    Parameters
    ----------
    gamma : float
        Peak enhancement factor γ ≥ 1.

    Returns
    -------
    float
        Dimensionless divisor of ``S_PM·γ^r``.
    """
    x = np.linspace(0.2, 12.0, 120001)  # ω/ωp; the PM tail beyond 12 ωp holds < 1e-4 of m0
    pm = pierson_moskowitz(x, 1.0, 2.0 * np.pi)  # ωp = 1
    enhanced = pm * _peak_shape(x, 1.0, gamma)
    return float(np.trapezoid(enhanced, x) / np.trapezoid(pm, x))


def jonswap(omega: np.ndarray | float, hs: float, t0: float, gamma: float = 3.3) -> np.ndarray:
    """JONSWAP spectrum: the ITTC spectrum sharpened at the peak by ``γ^r``.

    ``S_J(ω) = S_PM(ω)·γ^r / N(γ)``, ``r = exp(−(ω−ωp)²/(2σ²ωp²))``, σ = 0.07 for
    ``ω ≤ ωp`` and 0.09 above ([Hasselmann1973], [DNV2010] §3.5.5), ``ωp = 2π/T0``,
    and ``N(γ)`` (:func:`jonswap_normalisation`) keeps ``m0 = Hs²/16``.  γ = 1 is
    the ITTC spectrum; γ = 3.3 the mean JONSWAP value.

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency, rad/s.
    hs : float
        Significant wave height, m.
    t0 : float
        Modal (peak) period, s.
    gamma : float
        Peak enhancement factor, ≥ 1.

    Returns
    -------
    ndarray
        Spectral density, m²·s/rad.
    """
    omega = np.asarray(omega, dtype=float)
    omega_p = 2.0 * np.pi / t0
    return (
        pierson_moskowitz(omega, hs, t0)
        * _peak_shape(omega, omega_p, gamma)
        / jonswap_normalisation(float(gamma))
    )


def wave_spectrum(
    omega: np.ndarray | float, hs: float, t0: float, kind: str = "ittc", gamma: float = 3.3
) -> np.ndarray:
    """The spectrum named ``kind`` (``"ittc"`` or ``"jonswap"``), m²·s/rad.

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency, rad/s.
    hs : float
        Significant wave height, m.
    t0 : float
        Modal (peak) period, s.
    kind : str
        ``"ittc"`` (:func:`pierson_moskowitz`) or ``"jonswap"`` (:func:`jonswap`).
    gamma : float
        JONSWAP peak enhancement (ignored for ``"ittc"``).

    Returns
    -------
    ndarray
        Spectral density, m²·s/rad.

    Raises
    ------
    ValueError
        For an unknown ``kind``.
    """
    if kind == "ittc":
        return pierson_moskowitz(omega, hs, t0)
    if kind == "jonswap":
        return jonswap(omega, hs, t0, gamma)
    raise ValueError(f"spectrum must be one of {SPECTRA}, got {kind!r}")


def spectral_moment(omega: np.ndarray, density: np.ndarray, order: int) -> float:
    """``m_n = ∫ ωⁿ S(ω) dω`` by the trapezoidal rule on the given grid.

    Parameters
    ----------
    omega : ndarray
        Increasing angular-frequency grid, rad/s.
    density : ndarray
        Spectral density on that grid (m²·s/rad for elevation).
    order : int
        Moment order n.

    Returns
    -------
    float
        ``m_n`` in (units of density)·(rad/s)^(n+1).
    """
    return float(np.trapezoid(omega**order * density, omega))


def deep_water_wavenumber(omega: np.ndarray | float) -> np.ndarray:
    """Deep-water dispersion ``k = ω²/g`` (rad/m) for angular frequency ``ω`` (rad/s)."""
    omega = np.asarray(omega, dtype=float)
    return omega**2 / GRAVITY


def orbital_decay(omega: np.ndarray | float, depth: float) -> np.ndarray:
    """Ratio of the wave orbital motion at ``depth`` (m below the mean surface) to the surface's.

    Linear deep-water waves: particle displacement, velocity and acceleration all
    decay as ``exp(−k·d)`` with ``k = ω²/g`` ([Faltinsen1990] §2.1).  At 10 m an
    8.8 s wave keeps 60 %, a 5 s wave 20 %; the cage, hung from the ship, keeps the
    full ship heave instead (see :mod:`auv_cage_target.tether`).

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency, rad/s.
    depth : float
        Depth below the mean free surface, m (≥ 0).

    Returns
    -------
    ndarray
        Dimensionless factor in (0, 1].
    """
    return np.exp(-deep_water_wavenumber(omega) * depth)


def encounter_frequency(omega: np.ndarray | float, speed: float, heading: float) -> np.ndarray:
    """Frequency seen by a ship at ``speed`` in waves from ``heading``: ``ωe = |ω − ω²U cos β / g|``.

    Parameters
    ----------
    omega : float or ndarray
        Wave angular frequency (absolute, earth-fixed), rad/s.
    speed : float
        Ship speed U, m/s.
    heading : float
        Wave heading β, rad: the angle between the ship's course and the waves'
        direction of travel, β = π head seas, 0 following seas ([Fossen2011] §8.1).

    Returns
    -------
    ndarray
        Encounter angular frequency, rad/s (≥ 0).
    """
    omega = np.asarray(omega, dtype=float)
    return np.abs(omega - omega**2 * speed * np.cos(heading) / GRAVITY)
