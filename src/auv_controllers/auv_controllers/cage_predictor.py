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
sample, extrapolated with its rate and the slope of a local fit of the rate
(:class:`~auv_controllers.reference.CageReferenceEstimator`), is then the estimate, as the
``latest`` estimator gives it. Otherwise the estimate comes from the model once the record
spans :attr:`min_span` seconds; until then there is none (``has_sample`` is False and the
node holds its depth). When the model in use changes (the other model wins a test, or the
frequencies move) the old one fades into the new one over :data:`BLEND_TIME`, derivatives
included, so the reference never jumps.

Everything is computed from the stamps, never from arrival times (those only feed the
``latency_s`` figure and the dense test), so a record delivered in another order gives the
same estimate.
"""

from __future__ import annotations

import threading
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np

from auv_controllers.reference import (
    CageReferenceEstimator,
    HeldDepth,
    ReferenceSignal,
    smoothstep,
)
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
"""The AR model is used when its test score is below this share of the harmonic model's."""
RATE_SCORE_TIME = 1.0
"""s: in a model's test score a rate error counts as the depth error it makes over this long
(1 cm/s as 1 cm), when the record has rates. The autopilot follows the rate and the
acceleration as much as the depth: on a noisy regular record an AR forecast can predict the
noisy depths about as well as the harmonic fit while its rate is off by 3 cm/s and its
acceleration by 40 % (docs/cage.md "Which model")."""
BACKTEST_SPAN = 10.0
BACKTEST_ORIGINS = 10
HARMONIC_MIN_PERIODS = 1.5
"""The harmonic model is used only on a record that spans this many of its longest period: a
sinusoid as long as the record is not identified, and extrapolates wildly (a 16 s record of a
noisy sea gave an 18.5 s component, and 0.37 m of reference error within 2 s)."""
HARMONIC_RATE = 4.0
"""Hz, the harmonic fit uses at most this many samples per second (enough for heave periods ≥ 2 s)."""
BLEND_TIME = 2.0
"""s over which a replaced model fades into its successor (quintic smoothstep)."""
REBUILD_FADE = 0.2
"""s (at most one sample interval): an AR forecast rebuilt from a new sample fades in from the
one it replaces over this long of the vehicle's time, from the sample's arrival, its depth,
rate and acceleration each blended (without the blend's own derivative terms). Each sample
moves the forecast by its noise and its forecast error. As a step, a step of the reference's
acceleration becomes a step of plane in the feedforward's inverse, which the feasible copy's
rate limit clips, and the copy then lags for seconds (docs/cage.md "Rebuilds fade in")."""
DENSE_INTERVAL = 0.03
"""s: a record at least this dense (≥ ~33 Hz: 50 Hz with jitter) and this fresh is used
directly (no model)."""
DENSE_EXIT = 0.06
"""s: a dense record stops being used directly only when its interval or latency passes this
(hysteresis: a lockstep or loaded link that delivers a sample a step late does not flap)."""
MAX_HORIZON = 3.0
"""s, estimates further past the newest stamp are held at this horizon."""
PREVIEW_MARGIN = 2.0
"""s the AR forecast reaches past the preview asked for (``preview_horizon``), so a plan made
between two refits still ends inside it."""
RADIUS_LIMIT = 1.2
"""Fresh AR coefficients whose recursion's companion radius passes this are not used: an
exploding fit of a short record (radius ≫ 1); narrow-band sea fits that forecast well reach
about 1.07."""
REFIT_LAG = 1.0
"""s: a refit due at a stamp identifies the models on the samples stamped up to this long
before it, on a worker thread started then (off the control step, with REFIT_LAG s of stamps to
finish); its result is applied at the first sample stamped at or after the due stamp, waited for
if the thread is not done, so the same record gives the same estimate whatever the thread's
timing."""
CONTROL_SWITCH_INTERVAL = 1e-4
"""s, the interpreter's thread switch interval (:func:`sys.setswitchinterval`) a process should
set when it runs refits on their thread beside a control loop (the autopilot node does): with
Python's default 5 ms, a step that gives up the GIL (an OSQP solve, a large numpy call) can wait
that long to get it back while the refit holds it (docs/design.md "MPC")."""


@dataclass(frozen=True)
class Identification:
    """What a refit found on the settled record (see :func:`identify`)."""

    settled_interval: float
    """s, median interval of the settled record."""
    omegas: np.ndarray
    """rad/s, the harmonic model's frequencies."""
    ar_coefficients: np.ndarray
    ar_mean: float
    """m, the mean the AR model is centred on."""
    ar_rates: bool
    """The AR model is a vector AR of depth and rate."""
    kind: str
    """The model that won the test: ``"harmonic"`` or ``"autoregressive"``."""
    backtest_rms: float
    """m, the winner's test error (its depth)."""
    scores: tuple[float, float] = (float("nan"), float("nan"))
    """m, the test scores of the harmonic and the AR model (the depth and, with rates, the
    rate error; the AR model is used below :data:`AR_ADVANTAGE` times the harmonic's)."""


def _rms(values: list[float]) -> float:
    """Root mean square of a model's test errors (inf when it was not tested)."""
    return float(np.sqrt(np.mean(np.square(values)))) if values else np.inf


def _stride(settled_interval: float) -> int:
    """Samples skipped so that at most HARMONIC_RATE samples per second are fitted."""
    return max(1, int(round(1.0 / (HARMONIC_RATE * settled_interval))))


def harmonic_model(
    times: np.ndarray,
    depths: np.ndarray,
    rates: np.ndarray,
    end: int,
    omegas: np.ndarray,
    settled_interval: float,
    forgetting: float,
    rate_weight: float,
) -> HarmonicFit:
    """The harmonic fit of the record's first ``end`` samples (at most HARMONIC_RATE per second)."""
    picked = np.arange(end - 1, -1, -_stride(settled_interval))[::-1]
    return fit_harmonic(
        times[picked], depths[picked], rates[picked], omegas, forgetting, rate_weight
    )


def autoregressive_model(
    times: np.ndarray,
    depths: np.ndarray,
    rates: np.ndarray,
    end: int,
    horizon: float,
    settled_interval: float,
    coefficients: np.ndarray,
    mean: float,
    use_rates: bool,
) -> AutoregressiveForecast:
    """The AR forecast ``horizon`` s past the record's first ``end`` samples."""
    step = max(AR_STEP_MIN, settled_interval)
    tail = times[end - 1] - step * np.arange(AR_ORDER + 8)[::-1]
    grid_depths = np.interp(tail, times[:end], depths[:end])
    grid_rates = np.interp(tail, times[:end], rates[:end]) if use_rates else None
    if grid_rates is not None and not np.all(
        np.isfinite(grid_rates)
    ):  # a sample since the fit without one
        grid_rates = np.where(np.isfinite(grid_rates), grid_rates, np.gradient(grid_depths, step))
    return forecast_autoregression(tail, grid_depths, coefficients, horizon, mean, grid_rates)


def fit_record_autoregression(
    times: np.ndarray,
    depths: np.ndarray,
    rates: np.ndarray,
    settled_interval: float,
    use_rates: bool,
) -> tuple[float, np.ndarray]:
    """The AR model's mean (m) and coefficients fitted to a record (resampled on its grid)."""
    step = max(AR_STEP_MIN, settled_interval)
    grid, grid_depths = resample(times, depths, step)
    coefficients = (
        fit_vector_autoregression(grid_depths, np.interp(grid, times, rates), AR_ORDER)
        if use_rates
        else fit_autoregression(grid_depths, AR_ORDER)
    )
    return float(grid_depths.mean()), coefficients


def autoregression_radius(coefficients: np.ndarray, use_rates: bool) -> float:
    """Spectral radius of the AR (or, ``use_rates``, the vector AR) recursion's companion matrix:
    below 1 the forecast decays to the mean, above it grows without bound."""
    order = len(coefficients) // 2 if use_rates else len(coefficients)
    columns = coefficients.T if use_rates else coefficients[None, :]
    size = columns.shape[0] * order
    companion = np.zeros((size, size))
    for block, row in enumerate(columns):
        companion[block * order] = row
        for lag in range(1, order):
            companion[block * order + lag, block * order + lag - 1] = 1.0
    return float(np.max(np.abs(np.linalg.eigvals(companion))))


def identify(
    times: np.ndarray,
    depths: np.ndarray,
    rates: np.ndarray,
    latency: float,
    max_components: int,
    forgetting: float,
    rate_weight: float,
) -> Identification:
    """Re-identify the frequencies, refit the AR coefficients and test both models on a settled
    record (times s ascending, depths m, rates m/s or NaN; at least 2·AR_ORDER samples), for
    samples ``latency`` s late. A pure function of its arguments (it runs on a worker thread)."""
    settled = times.size
    settled_interval = float(np.median(np.diff(times)))
    # identified on at most HARMONIC_RATE samples per second, as the harmonic fit uses: a
    # 20–100 Hz record costs then what a 4 Hz one does
    picked = np.arange(settled - 1, -1, -_stride(settled_interval))[::-1]
    omegas = identify_frequencies(times[picked], depths[picked], max_components)
    # the rates too when every sample of the record has one: a vector AR of depth and rate
    ar_rates = bool(np.all(np.isfinite(rates)))
    ar_mean, coefficients = fit_record_autoregression(
        times, depths, rates, settled_interval, ar_rates
    )
    horizon = round(latency, 1) + 0.5 * settled_interval
    errors: dict[str, list[float]] = {"harmonic": [], "autoregressive": []}
    rate_errors: dict[str, list[float]] = {"harmonic": [], "autoregressive": []}
    origins = np.linspace(times[-1] - BACKTEST_SPAN, times[-1] - horizon, BACKTEST_ORIGINS)
    for origin in origins:
        end = int(np.searchsorted(times, origin, side="right"))
        target = int(np.searchsorted(times, origin + horizon))
        if end < 2 * AR_ORDER or target >= settled:
            continue
        t, z, rate = times[target], depths[target], rates[target]
        if omegas.size:
            fit = harmonic_model(
                times, depths, rates, end, omegas, settled_interval, forgetting, rate_weight
            )
            predicted = fit.at(t)
            errors["harmonic"].append(float(predicted[0][0]) - z)
            rate_errors["harmonic"].append(float(predicted[1][0]) - rate)
        forecast = autoregressive_model(
            times,
            depths,
            rates,
            end,
            horizon + 1.0,
            settled_interval,
            coefficients,
            ar_mean,
            ar_rates,
        )
        predicted = forecast.at(t)
        errors["autoregressive"].append(float(predicted[0][0]) - z)
        rate_errors["autoregressive"].append(float(predicted[1][0]) - rate)
    rms = {k: _rms(v) for k, v in errors.items()}
    score = (  # every sample has its rate: the rate is scored too (RATE_SCORE_TIME)
        {k: float(np.hypot(rms[k], RATE_SCORE_TIME * _rms(rate_errors[k]))) for k in rms}
        if ar_rates
        else rms
    )
    # the harmonic model's derivatives are exact, the AR forecast's come from a spline: the
    # AR model must predict clearly better to be used; but not the harmonic model on a record
    # shorter than HARMONIC_MIN_PERIODS of its longest period
    spans = bool(omegas.size) and bool(
        times[-1] - times[0] >= HARMONIC_MIN_PERIODS * 2 * np.pi / omegas.min()
    )
    kind = (
        "autoregressive"
        if score["autoregressive"] < AR_ADVANTAGE * score["harmonic"]
        or (not spans and np.isfinite(score["autoregressive"]))
        else "harmonic"
    )
    return Identification(
        settled_interval,
        omegas,
        coefficients,
        ar_mean,
        ar_rates,
        kind,
        rms[kind],
        (score["harmonic"], score["autoregressive"]),
    )


class _Refit:
    """One :func:`identify` call on a worker thread, and the stamp its result is due at."""

    def __init__(self, due: float, arguments: tuple) -> None:
        self.due = due
        self._arguments = arguments
        self._result: Identification | None = None
        self._thread = threading.Thread(target=self._run, name="cage-refit", daemon=True)

    def start(self) -> None:
        """Start the thread (once)."""
        if self._thread.ident is None:
            self._thread.start()

    def _run(self) -> None:
        try:
            self._result = identify(*self._arguments)
        except BaseException:  # noqa: BLE001 - recomputed (and raised) on the caller's thread
            self._result = None

    def result(self) -> Identification:
        """The identification, waiting for the thread if it is not done (computed here if the
        thread failed or does not exist, e.g. in a forked process)."""
        self.start()
        self._thread.join()
        return self._result if self._result is not None else identify(*self._arguments)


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
        s, sets the span of the direct estimate's fit of d(rate)/dt (dense records; see
        :class:`~auv_controllers.reference.CageReferenceEstimator`).
    fit_dense : bool
        Fit the models on a dense record too (see :attr:`fit_dense`).
    preview_horizon : float
        s ahead of now the preview is wanted (the MPC's planning horizon); the AR forecast
        reaches :data:`PREVIEW_MARGIN` further past the newest stamp, then is held.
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
        preview_horizon: float = 10.0,
    ) -> None:
        for name, value in (
            ("depth_noise", depth_noise),
            ("rate_noise", rate_noise),
            ("window", window),
            ("forgetting", forgetting),
            ("refit_period", refit_period),
            ("min_span", min_span),
            ("preview_horizon", preview_horizon),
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
        self.preview_horizon = float(preview_horizon)
        """s, the preview wanted when :attr:`fit_dense` (see ``preview_horizon``)."""
        self.reset()

    @property
    def accel_filter_tau(self) -> float:
        """s, sets the span of the direct estimate's fit of d(rate)/dt."""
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
        self.rebuilt: tuple[AutoregressiveForecast, float, float] | None = None
        """The AR forecast the last rebuild replaced, the vehicle's time (s) it starts fading
        out at, and the fade's duration (s) (:data:`REBUILD_FADE`)."""
        self._arrival: float | None = None  # s, the newest sample's arrival, when given
        self.kind = "none"
        self.omegas = np.zeros(0)
        self.ar_coefficients: np.ndarray | None = None
        self._ar_rates = False  # the AR model is a vector AR of depth and rate
        self.backtest_rms = float("nan")
        self.test_scores = (float("nan"), float("nan"))
        """m, the last model test's scores: harmonic, AR (:class:`Identification`)."""
        self._last_refit = -1  # the refit slot (refit_period s of stamps) last fitted
        self._pending: _Refit | None = None  # the refit running on its worker thread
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
        self._arrival = None if received_ns is None else received_ns * 1e-9
        self._update_dense()
        self._refresh()
        if self.has_sample:
            self.held_depth = None  # an estimate again: the hold ends
        if self._pending is not None:
            self._pending.start()  # last: the thread competes with none of this sample's work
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
                s = smoothstep(tau)
                s1 = 30 * tau**2 * (1 - tau) ** 2 / BLEND_TIME
                s2 = 60 * tau * (1 - tau) * (1 - 2 * tau) / BLEND_TIME**2
                z0, v0, a0 = old.at(t)
                gap, gap_rate, gap_accel = depth - z0, rate - v0, acceleration - a0
                depth, rate, acceleration = (
                    z0 + s * gap,
                    v0 + s * gap_rate + s1 * gap,
                    a0 + s * gap_accel + 2 * s1 * gap_rate + s2 * gap,
                )
        if self.rebuilt is not None:
            old, start, duration = self.rebuilt
            tau = np.clip((now_ns * 1e-9 + np.asarray(horizons, float) - start) / duration, 0, 1)
            if np.all(tau >= 1.0):
                self.rebuilt = None
            else:  # each of the three blended alone: its derivative terms would be the step again
                s = smoothstep(tau)
                z0, v0, a0 = old.at(t)
                depth = z0 + s * (depth - z0)
                rate = v0 + s * (rate - v0)
                acceleration = a0 + s * (acceleration - a0)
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
        return harmonic_model(
            self.times,
            self.depths,
            self.rates,
            end,
            self.omegas,
            self._settled_interval,
            self.forgetting,
            (self.depth_noise / self.rate_noise) ** 2,
        )

    def _autoregressive(self, end: int, horizon: float) -> AutoregressiveForecast:
        return autoregressive_model(
            self.times,
            self.depths,
            self.rates,
            end,
            horizon,
            self._settled_interval,
            self.ar_coefficients,
            self._ar_mean,
            self._ar_rates,
        )

    def _refresh(self) -> None:
        """Refit the models when due; rebuild the one in use with the newest sample."""
        if self.dense and not self.fit_dense:
            self.model = None  # nothing to fit: the direct estimate is exact
            return
        if len(self._t) < 2 * AR_ORDER:
            return
        kind, omegas = self.kind, self.omegas
        applied = self._pending is not None and self._t[-1] >= self._pending.due
        if applied:
            due = self._pending.due
            self._apply(self._pending.result())
            self._pending = None
            self._fit_autoregression(due)
        # fade the old model out when the model changes its form: the other kind won, or the
        # harmonic model's frequencies moved. An AR forecast is rebuilt from every new sample
        # anyway (a refit only changes its coefficients): fading from the stale one would mix
        # in a forecast up to refit_period s older
        if (
            applied
            and self.model is not None
            and (
                self.kind != kind
                or (
                    self.kind == "harmonic"
                    and (
                        omegas.shape != self.omegas.shape
                        or not np.allclose(omegas, self.omegas, rtol=1e-3)
                    )
                )
            )
        ):
            self.previous = (self.model, due)
            self.rebuilt = None  # the model's form changed: BLEND_TIME's fade instead
        if self.kind != "none" and not (  # a model identified, and due to be rebuilt
            self.dense
            and not applied
            and self.model is not None
            and self._t[-1] - self._model_time < 1.0 / HARMONIC_RATE
        ):  # (a dense record fitted for the preview only: rebuilt HARMONIC_RATE times a second)
            horizon = self.latency + self._settled_interval + MAX_HORIZON
            if self.fit_dense:  # the preview reaches further than the reference's hold
                horizon = max(horizon, self.preview_horizon + PREVIEW_MARGIN)
            replaced = self.model
            self.model = (
                self._harmonic(self.times.size)
                if self.kind == "harmonic"
                else self._autoregressive(self.times.size, horizon)
            )
            self._model_time = self._t[-1]
            if (
                REBUILD_FADE > 0
                and isinstance(replaced, AutoregressiveForecast)
                and isinstance(self.model, AutoregressiveForecast)
                and not self.dense
                and self.previous is None
            ):
                start = self._t[-1] + self.latency if self._arrival is None else self._arrival
                self.rebuilt = (replaced, start, min(REBUILD_FADE, self.sample_interval))
        # the refit due at the next slot boundary starts REFIT_LAG s of stamps before it
        slot = int(np.floor((self._t[-1] + REFIT_LAG) / self.refit_period))
        if slot > self._last_refit and self._t[-1] - self._t[0] + REFIT_LAG >= self.min_span:
            self._last_refit = slot
            self._refit(slot * self.refit_period)

    def _refit(self, due: float) -> None:
        """Start identifying the models on the samples stamped up to ``due`` − :data:`REFIT_LAG`
        s (settled: every late sample of them has arrived, so the result does not depend on the
        order of delivery) on a worker thread; :meth:`_refresh` applies the result at the first
        sample stamped at or after ``due``."""
        settled = int(np.searchsorted(self.times, due - REFIT_LAG, side="right"))
        if settled < 2 * AR_ORDER:
            return
        self._pending = _Refit(
            due,
            (
                self.times[:settled].copy(),
                self.depths[:settled].copy(),
                self.rates[:settled].copy(),
                self.latency,
                self.max_components,
                self.forgetting,
                (self.depth_noise / self.rate_noise) ** 2,
            ),
        )

    def _fit_autoregression(self, cutoff: float) -> None:
        """Refit the AR model (mean and coefficients: a few hundred µs) on the samples stamped up
        to ``cutoff`` s."""
        settled = int(np.searchsorted(self.times, cutoff, side="right"))
        rates = self.rates[:settled]
        use_rates = bool(np.all(np.isfinite(rates)))
        mean, coefficients = fit_record_autoregression(
            self.times[:settled], self.depths[:settled], rates, self._settled_interval, use_rates
        )
        # the refit tested its own coefficients: these replace them unless their recursion
        # explodes (a short record can give such a fit, which the test never saw)
        if autoregression_radius(coefficients, use_rates) <= RADIUS_LIMIT:
            self._ar_rates, self._ar_mean, self.ar_coefficients = use_rates, mean, coefficients

    def _apply(self, found: Identification) -> None:
        """Use a refit's identification from now on."""
        self._settled_interval = found.settled_interval
        self.omegas = found.omegas
        self._ar_mean = found.ar_mean
        self._ar_rates = found.ar_rates
        self.ar_coefficients = found.ar_coefficients
        self.kind = found.kind
        self.backtest_rms = found.backtest_rms
        self.test_scores = found.scores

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
            "cage_test_harmonic_m": round(self.test_scores[0], 5),
            "cage_test_autoregressive_m": round(self.test_scores[1], 5),
            "cage_model": self.kind,
            "cage_locked": self.locked,
            "cage_periods_s": [round(2 * np.pi / w, 3) for w in self.omegas],
        }
