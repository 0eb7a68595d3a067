"""The compiled Monte-Carlo step kernel equals the nodes' numpy step code (issue 21: one behaviour)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_cage_target.motions import SineMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim import kernel
from auv_sim import montecarlo as mc

TOLERANCE_M = 1e-12


@pytest.fixture(scope="module")
def model():
    return load_vehicle(CONFIG_DIR / "vehicle.yaml")


def make_study(model, profile: str, feedforward: bool = True, kind: str = "linear", runs=3):
    settings = load_settings(CONFIG_DIR / profile).with_changes(feedforward=feedforward)
    plant = PlantSettings(
        model_kind=kind,
        noise_std=mc.DEFAULT_NOISE,
        noise_seed=5,
        initial_state=(0.0, 0.0, 0.0, 10.0),
        heave_force=2.0,  # a constant disturbance: the ZOH's offset term is exercised too
    )
    return mc.Study(
        model,
        settings,
        SineMotion(10.0, 1.0, 8.0),
        60.0,
        plant,
        mc.draw_truths(runs, 0.2, 5),
        settle=10.0,
    )


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
@pytest.mark.parametrize(
    "feedforward", [True, False], ids=["paper profile", "paper profile, no feedforward"]
)
def test_kernel_equals_the_numpy_step_code_over_60_s_with_noise(model, mode, feedforward):
    study = make_study(model, "autopilot_paper.yaml", feedforward)
    assert kernel.supports(study.scenario(mode)) == kernel.sums_like_einsum()
    numpy_run = study.run_mode(mode, keep_run=1, engine="numpy")
    compiled = study.run_mode(mode, keep_run=1, engine="kernel")
    assert numpy_run["engine"] == "numpy" and compiled["engine"] == "kernel"
    kept, expected = compiled["kept"], numpy_run["kept"]
    assert len(kept["state"]) == 6001  # 60 s at 100 Hz
    depth_gap = np.max(np.abs(kept["state"][:, 3] - expected["state"][:, 3]))
    assert depth_gap <= TOLERANCE_M, depth_gap
    np.testing.assert_allclose(kept["state"], expected["state"], rtol=0, atol=TOLERANCE_M)
    np.testing.assert_allclose(kept["plane"], expected["plane"], rtol=0, atol=TOLERANCE_M)
    np.testing.assert_allclose(kept["measured"], expected["measured"], rtol=0, atol=TOLERANCE_M)
    np.testing.assert_array_equal(kept["reference"], expected["reference"])
    assert np.ptp(kept["measured"][:, 3] - kept["state"][:, 3]) > 0.05  # the noise is there
    # every run's metrics and flags, and the |e| envelope
    for name in mc.METRICS:
        np.testing.assert_allclose(
            compiled["metrics"][name], numpy_run["metrics"][name], rtol=1e-9, atol=1e-12
        )
    np.testing.assert_array_equal(compiled["unstable"], numpy_run["unstable"])
    np.testing.assert_allclose(
        compiled["envelope"], numpy_run["envelope"], rtol=0, atol=TOLERANCE_M
    )


def test_runs_in_a_full_block_and_in_a_padded_one_equal_the_numpy_step_code(model):
    """40 runs: a block of kernel.LANES runs and a padded block of 8; run 37 (the second block's
    fifth lane) kept. Each run's lanes are its own: every run equals the numpy step code."""
    assert kernel.LANES == 32
    study = make_study(model, "autopilot_paper.yaml", runs=40)
    numpy_run = study.run_mode("smc", keep_run=37, engine="numpy")
    compiled = study.run_mode("smc", keep_run=37, engine="kernel")
    np.testing.assert_allclose(
        compiled["kept"]["state"], numpy_run["kept"]["state"], rtol=0, atol=TOLERANCE_M
    )
    assert np.ptp(compiled["metrics"]["rms_depth_error_m"]) > 1e-4  # 40 different truths
    for name in mc.METRICS:
        np.testing.assert_allclose(
            compiled["metrics"][name], numpy_run["metrics"][name], rtol=1e-9, atol=1e-12
        )
    np.testing.assert_allclose(
        compiled["envelope"], numpy_run["envelope"], rtol=0, atol=TOLERANCE_M
    )


def test_every_batch_shape_runs_the_one_compiled_signature(model):
    """Blocks of 1, 7 and 40 runs, with and without a kept run, both modes: the arrays handed to
    the kernel always have the same types, so the kernel compiled at make setup is the only one
    (another layout or a read-only array would compile it again: ~6 s in each process)."""
    for runs, keep in ((1, 0), (7, None), (40, 33)):
        study = make_study(model, "autopilot_paper.yaml", runs=runs)
        study = dataclasses.replace(study, duration=2.0)
        study.run_paired(["lq_servo", "smc"], keep_run=keep, engine="kernel")
    assert len(kernel.run_block.signatures) == 1, kernel.run_block.signatures
    assert len(kernel.draw_noise.signatures) == 1, kernel.draw_noise.signatures


@pytest.mark.parametrize(
    "profile, kind, changes",
    [
        ("autopilot.yaml", "linear", {}),  # Kalman filter, internal model, governor
        ("autopilot_paper.yaml", "nonlinear", {}),
        ("autopilot_paper.yaml", "linear", {"authority_governor": "smc"}),
        ("autopilot_paper.yaml", "linear", {"internal_model_period": 8.0}),
    ],
)
def test_settings_the_kernel_does_not_cover_run_the_numpy_step_code(model, profile, kind, changes):
    study = make_study(model, profile, kind=kind, runs=1)
    study = dataclasses.replace(study, autopilot=study.autopilot.with_changes(**changes))
    assert not kernel.supports(study.scenario("lq_servo"))
    assert study.engine("lq_servo") == "numpy"
