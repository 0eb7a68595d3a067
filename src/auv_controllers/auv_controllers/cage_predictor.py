"""The cage's depth, heave rate and acceleration *now* and ahead, from sparse, late, noisy samples.

:class:`CagePredictor` takes the cage samples a ship relays (each stamped with its measurement
time, arriving late, in any order, possibly twice, with centimetres of noise, the rate often
missing) and answers, at the vehicle's current time, what the cage is doing (``at``) and will
do (``predict``). It keeps the record of the last :attr:`window` seconds and two models of it
(:mod:`auv_controllers.wave_models`): a harmonic fit (regular heave) and an autoregressive
forecast (irregular sea). Every :attr:`refit_period` seconds of record each model is tested as
it will be used, predicting samples ``latency + half a sample interval`` ahead from the record
before them over the last ten seconds, and the better one is used until the next test.

A dense record on time (samples every ≤ 30 ms, delivered within 30 ms, rate measured: the
project's own cage, or a cage sensor on the vehicle's own bus) needs no model: the newest
sample, extrapolated with its rate and a filtered derivative of the rate
(:class:`~auv_controllers.reference.CageReferenceEstimator`), is then the estimate, exactly
as before this predictor existed. Otherwise the estimate comes from the model once the record
spans :attr:`min_span` seconds; until then there is none (``has_sample`` is False and the
node holds its depth). When the model in use changes (the other model wins a test, or the
frequencies move) the old one fades into the new one over :data:`BLEND_TIME`, derivatives
included, so the reference never jumps.

Everything is computed from the stamps, never from arrival times (those only feed the
``latency_s`` figure and the dense test), so a record delivered in another order gives the
same estimate.
"""

from __future__ import annotations

from bisect import bisect_left
from collections import deque

import numpy as np

from auv_controllers.reference import CageReferenceEstimator, HeldDepth, ReferenceSignal
from auv_controllers.wave_models import (
    AutoregressiveForecast,
    HarmonicFit,
    fit_autoregression,
    fit_harmonic,
    fit_vector_autoregression,
    forecast_autoregression,
    identify_frequencies,
    resample,
)

AR_ORDER = 8
AR_STEP_MIN = 0.25
"""s, the finest grid of the AR model (a 100 Hz record is subsampled to 4 Hz)."""
AR_ADVANTAGE = 0.5
"""The AR model is used when its test error is below this share of the harmonic model's."""
BACKTEST_SPAN = 10.0
BACKTEST_ORIGINS = 10
HARMONIC_RATE = 4.0
"""Hz, the harmonic fit uses at most this many samples per second (enough for heave periods ≥ 2 s)."""
SETTLE = 0.0
"""s: models are identified from samples stamped this long before the refit time (later
ones may still be on their way)."""
BLEND_TIME = 2.0
"""s over which a replaced model fades into its successor (quintic smoothstep)."""
DENSE_INTERVAL = 0.03
"""s: a record at least this dense (≥ ~33 Hz: 50 Hz with jitter) and this fresh is used
directly (no model)."""
DENSE_EXIT = 0.06
"""s: a dense record stops being used directly only when its interval or latency passes this
(hysteresis: a lockstep or loaded link that delivers a sample a step late does not flap)."""
MAX_HORIZON = 3.0
"""s, estimates further past the newest stamp are held at this horizon."""


class CagePredictor(HeldDepth):
    """Cage-motion estimator and predictor (scalar cage, NED depth).

    Parameters
    ----------
    depth_noise : float
        m, the depth noise std the record may carry (> 0): it weighs measured rates against
        depths and sets the ``locked`` criterion.
    rate_noise : float
        m/s, the same for the heave rate (> 0).
    measured : tuple of str
        ``("depth", "rate")`` or ``("depth",)``: whether a sample's rate is used at all.
    window : float
        s of record kept and fitted.
    forgetting : float
        s, time constant of the harmonic fit's exponential weights.
    refit_period : float
        s of record between re-identifications and model tests.
    min_span : float
        s of record before a model is fitted.
    max_components : int
        sinusoids of the harmonic model.
    accel_filter_tau : float
        s, the direct estimate's filter on d(rate)/dt (dense records).
    fit_dense : bool
        Fit the models on a dense record too (see :attr:`fit_dense`).
    """

    def __init__(
        self,
        depth_noise: float = 0.05,
        rate_noise: float = 0.05,
        measured: tuple[str, ...] = ("depth", "rate"),
        window: float = 90.0,
        forgetting: float = 30.0,
        refit_period: float = 2.0,
        min_span: float = 12.0,
        max_components: int = 3,
        accel_filter_tau: float = 0.05,
        fit_dense: bool = False,
    ) -> None:
        for name, value in (
            ("depth_noise", depth_noise),
            ("rate_noise", rate_noise),
            ("window", window),
            ("forgetting", forgetting),
            ("refit_period", refit_period),
            ("min_span", min_span),
        ):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if tuple(measured) not in (("depth", "rate"), ("depth",)):
            raise ValueError(f"measured must be [depth, rate] or [depth], got {list(measured)}")
        if int(max_components) < 1:
            raise ValueError(f"max_components must be >= 1, got {max_components!r}")
        self.depth_noise, self.rate_noise = float(depth_noise), float(rate_noise)
        self.use_rate = "rate" in measured
        self.window, self.forgetting = float(window), float(forgetting)
        self.refit_period, self.min_span = float(refit_period), float(min_span)
        self.max_components = int(max_components)
        self.direct = CageReferenceEstimator(accel_filter_tau)
        self.fit_dense = bool(fit_dense)
        """Fit the models on a dense record too: ``at`` still uses the direct estimate, ``predict``
        ahead the model (the MPC's preview)."""
        self.reset()

    @property
    def accel_filter_tau(self) -> float:
        """s, the direct estimate's filter on d(rate)/dt."""
        return self.direct.accel_filter_tau

    @accel_filter_tau.setter
    def accel_filter_tau(self, value: float) -> None:
        self.direct.accel_filter_tau = float(value)

    def reset(self) -> None:
        """Forget the record and the models."""
        self._t: list[float] = []
        self._z: list[float] = []
        self._v: list[float] = []
        self._arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.stamp_ns: int | None = None
        self.held_depth: np.ndarray | None = None
        self.model: HarmonicFit | AutoregressiveForecast | None = None
        self.previous: tuple[HarmonicFit | AutoregressiveForecast, float] | None = None
        self.kind = "none"
        self.omegas = np.zeros(0)
        self.ar_coefficients: np.ndarray | None = None
        self._ar_rates = False  # the AR model is a vector AR of depth and rate
        self.backtest_rms = float("nan")
        self._last_refit = -1  # the refit slot (refit_period s of stamps) last fitted
        self._model_time = -np.inf  # s, the newest stamp when the model in use was built
        self._interval: float | None = None  # s, running mean of the newest-stamp increments
        self._settled_interval = 0.01  # s, median interval of the record the models were fitted to
        self._latency = 0.0  # s, running mean of arrival − stamp
        self._latencies_seen = 0
        self._innovations: deque[float] = deque(maxlen=50)
        self._dense = self._dense_measured = False
        self.direct.reset()

    def _record(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times s, depths m, rates m/s or NaN) of the record, as arrays (cached)."""
        if self._arrays is None:
            self._arrays = (np.array(self._t), np.array(self._z), np.array(self._v))
        return self._arrays

    @property
    def times(self) -> np.ndarray:
        return self._record()[0]

    @property
    def depths(self) -> np.ndarray:
        return self._record()[1]

    @property
    def rates(self) -> np.ndarray:
        return self._record()[2]

    # -- the interface of CageReferenceEstimator ---------------------------------------
    @property
    def has_sample(self) -> bool:
        """True once there is an estimate: a dense record, or a fitted model."""
        return self.stamp_ns is not None and (self.dense or self.model is not None)

    @property
    def dense(self) -> bool:
        """The record is dense and on time, with rates: used directly (see the module docstring)."""
        return self._dense

    def _update_dense(self) -> None:
        # until two stamps give an interval a record with rates counts as dense: the node and the
        # offline simulation then start on the first sample, as with the latest-sample estimate
        # (the hysteresis counts only once a measured interval has shown the record dense)
        limit = DENSE_EXIT if self._dense and self._dense_measured else DENSE_INTERVAL
        self._dense = (
            bool(self._t)
            and self.sample_interval <= limit
            and self.latency <= limit
            and bool(np.isfinite(self._v[-1]))
        )
        self._dense_measured = self._dense and self._interval is not None

    @property
    def depth(self) -> np.ndarray:
        """m, the newest sample's depth."""
        return np.asarray(self._z[-1] if self._z else 0.0)

    def update(
        self, stamp_ns: int, depth: float, rate: float, received_ns: int | None = None
    ) -> bool:
        """Take a sample measured at ``stamp_ns``; False for a duplicate, a non-finite depth or
        one older than the window."""
        depth, rate = float(np.asarray(depth)), float(np.asarray(rate))
        if not np.isfinite(depth):
            return False
        t = stamp_ns * 1e-9
        newest = self._t[-1] if self._t else -np.inf
        if t < newest - self.window:
            return False
        rate = rate if (self.use_rate and np.isfinite(rate)) else np.nan
        if t > newest:
            if self.model is not None:
                self._innovations.append(depth - float(self.model.at(t)[0][0]))
            if self._t:
                step = t - newest
                self._interval = (
                    step if self._interval is None else 0.9 * self._interval + 0.1 * step
                )
            self._t.append(t)
            self._z.append(depth)
            self._v.append(rate)
            self.stamp_ns = int(stamp_ns)
            old = bisect_left(self._t, t - self.window)
            if old > 64:  # trim in blocks: a list's front deletion is O(n)
                del self._t[:old], self._z[:old], self._v[:old]
        else:
            index = bisect_left(self._t, t)
            if self._t[index] == t:
                return False  # the same measurement again
            self._t.insert(index, t)
            self._z.insert(index, depth)
            self._v.insert(index, rate)
        self._arrays = None
        if received_ns is not None:
            delay = (received_ns - stamp_ns) * 1e-9
            self._latencies_seen += 1
            self._latency = (
                delay if self._latencies_seen == 1 else 0.95 * self._latency + 0.05 * delay
            )
        if np.isfinite(rate):
            self.direct.update(stamp_ns, depth, rate)
        self._update_dense()
        self._refresh()
        if self.has_sample:
            self.held_depth = None  # an estimate again: the hold ends
        return True

    def at(self, stamp_ns: int, depth_offset: float = 0.0) -> ReferenceSignal:
        """The cage at ``stamp_ns`` (+ ``depth_offset`` m on the depth)."""
        if self.held_depth is not None:
            return self.held(depth_offset)
        if self.stamp_ns is None:
            raise RuntimeError("no cage sample yet")
        if self.dense:
            return self.direct.at(stamp_ns, depth_offset)
        depth, rate, acceleration = self.predict(stamp_ns, np.zeros(1))
        return ReferenceSignal(
            np.asarray(depth[0] + depth_offset), np.asarray(rate[0]), np.asarray(acceleration[0])
        )

    # -- prediction --------------------------------------------------------------------
    def predict(
        self, now_ns: int, horizons: np.ndarray, limit: float = MAX_HORIZON
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth (m), rate (m/s), acceleration (m/s²) at ``now_ns`` + ``horizons`` (s), held
        ``limit`` s past the newest stamp."""
        if self.stamp_ns is None:
            raise RuntimeError("no cage sample yet")
        newest = self._t[-1]
        t = np.minimum(now_ns * 1e-9 + np.asarray(horizons, dtype=float), newest + limit)
        if self.model is None:  # a dense record not fitted yet: the direct estimate, extrapolated
            return tuple(
                np.broadcast_to(np.asarray(v, dtype=float), t.shape).copy()
                for v in (lambda r: (r.depth, r.rate, r.acceleration))(self.direct.at(now_ns))
            )
        depth, rate, acceleration = self.model.at(t)
        if self.previous is not None:
            old, start = self.previous
            tau = np.clip((t - start) / BLEND_TIME, 0.0, 1.0)
            if np.all(tau >= 1.0):
                self.previous = None
            else:  # (1 − s)·old + s·new with s the quintic smoothstep of tau, and its derivatives
                s = tau**3 * (10 - 15 * tau + 6 * tau**2)
                s1 = 30 * tau**2 * (1 - tau) ** 2 / BLEND_TIME
                s2 = 60 * tau * (1 - tau) * (1 - 2 * tau) / BLEND_TIME**2
                z0, v0, a0 = old.at(t)
                gap, gap_rate, gap_accel = depth - z0, rate - v0, acceleration - a0
                depth, rate, acceleration = (
                    z0 + s * gap,
                    v0 + s * gap_rate + s1 * gap,
                    a0 + s * gap_accel + 2 * s1 * gap_rate + s2 * gap,
                )
        return depth, rate, acceleration

    # -- models ------------------------------------------------------------------------
    @property
    def sample_interval(self) -> float:
        """s, the running mean of the interval between new stamps (0.01 before two samples)."""
        return 0.01 if self._interval is None else self._interval

    @property
    def latency(self) -> float:
        """s, the running mean delivery delay seen (0 before any arrival time was given)."""
        return self._latency

    def _harmonic(self, end: int) -> HarmonicFit:
        stride = max(1, int(round(1.0 / (HARMONIC_RATE * self._settled_interval))))
        picked = np.arange(end - 1, -1, -stride)[::-1]
        weight = (self.depth_noise / self.rate_noise) ** 2
        return fit_harmonic(
            self.times[picked],
            self.depths[picked],
            self.rates[picked],
            self.omegas,
            self.forgetting,
            weight,
        )

    def _autoregressive(self, end: int, horizon: float) -> AutoregressiveForecast:
        step = max(AR_STEP_MIN, self._settled_interval)
        tail = self.times[end - 1] - step * np.arange(AR_ORDER + 8)[::-1]
        grid_depths = np.interp(tail, self.times[:end], self.depths[:end])
        grid_rates = (
            np.interp(tail, self.times[:end], self.rates[:end]) if self._ar_rates else None
        )
        if grid_rates is not None and not np.all(
            np.isfinite(grid_rates)
        ):  # a sample since the fit without one
            grid_rates = np.where(
                np.isfinite(grid_rates), grid_rates, np.gradient(grid_depths, step)
            )
        return forecast_autoregression(
            tail, grid_depths, self.ar_coefficients, horizon, self._ar_mean, grid_rates
        )

    def _refresh(self) -> None:
        """Refit the models when due; rebuild the one in use with the newest sample."""
        if self.dense and not self.fit_dense:
            self.model = None  # nothing to fit: the direct estimate is exact
            return
        span = self._t[-1] - self._t[0]
        if span < self.min_span or len(self._t) < 2 * AR_ORDER:
            return
        kind, omegas = self.kind, self.omegas
        slot = int(np.floor(self._t[-1] / self.refit_period))
        refitted = slot > self._last_refit
        if refitted:
            self._last_refit = slot
            self._refit(slot * self.refit_period - SETTLE)
        # fade the old model out when the model changes its form: the other kind won, or the
        # harmonic model's frequencies moved. An AR forecast is rebuilt from every new sample
        # anyway (a refit only changes its coefficients): fading from the stale one would mix
        # in a forecast up to refit_period s older
        if self.model is not None and (
            self.kind != kind
            or (
                self.kind == "harmonic"
                and (
                    omegas.shape != self.omegas.shape
                    or not np.allclose(omegas, self.omegas, rtol=1e-3)
                )
            )
        ):
            self.previous = (self.model, slot * self.refit_period)
        if self.kind == "none":
            return  # nothing identified yet
        if (
            self.dense
            and not refitted
            and self.model is not None
            and self._t[-1] - self._model_time < 1.0 / HARMONIC_RATE
        ):
            return  # a dense record fitted for the preview only: refitted HARMONIC_RATE times a second
        horizon = self.latency + self._settled_interval + MAX_HORIZON
        self.model = (
            self._harmonic(self.times.size)
            if self.kind == "harmonic"
            else self._autoregressive(self.times.size, horizon)
        )
        self._model_time = self._t[-1]

    def _refit(self, cutoff: float) -> None:
        """Re-identify the frequencies, refit the AR coefficients and test both models on the
        samples stamped up to ``cutoff`` s (settled: every late sample of them has arrived, so
        the result does not depend on the order of delivery)."""
        settled = int(np.searchsorted(self.times, cutoff, side="right"))
        if settled < 2 * AR_ORDER:
            return
        times, depths = self.times[:settled], self.depths[:settled]
        self._settled_interval = float(np.median(np.diff(times)))
        # identified on at most HARMONIC_RATE samples per second, as the harmonic fit uses: a
        # 20–100 Hz record costs then what a 4 Hz one does (the refit runs on the control step)
        stride = max(1, int(round(1.0 / (HARMONIC_RATE * self._settled_interval))))
        picked = np.arange(settled - 1, -1, -stride)[::-1]
        self.omegas = identify_frequencies(times[picked], depths[picked], self.max_components)
        step = max(AR_STEP_MIN, self._settled_interval)
        grid, grid_depths = resample(times, depths, step)
        self._ar_mean = float(grid_depths.mean())
        # the rates too when every sample of the record has one: a vector AR of depth and rate
        self._ar_rates = bool(np.all(np.isfinite(self.rates[:settled])))
        self.ar_coefficients = (
            fit_vector_autoregression(
                grid_depths, np.interp(grid, times, self.rates[:settled]), AR_ORDER
            )
            if self._ar_rates
            else fit_autoregression(grid_depths, AR_ORDER)
        )
        horizon = round(self.latency, 1) + 0.5 * self._settled_interval
        errors: dict[str, list[float]] = {"harmonic": [], "autoregressive": []}
        origins = np.linspace(times[-1] - BACKTEST_SPAN, times[-1] - horizon, BACKTEST_ORIGINS)
        for origin in origins:
            end = int(np.searchsorted(times, origin, side="right"))
            target = int(np.searchsorted(times, origin + horizon))
            if end < 2 * AR_ORDER or target >= settled:
                continue
            t, z = times[target], depths[target]
            if self.omegas.size:
                errors["harmonic"].append(float(self._harmonic(end).at(t)[0][0]) - z)
            errors["autoregressive"].append(
                float(self._autoregressive(end, horizon + 1.0).at(t)[0][0]) - z
            )
        rms = {
            k: float(np.sqrt(np.mean(np.square(v)))) if v else np.inf for k, v in errors.items()
        }
        # the harmonic model's derivatives are exact, the AR forecast's come from a spline: the
        # AR model must predict the depth clearly better to be used
        self.kind = (
            "autoregressive"
            if rms["autoregressive"] < AR_ADVANTAGE * rms["harmonic"]
            else "harmonic"
        )
        self.backtest_rms = rms[self.kind]

    # -- figures -----------------------------------------------------------------------
    @property
    def innovation_rms(self) -> float:
        """m, RMS of (sample − what the model predicted for it) over the last 50 new samples."""
        return (
            float(np.sqrt(np.mean(np.square(self._innovations))))
            if self._innovations
            else float("nan")
        )

    @property
    def locked(self) -> bool:
        """A model is fitted and its innovations stay within three noise std (plus 1 cm)."""
        return self.model is not None and bool(self.innovation_rms <= 3 * self.depth_noise + 0.01)

    def figures(self) -> dict[str, object]:
        """The estimator's figures for /diagnostics."""
        interval = self.sample_interval if len(self._t) > 2 else float("nan")
        return {
            "cage_sample_rate_hz": round(1.0 / interval, 3) if interval > 0 else float("nan"),
            "cage_latency_s": round(self.latency, 4),
            "cage_innovation_rms_m": round(self.innovation_rms, 5),
            "cage_prediction_rms_m": round(self.backtest_rms, 5),
            "cage_model": self.kind,
            "cage_locked": self.locked,
            "cage_periods_s": [round(2 * np.pi / w, 3) for w in self.omegas],
        }
