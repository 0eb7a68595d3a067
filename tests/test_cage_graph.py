"""A foreign cage and a foreign vehicle in the graph: the autopilot node under lockstep sim
time between tests/foreign_cage_node.py (a cage the project did not write: 1 m / 9 s sine
about 10 m, stamped at measurement time, delivered late, with noise, depth only in one case)
and tests/foreign_vehicle.py (its own nonlinear model and integrator), which owns /clock and
steps once the autopilot has answered and the cage has sent what was due.

The figures are proved offline (``test_cage_predictor.py``: the same samples, the same
reference guard, the project's linear plant, RMS over 30-90 s); here the graph, with nothing
of the project but the autopilot, must land near the offline figure of the same 60 s run.
"""

from __future__ import annotations

import numpy as np
import pytest
from foreign_cage import ForeignSampler, SineHeave
from graphutil import rms_window, run_foreign_lockstep
from test_cage_predictor import closed_loop

GRAPH_GROUP = "graph_sim"
"""Every graph here runs in lockstep sim time (tests/conftest.py)."""
DURATION = 60.0
"""s: 30 s of capture, then 30 s compared with offline over the same window."""
CASES = {
    "2 Hz, 0.5 s late, 2 cm": (dict(rate_hz=2.0, latency=0.5, noise=0.02, seed=1), 0.02),
    "1 Hz, 1 s late, 5 cm, depth only": (
        dict(rate_hz=1.0, latency=1.0, noise=0.05, depth_only=True, seed=1),
        0.04,
    ),
}


def cage_args(
    rate_hz: float,
    latency: float = 0.0,
    noise: float = 0.0,
    depth_only: bool = False,
    seed: int = 1,
) -> list[str]:
    return [
        "--rate",
        str(rate_hz),
        "--latency",
        str(latency),
        "--noise",
        str(noise),
        "--seed",
        str(seed),
        "--period",
        "9",
        "--stop",
        f"{DURATION:g}",
        *(["--depth-only"] if depth_only else []),
    ]


@pytest.mark.parametrize(
    "case, mode",
    [("2 Hz, 0.5 s late, 2 cm", "lq_servo"), ("1 Hz, 1 s late, 5 cm, depth only", "smc")],
)
def test_the_graph_follows_a_foreign_cage_as_offline(processes, ros_env, tmp_path, case, mode):
    kwargs, target = CASES[case]
    log = tmp_path / "driver.csv"
    run_foreign_lockstep(
        processes,
        ros_env,
        ["--mode", mode],
        cage_args(**kwargs),
        ["--log", str(log), "--duration", f"{DURATION:g}", "--rate", "100"],
    )
    data = np.genfromtxt(log, delimiter=",", names=True)
    t, depth = data["stamp"] * 1e-9, data["z"]
    assert len(t) == int(DURATION * 100)
    assert np.all(np.isfinite(data["command"])) and np.abs(data["command"]).max() <= 0.4 + 1e-12
    graph = rms_window(t, depth - np.asarray(SineHeave()(t)[0]), 30.0, DURATION)
    heave = SineHeave()
    offline, _ = closed_loop(
        mode,
        heave,
        ForeignSampler(**kwargs).samples(heave, DURATION),
        duration=DURATION,
        window=(30.0, DURATION),
    )
    print(
        f"{case}, {mode}: graph (foreign vehicle) {graph:.4f} m, offline {offline:.4f} m (30-{DURATION:g} s; target {target} m over 30-90 s, offline)"
    )
    assert graph <= target  # already met offline over 30-90 s; this window is a part of it
    assert abs(graph - offline) <= 0.25 * offline + 0.002
