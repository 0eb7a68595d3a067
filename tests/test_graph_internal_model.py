"""The vehicle profile's internal model through the real graph (lockstep sim time).

The plant node runs a nonlinear truth 20 % off the design model (one of the worst corners
of the 2^10-corner sweep, written as its own vehicle file) with sensor noise; the
autopilot runs config/autopilot.yaml (period auto).  Checked: the node estimates
the cage's period and tunes the internal model to it (its log says so) and the graph
equals the offline simulation of the same scenario over the estimate, the engagement and
20 s of tracking with the internal model. How well it then tracks (within 2× of the nominal
truth's error after 160 s, both modes) is an offline claim: test_internal_model.py.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from corners import sign_truth
from graphutil import launch
from test_internal_model import SWEEP_WORST

from auv_cage_target.motions import SineMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim.simulation import Scenario, simulate

GRAPH_GROUP = "graph_sim"
"""Every graph here runs in lockstep sim time (tests/conftest.py)."""
MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
PROFILE_FILE = CONFIG_DIR / "autopilot.yaml"
PROFILE = load_settings(PROFILE_FILE)
NOISE = (0.002, 0.002, 0.02, 0.02)
DURATION = 100.0
"""s: the period is known at ~70 s and the internal model engaged by ~80 s."""


def write_vehicle(model, path):
    data = yaml.safe_load((CONFIG_DIR / "vehicle.yaml").read_text())
    data["mass_matrix"] = model.mass_matrix.tolist()
    data["system_matrix"] = model.system_matrix.tolist()
    data["input_matrix"] = model.input_matrix.tolist()
    path.write_text(yaml.safe_dump(data))
    return path


def plant_settings(seed: int) -> PlantSettings:
    return PlantSettings(
        model_kind="nonlinear",
        noise_std=NOISE,
        noise_seed=seed,
        initial_state=(0.0, 0.0, 0.0, 10.0),
    )


def test_internal_model_engages_in_the_graph_and_equals_offline(ros_env, tmp_path):
    mode = "lq_servo"  # each mode runs through the graph in test_graph_tracking
    truth = sign_truth(SWEEP_WORST[0])
    vehicle = write_vehicle(truth, tmp_path / "truth_vehicle.yaml")
    assert np.allclose(load_vehicle(vehicle).A, truth.A, rtol=1e-12, atol=0)
    run = launch(
        ros_env,
        tmp_path,
        "--sim-time",
        "--duration",
        f"{DURATION:g}",
        "--mode",
        mode,
        "-p",
        "cage_target.motion:=sine",
        "-p",
        "cage_target.depth:=10.0",
        "-p",
        "cage_target.heave_amplitude:=0.5",
        "-p",
        "cage_target.heave_period:=8.0",
        "-p",
        "auv_plant.initial_depth:=10.0",
        "-p",
        "auv_plant.model:=nonlinear",
        "-p",
        f"auv_plant.vehicle_file:={vehicle}",
        "-p",
        "auv_plant.noise_seed:=5",
        "-p",
        f"auv_plant.noise_std_q:={NOISE[0]}",
        "-p",
        f"auv_plant.noise_std_theta:={NOISE[1]}",
        "-p",
        f"auv_plant.noise_std_w:={NOISE[2]}",
        "-p",
        f"auv_plant.noise_std_z:={NOISE[3]}",
        "-p",
        f"depth_autopilot.autopilot_file:={PROFILE_FILE}",
        timeout=400.0,
    )
    assert run.returncode == 0, run.output[-3000:]
    t, depth = run.truth[:, 0], run.truth[:, 4]
    assert len(t) == int(DURATION * 100) + 1
    motion = SineMotion(10.0, 0.5, 8.0)
    settings = PROFILE.with_changes(mode=mode)
    offline = simulate(
        Scenario(MODEL, settings, motion, DURATION, plant=plant_settings(5), truth=truth)
    )
    np.testing.assert_allclose(depth, offline.state[:, 3], atol=1e-9, rtol=0)
    tuned = re.findall(
        r"internal model tuned to heave period ([0-9.]+) s \(estimated from the cage\)", run.output
    )
    assert tuned, run.output[-3000:]
    assert float(tuned[-1]) == pytest.approx(8.0, rel=2e-3)
    assert "internal model dropped" not in run.output
