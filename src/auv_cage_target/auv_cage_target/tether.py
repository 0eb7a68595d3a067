"""The cage on its cable: the axial spring–mass–damper between crane tip and cage (no rclpy).

The cage (mass m plus added mass Ca·m) hangs from the crane tip on a cable of
length L and axial stiffness EA.  Its first axial mode is the lumped
spring–mass–damper

    M·z̈c + c·(żc − żt) + (EA/L)·(zc − zt) = 0,   M = m·(1 + Ca),  c = 2ζ·√((EA/L)·M),

(z up, about the static equilibrium), the single-mode model used for ROV cages and
tether-management systems by Driscoll, Lueck & Nahon (2000) [Driscoll2000].  Its
transmissibility from tip heave to cage heave is

    Tr(ω) = (k + i c ω) / (k − M ω² + i c ω),   k = EA/L.

For the short, stiff cables of a recovery cage (10–100 m of steel wire rope, EA of
order 10⁷ N, cage a few tonnes) the natural frequency ``√(k/M)`` is tens of rad/s,
far above the wave band (0.3–2 rad/s), so ``Tr ≈ 1``: the cage keeps the full tip
heave at any depth, whereas the wave orbital motion felt by the free vehicle decays
as ``exp(−k d)`` (:func:`auv_cage_target.spectrum.orbital_decay`).

Assumptions: the cable stays taut (the dynamic tension ``M·|z̈c|`` stays below the
cage's submerged weight, true at the default figures up to sea state 5), the cable's
own mass is small against the cage's, and drag on the cage is folded into ζ.

References
----------
.. [Driscoll2000] F. R. Driscoll, R. G. Lueck, M. Nahon, "Development and validation of
   a lumped-mass dynamics model of a deep-sea ROV system", *Applied Ocean Research*
   22(3), 169–182, 2000.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tether:
    """Cable and cage of the single axial mode.

    The defaults: 10 m of 26 mm six-strand steel wire rope (EA ≈ 3·10⁷ N) and a
    2 t open-frame cage whose heave added mass is half its mass.

    Attributes
    ----------
    length : float
        Cable length from tip to cage, m (> 0).
    axial_stiffness : float
        EA of the cable, N (> 0).
    cage_mass : float
        Cage mass in air, kg (> 0).
    added_mass_coefficient : float
        Heave added mass of the cage as a fraction Ca of its mass (≥ 0).
    damping_ratio : float
        ζ of the axial mode (structural plus linearised drag), dimensionless (≥ 0).
    """

    length: float = 10.0
    axial_stiffness: float = 3.0e7
    cage_mass: float = 2000.0
    added_mass_coefficient: float = 0.5
    damping_ratio: float = 0.05

    @property
    def stiffness(self) -> float:
        """Axial spring constant ``k = EA/L``, N/m."""
        return self.axial_stiffness / self.length

    @property
    def effective_mass(self) -> float:
        """``M = m·(1 + Ca)``, kg."""
        return self.cage_mass * (1.0 + self.added_mass_coefficient)

    @property
    def natural_frequency(self) -> float:
        """Undamped natural frequency ``√(k/M)`` of the axial mode, rad/s."""
        return float(np.sqrt(self.stiffness / self.effective_mass))

    @property
    def damping(self) -> float:
        """Dashpot ``c = 2ζ√(kM)``, N·s/m."""
        return 2.0 * self.damping_ratio * float(np.sqrt(self.stiffness * self.effective_mass))

    def transmissibility(self, omega: np.ndarray | float) -> np.ndarray:
        """Complex ratio of cage heave to tip heave at encounter frequency ``omega``.

        Parameters
        ----------
        omega : float or ndarray
            Angular frequency of the tip motion, rad/s (≥ 0).

        Returns
        -------
        ndarray
            ``Tr(ω) = (k + icω)/(k − Mω² + icω)``, complex; 1 at ω = 0.
        """
        omega = np.asarray(omega, dtype=float)
        k, c, m = self.stiffness, self.damping, self.effective_mass
        return (k + 1j * c * omega) / (k - m * omega**2 + 1j * c * omega)
