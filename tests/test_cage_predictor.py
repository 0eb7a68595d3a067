"""The cage-motion predictor (auv_controllers.cage_predictor), offline, against closed forms,
against the old estimator, and in the closed loop fed by a foreign cage (tests/foreign_cage.py).

The closed loop is the project's Plant + DepthAutopilot stepped at 100 Hz as
``simulation.run_loop`` does, but a cage sample reaches ``update_reference`` only once it has
arrived, and the loop applies the node's reference guard as the node does: hold while there
is no estimate or no sample arrived for ``reference_timeout``, capture afresh when it is back.
RMS depth error over 30–90 s against the *true* cage.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG_DIR
from foreign_cage import DEPTH, ForeignSampler, RecordedHeave, SineHeave

from auv_cage_target.motions import make_motion
from auv_controllers import cage_predictor
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.cage_predictor import CagePredictor
from auv_controllers.reference import CageReferenceEstimator
from auv_controllers.settings import load_settings, settings_from_mapping
from auv_controllers.wave_models import fit_vector_autoregression, forecast_autoregression
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
DESIGN = load_settings(CONFIG_DIR / "autopilot.yaml")
STEP_NS = 10_000_000
REFERENCE_TIMEOUT = 2.0
"""s, the node's default reference_timeout (measured from the last *arrival*)."""


OWN_SEA_FILTERED = 0.0025
"""m, the sea-state-4 record at 100 Hz on time when the dense path's acceleration was a
first-order filter of the rate's difference (τ = 50 ms): the own-cage figure the issue's
"≤ 1.5× own" was met against (benchmarks/cage_table.json, docs/cage.md)."""
KRIGING_NOISE_FREE = 0.00044
"""m, the same record's 2 Hz samples 0.5 s late through kriging on the sea's true spectrum
(10 µm of noise assumed: its conditioning), the closed loop LQ (benchmarks/cage_table.py
--bound): a second predictor, the best linear one up to that noise."""


def closed_loop(
    mode, heave, samples, settings=DESIGN, duration=90.0, window=(30.0, 90.0), estimator=None
):
    """RMS depth error over ``window`` (s), and the autopilot; ``closed_loop.held`` per step.

    ``estimator``: a cage estimator to use instead of the design's (benchmarks/cage_table.py's bound)."""
    plant = Plant(
        MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, float(heave(np.array([0.0]))[0][0])))
    )
    autopilot = DepthAutopilot(MODEL, settings.with_changes(mode=mode))
    if estimator is not None:
        autopilot.reference_estimator = estimator
    estimator = autopilot.reference_estimator
    n = int(round(duration / 0.01)) + 1
    errors = np.empty(n)
    holding = np.zeros(n, dtype=bool)
    i, received, held = 0, None, False
    for k in range(n):
        t_ns = k * STEP_NS
        while i < len(samples) and samples[i][0] <= t_ns:
            arrival, stamp, depth, rate = samples[i]
            if autopilot.update_reference(stamp, depth, rate, received_ns=arrival):
                received = arrival
            i += 1
        fresh = received is not None and t_ns - received <= REFERENCE_TIMEOUT * 1e9
        if not estimator.holding and not (estimator.has_sample and fresh):
            estimator.hold(float(estimator.depth) if estimator.has_sample else float(plant.depth))
            held = True
        elif held and not estimator.holding:  # the node's "cage reference back": capture afresh
            held = False
            autopilot.reset(plane=autopilot.last_plane, keep_estimate=True)
        holding[k] = estimator.holding
        out = autopilot.compute(t_ns, plant.measure())
        errors[k] = plant.depth - heave(np.array([k * 0.01]))[0][0]
        plant.step(out.plane)
    time = np.arange(n) * 0.01
    selected = (time >= window[0]) & (time <= window[1])
    closed_loop.held = holding
    return float(np.sqrt(np.mean(errors[selected] ** 2))), autopilot


def irregular_sine(amplitude=0.8, period=7.0, phase=0.4, duration=60.0, noise=0.0, seed=4):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.2, 0.8, int(duration / 0.5) + 10))
    t = t[t < duration]
    w = 2 * np.pi / period
    z = DEPTH + amplitude * np.sin(w * t + phase) + noise * rng.standard_normal(t.size)
    return t, z, amplitude * w * np.cos(w * t + phase), w


# -- the predictor alone ---------------------------------------------------------------
def test_an_irregularly_sampled_sine_is_identified_and_predicted():
    t, z, _, w = irregular_sine(noise=0.01)
    predictor = CagePredictor(measured=("depth",), depth_noise=0.01)
    for ti, zi in zip(t, z):
        assert predictor.update(int(ti * 1e9), zi, np.nan)
    assert predictor.kind == "harmonic" and predictor.locked
    assert 2 * np.pi / predictor.omegas[0] == pytest.approx(7.0, rel=1e-3)
    now = t[-1] + 0.3
    horizons = np.array([0.0, 0.5, 1.0, 2.0])
    depth, rate, accel = predictor.predict(int(now * 1e9), horizons)
    tt = now + horizons
    np.testing.assert_allclose(depth, DEPTH + 0.8 * np.sin(w * tt + 0.4), atol=0.01)
    np.testing.assert_allclose(rate, 0.8 * w * np.cos(w * tt + 0.4), atol=0.01)
    np.testing.assert_allclose(accel, -0.8 * w * w * np.sin(w * tt + 0.4), atol=0.01)


def test_out_of_order_delivery_gives_the_in_order_estimate():
    samples = ForeignSampler(
        5.0, latency=0.3, latency_jitter=1.2, stamp_jitter=0.5, noise=0.02, seed=7
    ).samples(SineHeave(), 70.0)
    stamps = [s[1] for s in samples]
    assert stamps != sorted(stamps)  # really out of order
    late, ordered = CagePredictor(), CagePredictor()
    for arrival, stamp, depth, rate in samples:
        late.update(stamp, depth, rate, received_ns=arrival)
    for arrival, stamp, depth, rate in sorted(samples, key=lambda s: s[1]):
        ordered.update(stamp, depth, rate, received_ns=arrival)
    assert late.stamp_ns == ordered.stamp_ns == max(stamps)
    # the same record, fitted at other moments of its arrival: the same heave within 1 mm
    np.testing.assert_allclose(late.omegas, ordered.omegas, rtol=1e-3)
    now = samples[-1][0]
    for a, b in zip(
        late.predict(now, np.linspace(0, 2, 5)), ordered.predict(now, np.linspace(0, 2, 5))
    ):
        np.testing.assert_allclose(a, b, atol=1e-3)
    assert 0.6 < late.latency < 1.2  # 0.3 s + uniform [0, 1.2] s: mean 0.9 s


def test_duplicates_and_bad_samples_are_refused():
    t, z, v, _ = irregular_sine(duration=30.0)
    predictor = CagePredictor()
    for ti, zi, vi in zip(t, z, v):
        predictor.update(int(ti * 1e9), zi, vi)
    before = predictor.predict(int(31e9), np.array([0.0, 1.0]))
    assert not predictor.update(int(t[-1] * 1e9), z[-1], v[-1])  # the same measurement again
    assert not predictor.update(int(t[-5] * 1e9), z[-5] + 0.3, v[-5])  # a stamp already used
    assert not predictor.update(int(32e9), np.nan, 0.0)  # a depth must be there
    for a, b in zip(before, predictor.predict(int(31e9), np.array([0.0, 1.0]))):
        np.testing.assert_array_equal(a, b)


def test_a_non_finite_rate_is_a_depth_only_sample():
    t, z, v, _ = irregular_sine(noise=0.01)
    no_rate, depth_only = CagePredictor(), CagePredictor(measured=("depth",))
    for i, (ti, zi, vi) in enumerate(zip(t, z, v)):
        no_rate.update(int(ti * 1e9), zi, (np.nan, np.inf)[i % 2])
        depth_only.update(int(ti * 1e9), zi, vi)  # the rate given is never used
    for a, b in zip(
        no_rate.predict(int(61e9), np.array([0.0, 1.0])),
        depth_only.predict(int(61e9), np.array([0.0, 1.0])),
    ):
        np.testing.assert_array_equal(a, b)


def test_a_dense_record_on_time_is_the_latest_sample_estimate_bit_for_bit():
    heave = SineHeave()
    predictor, latest = CagePredictor(), CageReferenceEstimator(0.05)
    for _, stamp, depth, rate in ForeignSampler(100.0).samples(heave, 20.0):
        predictor.update(stamp, depth, rate, received_ns=stamp)
        latest.update(stamp, depth, rate)
        now = stamp + 5_000_000
        a, b = predictor.at(now, 0.5), latest.at(now, 0.5)
        assert (float(a.depth), float(a.rate), float(a.acceleration)) == (
            float(b.depth),
            float(b.rate),
            float(b.acceleration),
        )
    assert predictor.dense and predictor.model is None


def test_the_dense_acceleration_is_the_slope_of_a_local_quadratic_fit():
    """The direct estimate's acceleration against closed forms: a rate quadratic in time gives
    its exact slope on jittered stamps (the fit's model); a 1 m / 9 s sine at 100 Hz is within
    0.25 % of −Aω²·sin (a first-order filter with τ = 50 ms lags it by atan(ωτ), 3.5 %); and
    the rate-noise gain is √Σw² of the fit's weights, below the filter's at the same τ."""
    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.uniform(0.007, 0.013, 300))
    estimator = CageReferenceEstimator(0.05)
    for t in stamps:
        estimator.update(int(round(t * 1e9)), 0.0, 0.2 - 0.3 * t + 0.05 * t**2)
        t_used = estimator.stamp_ns * 1e-9
    assert float(estimator.acceleration) == pytest.approx(-0.3 + 0.1 * t_used, abs=1e-9)

    w, worst = 2 * np.pi / 9.0, 0.0
    sine = CageReferenceEstimator(0.05)
    for k in range(1000):
        t = k * 0.01
        sine.update(k * STEP_NS, np.sin(w * t), w * np.cos(w * t))
        if k > 20:
            worst = max(worst, abs(float(sine.acceleration) + w**2 * np.sin(w * t)))
    assert worst <= 0.0025 * w**2

    noise = rng.standard_normal(4000) * 0.01  # m/s of rate noise, nothing else
    fitted = CageReferenceEstimator(0.05)
    filtered, previous, slopes, lows = 0.0, 0.0, [], []
    for k, rate in enumerate(noise):
        fitted.update(k * STEP_NS, 0.0, rate)
        if k:
            filtered += 0.01 / 0.06 * ((rate - previous) / 0.01 - filtered)
        previous = rate
        slopes.append(float(fitted.acceleration))
        lows.append(filtered)
    assert np.std(slopes[100:]) < 0.9 * np.std(lows[100:])


def test_the_dense_acceleration_of_a_batch_is_each_run_s_bit_for_bit():
    stamps = np.cumsum(np.random.default_rng(4).uniform(0.005, 0.015, 60))
    rates = np.random.default_rng(5).standard_normal((60, 3))
    batch, singles = CageReferenceEstimator(0.05), [CageReferenceEstimator(0.05) for _ in range(3)]
    for t, rate in zip(stamps, rates):
        batch.update(int(t * 1e9), np.zeros(3), rate)
        for i, single in enumerate(singles):
            single.update(int(t * 1e9), 0.0, rate[i])
        assert [float(s.acceleration) for s in singles] == list(batch.acceleration)
        assert [float(s.jerk) for s in singles] == list(batch.jerk)


def test_a_late_dense_sample_is_extrapolated_with_the_fit_s_jerk():
    """A rate quadratic in time (the depth its integral) on jittered stamps: the direct estimate
    150 ms past the newest sample is exact in depth, rate and acceleration (the fit's model and
    its extrapolation). Three samples only interpolate: no jerk from them."""
    stamps = np.cumsum(np.random.default_rng(6).uniform(0.007, 0.013, 300))

    def depth(t):
        return DEPTH + 0.2 * t - 0.15 * t**2 + 0.05 / 3 * t**3

    def rate(t):
        return 0.2 - 0.3 * t + 0.05 * t**2

    estimator = CageReferenceEstimator(0.05)
    for t in stamps:
        estimator.update(int(round(t * 1e9)), depth(t), rate(t))
    later = estimator.stamp_ns + 150_000_000
    signal, t = estimator.at(later), later * 1e-9
    assert float(signal.depth) == pytest.approx(depth(t), abs=1e-9)
    assert float(signal.rate) == pytest.approx(rate(t), abs=1e-9)
    assert float(signal.acceleration) == pytest.approx(-0.3 + 0.1 * t, abs=1e-9)

    sparse = CageReferenceEstimator(0.05)
    for t in (0.0, 0.5, 1.0):
        sparse.update(int(t * 1e9), depth(t), rate(t))
    assert float(sparse.jerk) == 0.0 and float(sparse.acceleration) != 0.0


def test_a_sample_newer_than_the_odometry_is_taken_back_to_its_stamp():
    """Real time: the cage's timer can stamp a sample after the odometry the step serves (8 ms
    here). The estimate at the odometry's stamp is the cage there, not the newer sample's
    depth: for the same cubic as above, exact in depth, rate and acceleration (taken as it
    was, the depth was off by rate × 8 ms, 1.6 mm here and up to 7 mm at the 1 m / 9 s sine's
    fastest; the 100 Hz rows of the real-time table were 4-23 mm against 2 mm at 20 Hz)."""

    def depth(t):
        return DEPTH + 0.2 * t - 0.15 * t**2 + 0.05 / 3 * t**3

    def rate(t):
        return 0.2 - 0.3 * t + 0.05 * t**2

    estimator = CageReferenceEstimator(0.05)
    for k in range(300):
        t = k * 0.01
        estimator.update(k * STEP_NS, depth(t), rate(t))
    odometry = estimator.stamp_ns - 8_000_000
    signal, t = estimator.at(odometry), odometry * 1e-9
    assert float(signal.depth) == pytest.approx(depth(t), abs=1e-9)
    assert float(signal.rate) == pytest.approx(rate(t), abs=1e-9)
    assert float(signal.acceleration) == pytest.approx(-0.3 + 0.1 * t, abs=1e-9)
    # the predictor's dense path is this estimate
    predictor = CagePredictor()
    for k in range(300):
        t = k * 0.01
        predictor.update(k * STEP_NS, depth(t), rate(t), received_ns=k * STEP_NS + 1_000_000)
    assert predictor.dense
    assert float(predictor.at(odometry).depth) == pytest.approx(depth(odometry * 1e-9), abs=1e-9)


def test_a_dense_record_that_turns_late_tracks_as_on_time():
    """A 100 Hz record whose delivery turns 100–180 ms late (reordered) for 15 s, as a loaded
    link delivered the ship's cage in the two-host test: the tracking stays as good as with the
    record on time. (With the acceleration held over the sample's age it was 5.2 mm here, 33×
    the on-time figure, until the estimate left the dense path.)"""
    heave = SineHeave()
    on_time = ForeignSampler(100.0).samples(heave, 95.0)
    rng = np.random.default_rng(3)
    late = sorted(
        (
            (
                stamp + int((0.10 + 0.08 * rng.uniform()) * 1e9)
                if 50e9 <= stamp < 65e9
                else arrival
            ),
            stamp,
            depth,
            rate,
        )
        for arrival, stamp, depth, rate in on_time
    )
    reference, _ = closed_loop("lq_servo", heave, on_time, window=(45.0, 90.0))
    rms, _ = closed_loop("lq_servo", heave, late, window=(45.0, 90.0))
    print(f"turning late: {rms:.5f} m, on time {reference:.5f} m")
    assert rms <= 2.0 * reference


def test_a_dense_record_delivered_a_step_or_two_late_stays_direct():
    """A 50 Hz record whose samples now and then arrive 20–40 ms late (a loaded link, or the
    lockstep race of which message comes first): still the direct estimate, never "no estimate"
    (which would make the node hold). A record that stays 100 ms late is no longer direct."""
    heave = SineHeave()
    predictor, latest = CagePredictor(), CageReferenceEstimator(0.05)
    lags = np.random.default_rng(5).choice(
        [0, 20_000_000, 40_000_000], size=500, p=[0.5, 0.3, 0.2]
    )
    lags[0] = 0  # (a first sample 40 ms late is judged late until the mean falls below 30 ms)
    for (_, stamp, depth, rate), lag in zip(ForeignSampler(50.0).samples(heave, 10.0), lags):
        predictor.update(stamp, depth, rate, received_ns=stamp + int(lag))
        latest.update(stamp, depth, rate)
        assert predictor.has_sample and predictor.dense, (stamp, predictor.latency)
        assert float(predictor.at(stamp, 0.0).depth) == float(latest.at(stamp, 0.0).depth)
    assert 0.01 < predictor.latency < 0.04  # the mean lag, 16 ms, seen
    for _, stamp, depth, rate in ForeignSampler(50.0).samples(heave, 14.0)[500:]:
        predictor.update(stamp, depth, rate, received_ns=stamp + 100_000_000)
    assert not predictor.dense and predictor.latency > 0.06


def test_the_vector_autoregression_of_a_sine_is_its_rotation():
    """Depth and rate of a sine one grid step on are the previous pair rotated by ωΔ (closed
    form): z_k = cos(ωΔ)·z_{k−1} + sin(ωΔ)/ω·v_{k−1}, v_k = −ω·sin(ωΔ)·z_{k−1} + cos(ωΔ)·v_{k−1}."""
    step, w = 0.5, 2 * np.pi / 9.0
    t = np.arange(108) * step  # six whole periods: the record's mean is the sine's
    coefficients = fit_vector_autoregression(
        DEPTH + np.sin(w * t + 0.3), w * np.cos(w * t + 0.3), 1, ridge=0.0
    )
    c, s = np.cos(w * step), np.sin(w * step)
    np.testing.assert_allclose(coefficients, [[c, -w * s], [s / w, c]], atol=1e-9)


def test_a_vector_ar_forecast_takes_its_rate_and_acceleration_from_the_rates():
    """A 1 m / 9 s sine at 2 Hz, 1 cm of depth noise, its rates exact: 0, 0.5 and 1 s past the
    newest sample the forecast's rate and acceleration are the closed form's (a sine's rate
    is itself an AR(2): the depths' noise does not reach them), its depth within 8 mm (the
    noise averaged over the grid's 16 samples), and its depth's slope is its rate. A spline
    through the noisy depths was 0.04–0.4 m/s² off in acceleration on these draws."""
    w = 2 * np.pi / 9.0
    t = np.arange(0.0, 60.0, 0.5)
    ahead = t[-1] + np.array([0.0, 0.5, 1.0])
    for seed in range(6):
        z = DEPTH + np.sin(w * t) + 0.01 * np.random.default_rng(seed).standard_normal(t.size)
        v = w * np.cos(w * t)
        coefficients = fit_vector_autoregression(z, v, 8)
        forecast = forecast_autoregression(t[-16:], z[-16:], coefficients, 3.0, z.mean(), v[-16:])
        depth, rate, acceleration = forecast.at(ahead)
        np.testing.assert_allclose(depth, DEPTH + np.sin(w * ahead), atol=0.008)
        np.testing.assert_allclose(rate, w * np.cos(w * ahead), atol=1e-3)
        np.testing.assert_allclose(acceleration, -(w**2) * np.sin(w * ahead), atol=2e-3)
        step = 1e-5
        slope = (forecast.at(ahead + step)[0] - forecast.at(ahead - step)[0]) / (2 * step)
        np.testing.assert_allclose(slope, rate, atol=1e-6)


@pytest.mark.parametrize("seed", [2, 3, 10])
def test_a_noisy_regular_record_keeps_the_harmonic_model_and_its_derivatives(seed):
    """2 Hz, 0.5 s late (jitter 0.1 s), stamps wandering 5 %, 2 cm of depth noise on the
    1 m / 9 s sine, 95 s: the AR forecast can match the harmonic fit on the noisy depths, but its
    rate is off by ~3 cm/s and its acceleration by up to 30 % of the heave's. The model test
    scores the rate too, so the harmonic model stays in use once the record spans 1.5 periods
    (before, only the AR model may be), and the reference's acceleration stays within 1 cm/s²
    of the sine's (closed form) all along. Scoring the depth alone, these
    records switched to the AR model for 2–5 % of the time, with 0.08–0.14 m/s² RMS of
    acceleration error (the real-time graph's 0.9 m excursions, docs/cage.md)."""
    heave = SineHeave(period=9.0)
    sampler = ForeignSampler(
        2.0, latency=0.5, latency_jitter=0.1, stamp_jitter=0.05, noise=0.02, seed=seed
    )
    samples = sampler.samples(heave, 95.0)
    predictor, kinds, errors = CagePredictor(), set(), []
    w = 2 * np.pi / heave.period
    i = 0
    for t_ns in range(0, 95_000_000_000, 50_000_000):
        while i < len(samples) and samples[i][0] <= t_ns:
            arrival, stamp, depth, rate = samples[i]
            predictor.update(stamp, depth, rate, received_ns=arrival)
            i += 1
        if predictor.has_sample:
            span = predictor.times[-1] - predictor.times[0]
            long_enough = (
                cage_predictor.HARMONIC_MIN_PERIODS * heave.period + cage_predictor.REFIT_LAG
            )
            if span >= long_enough + predictor.refit_period:  # a refit has seen it long enough
                kinds.add(predictor.kind)
            depth, _ = heave(np.array([t_ns * 1e-9]))
            true_acceleration = -w * w * (depth[0] - heave.depth)
            errors.append(float(predictor.at(t_ns).acceleration) - true_acceleration)
    assert kinds == {"harmonic"}, kinds
    assert np.sqrt(np.mean(np.square(errors))) < 0.01, np.sqrt(np.mean(np.square(errors)))
    figures = predictor.figures()  # the last test's scores, as /diagnostics shows them
    harmonic, autoregressive = (
        figures["cage_test_harmonic_m"],
        figures["cage_test_autoregressive_m"],
    )
    assert 0.0 < harmonic < 0.05 and autoregressive >= cage_predictor.AR_ADVANTAGE * harmonic


def test_the_harmonic_model_needs_a_record_of_one_and_a_half_periods():
    """A 1 m / 9 s sine at 2 Hz with 2 cm of noise: on 12 s of record (1.33 periods) the refit
    keeps the AR model whatever the scores; on 20 s (2.2 periods) the harmonic one."""
    w = 2 * np.pi / 9.0
    for span, expected in ((12.0, "autoregressive"), (20.0, "harmonic")):
        t = np.arange(0.0, span + 0.25, 0.5)
        z = DEPTH + np.sin(w * t) + 0.02 * np.random.default_rng(5).standard_normal(t.size)
        found = cage_predictor.identify(t, z, w * np.cos(w * t), 0.5, 3, 30.0, 1.0)
        assert 2 * np.pi / found.omegas.min() == pytest.approx(9.0, rel=0.05)
        assert found.kind == expected, (span, found.kind, found.scores)


def test_an_autoregressive_forecast_is_not_faded_from_a_stale_one():
    """While the AR model stays in use, a refit (new coefficients, the unused harmonic model's
    frequencies moved) starts no fade: the AR forecast is rebuilt from each new sample, and a fade
    would mix in the forecast of up to 2 s before (that fade doubled the reference's error here)."""
    heave = RecordedHeave(
        make_motion({"motion": "sea_state", "depth": DEPTH, "sea_state": 4, "seed": 0}, "test"),
        60.0,
    )
    predictor, fades = CagePredictor(), []
    for arrival, stamp, depth, rate in ForeignSampler(2.0, latency=0.5).samples(heave, 60.0):
        kind, previous = predictor.kind, predictor.previous
        predictor.update(stamp, depth, rate, received_ns=arrival)
        if predictor.previous is not None and predictor.previous is not previous:
            fades.append((kind, predictor.kind))
    assert predictor.kind == "autoregressive"
    assert ("autoregressive", "autoregressive") not in fades, fades


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"measured": ("rate",)}, "measured"),
        ({"depth_noise": 0.0}, "depth_noise"),
        ({"rate_noise": np.nan}, "rate_noise"),
        ({"window": -1.0}, "window"),
        ({"refit_period": 0.0}, "refit_period"),
        ({"max_components": 0}, "max_components"),
    ],
)
def test_bad_arguments_are_named(kwargs, name):
    with pytest.raises(ValueError, match=name):
        CagePredictor(**kwargs)


def test_the_design_file_chooses_the_estimator_and_names_bad_keys():
    assert DESIGN.cage_estimator == "predictor" and DESIGN.cage_measured == ("depth", "rate")
    assert isinstance(DepthAutopilot(MODEL, DESIGN).reference_estimator, CagePredictor)
    latest = settings_from_mapping({"cage": {"estimator": "latest"}}, "d.yaml")
    assert isinstance(DepthAutopilot(MODEL, latest).reference_estimator, CageReferenceEstimator)
    for text, key in (
        ({"estimator": "kalman"}, "cage.estimator"),
        ({"measured": ["rate"]}, "cage.measured"),
        ({"depth_noise": -1.0}, "cage.depth_noise"),
        ({"jitter": 1}, "cage.jitter"),
    ):
        with pytest.raises(ConfigError, match=key):
            settings_from_mapping({"cage": text}, "d.yaml")


# -- the closed loop -------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_own_cage_figure_is_unchanged(mode):
    """The project's own cage (100 Hz, on time): the predictor is the old estimator."""
    heave = SineHeave()
    samples = ForeignSampler(100.0).samples(heave, 95.0)
    rms, _ = closed_loop(mode, heave, samples)
    old, _ = closed_loop(mode, heave, samples, DESIGN.with_changes(cage_estimator="latest"))
    assert rms == pytest.approx(old, rel=1e-9) and rms < 0.005


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_two_hertz_half_a_second_late_with_two_centimetres_of_noise(mode):
    """The target, ≤ 0.02 m, on each of three noise draws; the old estimator is over a metre off."""
    heave = SineHeave()
    for seed in (1, 2, 3):
        samples = ForeignSampler(2.0, latency=0.5, noise=0.02, seed=seed).samples(heave, 95.0)
        rms, autopilot = closed_loop(mode, heave, samples)
        print(f"2 Hz, 0.5 s late, 2 cm, draw {seed}, {mode}: {rms:.4f} m")
        assert rms <= 0.02, (seed, rms)
        assert autopilot.reference_estimator.locked


def test_a_noisy_sea_state_with_measured_rates_stays_within_the_target():
    """Sea state 4, 2 Hz, 0.5 s late, rates exact: noise-free within the kriging figure (the
    best linear prediction on the true spectrum, 0.44 mm: docs/cage.md), and with 1 cm of depth
    noise, three draws, within the row's target offline, 1.5× :data:`OWN_SEA_FILTERED`.

    Draw 1 gave 0.12 m when the AR forecast was a spline through the depths (its acceleration
    passed their noise on to the feedforward); draws 2 and 6 gave 0.047 m after that, from a
    harmonic fit used on the first 16 s of record with an 18.5 s component (0.37 m of reference
    error within 2 s of the capture), which the record must now span 1.5 times. Before the
    relative ridge (docs/cage.md, "The AR fit's ridge") noise-free was 0.0030 m; now 0.00012 m,
    and 0.0020 / 0.0027 / 0.0016 m with the noise."""
    heave = RecordedHeave(
        make_motion({"motion": "sea_state", "depth": DEPTH, "sea_state": 4, "seed": 0}, "test"),
        95.0,
    )
    clean, _ = closed_loop(
        "lq_servo", heave, ForeignSampler(2.0, latency=0.5).samples(heave, 95.0)
    )
    assert clean <= KRIGING_NOISE_FREE, clean
    for seed in (1, 2, 6):
        samples = ForeignSampler(2.0, latency=0.5, noise=0.01, seed=seed).samples(heave, 95.0)
        noisy, autopilot = closed_loop("lq_servo", heave, samples)
        print(f"sea state 4, 2 Hz, 0.5 s late: {clean:.4f} m; 1 cm, draw {seed}: {noisy:.4f} m")
        assert autopilot.reference_estimator.kind == "autoregressive"
        assert noisy <= 1.5 * OWN_SEA_FILTERED, (seed, noisy, clean)


def sea_state_record(seed: int, noise: float = 0.0):
    """Sea state 4 (draw ``seed``) and its samples at 2 Hz, 0.5 s late (rates exact)."""
    heave = RecordedHeave(
        make_motion({"motion": "sea_state", "depth": DEPTH, "sea_state": 4, "seed": seed}, "test"),
        95.0,
    )
    samples = ForeignSampler(2.0, latency=0.5, noise=noise, seed=seed + 1).samples(heave, 95.0)
    return heave, samples


def acceleration_kinks(samples, duration: float = 60.0) -> np.ndarray:
    """|second difference| (m/s²) of the acceleration the predictor estimates at each 10 ms
    step, the samples delivered at their arrival, from 30 s on (the AR forecast in use): the
    smooth forecast gives jerk changes of ~1e-5 m/s² a step, a step of the estimate its size."""
    predictor = CagePredictor()
    accelerations, i = [], 0
    for k in range(int(duration / 0.01) + 1):
        t_ns = k * STEP_NS
        while i < len(samples) and samples[i][0] <= t_ns:
            arrival, stamp, depth, rate = samples[i]
            predictor.update(stamp, depth, rate, received_ns=arrival)
            i += 1
        if k * 0.01 >= 30.0:
            assert predictor.kind == "autoregressive"
            accelerations.append(float(predictor.at(t_ns).acceleration))
    return np.abs(np.diff(accelerations, 2))


def test_a_rebuilt_forecast_fades_in_instead_of_stepping(monkeypatch):
    """Each new sample rebuilds the AR forecast; the estimate then fades from the old forecast
    into the new one over REBUILD_FADE (0.2 s at 2 Hz), its acceleration included. A step of
    the acceleration at a rebuild becomes the quintic smoothstep's: its second difference over
    10 ms steps is at most max|s''| · (0.01 s / 0.2 s)² = 10/√3 · 0.0025 = 0.0144 of the gap.
    With 1 cm of noise (draw 1 of the noisy sea-state test above): below 0.03 of the largest kink
    without the fade."""
    _, samples = sea_state_record(0, noise=0.01)
    faded = acceleration_kinks(samples).max()
    monkeypatch.setattr(cage_predictor, "REBUILD_FADE", 0.0)
    stepped = acceleration_kinks(samples).max()
    print(f"largest acceleration kink per 10 ms: {faded:.6f} faded, {stepped:.6f} stepped")
    assert faded <= 0.03 * stepped


def test_sea_state_draws_that_lagged_are_followed_as_the_first():
    """Sea state 4, 2 Hz, 0.5 s late, no noise, draws 3 and 4: without the rebuild fade 0.0150
    and 0.0074 m (the feasible copy rate-limited the reference's steps and lagged), with it
    0.0038 and 0.0031 m, as draw 0 (0.0030 m); with the relative ridge 0.00013 and 0.00014 m
    (draw 0: 0.00012 m): within the kriging figure of draw 0."""
    for seed in (3, 4):
        heave, samples = sea_state_record(seed)
        rms, _ = closed_loop("lq_servo", heave, samples)
        print(f"sea state 4 draw {seed}, 2 Hz, 0.5 s late: {rms:.4f} m")
        assert rms <= KRIGING_NOISE_FREE, (seed, rms)


def test_jitter_drop_outs_and_duplicates_stay_bounded_and_beat_the_latest_sample():
    """Latency 0.5–1.1 s (reordering), stamp jitter, 10 % lost, 10 % twice: bounded, and far
    better than the latest-sample estimate on the same samples. Each alone gives 0.0067 m; together
    they leave one 2.35 s gap between arrivals, longer than reference_timeout (2 s): the node
    holds, then captures the cage afresh, which is most of the error."""
    heave = SineHeave()
    samples = ForeignSampler(
        2.0,
        latency=0.5,
        latency_jitter=0.6,
        stamp_jitter=0.3,
        noise=0.02,
        dropout=0.1,
        duplicate=0.1,
        seed=5,
    ).samples(heave, 95.0)
    assert [s[1] for s in samples] != sorted(s[1] for s in samples)
    rms, _ = closed_loop("lq_servo", heave, samples)
    old, _ = closed_loop("lq_servo", heave, samples, DESIGN.with_changes(cage_estimator="latest"))
    print(f"jitter, drop-outs, duplicates: predictor {rms:.4f} m, latest sample {old:.4f} m")
    assert rms <= 0.25 and rms < 0.5 * old


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_twenty_hertz_on_time_within_one_and_a_half_times_the_own_cage(mode):
    heave = SineHeave()
    own, _ = closed_loop(mode, heave, ForeignSampler(100.0).samples(heave, 95.0))
    rms, _ = closed_loop(mode, heave, ForeignSampler(20.0, seed=2).samples(heave, 95.0))
    assert rms <= 1.5 * own, (rms, own)


@pytest.mark.parametrize(
    "case", ["1 Hz, 1 s late, 5 cm, depth only", "sea state 4 at 2 Hz, 0.5 s late"]
)
def test_far_better_than_the_latest_sample(case):
    """1 Hz, 1 s late, 5 cm, depth only: the target, ≤ 0.04 m. Sea state 4 at 2 Hz, 0.5 s
    late: ≤ 1.5× the same record from the own cage at 100 Hz, the issue's target (0.12 against
    0.18 mm; docs/cage.md for the table's record). Both an order of magnitude better than the
    latest-sample estimate on the same samples."""
    if case.startswith("1 Hz"):
        heave = SineHeave()
        samples = ForeignSampler(1.0, latency=1.0, noise=0.05, depth_only=True).samples(
            heave, 95.0
        )
        settings, old_settings = (
            DESIGN.with_changes(cage_measured=("depth",)),
            DESIGN.with_changes(cage_estimator="latest"),
        )
        bound = 0.04
    else:
        motion = make_motion(
            {"motion": "sea_state", "depth": DEPTH, "sea_state": 4, "seed": 0}, "test"
        )
        heave = RecordedHeave(motion, 95.0)
        samples = ForeignSampler(2.0, latency=0.5).samples(heave, 95.0)
        settings, old_settings = DESIGN, DESIGN.with_changes(cage_estimator="latest")
        own = closed_loop("lq_servo", heave, ForeignSampler(100.0).samples(heave, 95.0))[0]
        assert own < 0.3 * OWN_SEA_FILTERED  # the lag-free dense acceleration
        bound = 1.5 * own  # the target, against the same record from the own cage
    if case.startswith(
        "1 Hz"
    ):  # the old estimator needs a rate: give it the sample-to-sample slope
        previous = {}
        patched = []
        for arrival, stamp, depth, _ in samples:
            last = previous.get("s")
            rate = 0.0 if last is None else (depth - last[1]) / ((stamp - last[0]) * 1e-9)
            previous["s"] = (stamp, depth)
            patched.append((arrival, stamp, depth, rate))
        old_samples = patched
    else:
        old_samples = samples
    rms, _ = closed_loop("lq_servo", heave, samples, settings)
    old, _ = closed_loop("lq_servo", heave, old_samples, old_settings)
    print(f"{case}: predictor {rms:.4f} m, latest sample {old:.4f} m")
    assert rms <= bound and rms < 0.1 * old


def test_silence_holds_then_the_cage_is_recaptured():
    """No sample stamped in 40–50 s: held from reference_timeout after the last arrival until
    the samples return, then captured again and back on the cage within 0.02 m."""
    heave = SineHeave()
    samples = ForeignSampler(2.0, latency=0.5, noise=0.02, gap=(40.0, 50.0)).samples(heave, 125.0)
    last_before = max(s[0] for s in samples if s[1] < 40e9) * 1e-9
    first_after = min(s[0] for s in samples if s[1] >= 50e9) * 1e-9
    rms, _ = closed_loop("lq_servo", heave, samples, duration=120.0, window=(90.0, 120.0))
    held = closed_loop.held
    time = np.arange(held.size) * 0.01
    assert not held[(time > 30.0) & (time < last_before + REFERENCE_TIMEOUT - 0.02)].any()
    assert held[
        (time > last_before + REFERENCE_TIMEOUT + 0.02) & (time < first_after - 0.02)
    ].all()
    assert not held[time > first_after + 0.02].any()
    assert rms <= 0.02, rms
