"""Tracking quality of the default design, offline (90 s runs, RMS over 30–90 s against the cage).

The graph equals the offline simulation (``test_graph_tracking.py``), so these figures are
the graph's too. Bounds: ≤ 0.03 m where the planes have the authority (1 m / 8 s and
0.5 m / 6 s need ≤ 0.29 rad), ≤ 0.35 m for the 2 m / 8 s heave that needs 0.58 rad; the
10 m step within 10 % overshoot and inside ±0.2 m from 40 s (the paper's ~18 s settling
plus the 10 s capture); sea state 3 nearly perfect, sea state 4 small but non-zero.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG_DIR
from graphutil import rms_window

from auv_cage_target.motions import FixedMotion, SineMotion, make_motion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim.simulation import Scenario, simulate

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
SETTINGS = load_settings(CONFIG_DIR / "autopilot_paper.yaml")
RATE_STEP = MODEL.plane_rate_limit * 0.01
MODES = ["lq_servo", "smc"]


def run(mode: str, motion, duration: float, initial_depth: float):
    return simulate(
        Scenario(
            MODEL,
            SETTINGS.with_changes(mode=mode),
            motion,
            duration,
            plant=PlantSettings(initial_state=(0.0, 0.0, 0.0, initial_depth)),
        )
    )


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    "amplitude, period, bound", [(1.0, 8.0, 0.03), (0.5, 6.0, 0.03), (2.0, 8.0, 0.35)]
)
def test_tracks_a_heaving_cage_within_the_limits(mode, amplitude, period, bound):
    result = run(mode, SineMotion(10.0, amplitude, period), 90.0, 10.0)
    rms = rms_window(result.time, result.depth_error, 30.0, 90.0)
    assert rms <= bound, f"{mode} {amplitude} m {period} s: RMS {rms:.4f} m"
    assert np.abs(result.plane).max() <= MODEL.plane_limit + 1e-12
    assert np.abs(np.diff(result.plane)).max() <= RATE_STEP + 1e-12


@pytest.mark.parametrize("mode", MODES)
def test_ten_metre_step(mode):
    result = run(mode, FixedMotion(10.0), 60.0, 0.0)
    depth = result.state[:, 3]
    assert (depth.max() - 10.0) / 10.0 <= 0.10
    assert (np.abs(depth - 10.0) <= 0.2)[result.time >= 40.0].all()


@pytest.mark.parametrize("sea_state, mode, bound", [(3, "lq_servo", 0.01), (4, "smc", 0.05)])
def test_tracks_a_sea_state_cage(sea_state, mode, bound):
    """Ship stopped, head seas, stern A-frame."""
    motion = make_motion(
        {"motion": "sea_state", "depth": 10.0, "sea_state": sea_state, "seed": 0}, "test"
    )
    start_depth = float(motion.sample(0.0).depth)
    result = run(mode, motion, 90.0, start_depth)
    rms = rms_window(result.time, result.depth_error, 30.0, 90.0)
    assert 0.0 < rms <= bound, f"SS{sea_state} {mode}: RMS {rms:.4f} m"
    assert np.abs(result.plane).max() <= MODEL.plane_limit + 1e-12
