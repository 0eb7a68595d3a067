"""The cage's heave in an irregular sea: spectrum → ship RAO → crane tip → tether → cage (no rclpy).

Linear superposition ([Faltinsen1990] §2.2, [Fossen2011] §8.2.2): the sea at the
ship is a sum of N regular components

    ζ(t) = Σ aᵢ cos(ωeᵢ t + φᵢ),    aᵢ = √(2 S(ωᵢ) Δω),

with independent uniform random phases φᵢ, and every linear response is the same
sum with each component multiplied by its complex transfer function.  The cage
heave (up) is

    hc(t) = Σ aᵢ |Hᵢ| cos(ωeᵢ t + φᵢ + arg Hᵢ),   Hᵢ = Htip(ωᵢ)·Tr(ωeᵢ),

with ``Htip`` the crane-tip RAO (:func:`auv_cage_target.ship.tip_heave_rao`) and
``Tr`` the tether transmissibility (:class:`auv_cage_target.tether.Tether`).  The
published depth is NED, positive **down**: ``depth(t) = depth0 − hc(t)``, so a ship
heave *up* makes the cage *shallower*.  Heave rate and acceleration are the exact
time derivatives of the same sum.

Frequencies: the band ``[0.6 ωp, 4 ωp]`` (``ωp = 2π/T0``), which holds all but
≈ 0.5 % of the ITTC spectrum's energy (the fraction below ω is ``exp(−1.25 (ωp/ω)⁴)``),
is cut into N equal bins of width Δω and one frequency is drawn uniformly inside
each bin (stratified sampling).  The jitter makes the sum aperiodic: with equally
spaced frequencies it would repeat every ``2π/Δω`` (≈ 13 min at sea state 4 with
N = 300); with it the sample variance still equals ``Σ aᵢ²/2 ≈ m0``.  Frequencies
and phases come from ``numpy.random.default_rng(seed)``: the same seed gives the same
series, bit for bit; another seed another realisation of the same sea.

Ship speed enters through the encounter frequency ``ωe = |ω − ω²U cos β/g|``
(the RAO itself is evaluated at the wave frequency, as in [Jensen2004]); when
``ω − ω²U cos β/g`` is negative (fast in following seas) the component runs backwards,
which for a random phase is the same process.

References
----------
.. [Faltinsen1990] O. M. Faltinsen, *Sea Loads on Ships and Offshore Structures*, 1990.
.. [Fossen2011] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion
   Control*, Wiley, 2011.
.. [Jensen2004] J. J. Jensen, A. E. Mansour, A. S. Olsen, *Ocean Engineering* 31, 2004.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from auv_cage_target.sample import CageSample
from auv_cage_target.ship import BoxHull, tip_heave_rao
from auv_cage_target.spectrum import deep_water_wavenumber, encounter_frequency, wave_spectrum
from auv_cage_target.tether import Tether

BAND_LOW = 0.6
"""Lower edge of the synthesised band, in units of ωp."""
BAND_HIGH = 4.0
"""Upper edge of the synthesised band, in units of ωp."""
_CHUNK = 4096
"""Samples evaluated at once (bounds the N × chunk work array)."""


@dataclass(frozen=True)
class SeaConditions:
    """Everything that defines the sea, the ship and the cable.

    Attributes
    ----------
    significant_wave_height : float
        Hs, m.
    modal_period : float
        T0, s.
    spectrum : str
        ``"ittc"`` or ``"jonswap"``.
    gamma : float
        JONSWAP peak enhancement (unused for ITTC).
    ship_speed : float
        U, m/s.
    wave_heading : float
        β, rad; π = head seas.
    lever_arm : float
        Crane-tip position forward of midships, m.
    hull : BoxHull
        The ship.
    tether : Tether
        Cable and cage.
    """

    significant_wave_height: float
    modal_period: float
    spectrum: str = "ittc"
    gamma: float = 3.3
    ship_speed: float = 0.0
    wave_heading: float = np.pi
    lever_arm: float = 0.0
    hull: BoxHull = field(default_factory=BoxHull)
    tether: Tether = field(default_factory=Tether)

    def wave_density(self, omega: np.ndarray | float) -> np.ndarray:
        """Wave-elevation spectrum ``S(ω)``, m²·s/rad."""
        return wave_spectrum(
            omega, self.significant_wave_height, self.modal_period, self.spectrum, self.gamma
        )

    def encounter(self, omega: np.ndarray | float) -> np.ndarray:
        """Encounter frequency ``ωe(ω)``, rad/s."""
        return encounter_frequency(omega, self.ship_speed, self.wave_heading)

    def cage_rao(self, omega: np.ndarray | float) -> np.ndarray:
        """Complex cage heave (up) per m of wave amplitude: ``Htip(ω)·Tr(ωe)``."""
        tip = tip_heave_rao(omega, self.hull, self.ship_speed, self.wave_heading, self.lever_arm)
        return tip * self.tether.transmissibility(self.encounter(omega))


@dataclass(frozen=True)
class HeaveStatistics:
    """Spectral statistics of the cage heave (from the response spectrum).

    Attributes
    ----------
    significant_heave : float
        ``4·√m0`` of the cage heave, m (the significant double amplitude, "H1/3").
    heave_std : float
        ``√m0``, m.
    heave_rate_std : float
        ``√m2``, m/s.
    heave_acceleration_std : float
        ``√m4``, m/s².
    mean_period : float
        ``T1 = 2π·m0/m1``, s (moments in encounter frequency).
    zero_crossing_period : float
        ``Tz = 2π·√(m0/m2)``, s.
    """

    significant_heave: float
    heave_std: float
    heave_rate_std: float
    heave_acceleration_std: float
    mean_period: float
    zero_crossing_period: float


def heave_statistics(
    conditions: SeaConditions, omega_max: float = 8.0, points: int = 40001
) -> HeaveStatistics:
    """Moments ``m_n = ∫ ωeⁿ |H(ω)|² S(ω) dω`` of the cage heave, by quadrature.

    Independent of the random synthesis: it integrates the response spectrum on a
    fine grid over ``(0, omega_max]``.

    Parameters
    ----------
    conditions : SeaConditions
        Sea, ship and tether.
    omega_max : float
        Upper integration limit, rad/s.
    points : int
        Grid points.

    Returns
    -------
    HeaveStatistics
        Significant heave, standard deviations and mean periods.
    """
    omega = np.linspace(omega_max / points, omega_max, points)
    response = np.abs(conditions.cage_rao(omega)) ** 2 * conditions.wave_density(omega)
    omega_e = conditions.encounter(omega)
    m0 = float(np.trapezoid(response, omega))
    m1 = float(np.trapezoid(omega_e * response, omega))
    m2 = float(np.trapezoid(omega_e**2 * response, omega))
    m4 = float(np.trapezoid(omega_e**4 * response, omega))
    return HeaveStatistics(
        significant_heave=4.0 * np.sqrt(m0),
        heave_std=float(np.sqrt(m0)),
        heave_rate_std=float(np.sqrt(m2)),
        heave_acceleration_std=float(np.sqrt(m4)),
        mean_period=2.0 * np.pi * m0 / m1,
        zero_crossing_period=2.0 * np.pi * float(np.sqrt(m0 / m2)),
    )


class SeaStateMotion:
    """Cage depth from a seeded random-phase realisation of the sea (see module docstring).

    Parameters
    ----------
    depth : float
        Mean cage depth, m (NED, down positive).
    conditions : SeaConditions
        Sea, ship and tether.
    components : int
        Number N of regular components (≥ 1); 200–400 resolve the spectrum well.
    seed : int
        Seed of ``numpy.random.default_rng`` for the frequencies and phases.

    Attributes
    ----------
    omega : ndarray
        Wave frequencies ωᵢ, rad/s, shape (N,).
    omega_e : ndarray
        Encounter frequencies ωeᵢ, rad/s.
    wave_amplitude : ndarray
        aᵢ = √(2 S(ωᵢ) Δω), m.
    phase : ndarray
        φᵢ, rad.
    heave_amplitude : ndarray
        aᵢ |Hᵢ|, m: the amplitude of each component of the cage heave.
    heave_phase : ndarray
        φᵢ + arg Hᵢ, rad.
    """

    def __init__(
        self, depth: float, conditions: SeaConditions, components: int = 300, seed: int = 0
    ) -> None:
        if components < 1:
            raise ValueError(f"components must be >= 1, got {components}")
        self.depth = float(depth)
        self.conditions = conditions
        self.components = int(components)
        self.seed = int(seed)
        omega_p = 2.0 * np.pi / conditions.modal_period
        low, high = BAND_LOW * omega_p, BAND_HIGH * omega_p
        self.bin_width = (high - low) / components
        rng = np.random.default_rng(seed)
        jitter = rng.uniform(0.0, 1.0, components)
        self.phase = rng.uniform(0.0, 2.0 * np.pi, components)
        self.omega = low + (np.arange(components) + jitter) * self.bin_width
        self.omega_e = conditions.encounter(self.omega)
        self.wave_amplitude = np.sqrt(2.0 * conditions.wave_density(self.omega) * self.bin_width)
        rao = conditions.cage_rao(self.omega)
        self.heave_amplitude = self.wave_amplitude * np.abs(rao)
        self.heave_phase = self.phase + np.angle(rao)
        self._rate_amplitude = self.heave_amplitude * self.omega_e
        self._accel_amplitude = self.heave_amplitude * self.omega_e**2

    def sample(self, t: np.ndarray | float) -> CageSample:
        """Cage depth (m, down), heave rate (m/s) and acceleration (m/s²) at ``t`` (s).

        ``depth = depth0 − Σ cᵢ cos ψᵢ``, ``rate = Σ cᵢ ωeᵢ sin ψᵢ``,
        ``accel = Σ cᵢ ωeᵢ² cos ψᵢ`` with ``ψᵢ = ωeᵢ t + φᵢ + arg Hᵢ``.
        """
        t_arr = np.asarray(t, dtype=float)
        if t_arr.ndim == 0:
            psi = self.omega_e * float(t_arr) + self.heave_phase
            cos_psi, sin_psi = np.cos(psi), np.sin(psi)
            return CageSample(
                self.depth - float(self.heave_amplitude @ cos_psi),
                float(self._rate_amplitude @ sin_psi),
                float(self._accel_amplitude @ cos_psi),
            )
        flat = t_arr.ravel()
        depth, rate, accel = (np.empty_like(flat) for _ in range(3))
        for start in range(0, flat.size, _CHUNK):
            psi = np.multiply.outer(flat[start : start + _CHUNK], self.omega_e) + self.heave_phase
            cos_psi, sin_psi = np.cos(psi), np.sin(psi)
            depth[start : start + _CHUNK] = self.depth - cos_psi @ self.heave_amplitude
            rate[start : start + _CHUNK] = sin_psi @ self._rate_amplitude
            accel[start : start + _CHUNK] = cos_psi @ self._accel_amplitude
        shape = t_arr.shape
        return CageSample(depth.reshape(shape), rate.reshape(shape), accel.reshape(shape))

    def elevation(self, t: np.ndarray | float) -> np.ndarray:
        """Wave elevation at midships in the ship's frame, m (up): ``Σ aᵢ cos(ωeᵢ t + φᵢ)``."""
        return self._sum(t, self.wave_amplitude, self.phase)

    def tip_heave(self, t: np.ndarray | float) -> np.ndarray:
        """Crane-tip heave (up, m) before the tether filter, from the same components."""
        tip = tip_heave_rao(
            self.omega,
            self.conditions.hull,
            self.conditions.ship_speed,
            self.conditions.wave_heading,
            self.conditions.lever_arm,
        )
        return self._sum(t, self.wave_amplitude * np.abs(tip), self.phase + np.angle(tip))

    def orbital_heave(self, t: np.ndarray | float, depth: float) -> np.ndarray:
        """Vertical water-particle displacement (up, m) at ``depth`` m below the surface at midships.

        Each component decays as ``exp(−kᵢ d)``, ``kᵢ = ωᵢ²/g`` (deep water); this is
        what the free vehicle feels, against the undamped ship heave of the cage.
        """
        decay = np.exp(-deep_water_wavenumber(self.omega) * depth)
        return self._sum(t, self.wave_amplitude * decay, self.phase)

    def component_variance(self) -> float:
        """Variance of the synthesised cage heave, ``Σ cᵢ²/2``, m²."""
        return float(0.5 * np.sum(self.heave_amplitude**2))

    def wave_variance(self) -> float:
        """Variance of the synthesised elevation, ``Σ aᵢ²/2``, m² (≈ Hs²/16)."""
        return float(0.5 * np.sum(self.wave_amplitude**2))

    def _sum(self, t: np.ndarray | float, amplitude: np.ndarray, phase: np.ndarray) -> np.ndarray:
        t_arr = np.asarray(t, dtype=float)
        flat = t_arr.ravel()
        out = np.empty_like(flat)
        for start in range(0, flat.size, _CHUNK):
            psi = np.multiply.outer(flat[start : start + _CHUNK], self.omega_e) + phase
            out[start : start + _CHUNK] = np.cos(psi) @ amplitude
        return out.reshape(t_arr.shape)
