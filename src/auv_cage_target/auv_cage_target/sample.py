"""The cage's kinematics at given times, and what a cage motion is (shared by every motion)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class CageSample:
    """Cage kinematics at one or more times.

    Attributes
    ----------
    depth : float or ndarray
        m, NED, positive down.
    heave_rate : float or ndarray
        m/s, d(depth)/dt.
    heave_acceleration : float or ndarray
        m/s², d²(depth)/dt².
    """

    depth: np.ndarray | float
    heave_rate: np.ndarray | float
    heave_acceleration: np.ndarray | float


class CageMotion(Protocol):
    """Anything that gives the cage's kinematics at time ``t`` (s)."""

    def sample(self, t: np.ndarray | float) -> CageSample:
        """Cage depth, heave rate and acceleration at ``t``."""
        ...
