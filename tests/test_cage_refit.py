"""The cage predictor's refit off the control step (auv_controllers.cage_predictor): it runs on
a worker thread and is applied at a fixed later sample, so the estimate is the same whatever the
thread's timing, and as accurate as the closed forms and the true record allow."""

from __future__ import annotations

import time

import numpy as np
import pytest
from foreign_cage import DEPTH, ForeignSampler, RecordedHeave, SineHeave

import auv_controllers.cage_predictor as cage_predictor
from auv_cage_target.motions import make_motion
from auv_controllers.cage_predictor import CagePredictor, autoregression_radius

HORIZONS = np.array([0.0, 0.5, 1.0, 2.0])


def forecasts(samples, duration: float, start: float = 30.0, **kwargs) -> np.ndarray:
    """Forecasts (depth m at now + HORIZONS) every 0.1 s from ``start`` to ``duration`` s, the
    samples fed as they arrive (rows: times, columns: horizons)."""
    predictor, i, out = CagePredictor(**kwargs), 0, []
    for k in range(int(round(duration * 10))):
        now = k * 100_000_000
        while i < len(samples) and samples[i][0] <= now:
            arrival, stamp, depth, rate = samples[i]
            predictor.update(stamp, depth, rate, received_ns=arrival)
            i += 1
        if k * 0.1 >= start:
            out.append(predictor.predict(now, HORIZONS, limit=5.0)[0])
    return np.array(out)


def test_a_slow_refit_thread_gives_the_same_estimate_bit_for_bit(monkeypatch):
    """The same samples, once with the worker as fast as it is and once with every refit 50 ms
    late on its thread (the step then waits for it): the same forecasts, to the bit."""
    heave = RecordedHeave(
        make_motion({"motion": "sea_state", "depth": DEPTH, "sea_state": 4, "seed": 1}, "t"), 40.0
    )
    samples = ForeignSampler(2.0, latency=0.5).samples(heave, 40.0)
    fast = forecasts(samples, 40.0, start=12.0)
    identify = cage_predictor.identify

    def slow(*arguments):
        time.sleep(0.05)
        return identify(*arguments)

    monkeypatch.setattr(cage_predictor, "identify", slow)
    np.testing.assert_array_equal(forecasts(samples, 40.0, start=12.0), fast)
    assert np.isfinite(fast).all()


@pytest.mark.parametrize("latency", [0.5, 1.0])
def test_a_late_sparse_sine_is_forecast_as_its_closed_form(latency):
    """1 m / 9 s sine, 2 Hz, late, 2 cm noise: the forecast 0–2 s ahead, every 0.1 s over
    30–70 s, within 8 mm RMS (the 2 cm noise averaged over the fit) and 2 cm at worst of the
    sine; its period within 0.1 %."""
    heave = SineHeave()
    samples = ForeignSampler(2.0, latency=latency, noise=0.02, seed=3).samples(heave, 75.0)
    got = forecasts(samples, 70.0)
    now = 30.0 + 0.1 * np.arange(got.shape[0])
    expected = heave(now[:, None] + HORIZONS[None, :])[0]
    error = got - expected
    assert np.all(np.sqrt(np.mean(error**2, axis=0)) <= 0.008), error
    assert np.abs(error).max() <= 0.02
    predictor = CagePredictor()
    for arrival, stamp, depth, rate in samples:
        predictor.update(stamp, depth, rate, received_ns=arrival)
    assert predictor.kind == "harmonic"
    assert 2 * np.pi / predictor.omegas[0] == pytest.approx(9.0, rel=1e-3)


def test_a_sea_state_record_is_forecast_within_millimetres_of_the_truth():
    """Sea state 4 (seed 0), 2 Hz, 0.5 s late: RMS forecast error over 30–90 s against the true
    record ≤ 1, 4, 8 and 35 mm at 0, 0.5, 1 and 2 s ahead (the cage's std is about 0.3 m)."""
    heave = RecordedHeave(
        make_motion({"motion": "sea_state", "depth": DEPTH, "sea_state": 4, "seed": 0}, "t"), 95.0
    )
    got = forecasts(ForeignSampler(2.0, latency=0.5).samples(heave, 95.0), 90.0)
    now = 30.0 + 0.1 * np.arange(got.shape[0])
    truth = heave(now[:, None] + HORIZONS[None, :])[0]
    rms = np.sqrt(np.mean((got - truth) ** 2, axis=0))
    assert np.all(rms <= [0.001, 0.004, 0.008, 0.035]), rms
    assert np.std(heave.z[heave.t >= 30.0]) > 0.1


def test_the_autoregression_radius_is_the_closed_form():
    """A sampled sine's vector AR is a rotation (radius 1); the AR(2) z_k = 2r·cos(θ)·z_{k−1} −
    r²·z_{k−2} has poles r·e^{±iθ} (radius r)."""
    w, step = 2 * np.pi / 9.0, 0.5
    c, s = np.cos(w * step), np.sin(w * step)
    assert autoregression_radius(np.array([[c, -w * s], [s / w, c]]), True) == pytest.approx(1.0)
    assert autoregression_radius(np.array([2 * 0.9 * c, -0.81]), False) == pytest.approx(0.9)
    assert autoregression_radius(np.array([2 * 1.2 * c, -1.44]), False) == pytest.approx(1.2)


def test_a_dense_record_previews_as_far_as_a_sparse_late_one():
    """The MPC's preview (``fit_dense``) of a sea-state-5 cage, 4, 6 and 8 s ahead, every 0.5 s
    over 30–120 s: from the own cage (100 Hz, on time) within 10 % over the three of a foreign
    one (2 Hz, 0.5 s late) of the same record, and each within half the cage's spread (the error
    of forecasting its mean; a forecast held past 3 s is 1.5–2× the spread). So far ahead both
    are near the sea's limit of predictability: 0.180 against 0.177 m here; on seed 1 the dense
    fit is as good 4 s ahead and 1.3× worse 6–8 s ahead (docs/cage.md, "The AR fit's ridge")."""
    heave = RecordedHeave(
        make_motion({"motion": "sea_state", "depth": DEPTH, "sea_state": 5, "seed": 0}, "t"), 125.0
    )
    ahead = np.array([4.0, 6.0, 8.0])
    errors = {}
    for name, sampler in (("own", ForeignSampler(100.0)), ("foreign", ForeignSampler(2.0, 0.5))):
        samples, predictor, i, out = sampler.samples(heave, 125.0), CagePredictor(), 0, []
        predictor.fit_dense = True
        for k in range(241):
            now = k * 500_000_000
            while i < len(samples) and samples[i][0] <= now:
                arrival, stamp, depth, rate = samples[i]
                predictor.update(stamp, depth, rate, received_ns=arrival)
                i += 1
            if k * 0.5 >= 30.0:
                out.append(
                    predictor.predict(now, ahead, limit=11.0)[0] - heave(k * 0.5 + ahead)[0]
                )
        errors[name] = np.sqrt(np.mean(np.square(out), axis=0))
    spread = np.std(heave.z[heave.t >= 30.0])
    overall = {name: float(np.sqrt(np.mean(e**2))) for name, e in errors.items()}
    assert overall["own"] <= 1.1 * overall["foreign"], errors
    for e in errors.values():
        assert np.all(e <= 0.5 * spread), (errors, spread)


@pytest.mark.parametrize("preview", [4.0, 16.0])
def test_the_preview_reaches_as_far_as_the_plan_asks(preview, monkeypatch):
    """A noise-free 1 m / 9 s sine at 100 Hz, 60 s, the AR model in use: the preview
    (``fit_dense``) is the sine itself to 1 mm up to ``preview_horizon`` + PREVIEW_MARGIN past
    the newest sample (an AR model of a pure sine forecasts it exactly), then held, off the sine
    by more than 10 cm. (The AR model is forced: on a pure sine the harmonic fit is as exact,
    and its exact rate wins the test.)"""
    monkeypatch.setattr(cage_predictor, "AR_ADVANTAGE", np.inf)
    heave = SineHeave()
    samples = ForeignSampler(100.0).samples(heave, 60.0)
    predictor = CagePredictor(fit_dense=True, preview_horizon=preview)
    for arrival, stamp, depth, rate in samples:
        predictor.update(stamp, depth, rate, received_ns=arrival)
    now = samples[-1][1]
    ahead = np.arange(0.0, 24.0, 0.25)
    error = predictor.predict(now, ahead, limit=30.0)[0] - heave(now * 1e-9 + ahead)[0]
    reach = preview + cage_predictor.PREVIEW_MARGIN
    assert predictor.kind == "autoregressive"
    assert np.max(np.abs(error[ahead <= reach])) < 1e-3, error
    assert np.max(np.abs(error[ahead > reach + 0.5])) > 0.1, error
