"""Designs and laws against the paper's table, python-control, and the issue's targets."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_cage_target.motions import FixedMotion, SineMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.design import design_lq, design_smc, transmission_zeros
from auv_controllers.settings import load_settings, settings_from_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.states import State
from auv_sim.simulation import ModeSwitch, Scenario, run_loop, simulate

PAPER_G = np.array([-0.7250, -1.0930, -0.0371, 0.0500])
PAPER_K = np.array([-138.6, -0.2807, -156.9654, 0.0])
PAPER_S = np.array([0.6531, -0.0353, 0.7564, 0.0050])
PAPER_ZEROS = np.array([-12.6951, -6.1054])
SMC_POLES = [-1.2 + 1.2j, -1.2 - 1.2j, -1.2, 0.0]


@pytest.fixture(scope="module")
def model():
    return load_vehicle(CONFIG_DIR / "vehicle.yaml")


@pytest.fixture(scope="module")
def settings():
    return load_settings(CONFIG_DIR / "autopilot_paper.yaml")


def unlimited(model):
    return dataclasses.replace(model, plane_limit=np.pi / 2, plane_rate_limit=1e6)


def rms_after(result, start=30.0):
    selected = result.time >= start
    return float(np.sqrt(np.mean(result.depth_error[selected] ** 2)))


def settling_time(time, depth, target, band=0.02):
    outside = np.nonzero(np.abs(depth - target) > band * abs(target))[0]
    return float(time[outside[-1] + 1]) if outside.size else 0.0


def test_paper_table(model):
    np.testing.assert_allclose(np.sort(transmission_zeros(model).real), PAPER_ZEROS, rtol=5e-3)
    np.testing.assert_allclose(design_lq(model, 400.0).gain, PAPER_G, rtol=5e-3)
    smc = design_smc(model, SMC_POLES)
    np.testing.assert_allclose(smc.gain[:3], PAPER_K[:3], rtol=5e-3)
    assert abs(smc.gain[State.Z]) < 1e-9
    np.testing.assert_allclose(smc.surface, PAPER_S, rtol=5e-3, atol=5e-5)
    for pole in SMC_POLES:
        assert np.min(np.abs(smc.closed_loop_poles - pole)) < 1e-6
    np.testing.assert_allclose(
        smc.surface @ (model.A - np.outer(model.B, smc.gain)), 0.0, atol=1e-9
    )


def test_lqr_scalar_closed_form():
    """python-control's lqr for ẋ = a x + b u, J = ∫ x² + ρ u²: K = (a + √(a² + b²/ρ))/b."""
    a, b, rho = -0.5, 2.0, 3.0
    gain, _, _ = control.lqr(a, b, 1.0, rho)
    assert gain[0, 0] == pytest.approx((a + np.sqrt(a * a + b * b / rho)) / b)


def test_lq_servo_step_settles_in_18_s_without_plane_limit(model, settings):
    paper = settings.with_changes(mode="lq_servo", feedforward=False)
    result = simulate(Scenario(unlimited(model), paper, FixedMotion(10.0), 60.0))
    t_settle = settling_time(result.time, result.state[:, State.Z], 10.0)
    assert 17.0 <= t_settle <= 19.0
    # second method: python-control's step_info of the closed loop δ = −G x + g_z r
    lq = design_lq(model, 400.0)
    closed = control.ss(
        model.A - np.outer(model.B, lq.gain),
        model.B[:, None] * lq.gain[State.Z],
        np.eye(4)[[State.Z]],
        0.0,
    )
    info = control.step_info(closed, SettlingTimeThreshold=0.02)
    assert t_settle == pytest.approx(info["SettlingTime"], abs=0.1)
    overshoot = (result.state[:, State.Z].max() - 10.0) * 10.0
    assert overshoot == pytest.approx(info["Overshoot"], abs=0.1)
    assert np.abs(result.plane).max() == pytest.approx(0.5, abs=1e-9)  # g_z · 10 m at t = 0


@pytest.mark.parametrize(
    "mode, feedforward", [("lq_servo", False), ("lq_servo", True), ("smc", True)]
)
def test_limited_step_no_windup_and_limits_respected(model, settings, mode, feedforward):
    # capture_time 0: the reference jumps by 10 m, so the plane must sit at its limit
    result = simulate(
        Scenario(
            model,
            settings.with_changes(mode=mode, feedforward=feedforward, capture_time=0.0),
            FixedMotion(10.0),
            80.0,
        )
    )
    depth = result.state[:, State.Z]
    assert (depth.max() - 10.0) / 10.0 <= 0.10
    assert settling_time(result.time, depth, 10.0) < 40.0
    assert np.abs(result.plane).max() <= model.plane_limit + 1e-12
    assert np.abs(np.diff(result.plane)).max() <= model.plane_rate_limit * 0.01 + 1e-12
    assert np.abs(result.plane).max() == pytest.approx(
        model.plane_limit
    )  # the limit really was reached


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_capture_blends_the_vehicle_onto_the_cage(model, settings, mode):
    """Engagement: the reference blends from the vehicle's depth over capture_time (10 s)."""
    step = simulate(Scenario(model, settings.with_changes(mode=mode), FixedMotion(10.0), 40.0))
    depth = step.state[:, State.Z]
    assert depth.max() - 10.0 < 0.01 and settling_time(step.time, depth, 10.0) < 12.0
    start = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    sine = simulate(
        Scenario(
            model, settings.with_changes(mode=mode), SineMotion(10.0, 1.0, 8.0), 40.0, plant=start
        )
    )
    no_capture = simulate(
        Scenario(
            model,
            settings.with_changes(mode=mode, capture_time=0.0),
            SineMotion(10.0, 1.0, 8.0),
            40.0,
            plant=start,
        )
    )
    overshoot = lambda r: np.max(np.abs(r.state[:, State.Z] - 10.0))  # noqa: E731 - excursion from 10 m
    assert (
        overshoot(sine) <= 1.0 + 0.02 < overshoot(no_capture)
    )  # no wrong-way excursion beyond the cage
    assert rms_after(sine, 15.0) < 0.01


def test_smc_step_does_not_chatter(model, settings):
    result = simulate(Scenario(model, settings.with_changes(mode="smc"), FixedMotion(10.0), 60.0))
    on_surface = np.abs(result.sigma) < settings.smc_boundary_layer
    on_surface[: int(15 / 0.01)] = False  # after the 10 s capture manoeuvre
    plane_rate = np.diff(result.plane) / 0.01
    assert on_surface.sum() > 1000
    assert np.sqrt(np.mean(plane_rate[on_surface[1:]] ** 2)) < 0.02  # rad/s
    assert abs(result.state[-1, State.Z] - 10.0) < 0.05


def test_paper_laws_lag_the_heaving_cage(model, settings):
    """The issue's figures for 1 m, 8 s without feedforward: 0.82 m (LQ) and 0.68 m (SMC)."""
    start = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    for mode, expected in (("lq_servo", 0.82), ("smc", 0.68)):
        result = simulate(
            Scenario(
                model,
                settings.with_changes(mode=mode, feedforward=False),
                SineMotion(10.0, 1.0, 8.0),
                90.0,
                plant=start,
            )
        )
        assert rms_after(result) == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_feedforward_tracks_the_cage(model, settings, mode):
    start = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    tuned = settings.with_changes(mode=mode)
    for amplitude, period, bound in ((1.0, 8.0, 0.03), (0.5, 6.0, 0.03), (2.0, 8.0, 0.35)):
        result = simulate(
            Scenario(model, tuned, SineMotion(10.0, amplitude, period), 90.0, plant=start)
        )
        assert rms_after(result) <= bound
        assert np.abs(result.plane).max() <= model.plane_limit + 1e-12


def test_mode_switch_is_bumpless(model, settings):
    start = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    switches = [ModeSwitch(20.0, "smc"), ModeSwitch(40.0, "lq_servo")]
    truth = model.scaled(np.ones(len(HYDRODYNAMIC_ENTRIES)), input_factor=0.9)  # laws then differ
    result = simulate(
        Scenario(
            model,
            settings,
            SineMotion(10.0, 1.0, 8.0),
            60.0,
            plant=start,
            truth=truth,
            switches=switches,
        )
    )
    jumps = np.abs(np.diff(result.plane))
    assert jumps.max() <= model.plane_rate_limit * 0.01 + 1e-12
    assert (
        jumps[1999] < 0.2 * model.plane_rate_limit * 0.01
    )  # no visible step at the switch itself
    assert rms_after(result, 45.0) < 0.1


def test_batch_equals_single_runs(model, settings):
    rng = np.random.default_rng(3)
    truths = [
        model.scaled(1 + 0.2 * rng.uniform(-1, 1, len(HYDRODYNAMIC_ENTRIES))) for _ in range(5)
    ]
    plant_settings = PlantSettings(
        initial_state=(0, 0, 0, 10.0), noise_std=(0.001, 0.001, 0.002, 0.01)
    )
    batch = run_loop(
        Plant(truths, plant_settings), DepthAutopilot(model, settings), SineMotion(10, 1, 8), 20.0
    )
    for i in (0, 4):
        single_settings = dataclasses.replace(plant_settings, run_index=i)
        single = run_loop(
            Plant(truths[i], single_settings),
            DepthAutopilot(model, settings),
            SineMotion(10, 1, 8),
            20.0,
        )
        np.testing.assert_allclose(batch.state[:, i], single.state, atol=1e-9)


@pytest.mark.parametrize(
    "data, key",
    [
        ({"smc": {"boundary_layer": 0.0}}, "smc.boundary_layer"),
        ({"smc": {"boundary_layer": -1.0}}, "smc.boundary_layer"),
        ({"lq": {"rho": float("inf")}}, "lq.rho"),
        ({"smc": {"poles": [[-1, 0], [-2, 0], [-3, 0], [-4, 0]]}}, "smc.poles"),
        ({"smc": {"poles": [[-1, 0], [-2, 0]]}}, "smc.poles"),
        ({"typo": {}}, "typo"),
    ],
)
def test_bad_autopilot_settings_are_rejected(model, data, key):
    with pytest.raises(ConfigError) as info:
        settings = settings_from_mapping(data, "autopilot_paper.yaml")
        DepthAutopilot(model, settings)
    assert "autopilot_paper.yaml" in str(info.value) and f"'{key}'" in str(info.value)
