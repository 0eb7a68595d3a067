"""The cage's heave period, estimated online from its depth samples.

The internal model (:mod:`auv_controllers.internal_model`) needs the period of the
cage's heave.  :class:`HeavePeriodEstimator` keeps the cage depth of the last
``window`` seconds (decimated to one sample per ``sample_interval``, by stamp) and every
``update_interval`` seconds of stamps fits the generalized Lomb–Scargle periodogram
(``scipy.signal.lombscargle``, floating mean, normalized: the share of the depth variance
one sinusoid explains) on a grid of periods between ``min_period`` and ``max_period``,
refined by a parabola through the peak and its neighbours.

The period is reported only for a heave that *is* periodic: the peak must explain at
least ``min_explained`` of the variance (a sine cage: ≈ 1; a sea-state cage, whose
energy spreads over a band: median 0.4, at most 0.72 over 120 s windows of sea states
2–5), its amplitude must be at least ``min_amplitude`` (a cage at rest has no period),
the samples must span :attr:`MIN_CYCLES` periods and two fits in a row must agree.  Pure numpy/scipy, no rclpy: the node
and the offline simulation feed it the same samples and get the same estimates.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.signal import lombscargle


@dataclass(frozen=True)
class PeriodEstimate:
    """One fit.

    Attributes
    ----------
    period : float
        s, the period of the periodogram's peak.
    explained : float
        Share of the depth variance (about its mean) the sinusoid at that period explains, 0–1.
    amplitude : float
        m, amplitude of that sinusoid.
    periodic : bool
        ``explained`` and ``amplitude`` pass the estimator's thresholds.
    """

    period: float
    explained: float
    amplitude: float
    periodic: bool


class HeavePeriodEstimator:
    """Dominant heave period of the cage from (stamp, depth) samples.

    Parameters
    ----------
    window : float
        s of history fitted (longer: finer period, slower to follow a change).
    sample_interval : float
        s, the samples are decimated to at most one per interval.
    update_interval : float
        s of stamps between fits.
    min_period, max_period : float
        s, the periods searched.
    min_explained : float
        Share of variance the peak must explain to count as periodic.
    min_amplitude : float
        m, smallest heave amplitude that counts.
    """

    GRID_POINTS = 600
    """Frequencies on the search grid (uniform in ω)."""
    COARSENING = 4
    """The first pass evaluates every COARSENING-th grid frequency."""
    REFINE_POINTS = 6
    """The second pass evaluates the full grid this many points either side of the coarse peak."""
    MIN_SPAN = 60.0
    """s of samples before the first fit (20–30 s of a sea can look like one sinusoid)."""
    MIN_CYCLES = 3.0
    """A period is reported only when the samples span this many of it."""
    AGREEMENT = 0.01
    """... and when the fit before found the same period within this share (a sea's peak
    wanders from window to window; a periodic cage's does not)."""

    def __init__(
        self,
        window: float = 120.0,
        sample_interval: float = 0.1,
        update_interval: float = 10.0,
        min_period: float = 3.0,
        max_period: float = 30.0,
        min_explained: float = 0.85,
        min_amplitude: float = 0.05,
    ) -> None:
        if not 0 < min_period < max_period:
            raise ValueError(f"need 0 < min_period < max_period, got {min_period}, {max_period}")
        if window < self.MIN_CYCLES * max_period:
            raise ValueError(
                f"window {window} s must cover {self.MIN_CYCLES} of the longest period ({max_period} s)"
            )
        self.window = float(window)
        self.sample_interval = float(sample_interval)
        self.update_interval = float(update_interval)
        self.min_explained = float(min_explained)
        self.min_amplitude = float(min_amplitude)
        self.frequencies = np.linspace(
            2 * np.pi / max_period, 2 * np.pi / min_period, self.GRID_POINTS
        )
        self.reset()

    def reset(self) -> None:
        """Forget every sample and the last estimate."""
        self._times: deque[float] = deque()
        self._depths: deque[float] = deque()
        self._next_fit = None
        self.latest: PeriodEstimate | None = None

    def update(self, stamp_ns: int, depth: float) -> PeriodEstimate | None:
        """Take one cage sample; returns a new estimate when a fit was due, else None.

        Samples whose stamp does not advance by ``sample_interval`` are skipped (so the
        decimation follows the stamps, not the arrival rate); a non-finite depth is ignored.
        """
        t = stamp_ns * 1e-9
        depth = float(depth)
        if not np.isfinite(depth):
            return None
        if self._times and t < self._times[-1] + self.sample_interval * (1 - 1e-9):
            if t < self._times[-1]:  # time went back (a replayed or restarted cage): start over
                self.reset()
            else:
                return None
        self._times.append(t)
        self._depths.append(depth)
        while self._times and self._times[0] < t - self.window:
            self._times.popleft()
            self._depths.popleft()
        if self._next_fit is None:
            self._next_fit = t + self.update_interval
        if t < self._next_fit:
            return None
        self._next_fit = t + self.update_interval
        previous = self.latest
        latest = self.fit()
        if latest is not None and latest.periodic:
            agrees = (
                previous is not None
                and np.isfinite(previous.period)
                and previous.explained >= self.min_explained
                and abs(latest.period - previous.period) <= self.AGREEMENT * previous.period
            )
            if not agrees:
                latest = PeriodEstimate(latest.period, latest.explained, latest.amplitude, False)
        self.latest = latest
        return latest

    @property
    def period(self) -> float | None:
        """s, the last estimate's period if it was periodic, else None."""
        latest = self.latest
        return latest.period if latest is not None and latest.periodic else None

    def fit(self) -> PeriodEstimate | None:
        """Fit the samples held now (None while they span less than :data:`MIN_SPAN`)."""
        times = np.asarray(self._times)
        span = times[-1] - times[0] if times.size else 0.0
        if times.size < 8 or span < self.MIN_SPAN:
            return None
        depths = np.asarray(self._depths)
        depths = depths - depths.mean()
        variance = float(np.mean(depths**2))
        if variance <= 0.0:
            return PeriodEstimate(float("nan"), 0.0, 0.0, False)
        # coarse to fine: every COARSENING-th grid frequency, then the full grid around that peak
        # (a window's peak is ~2π/window wide, several coarse steps: the same peak, 3.7x cheaper)
        tau = times - times[0]
        coarse = lombscargle(
            tau, depths, self.frequencies[:: self.COARSENING], normalize=True, floating_mean=True
        )
        centre_index = int(np.argmax(coarse)) * self.COARSENING
        low = max(0, centre_index - self.REFINE_POINTS)
        fine = self.frequencies[low : centre_index + self.REFINE_POINTS + 1]
        power = lombscargle(tau, depths, fine, normalize=True, floating_mean=True)
        peak = int(np.argmax(power))
        omega = fine[peak]
        edge = (peak == 0 and low > 0) or (
            peak == power.size - 1 and low + peak < self.frequencies.size - 1
        )
        if (
            0 < peak < power.size - 1 and not edge
        ):  # parabola through the peak and its two neighbours
            left, centre, right = power[peak - 1 : peak + 2]
            curvature = left - 2 * centre + right
            if curvature < 0:
                shift = 0.5 * (left - right) / curvature
                omega = omega + shift * (self.frequencies[1] - self.frequencies[0])
        at_peak = lombscargle(tau, depths, np.array([omega]), normalize=True, floating_mean=True)
        explained = float(np.clip(np.ravel(at_peak)[0], 0.0, 1.0))
        amplitude = float(np.sqrt(2.0 * explained * variance))
        period = float(2 * np.pi / omega)
        periodic = (
            explained >= self.min_explained
            and amplitude >= self.min_amplitude
            and span >= self.MIN_CYCLES * period
        )
        return PeriodEstimate(period, explained, amplitude, periodic)
