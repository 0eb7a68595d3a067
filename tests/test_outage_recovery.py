"""Recovery from a 1 s odometry outage with the default design (w not measured), offline.

The node's sequence, replayed on the core: tracking; no odometry for 1 s (the command held
for input_timeout 0.5 s, then the failsafe's nose-up −0.2 rad, the plant's rate limit
between); odometry back, ``reset(plane=last command, keep_estimate=True)`` and capture. The
estimator predicts over the gap with the plane it was given instead of re-initializing the
unmeasured heave rate as ż = 0; the expectation it is judged by is the second method, the
re-initialized estimator on the same outage.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
DEFAULT = load_settings(CONFIG_DIR / "autopilot.yaml")
STEP_NS = 10_000_000


def outage_run(
    mode: str,
    keep_estimate: bool,
    outage_start: float = 30.0,
    outage: float = 1.0,
    duration: float = 70.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(time s, depth error m) of one run with an outage of ``outage`` s."""
    motion = SineMotion(10.0, 1.0, 8.0)
    plant = Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
    autopilot = DepthAutopilot(MODEL, DEFAULT.with_changes(mode=mode))
    n = int(round(duration / 0.01)) + 1
    errors = np.empty(n)
    command, out_from, back_at = 0.0, int(outage_start * 100), int((outage_start + outage) * 100)
    for k in range(n):
        t_ns = k * STEP_NS
        cage = motion.sample(t_ns * 1e-9)
        errors[k] = plant.depth - float(cage.depth)
        if out_from <= k < back_at:
            if k >= out_from + 50:  # input_timeout 0.5 s: the failsafe's surface plane
                command = -0.2
        else:
            if k == back_at:
                autopilot.reset(plane=command, keep_estimate=keep_estimate)
            autopilot.update_reference(t_ns, cage.depth, cage.heave_rate, received_ns=t_ns)
            command = float(autopilot.compute(t_ns, plant.measure()).plane)
        plant.step(command)
    return np.arange(n) * 0.01, errors


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_an_outage_is_recovered_without_relearning_the_heave_rate(mode):
    t, kept = outage_run(mode, keep_estimate=True)
    _, reset = outage_run(mode, keep_estimate=False)
    after = t >= 31.0
    worst_kept, worst_reset = np.abs(kept[after]).max(), np.abs(reset[after]).max()
    settled = t >= 60.0
    print(
        f"{mode}: largest error after the outage {worst_kept:.3f} m (re-initialized: {worst_reset:.3f} m); "
        f"RMS 60-70 s {np.sqrt(np.mean(kept[settled] ** 2)):.4f} m"
    )
    assert (
        worst_kept < 0.6 * worst_reset
    )  # 0.70 against 1.30 m (the capture starts where the vehicle is)
    assert np.sqrt(np.mean(kept[settled] ** 2)) < 0.01
