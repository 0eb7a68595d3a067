"""The internal-model resonator (auv_controllers/internal_model.py), offline, no ROS.

Robustness claim checked here: with the resonator tuned to the cage period and the
estimator retuned (README "Internal model"), a nonlinear truth with the nine hydrodynamic
entries and M_δ ±20 % tracks a cage motion within the plane's authority (0.5 m / 8 s)
within 2× of the nominal RMS error, in both laws, on two independent sets of corners.
"""
from __future__ import annotations

import numpy as np
import pytest

from auv_bringup.simulation import Scenario, simulate
from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot import RESONATOR_PLANE_SHARE, DepthAutopilot
from auv_controllers.internal_model import design_resonator, resonator_matrix
from auv_controllers.settings import load_settings, settings_from_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle
from auv_dynamics.plant import PlantSettings
from conftest import CONFIG_DIR

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
PROFILE = load_settings(CONFIG_DIR / "autopilot_vehicle.yaml")
NOISE = (0.002, 0.002, 0.02, 0.02)
VARIANT = PROFILE.with_changes(internal_model_period=8.0, process_noise=(0.003, 0.015), disturbance_walk=(10.0, 10.0))
"""The vehicle profile with the resonator on (the values README "Internal model" gives)."""


def corner_truths(seed: int):
    rng = np.random.default_rng(seed)
    n = len(HYDRODYNAMIC_ENTRIES)
    factors = [np.full(n, 1.2), np.full(n, 0.8)] + [1 + 0.2 * rng.choice([-1, 1], n) for _ in range(6)]
    inputs = [0.8, 1.2] + list(1 + 0.2 * rng.choice([-1, 1], 6))
    return [MODEL.scaled(f, input_factor=i) for f, i in zip(factors, inputs)]


def settled_rms(settings, truths, amplitude=0.5, period=8.0, noise=NOISE, kind="nonlinear"):
    plant = PlantSettings(model_kind=kind, noise_std=noise, initial_state=(0.0, 0.0, 0.0, 10.0))
    result = simulate(Scenario(MODEL, settings, SineMotion(10.0, amplitude, period), 80.0, plant=plant,
                               truth=truths))
    assert np.all(np.isfinite(result.plane)) and np.abs(result.plane).max() <= MODEL.plane_limit + 1e-12
    selected = result.time >= 40.0
    return np.sqrt(np.mean(result.depth_error[selected] ** 2, axis=0))


def test_resonator_has_its_poles_at_the_period_and_the_augmented_loop_is_stable():
    a_r = resonator_matrix(8.0, 0.05)
    poles = np.linalg.eigvals(a_r)
    omega = 2 * np.pi / 8.0
    np.testing.assert_allclose(np.abs(poles), omega, rtol=1e-12)  # natural frequency ω
    np.testing.assert_allclose(-poles.real / np.abs(poles), 0.05, rtol=1e-12)  # damping ζ_r
    design = design_resonator(MODEL, 400.0, 8.0, 0.05, 30.0)
    assert np.all(design.closed_loop_poles.real < 0)


def test_off_by_default_and_the_paper_design_is_untouched():
    assert load_settings(CONFIG_DIR / "autopilot.yaml").internal_model_period == 0.0
    assert PROFILE.internal_model_period == 0.0
    assert DepthAutopilot(MODEL, PROFILE).resonator is None


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_resonator_removes_the_model_error_at_the_cage_period(mode):
    """Linear truth, no noise: the error left by the inverse's model error drops ≥ 4× with the resonator."""
    truths = [MODEL, *corner_truths(0)[2:5]]
    without = settled_rms(VARIANT.with_changes(mode=mode, internal_model_period=0.0), truths, noise=(0.0,) * 4,
                          kind="linear")
    with_resonator = settled_rms(VARIANT.with_changes(mode=mode), truths, noise=(0.0,) * 4, kind="linear")
    print(f"{mode}: without {np.round(without, 4)}, with {np.round(with_resonator, 4)}")
    hurt = without[1:] > 2 * without[0]  # corners whose model error shows in the tracking
    assert hurt.sum() >= 2
    assert np.all(with_resonator[1:][hurt] < 0.25 * without[1:][hurt])
    assert with_resonator[1:].max() <= 3 * with_resonator[0]


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_within_twice_the_nominal_error_under_twenty_percent_model_error(mode):
    truths = [MODEL, *corner_truths(0), *corner_truths(1)]
    rms = settled_rms(VARIANT.with_changes(mode=mode), truths)
    nominal, worst = rms[0], rms[1:].max()
    print(f"{mode}: nominal {nominal:.4f} m, median {np.median(rms[1:]):.4f} m, worst {worst:.4f} m "
          f"({worst / nominal:.2f}x)")
    assert nominal < 0.006
    assert worst <= 2.0 * nominal


@pytest.mark.parametrize("share", [RESONATOR_PLANE_SHARE, 0.01])
def test_resonator_action_is_capped(monkeypatch, share):
    """A truth with 20 % less plane authority on a 1.5 m / 8 s cage: |K_ξ·ξ| ≤ share × plane limit.

    With the shipped share (0.25) the resonator needs ~0.008 rad here; with 0.01 (0.004 rad)
    the cap is what bounds it.
    """
    import auv_controllers.autopilot as autopilot_module

    monkeypatch.setattr(autopilot_module, "RESONATOR_PLANE_SHARE", share)
    autopilot = DepthAutopilot(MODEL, VARIANT)
    plant_settings = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    truth = corner_truths(0)[0]  # every entry +20 %, M_delta −20 %
    from auv_bringup.simulation import run_loop
    from auv_dynamics.plant import Plant

    class Probe:
        def start(self, *args):
            self.action = []

        def record(self, k, state, measured, out):
            self.action.append(abs(float(autopilot.resonator.feedback())))

        def finish(self):
            return np.array(self.action)

    action = run_loop(Plant(truth, plant_settings), autopilot, SineMotion(10.0, 1.5, 8.0), 60.0, recorder=Probe())
    cap = share * MODEL.plane_limit
    assert action.max() <= cap * (1 + 1e-9)
    if share < 0.02:
        assert action.max() > 0.9 * cap  # the cap is what bounds it here


@pytest.mark.parametrize("text, key", [
    ("internal_model:\n  period: -1\n", "internal_model.period"),
    ("internal_model:\n  damping: 1.5\n", "internal_model.damping"),
    ("internal_model:\n  weight: 0\n", "internal_model.weight"),
    ("internal_model:\n  frequency: 1\n", "internal_model.frequency"),
])
def test_bad_internal_model_values_name_the_key(text, key):
    import yaml

    with pytest.raises(ConfigError) as info:
        settings_from_mapping(yaml.safe_load(text), "design.yaml")
    assert key in str(info.value) and "design.yaml" in str(info.value)
