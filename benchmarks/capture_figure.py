"""The capture go/no-go figure of docs/vehicle.md: a recovery run, offline (no ROS).

The shipped design on the nonlinear vehicle with sensor noise, engaged 0.5 m above a 1 m / 8 s
cage (feasible: GO comes and stays) and a 2 m / 8 s cage (beyond the planes: never GO). Three
panels per case: depth error with the ±``capture_tolerance`` band, plane angle with its limits,
and the go/no-go (``auv_controllers.capture.capture_series``, the node's criterion).

    .venv/bin/python benchmarks/capture_figure.py [--out docs/capture_recovery.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from auv_cage_target.motions import SineMotion  # noqa: E402
from auv_controllers.capture import CaptureCriterion, capture_series  # noqa: E402
from auv_controllers.settings import load_settings  # noqa: E402
from auv_dynamics.model import load_vehicle  # noqa: E402
from auv_dynamics.plant import PlantSettings  # noqa: E402
from auv_dynamics.states import State  # noqa: E402
from auv_ros.paths import default_config_dir  # noqa: E402
from auv_sim.simulation import Scenario, simulate  # noqa: E402

DURATION = 60.0
"""s: the length of each run."""


def recovery_run(amplitude: float, mode: str = "lq_servo") -> dict[str, np.ndarray]:
    """Time, depth error, plane and go/no-go of one engagement 0.5 m above the cage."""
    config = default_config_dir()
    model = load_vehicle(config / "vehicle.yaml")
    profile = load_settings(config / "autopilot.yaml").with_changes(mode=mode)
    plant = PlantSettings(
        model_kind="nonlinear",
        noise_std=(0.002, 0.002, 0.02, 0.02),
        initial_state=(0.0, 0.0, 0.0, 9.5),
    )
    motion = SineMotion(10.0, amplitude, 8.0)
    result = simulate(Scenario(model, profile, motion, DURATION, plant=plant))
    cage = motion.sample(result.time)
    error = result.state[:, State.Z] - cage.depth
    rate_error = result.state @ model.A[State.Z] - cage.heave_rate
    go = capture_series(
        CaptureCriterion(), result.time, error, rate_error, result.plane, model.plane_limit
    )
    return {
        "time": result.time,
        "error": error,
        "plane": result.plane,
        "go": go,
        "limit": np.full(1, model.plane_limit),
    }


def draw(out: Path) -> dict[str, float | None]:
    """Draw both cases into ``out``; return the first GO time of each (None: never)."""
    tolerance = CaptureCriterion().tolerance
    cases = {"1 m / 8 s cage": recovery_run(1.0), "2 m / 8 s cage": recovery_run(2.0)}
    fig, axes = plt.subplots(3, 2, sharex=True, figsize=(11, 7), height_ratios=(3, 3, 1))
    first: dict[str, float | None] = {}
    for column, (title, run) in enumerate(cases.items()):
        t, go, limit = run["time"], run["go"], float(run["limit"][0])
        first[title] = float(t[np.argmax(go)]) if go.any() else None
        ax = axes[0, column]
        ax.plot(t, run["error"], lw=0.8, label="depth − cage depth")
        ax.axhspan(-tolerance, tolerance, color="tab:green", alpha=0.15, label="± tolerance")
        ax.set_ylim(-0.6, 0.6)
        ax.set_ylabel("depth error [m]")
        ax.set_title(
            f"{title}: GO from {first[title]:.1f} s" if first[title] else f"{title}: never GO"
        )
        ax.legend(loc="lower right", fontsize=8)
        ax = axes[1, column]
        ax.plot(t, run["plane"], lw=0.8, color="tab:orange")
        for bound in (-limit, limit):
            ax.axhline(bound, color="k", ls="--", lw=0.8)
        ax.set_ylabel("plane δ [rad]")
        ax = axes[2, column]
        ax.fill_between(t, 0, 1, where=go, color="tab:green", step="post", label="GO")
        ax.fill_between(t, 0, 1, where=~go, color="tab:red", alpha=0.5, step="post", label="NO-GO")
        ax.set_yticks([])
        ax.set_xlabel("time since engagement [s]")
        ax.legend(loc="upper right", fontsize=8, ncols=2)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/capture_recovery.png"))
    first = draw(parser.parse_args().out)
    for title, when in first.items():
        print(f"{title}: " + (f"GO from {when:.2f} s" if when is not None else "never GO"))


if __name__ == "__main__":
    main()
