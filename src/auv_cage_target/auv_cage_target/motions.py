"""Cage motions: the cage's depth, heave rate and heave acceleration as functions of time.

Every motion is a pure, vectorised function of time ``t`` (s, float or array):
``motion.sample(t)`` returns a :class:`CageSample` whose fields have ``t``'s shape.
Depth is NED, positive down (m); heave rate and acceleration are d/dt of it.
"""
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


@dataclass(frozen=True)
class FixedMotion:
    """The cage holds ``depth`` (m)."""

    depth: float

    def sample(self, t: np.ndarray | float) -> CageSample:
        zeros = np.zeros_like(np.asarray(t, dtype=float))
        return CageSample(zeros + self.depth, zeros, zeros)


@dataclass(frozen=True)
class StepMotion:
    """The cage is at ``depth`` until ``step_time`` (s), then at ``depth + step_size`` (m)."""

    depth: float
    step_size: float
    step_time: float

    def sample(self, t: np.ndarray | float) -> CageSample:
        t = np.asarray(t, dtype=float)
        zeros = np.zeros_like(t)
        return CageSample(self.depth + np.where(t >= self.step_time, self.step_size, 0.0) + zeros,
                          zeros, zeros)


@dataclass(frozen=True)
class SineMotion:
    """``depth + amplitude·sin(2π t / period)``: a single-frequency heave.

    Attributes
    ----------
    depth : float
        Mean depth, m.
    amplitude : float
        Heave amplitude, m.
    period : float
        Heave period, s (> 0).
    """

    depth: float
    amplitude: float
    period: float

    def sample(self, t: np.ndarray | float) -> CageSample:
        t = np.asarray(t, dtype=float)
        omega = 2.0 * np.pi / self.period
        phase = omega * t
        return CageSample(self.depth + self.amplitude * np.sin(phase),
                          self.amplitude * omega * np.cos(phase),
                          -self.amplitude * omega**2 * np.sin(phase))
