"""Capture go/no-go (auv_controllers/capture.py), offline, no ROS.

The criterion by construction (scripted inputs, the exact time it turns true), then the
issue's targets on the closed loop: 1 m / 8 s true within 40 s and stays true; 2 m / 8 s
never true in any mode.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG_DIR
from foreign_cage import ForeignSampler, SineHeave

from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.capture import CaptureCriterion, CaptureMonitor, capture_series
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.states import State
from auv_sim.simulation import Scenario, simulate

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
PROFILE = load_settings(CONFIG_DIR / "autopilot.yaml")
STEP = 0.01


def scripted(monitor: CaptureMonitor, times: np.ndarray, **overrides):
    """Every condition met except what ``overrides`` sets per step (callables of t)."""
    base = {
        "depth_error": lambda t: 0.05,
        "rate_error": lambda t: -0.05,
        "plane": lambda t: 0.1,
        "cage_locked": lambda t: True,
        "cage_fresh": lambda t: True,
    }
    base.update(overrides)
    return [
        monitor.update(
            t,
            base["depth_error"](t),
            base["rate_error"](t),
            base["plane"](t),
            0.4,
            base["cage_locked"](t),
            base["cage_fresh"](t),
        )
        for t in times
    ]


def test_turns_true_after_the_hold_and_false_at_once():
    times = np.round(np.arange(0.0, 30.0, STEP), 6)
    # depth error out of tolerance from 15 s to 15.5 s: false at once, the window restarts
    status = scripted(
        CaptureMonitor(), times, depth_error=lambda t: 0.2 if 15.0 <= t < 15.5 else 0.05
    )
    ready = np.array([s.ready for s in status])
    first = times[np.argmax(ready)]
    assert first == pytest.approx(10.0)
    assert np.all(ready[(times >= 10.0) & (times < 15.0)])
    assert not np.any(ready[(times >= 15.0) & (times < 25.5)])
    assert times[(times >= 15.0) & ready][0] == pytest.approx(25.5)
    assert status[int(round(15.2 / STEP))].reason == "depth error +0.200 m beyond 0.100 m"
    assert status[int(round(20.0 / STEP))].held == pytest.approx(4.5)
    assert status[int(round(5.0 / STEP))].reason == "holding"


@pytest.mark.parametrize(
    "override, reason",
    [
        ({"rate_error": lambda t: 0.11}, "rate error +0.110 m/s beyond 0.100 m/s"),
        ({"plane": lambda t: -0.4}, "plane at its limit"),
        ({"plane": lambda t: 0.3995}, "plane at its limit"),
        ({"cage_locked": lambda t: False}, "cage estimate not locked"),
        ({"cage_fresh": lambda t: False}, "cage estimate stale"),
        ({"depth_error": lambda t: float("nan")}, "depth error +nan m beyond 0.100 m"),
    ],
)
def test_each_condition_vetoes_it(override, reason):
    times = np.arange(0.0, 12.0, STEP)
    monitor = CaptureMonitor()
    scripted(monitor, times)  # ready by now
    status = scripted(monitor, [12.0], **override)[0]
    assert not status.ready and status.reason == reason and status.held == 0.0
    assert not scripted(monitor, [12.01])[0].ready  # the window restarted


def test_bad_thresholds_are_refused_with_the_name():
    with pytest.raises(ValueError, match="capture tolerance must be a finite number > 0"):
        CaptureCriterion(tolerance=0.0)
    with pytest.raises(ValueError, match="capture hold"):
        CaptureCriterion(hold=float("nan"))


def closed_loop_capture(
    amplitude: float, modes: tuple[str, ...], duration: float = 50.0
) -> dict[str, np.ndarray]:
    """The default design on the nonlinear vehicle with sensor noise, from 0.5 m off the cage."""
    plant = PlantSettings(
        model_kind="nonlinear",
        noise_std=(0.002, 0.002, 0.02, 0.02),
        initial_state=(0.0, 0.0, 0.0, 9.5),
    )
    motion = SineMotion(10.0, amplitude, 8.0)
    ready = {}
    for mode in modes:
        result = simulate(
            Scenario(MODEL, PROFILE.with_changes(mode=mode), motion, duration, plant=plant)
        )
        state = result.state
        depth_rate = state @ MODEL.A[State.Z]  # ż = A_z · x, the linear model's depth rate
        cage = motion.sample(result.time)
        ready[mode] = capture_series(
            CaptureCriterion(),
            result.time,
            state[:, State.Z] - cage.depth,
            depth_rate - cage.heave_rate,
            result.plane,
            MODEL.plane_limit,
        )
        ready[mode + "_time"] = result.time
    return ready


def test_a_feasible_cage_is_captured_within_forty_seconds_and_stays():
    ready = closed_loop_capture(1.0, ("lq_servo", "smc"))
    for mode in ("lq_servo", "smc"):
        time, go = ready[mode + "_time"], ready[mode]
        first = time[np.argmax(go)] if go.any() else np.inf
        print(f"{mode}: capture_ready from {first:.2f} s")
        assert first <= 40.0
        assert np.all(go[time >= first])


def test_a_cage_beyond_the_planes_is_never_captured():
    """2 m / 8 s needs 0.58 rad: in any mode, the MPC on the physical bound included (0.19 m
    RMS), the vehicle never holds 0.10 m."""
    modes = ("lq_servo", "smc", "mpc")
    ready = closed_loop_capture(2.0, modes)
    for mode in modes:
        assert not ready[mode].any(), mode


def test_a_foreign_cage_2_hz_late_and_noisy_is_captured_within_forty_seconds_and_stays():
    """The issue's foreign case: a cage the project did not write (tests/foreign_cage.py), 1 m /
    8 s, 2 Hz, 0.5 s late, 2 cm of noise, into the shipped design and its cage predictor; the
    criterion on the vehicle against the *true* cage, with the predictor's own lock."""
    heave = SineHeave(amplitude=1.0, period=8.0)
    samples = ForeignSampler(rate_hz=2.0, latency=0.5, noise=0.02, seed=1).samples(heave, 60.0)
    plant = Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, 9.5)))
    autopilot = DepthAutopilot(MODEL, PROFILE)
    n = 6001
    time = np.arange(n) * STEP
    depth, rate, plane, locked = (np.empty(n) for _ in range(4))
    i = 0
    for k in range(n):
        t_ns = k * 10_000_000
        while i < len(samples) and samples[i][0] <= t_ns:  # delivered when it arrives
            arrival, stamp, cage_depth, cage_rate = samples[i]
            autopilot.update_reference(stamp, cage_depth, cage_rate, received_ns=arrival)
            i += 1
        locked[k] = autopilot.reference_estimator.locked
        # engaged at the first cage sample (the node holds its depth until then: plane 0 here)
        command = (
            autopilot.compute(t_ns, plant.measure()).plane if autopilot.has_reference else 0.0
        )
        depth[k], rate[k], plane[k] = plant.depth, plant.state @ MODEL.A[State.Z], command
        plant.step(command)
    cage_depth, cage_rate = heave(time)
    go = capture_series(
        CaptureCriterion(),
        time,
        depth - cage_depth,
        rate - cage_rate,
        plane,
        MODEL.plane_limit,
        cage_locked=locked.astype(bool),
    )
    first = time[np.argmax(go)] if go.any() else np.inf
    engaged = samples[0][0] * 1e-9
    print(f"foreign cage 2 Hz, 0.5 s late: capture_ready {first - engaged:.2f} s after engaging")
    assert first - engaged <= 40.0
    assert np.all(go[time >= first])
