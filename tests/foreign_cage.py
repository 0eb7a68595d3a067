"""A foreign cage for the tests: what a ship relays, written without the project's code.

Its own heave sources (a sine with its exact rate, or a recorded heave table interpolated
linearly) and :class:`ForeignSampler`: sample rate, measurement-time jitter, delivery
latency and its jitter (which reorders samples), Gaussian depth noise, drop-outs,
duplicates, depth-only samples (rate NaN) and a silent gap. It returns what a receiver
sees: (arrival ns, stamp ns, depth m, rate m/s) in arrival order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEPTH = 10.0


# -- the foreign cage ------------------------------------------------------------------
@dataclass
class SineHeave:
    """Its own heave source: depth + a·sin(2π t/T + φ), with the exact rate."""

    amplitude: float = 1.0
    period: float = 9.0
    phase: float = 0.0
    depth: float = DEPTH

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = 2 * np.pi / self.period
        return (
            self.depth + self.amplitude * np.sin(w * t + self.phase),
            self.amplitude * w * np.cos(w * t + self.phase),
        )


class RecordedHeave:
    """A recorded heave (any motion's sample(t)), resampled on a 100 Hz table and interpolated linearly."""

    def __init__(self, motion, duration: float) -> None:
        self.t = np.arange(0.0, duration + 5.0, 0.01)
        s = motion.sample(self.t)
        self.z, self.v = np.asarray(s.depth, float), np.asarray(s.heave_rate, float)

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.interp(t, self.t, self.z), np.interp(t, self.t, self.v)


class ReplayHeave:
    """A heave recorded as CSV rows of time s, depth m (``auv cage`` writes one; a header row
    is skipped), interpolated linearly; the rate is the table's own slope."""

    def __init__(self, path: str) -> None:
        table = np.genfromtxt(path, delimiter=",", names=True)
        self.t, self.z = (
            np.asarray(table[table.dtype.names[0]]),
            np.asarray(table[table.dtype.names[1]]),
        )
        self.v = np.gradient(self.z, self.t)

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.interp(t, self.t, self.z), np.interp(t, self.t, self.v)


@dataclass
class ForeignSampler:
    """What a real cage sends: (arrival_ns, stamp_ns, depth, rate), in arrival order."""

    rate_hz: float
    latency: float = 0.0  # s, mean delay of delivery
    latency_jitter: float = 0.0  # s, uniform extra delay in [0, jitter] (reorders when > 1/rate)
    stamp_jitter: float = 0.0  # share of the sample period the measurement instant wanders
    noise: float = 0.0  # m, Gaussian depth noise std
    dropout: float = 0.0  # probability a sample is lost
    duplicate: float = 0.0  # probability a sample is delivered twice
    depth_only: bool = False  # rate = NaN
    gap: tuple[float, float] | None = None  # s, no sample stamped in [start, end)
    seed: int = 1

    def samples(self, heave, duration: float) -> list[tuple[int, int, float, float]]:
        rng = np.random.default_rng(self.seed)
        n = int(duration * self.rate_hz)
        base = np.arange(n) / self.rate_hz
        t = np.maximum(base + self.stamp_jitter / self.rate_hz * rng.uniform(-0.5, 0.5, n), 0.0)
        depth, rate = heave(t)
        depth = depth + self.noise * rng.standard_normal(n)
        if self.depth_only:
            rate = np.full(n, np.nan)
        delay = self.latency + self.latency_jitter * rng.uniform(0, 1, n)
        keep = rng.uniform(0, 1, n) >= self.dropout
        if self.gap is not None:
            keep &= ~((t >= self.gap[0]) & (t < self.gap[1]))
        out = []
        for i in np.flatnonzero(keep):
            stamp = int(round(t[i] * 1e9))
            arrival = stamp + int(round(delay[i] * 1e9))
            out.append((arrival, stamp, float(depth[i]), float(rate[i])))
            if rng.uniform() < self.duplicate:
                out.append(
                    (arrival + int(0.3e9 * rng.uniform()), stamp, float(depth[i]), float(rate[i]))
                )
        out.sort(key=lambda s: s[0])
        return out
