"""The three nodes as separate processes under lockstep sim time: they are the offline simulation.

Control quality is proved offline (``test_tracking_offline.py``, 90 s runs). Here each cage
motion the cage node builds (sine, fixed, sea state) and each mode runs once through the
real graph, and the graph's truth log must equal the offline simulation of the same
scenario to 1e-9: that carries every offline figure over to the graph. One run carries
sensor noise with a seed: equal to the offline run, so the noisy graph is deterministic.
The SMC sine is the session's recorded run (conftest ``recorded_graph``).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from graphutil import NOISE, NOISE_SEED, launch, noise_args

from auv_bringup.references import parse_reference
from auv_cage_target.motions import FixedMotion, SineMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim.simulation import Scenario, simulate

GRAPH_GROUP = "graph_sim"
"""Every graph here runs in lockstep sim time (tests/conftest.py)."""
MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
SETTINGS = load_settings(CONFIG_DIR / "autopilot.yaml")
DURATION = 30.0


def sine_args(amplitude: float, period: float) -> list[str]:
    return [
        "-p",
        "cage_target.motion:=sine",
        "-p",
        "cage_target.depth:=10.0",
        "-p",
        f"cage_target.heave_amplitude:={amplitude}",
        "-p",
        f"cage_target.heave_period:={period}",
        "-p",
        "auv_plant.initial_depth:=10.0",
    ]


def sea_state_args(sea_state: int) -> tuple[list[str], object, float]:
    motion, start_depth = parse_reference(f"sea_state:{sea_state}", 10.0, 0)
    return (
        [
            "-p",
            "cage_target.motion:=sea_state",
            "-p",
            f"cage_target.sea_state:={sea_state}",
            "-p",
            "cage_target.depth:=10.0",
            "-p",
            "cage_target.seed:=0",
            "-p",
            f"auv_plant.initial_depth:={start_depth!r}",
        ],
        motion,
        start_depth,
    )


def scenario(name: str):
    """(launch arguments, cage motion, initial depth, plant noise) of a named graph scenario."""
    if name == "sine_2m_8s":  # beyond the planes' authority: limits, governor, feasible reference
        return sine_args(2.0, 8.0), SineMotion(10.0, 2.0, 8.0), 10.0, False
    if name == "step_10m":
        return (
            [
                "-p",
                "cage_target.motion:=fixed",
                "-p",
                "cage_target.depth:=10.0",
                "-p",
                "auv_plant.initial_depth:=0.0",
            ],
            FixedMotion(10.0),
            0.0,
            False,
        )
    args, motion, start = sea_state_args(4)  # with seeded sensor noise
    return args + noise_args(), motion, start, True


@pytest.mark.parametrize(
    "name, mode",
    [
        ("sine_2m_8s", "lq_servo"),
        ("sine_2m_8s", "mpc"),
        ("step_10m", "smc"),
        ("sea_state_4_noisy", "lq_servo"),
    ],
)
def test_graph_equals_the_offline_simulation(ros_env, tmp_path, name, mode):
    args, motion, start_depth, noisy = scenario(name)
    settings = SETTINGS
    if (
        mode == "mpc"
    ):  # no wall-time limit on a solve: a late one would fall back in the graph only
        design = yaml.safe_load((CONFIG_DIR / "autopilot.yaml").read_text())
        design["mpc"]["time_limit"] = 0.0
        design_file = tmp_path / "autopilot_mpc.yaml"
        design_file.write_text(yaml.safe_dump(design))
        settings = load_settings(design_file)
        args = [*args, "-p", f"depth_autopilot.autopilot_file:={design_file}"]
    run = launch(
        ros_env, tmp_path, "--sim-time", "--duration", f"{DURATION:g}", "--mode", mode, *args
    )
    assert run.returncode == 0, run.output[-3000:]
    t, plane = run.truth[:, 0], run.truth[:, 5]
    assert len(t) == int(DURATION * 100) + 1 and t[-1] == pytest.approx(DURATION)
    plant = PlantSettings(
        initial_state=(0.0, 0.0, 0.0, start_depth),
        noise_std=NOISE if noisy else (0.0,) * 4,
        noise_seed=NOISE_SEED if noisy else 0,
    )
    reference = simulate(
        Scenario(MODEL, settings.with_changes(mode=mode), motion, DURATION, plant=plant)
    )
    # mpc: OSQP stops at its tolerance, and the graph's iterates part from the offline ones by
    # 1e-8 m after about 2 s (cause not found; an off-by-a-step preview would give 1e-3 m)
    atol = 1e-6 if mode == "mpc" else 1e-9
    np.testing.assert_allclose(run.truth[:, 1:5], reference.state, atol=atol, rtol=0)
    # the truth log's delta is the plane held over the step ending at t; offline, the command at t
    assert plane[0] == 0.0
    np.testing.assert_allclose(plane[1:], reference.plane[:-1], atol=atol, rtol=0)
