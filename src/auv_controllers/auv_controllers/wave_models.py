"""Two models of a heaving cage's depth record, fitted to irregularly stamped samples.

Both are pure numpy/scipy functions of a record (times s, depths m, rates m/s or NaN):

* a **harmonic** model z(t) = c₀ + c₁·τ + Σₖ aₖ cos ωₖτ + bₖ sin ωₖτ (τ = t − t_anchor) whose
  frequencies are found by a pre-whitened Lomb–Scargle periodogram refined by a golden-section
  search of the least-squares residual, and whose coefficients are a weighted least-squares fit
  with exponential forgetting (depth and, where measured, rate rows). It is the right model for a
  regular heave: it averages the noise over many periods and extrapolates exactly.
* an **autoregressive** predictor on a uniform grid (the record linearly interpolated), fitted by
  ridge least squares, of the depth alone or, where the rate is measured, of depth and rate
  together (a vector AR): the right model for an irregular, narrow-band sea, which a few
  sinusoids do not hold for long.

References: Lomb (1976), Scargle (1982) for the periodogram (``scipy.signal.lombscargle``);
Box, Jenkins & Reinsel, *Time Series Analysis*, ch. 3 and 5, for the AR predictor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, PPoly
from scipy.signal import lombscargle

FREQUENCIES = 2 * np.pi * np.linspace(0.03, 0.5, 800)
"""rad/s, the periodogram's grid: periods of 2–33 s, every ship-heave period."""
GOLDEN_STEPS = 30
EXPLAINED_ENOUGH = 0.98
"""Stop adding sinusoids once they explain this share of the detrended variance."""
AR_RIDGE = 1e-14
"""The AR fits' ridge, relative to the regressors' mean power. A smooth sea sampled at 2 Hz
makes the lag columns nearly collinear, so any larger ridge biases the fit (docs/cage.md
"The AR fit's ridge"); noise in a record regularises its own fit."""


def _harmonic_columns(tau: np.ndarray, omegas: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Regressors of the harmonic model at ``tau`` (``derivative`` 1: their time derivative,
    the rate's regressors; :meth:`HarmonicFit.at` evaluates the fitted model itself)."""
    tau = np.asarray(tau, dtype=float)
    ones, zeros = np.ones_like(tau), np.zeros_like(tau)
    trend = [ones, tau] if derivative == 0 else [zeros, ones]
    columns = []
    for omega in omegas:
        phase = omega * tau
        cos, sin = np.cos(phase), np.sin(phase)
        columns += [cos, sin] if derivative == 0 else [-omega * sin, omega * cos]
    return np.column_stack(trend + columns)


def _residual_power(
    tau: np.ndarray, depth: np.ndarray, omegas: list[float]
) -> tuple[float, np.ndarray]:
    """Sum of squares left by an unweighted fit with ``omegas``, and the residual."""
    x = _harmonic_columns(tau, np.asarray(omegas))
    coefficients = np.linalg.lstsq(x, depth, rcond=None)[0]
    residual = depth - x @ coefficients
    return float(residual @ residual), residual


def identify_frequencies(times: np.ndarray, depths: np.ndarray, max_components: int) -> np.ndarray:
    """Up to ``max_components`` heave frequencies (rad/s) in the record, strongest first.

    Each is the periodogram peak of what the previous ones left, refined to the frequency
    that minimises the least-squares residual of the joint fit.
    """
    tau = times - times[-1]
    total, residual = _residual_power(tau, depths, [])
    omegas: list[float] = []
    # the periodogram's peak of a short record sits up to a fraction of its lobe (2π/span) off
    # the least-squares frequency: search a quarter lobe either side, at least one grid step
    span = float(tau[-1] - tau[0]) if tau.size > 1 else 1.0
    step = max(FREQUENCIES[1] - FREQUENCIES[0], 0.5 * np.pi / span)
    for _ in range(max_components):
        if total <= 0 or residual @ residual <= (1 - EXPLAINED_ENOUGH) * total:
            break
        peak = FREQUENCIES[int(np.argmax(lombscargle(tau, residual, FREQUENCIES)))]
        low, high = peak - step, peak + step
        ratio = (np.sqrt(5.0) - 1.0) / 2.0
        a, b = low + (1 - ratio) * (high - low), low + ratio * (high - low)
        fa, fb = (
            _residual_power(tau, depths, omegas + [a])[0],
            _residual_power(tau, depths, omegas + [b])[0],
        )
        for _ in range(GOLDEN_STEPS):
            if fa < fb:
                high, b, fb = b, a, fa
                a = low + (1 - ratio) * (high - low)
                fa = _residual_power(tau, depths, omegas + [a])[0]
            else:
                low, a, fa = a, b, fb
                b = low + ratio * (high - low)
                fb = _residual_power(tau, depths, omegas + [b])[0]
        omegas.append(0.5 * (low + high))
        residual = _residual_power(tau, depths, omegas)[1]
    return np.asarray(omegas)


@dataclass
class HarmonicFit:
    """A fitted harmonic model; evaluate with :meth:`at`."""

    anchor: float
    omegas: np.ndarray
    coefficients: np.ndarray

    def at(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth (m), rate (m/s) and acceleration (m/s²) at times ``t`` (s)."""
        tau = np.atleast_1d(np.asarray(t, dtype=float)) - self.anchor
        # the model of :func:`_harmonic_columns` and its derivatives from one cos and sin each
        offset, slope = self.coefficients[:2]
        cosines, sines = self.coefficients[2::2], self.coefficients[3::2]
        phase = tau[:, None] * self.omegas
        cos, sin = np.cos(phase), np.sin(phase)
        depth = offset + slope * tau + (cos @ cosines + sin @ sines)
        rate = slope + (cos @ (self.omegas * sines) - sin @ (self.omegas * cosines))
        squared = self.omegas**2
        acceleration = -(cos @ (squared * cosines) + sin @ (squared * sines))
        return depth, rate, acceleration


def fit_harmonic(
    times: np.ndarray,
    depths: np.ndarray,
    rates: np.ndarray,
    omegas: np.ndarray,
    forgetting: float,
    rate_weight: float,
) -> HarmonicFit:
    """Weighted least squares of the harmonic model with weights exp((t − t_newest)/forgetting).

    ``rates`` rows (NaN: not measured) count ``rate_weight`` times a depth row (the ratio of
    the depth to the rate noise variance).
    """
    anchor = float(times[-1])
    tau = times - anchor
    weight = np.sqrt(np.exp(tau / forgetting))
    rows = [_harmonic_columns(tau, omegas) * weight[:, None]]
    targets = [depths * weight]
    measured = np.isfinite(rates)
    if measured.any() and rate_weight > 0:
        scale = weight[measured] * np.sqrt(rate_weight)
        rows.append(_harmonic_columns(tau[measured], omegas, 1) * scale[:, None])
        targets.append(rates[measured] * scale)
    coefficients = np.linalg.lstsq(np.vstack(rows), np.concatenate(targets), rcond=None)[0]
    return HarmonicFit(anchor, omegas, coefficients)


def resample(times: np.ndarray, depths: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The record on a uniform grid of ``step`` s ending at its newest sample (linear interpolation)."""
    count = int((times[-1] - times[0]) / step) + 1
    grid = times[-1] - step * np.arange(count)[::-1]
    return grid, np.interp(grid, times, depths)


def _ridge_solve(lags: np.ndarray, target: np.ndarray, ridge: float) -> np.ndarray:
    """Least squares of ``target`` on ``lags`` with ``ridge`` times the mean regressor power
    as the ridge (scale-free: a ridge relative to the data), solved as the augmented system
    by SVD: the normal equations would square its condition number."""
    dim = lags.shape[1]
    damping = np.sqrt(ridge * np.sum(lags**2) / dim) * np.eye(dim)
    zeros = np.zeros((dim,) + target.shape[1:])
    return np.linalg.lstsq(
        np.vstack([lags, damping]), np.concatenate([target, zeros]), rcond=None
    )[0]


def fit_autoregression(grid_depths: np.ndarray, order: int, ridge: float = AR_RIDGE) -> np.ndarray:
    """AR coefficients a (newest lag first): z_k − μ ≈ Σⱼ aⱼ·(z_{k−1−j} − μ), ridge least squares."""
    centred = grid_depths - grid_depths.mean()
    lags = np.column_stack([centred[order - 1 - j : len(centred) - 1 - j] for j in range(order)])
    return _ridge_solve(lags, centred[order:], ridge)


def fit_vector_autoregression(
    grid_depths: np.ndarray, grid_rates: np.ndarray, order: int, ridge: float = AR_RIDGE
) -> np.ndarray:
    """VAR coefficients (2·order, 2) of (depth − μ, rate) on ``order`` lags of both (newest lag
    first, depths' lags before rates'), ridge least squares: a measured rate carries the
    phase of the heave, which the depths alone give only through their differences."""
    centred = grid_depths - grid_depths.mean()
    lags = np.column_stack(
        [centred[order - 1 - j : len(centred) - 1 - j] for j in range(order)]
        + [grid_rates[order - 1 - j : len(grid_rates) - 1 - j] for j in range(order)]
    )
    target = np.column_stack([centred[order:], grid_rates[order:]])
    return _ridge_solve(lags, target, ridge)


@dataclass
class AutoregressiveForecast:
    """An AR forecast from a grid, as a cubic spline through the last grid values and the forecast.

    Of the depths (a scalar AR): the depth, and its derivatives. Of the rates (a vector AR, the
    rate measured): the rate and its derivative; the depth is then the rate spline's integral
    plus ``depth_offset``, so that the three are consistent whatever the depths' noise.
    """

    spline: CubicSpline
    last: float
    integral: PPoly | None = None
    """The rate spline's antiderivative; None: ``spline`` is of the depths."""
    depth_offset: float = 0.0
    """m, added to ``integral`` to give the depth."""

    def at(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth (m), rate (m/s) and acceleration (m/s²) at times ``t`` (s) (held past the forecast)."""
        t = np.minimum(np.atleast_1d(np.asarray(t, dtype=float)), self.last)
        if self.integral is None:
            return self.spline(t), self.spline(t, 1), self.spline(t, 2)
        return self.integral(t) + self.depth_offset, self.spline(t), self.spline(t, 1)


def forecast_autoregression(
    grid: np.ndarray,
    grid_depths: np.ndarray,
    coefficients: np.ndarray,
    horizon: float,
    mean: float,
    grid_rates: np.ndarray | None = None,
) -> AutoregressiveForecast:
    """Iterate the AR recursion ``horizon`` s past the grid's end; spline it with the grid's values.

    Without ``grid_rates``: a spline of the last 8 grid depths and the forecast ones. With
    ``grid_rates`` the ``coefficients`` are :func:`fit_vector_autoregression`'s, the depth
    and the rate are iterated together, and the forecast is the spline of the rates: the
    measured rates of the grid's points, then the forecast ones. Its integral is anchored to
    the grid's depths by least squares (their mean offset), which averages their noise,
    where a spline through the depths would pass every sample's noise into the rate and, twice
    differentiated, into the acceleration (docs/cage.md "Noise on a sea-state record").
    """
    order = len(coefficients) // 2 if grid_rates is not None else len(coefficients)
    step = grid[1] - grid[0]
    history = list((grid_depths[-order:] - mean)[::-1])
    rates = [] if grid_rates is None else list(grid_rates[-order:][::-1])
    count = int(np.ceil(horizon / step)) + 2
    future = []
    for _ in range(count):
        if grid_rates is None:
            value = float(np.dot(coefficients, history[:order]))
        else:
            value, rate = np.asarray(history[:order] + rates[:order]) @ coefficients
            rates.insert(0, float(rate))
        future.append(float(value))
        history.insert(0, float(value))
    ahead = grid[-1] + step * np.arange(1, count + 1)
    if grid_rates is None:
        keep = min(8, len(grid))
        times = np.concatenate([grid[-keep:], ahead])
        values = np.concatenate([grid_depths[-keep:], np.asarray(future) + mean])
        return AutoregressiveForecast(CubicSpline(times, values), float(times[-1]))
    # every grid point (16 from the predictor): the more depths the anchor averages, the less
    # it moves from one sample to the next
    times = np.concatenate([grid, ahead])
    rate_values = np.concatenate([grid_rates, np.asarray(rates[:count][::-1])])
    spline = CubicSpline(times, rate_values)
    integral = spline.antiderivative()
    offset = float(np.mean(grid_depths - integral(grid)))
    return AutoregressiveForecast(spline, float(times[-1]), integral, offset)
