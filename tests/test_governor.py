"""The authority governor (auv_controllers/governor.py), offline, no ROS.

Independent expectations: the budget's closed-form trajectory (exponential average
crossing a threshold, then a constant rate); bit-equality with the governor-free loop
where the plane never reaches its limit; and the SMC on corners that lack the plane
authority for the cage, where without the governor it limit-cycles.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from corners import SHORT_OF_AUTHORITY, sign_truth

from auv_cage_target.motions import SineMotion
from auv_controllers import governor
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.governor import AuthorityGovernor
from auv_controllers.settings import load_settings, settings_from_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_sim.simulation import Scenario, run_loop, simulate

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
PROFILE = load_settings(CONFIG_DIR / "autopilot.yaml")
NOISE = (0.002, 0.002, 0.02, 0.02)


def test_budget_follows_its_closed_form():
    step = 0.01
    gov = AuthorityGovernor()
    budgets = [float(gov.update(True, step)) for _ in range(3000)]
    # the average of a constant 1 crosses HIGH after −τ·ln(1 − HIGH); then g falls at DOWN_RATE
    crossing = -governor.TIME_CONSTANT * np.log(1 - governor.HIGH)
    first_drop = next(k for k, b in enumerate(budgets) if b < 1.0) * step
    assert first_drop == pytest.approx(crossing, abs=step)
    at = int(round((crossing + 4.0) / step))
    assert budgets[at] == pytest.approx(
        1 - governor.DOWN_RATE * 4.0, abs=2 * governor.DOWN_RATE * step
    )
    assert budgets[-1] == governor.MINIMUM
    # released: the average falls from s0 below LOW after τ·ln(s0/LOW), then g rises at UP_RATE
    s0 = float(gov.saturation)
    assert s0 == pytest.approx(1 - np.exp(-30.0 / governor.TIME_CONSTANT), rel=1e-3)
    recovery = [float(gov.update(False, step)) for _ in range(15000)]
    start = next(k for k, b in enumerate(recovery) if b > governor.MINIMUM) * step
    assert start == pytest.approx(governor.TIME_CONSTANT * np.log(s0 / governor.LOW), rel=0.01)
    assert recovery[int(round((start + 10.0) / step))] == pytest.approx(
        governor.MINIMUM + governor.UP_RATE * 10.0, abs=2 * governor.UP_RATE * step
    )
    assert recovery[-1] == 1.0


def test_off_in_the_paper_design_on_in_the_profile_and_bad_values_rejected():
    assert load_settings(CONFIG_DIR / "autopilot_paper.yaml").authority_governor == "off"
    assert PROFILE.authority_governor == "smc"
    assert (
        settings_from_mapping(
            yaml.safe_load("feedforward:\n  authority_governor: true\n")
        ).authority_governor
        == "always"
    )
    with pytest.raises(ConfigError, match="feedforward.authority_governor"):
        settings_from_mapping(
            yaml.safe_load("feedforward:\n  authority_governor: maybe\n"), "d.yaml"
        )
    with pytest.raises(ConfigError, match="feedforward.governor"):
        settings_from_mapping(yaml.safe_load("feedforward:\n  governor: true\n"), "d.yaml")


def run(settings, truths, amplitude, duration):
    plant = PlantSettings(
        model_kind="nonlinear", noise_std=NOISE, initial_state=(0.0, 0.0, 0.0, 10.0)
    )
    return simulate(
        Scenario(
            MODEL, settings, SineMotion(10.0, amplitude, 8.0), duration, plant=plant, truth=truths
        )
    )


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_no_effect_while_the_plane_stays_off_its_limit(mode):
    settings = PROFILE.with_changes(
        mode=mode, internal_model_auto=False, authority_governor="always"
    )
    with_governor = run(settings, MODEL, 0.5, 60.0)
    without = run(settings.with_changes(authority_governor="off"), MODEL, 0.5, 60.0)
    assert np.abs(with_governor.plane).max() < MODEL.plane_limit
    np.testing.assert_array_equal(with_governor.plane, without.plane)


def test_the_smc_no_longer_limit_cycles_short_of_plane_authority():
    truths = [sign_truth(s) for s in SHORT_OF_AUTHORITY]
    settings = PROFILE.with_changes(mode="smc", internal_model_auto=False)
    rms = {}
    for label, s in (
        ("governor", settings),
        ("none", settings.with_changes(authority_governor="off")),
    ):
        result = run(s, truths, 1.0, 200.0)
        selected = result.time >= 120.0
        rms[label] = np.sqrt(np.mean(result.depth_error[selected] ** 2, axis=0))
        assert (
            np.all(np.isfinite(result.plane))
            and np.abs(result.plane).max() <= MODEL.plane_limit + 1e-12
        )
    print(
        f"smc short of authority: governor {np.round(rms['governor'], 3)}, none {np.round(rms['none'], 3)}"
    )
    assert rms["none"].max() > 0.4  # the limit cycle the governor is for
    # the 1 m / 8 s cage needs up to 0.47 rad here: a residual is physical, a limit cycle is not
    assert rms["governor"].max() < 0.1


def test_with_smc_it_acts_in_smc_mode_only():
    """``smc``: in LQ mode the budget stays full however long the plane saturates."""
    truths = [sign_truth(s) for s in SHORT_OF_AUTHORITY]

    budgets = {}
    for mode in ("lq_servo", "smc"):
        autopilot = DepthAutopilot(
            MODEL, PROFILE.with_changes(mode=mode, internal_model_auto=False)
        )
        run_loop(
            Plant(truths, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))),
            autopilot,
            SineMotion(10.0, 1.0, 8.0),
            120.0,
        )
        budgets[mode] = np.asarray(autopilot.governor.budget)
    assert np.all(budgets["lq_servo"] == 1.0)
    assert np.all(budgets["smc"] < 1.0)
