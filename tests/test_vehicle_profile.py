"""config/autopilot.yaml: the design profile for a real vehicle (estimator on, SMC retuned).

Offline, nonlinear truth with the nine hydrodynamic entries and M_δ ±20 % (all +, all −, six
random sign patterns), sensor noise, w not measured, 1 m / 8 s cage: both laws stay bounded
and close to the cage, where the paper's SMC design reaches 1.4 m in the worst corner.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_cage_target.motions import FixedMotion, SineMotion
from auv_controllers.design import design_smc
from auv_controllers.settings import load_settings
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim.simulation import Scenario, simulate

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
PROFILE = load_settings(CONFIG_DIR / "autopilot.yaml")
NOISE = (0.002, 0.002, 0.02, 0.02)


def corners():
    rng = np.random.default_rng(0)
    n = len(HYDRODYNAMIC_ENTRIES)
    factors = [np.full(n, 1.2), np.full(n, 0.8)] + [
        1 + 0.2 * rng.choice([-1, 1], n) for _ in range(6)
    ]
    inputs = [0.8, 1.2] + list(1 + 0.2 * rng.choice([-1, 1], 6))
    return [MODEL.scaled(f, input_factor=i) for f, i in zip(factors, inputs)]


def test_profile_is_the_vehicle_configuration():
    assert PROFILE.measured_states == ("q", "theta", "z")
    assert set(PROFILE.disturbances) == {"pitch_moment", "heave_force"}
    smc = design_smc(MODEL, PROFILE.smc_poles)
    assert np.abs(smc.gain).max() < 2.0  # the paper's poles need |k_w| = 157
    assert (
        np.abs(
            design_smc(MODEL, load_settings(CONFIG_DIR / "autopilot_paper.yaml").smc_poles).gain
        ).max()
        > 100
    )


@pytest.mark.parametrize("mode, bound", [("lq_servo", 0.12), ("smc", 0.12)])
def test_profile_is_robust_to_twenty_percent_model_error(mode, bound):
    settings = PROFILE.with_changes(mode=mode)
    plant = PlantSettings(
        model_kind="nonlinear", noise_std=NOISE, initial_state=(0.0, 0.0, 0.0, 10.0)
    )
    # one batch: run i equals the single run of the same draw (test_montecarlo), at a ninth of the cost
    result = simulate(
        Scenario(
            MODEL,
            settings,
            SineMotion(10.0, 1.0, 8.0),
            80.0,
            plant=plant,
            truth=[MODEL, *corners()],
        )
    )
    assert (
        np.all(np.isfinite(result.plane))
        and np.abs(result.plane).max() <= MODEL.plane_limit + 1e-12
    )
    selected = result.time >= 40.0
    rms = np.sqrt(np.mean(result.depth_error[selected] ** 2, axis=0)).tolist()
    print(
        f"{mode}: nominal {rms[0]:.4f} m, median {np.median(rms[1:]):.4f} m, worst {max(rms[1:]):.4f} m"
    )
    assert rms[0] < 0.02
    assert max(rms[1:]) < bound


def test_profile_rejects_a_constant_disturbance_with_partial_sensing():
    plant = PlantSettings(
        model_kind="nonlinear",
        noise_std=NOISE,
        heave_force=50.0,
        pitch_moment=20.0,
        initial_state=(0.0, 0.0, 0.0, 10.0),
    )
    for mode in ("lq_servo", "smc"):
        result = simulate(
            Scenario(MODEL, PROFILE.with_changes(mode=mode), FixedMotion(10.0), 90.0, plant=plant)
        )
        error = result.depth_error[result.time >= 60.0]
        assert abs(float(np.mean(error))) <= 0.02, mode
