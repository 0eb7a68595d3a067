"""The online heave-period estimate (auv_controllers/heave_period.py) and the internal
model's engagement (auv_controllers/internal_model.py, Engagement), offline, no ROS.

Independent expectations: the period of the sine the samples were made from; the
sea-state cage of auv_cage_target (a broadband heave, which must *not* count as
periodic); the ramp and hold times in closed form.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lombscargle

from auv_cage_target.motions import make_motion
from auv_controllers import internal_model
from auv_controllers.heave_period import HeavePeriodEstimator
from auv_controllers.internal_model import Engagement

STEP_NS = 10_000_000


def feed(estimator, depth_of_time, duration, start=0.0, noise=0.0, seed=0, step=0.01):
    """Feed ``depth_of_time`` (vectorised over an array of times, s) sampled every ``step`` s."""
    rng = np.random.default_rng(seed)
    times = start + np.arange(int(round(duration / step))) * step
    depths = np.broadcast_to(depth_of_time(times), times.shape)
    estimates = []
    for t, depth in zip(times.tolist(), depths.tolist()):
        result = estimator.update(int(round(t * 1e9)), depth + noise * rng.standard_normal())
        if result is not None:
            estimates.append((t, result))
    return estimates


@pytest.mark.parametrize("period", [4.0, 8.0, 11.3, 17.0])
def test_sine_period_found_within_a_tenth_of_a_percent(period):
    estimator = HeavePeriodEstimator()
    estimates = feed(
        estimator, lambda t: 10.0 + 0.5 * np.sin(2 * np.pi * t / period + 0.3), 150.0, noise=0.02
    )
    first_periodic = next(t for t, e in estimates if e.periodic)
    # the first fit spanning MIN_CYCLES periods, and the one after it agreeing
    assert (
        first_periodic
        <= max(HeavePeriodEstimator.MIN_SPAN, HeavePeriodEstimator.MIN_CYCLES * period) + 20.5
    )
    assert abs(estimator.period - period) / period < 1e-3
    assert estimator.latest.amplitude == pytest.approx(0.5, rel=0.02)
    assert estimator.latest.explained > 0.99


def test_follows_a_change_of_period():
    estimator = HeavePeriodEstimator()
    feed(estimator, lambda t: 0.8 * np.sin(2 * np.pi * t / 8.0), 200.0)
    assert estimator.period == pytest.approx(8.0, rel=1e-3)
    feed(estimator, lambda t: 0.8 * np.sin(2 * np.pi * t / 6.0), 140.0, start=200.0)
    assert estimator.period == pytest.approx(6.0, rel=1e-3)


@pytest.mark.parametrize("sea_state", [2, 3, 4, 5])
def test_sea_state_cage_is_not_periodic(sea_state):
    """A broadband heave: never periodic; over full 120 s windows the best single sinusoid
    explains < 0.85 of it (short early windows can look sinusoidal: the agreement of two
    fits and the cycle count reject them)."""
    for seed in (0, 1, 2):
        motion = make_motion(
            {"motion": "sea_state", "depth": 10.0, "sea_state": sea_state, "seed": seed}, "test"
        )
        estimator = HeavePeriodEstimator()
        estimates = feed(estimator, lambda t: np.asarray(motion.sample(t).depth), 600.0, step=0.1)
        assert len(estimates) >= 50
        assert not any(e.periodic for _, e in estimates), (sea_state, seed)
        full = [e.explained for t, e in estimates if t >= estimator.window]
        assert (
            max(full) < estimator.min_explained
        )  # over full windows even the candidate test fails


def test_small_or_flat_heave_has_no_period_and_bad_samples_are_ignored():
    estimator = HeavePeriodEstimator()
    feed(estimator, lambda t: 10.0 + 0.01 * np.sin(2 * np.pi * t / 8.0), 80.0)
    assert (
        estimator.latest is not None and not estimator.latest.periodic
    )  # 1 cm < min_amplitude 5 cm
    assert estimator.period is None
    flat = HeavePeriodEstimator()
    feed(flat, lambda t: 10.0, 80.0)
    assert flat.period is None
    assert (
        flat.update(81 * 10**9, float("nan")) is None
        and flat.update(82 * 10**9, float("inf")) is None
    )


def test_time_going_back_starts_over():
    estimator = HeavePeriodEstimator()
    feed(estimator, lambda t: np.sin(2 * np.pi * t / 8.0), 80.0, start=100.0)
    assert estimator.period == pytest.approx(8.0, rel=1e-3)
    estimator.update(0, 0.0)  # a restarted cage (bag replay, sim restart)
    assert estimator.latest is None and len(estimator._times) == 1


def test_bad_construction_is_rejected():
    with pytest.raises(ValueError, match="min_period"):
        HeavePeriodEstimator(min_period=10.0, max_period=5.0)
    with pytest.raises(ValueError, match="window"):
        HeavePeriodEstimator(window=30.0, max_period=30.0)


def test_engagement_ramps_in_and_out_in_the_stated_times():
    engagement = Engagement()
    step = 0.01
    levels = [float(engagement.update(True, np.zeros(()), step)) for _ in range(1200)]
    ramp = internal_model.ENGAGE_TIME
    assert levels[int(ramp / step / 2) - 1] == pytest.approx(0.5, abs=1e-9)
    assert levels[int(ramp / step)] == 1.0
    out = [float(engagement.update(False, np.zeros(()), step)) for _ in range(300)]
    assert out[int(internal_model.DISENGAGE_TIME / step / 2) - 1] == pytest.approx(0.5, abs=1e-9)
    assert out[-1] == 0.0
    assert np.all(
        np.abs(np.diff(levels + out)) <= step / internal_model.DISENGAGE_TIME + 1e-12
    )  # no jump


def test_sustained_saturation_drops_the_internal_model_for_the_hold_time():
    engagement = Engagement()
    step = 0.01
    for _ in range(1000):  # fully engaged
        engagement.update(True, np.zeros(()), step)
    # saturated all the time: EMA 1 − e^(−t/τ) passes SATURATION_LIMIT after −τ·ln(1 − limit)
    expected = -internal_model.SATURATION_TIME_CONSTANT * np.log(
        1 - internal_model.SATURATION_LIMIT
    )
    k = 0
    while engagement.dropped == 0:
        engagement.update(True, np.ones((), bool), step)
        k += 1
    assert k * step == pytest.approx(expected, rel=0.01)
    hold_steps = 0
    while float(engagement.update(True, np.zeros(()), step)) < 1e-12 or hold_steps < 300:
        hold_steps += 1
        if hold_steps > 20000:
            break
    # λ stayed at 0 until the hold ran out (λ leaves 0 one step after)
    assert hold_steps * step == pytest.approx(internal_model.DISENGAGED_HOLD, abs=0.05)
    assert engagement.dropped == 1


def test_engagement_is_per_run_in_a_batch():
    engagement = Engagement()
    for _ in range(1000):
        engagement.update(True, np.zeros(2, bool), 0.01)
    for _ in range(600):
        level = engagement.update(True, np.array([False, True]), 0.01)
    assert level[0] == 1.0 and level[1] == 0.0
    assert engagement.dropped == 1


def test_repeated_drops_double_the_hold():
    engagement = Engagement()
    step = 0.1
    holds = []
    for _ in range(3):
        while float(engagement.level) < 1.0:  # engage
            engagement.update(True, np.zeros(()), step)
        before = engagement.dropped
        while engagement.dropped == before:  # saturate until dropped
            engagement.update(True, np.ones((), bool), step)
        holds.append(float(engagement.hold))
    assert holds == pytest.approx([internal_model.DISENGAGED_HOLD * 2**k for k in range(3)])
    # a long clean engagement forgives: the next drop holds DISENGAGED_HOLD again
    while float(engagement.level) < 1.0:
        engagement.update(True, np.zeros(()), step)
    for _ in range(int(internal_model.FORGIVE_TIME / step) + 2):
        engagement.update(True, np.zeros(()), step)
    before = engagement.dropped
    while engagement.dropped == before:
        engagement.update(True, np.ones((), bool), step)
    assert float(engagement.hold) == pytest.approx(internal_model.DISENGAGED_HOLD)


def test_no_engagement_while_the_plane_keeps_saturating():
    """A cage the plain law cannot follow either: the internal model is not (re)tried.

    (As with ``period: auto``: not wanted until the period is known, by then the saturation
    average tells whether the plane has a margin.)"""
    engagement = Engagement()
    step = 0.1
    rng = np.random.default_rng(0)
    for k in range(6000):  # saturated 40 % of the time; the period known after 100 s
        level = engagement.update(k >= 1000, np.array(rng.random() < 0.4), step)
    assert float(level) == 0.0 and engagement.dropped == 0
    for _ in range(int(-internal_model.SATURATION_TIME_CONSTANT * np.log(0.05 / 0.4) / step) + 20):
        level = engagement.update(True, np.zeros((), bool), step)
    assert float(level) > 0.0  # margin back: it engages


def test_the_coarse_to_fine_search_finds_the_full_grid_peak():
    """The fit's two passes give the period a full-grid Lomb–Scargle search gives (scipy on all
    600 frequencies, then the same parabola), on sines and on sea-state records."""

    def full_grid_period(estimator):
        times, depths = np.asarray(estimator._times), np.asarray(estimator._depths)
        depths = depths - depths.mean()
        grid = estimator.frequencies
        power = lombscargle(times - times[0], depths, grid, normalize=True, floating_mean=True)
        peak = int(np.argmax(power))
        left, centre, right = power[peak - 1 : peak + 2]
        omega = grid[peak] + 0.5 * (left - right) / (left - 2 * centre + right) * (
            grid[1] - grid[0]
        )
        return 2 * np.pi / omega

    records = [
        lambda t, p=p: 10.0 + 0.5 * np.sin(2 * np.pi * t / p) for p in (3.4, 8.0, 13.7, 29.0)
    ]
    for sea_state in (3, 5):
        motion = make_motion(
            {"motion": "sea_state", "depth": 10.0, "sea_state": sea_state, "seed": 1}, "test"
        )
        records.append(lambda t, m=motion: np.asarray(m.sample(t).depth))
    for depth_of_time in records:
        estimator = HeavePeriodEstimator(update_interval=1e9)  # fill the window, fit once by hand
        feed(estimator, depth_of_time, 120.0, step=0.1)
        assert estimator.fit().period == pytest.approx(full_grid_period(estimator), rel=1e-12)
