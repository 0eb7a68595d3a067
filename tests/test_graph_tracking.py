"""The three nodes as separate processes under lockstep sim time: targets, determinism,
equality with the offline simulation (the same step code), runtime mode switch."""
from __future__ import annotations

import numpy as np
import pytest

from auv_bringup.simulation import Scenario, simulate
from auv_cage_target.motions import FixedMotion, SineMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from conftest import CONFIG_DIR
from graphutil import launch, rms_window

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
SETTINGS = load_settings(CONFIG_DIR / "autopilot.yaml")
RATE_STEP = MODEL.plane_rate_limit * 0.01

SINES = [(1.0, 8.0, 0.03), (0.5, 6.0, 0.03), (2.0, 8.0, 0.35)]


def offline(mode: str, motion, duration: float, initial_depth: float):
    return simulate(Scenario(MODEL, SETTINGS.with_changes(mode=mode), motion, duration,
                             plant=PlantSettings(initial_state=(0.0, 0.0, 0.0, initial_depth))))


def sine_args(amplitude: float, period: float) -> list[str]:
    return ["-p", "cage_target.motion:=sine", "-p", "cage_target.depth:=10.0",
            "-p", f"cage_target.heave_amplitude:={amplitude}", "-p", f"cage_target.heave_period:={period}",
            "-p", "auv_plant.initial_depth:=10.0"]


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_graph_tracks_heaving_cage_and_equals_offline(ros_env, tmp_path, mode):
    for i, (amplitude, period, bound) in enumerate(SINES):
        run = launch(ros_env, tmp_path, "--sim-time", "--duration", "90", "--mode", mode,
                     *sine_args(amplitude, period), name=f"sine{i}")
        assert run.returncode == 0, run.output[-3000:]
        t, depth, plane = run.truth[:, 0], run.truth[:, 4], run.truth[:, 5]
        assert len(t) == 9001 and t[-1] == pytest.approx(90.0)
        cage = SineMotion(10.0, amplitude, period).sample(t).depth
        rms = rms_window(t, depth - cage, 30.0, 90.0)
        assert rms <= bound, f"{mode} {amplitude} m {period} s: RMS {rms:.4f} m"
        assert np.abs(plane).max() <= MODEL.plane_limit + 1e-12
        assert np.abs(np.diff(plane)).max() <= RATE_STEP + 1e-12
        reference = offline(mode, SineMotion(10.0, amplitude, period), 90.0, 10.0)
        np.testing.assert_allclose(depth, reference.state[:, 3], atol=1e-9, rtol=0)
        # the truth log's delta is the plane held over the step ending at t; offline, the command at t
        assert plane[0] == 0.0
        np.testing.assert_allclose(plane[1:], reference.plane[:-1], atol=1e-9, rtol=0)


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_graph_ten_metre_step(ros_env, tmp_path, mode):
    run = launch(ros_env, tmp_path, "--sim-time", "--duration", "60", "--mode", mode,
                 "-p", "cage_target.motion:=fixed", "-p", "cage_target.depth:=10.0",
                 "-p", "auv_plant.initial_depth:=0.0")
    assert run.returncode == 0, run.output[-3000:]
    t, depth = run.truth[:, 0], run.truth[:, 4]
    assert (depth.max() - 10.0) / 10.0 <= 0.10
    settled = np.abs(depth - 10.0) <= 0.2
    assert settled[t >= 40.0].all()
    np.testing.assert_allclose(depth, offline(mode, FixedMotion(10.0), 60.0, 0.0).state[:, 3], atol=1e-9, rtol=0)


def test_graph_is_deterministic(ros_env, tmp_path):
    runs = [launch(ros_env, tmp_path, "--sim-time", "--duration", "20", "--mode", "smc", *sine_args(1.0, 8.0),
                   "-p", "auv_plant.noise_std_z:=0.01", "-p", "auv_plant.noise_std_q:=0.0005",
                   "-p", "auv_plant.noise_seed:=7", name=f"run{i}") for i in range(2)]
    for run in runs:
        assert run.returncode == 0, run.output[-3000:]
    np.testing.assert_array_equal(runs[0].truth, runs[1].truth)
    print(f"lockstep wall time for 20 s simulated: {runs[0].wall_time:.1f} s, {runs[1].wall_time:.1f} s")


@pytest.mark.parametrize("sea_state, mode, bound", [(3, "lq_servo", 0.01), (4, "smc", 0.05)])
def test_graph_tracks_sea_state_cage(ros_env, tmp_path, sea_state, mode, bound):
    """Ship stopped, head seas, stern A-frame: SS3 nearly perfect, SS4 small but non-zero."""
    from auv_bringup.references import parse_reference

    motion, start_depth = parse_reference(f"sea_state:{sea_state}", 10.0, 0)
    run = launch(ros_env, tmp_path, "--sim-time", "--duration", "90", "--mode", mode,
                 "-p", "cage_target.motion:=sea_state", "-p", f"cage_target.sea_state:={sea_state}",
                 "-p", "cage_target.depth:=10.0", "-p", "cage_target.seed:=0",
                 "-p", f"auv_plant.initial_depth:={start_depth!r}")
    assert run.returncode == 0, run.output[-3000:]
    t, depth, plane = run.truth[:, 0], run.truth[:, 4], run.truth[:, 5]
    rms = rms_window(t, depth - motion.sample(t).depth, 30.0, 90.0)
    assert 0.0 < rms <= bound, f"SS{sea_state} {mode}: RMS {rms:.4f} m"
    assert np.abs(plane).max() <= MODEL.plane_limit + 1e-12
    np.testing.assert_allclose(depth, offline(mode, motion, 90.0, start_depth).state[:, 3], atol=1e-9, rtol=0)
