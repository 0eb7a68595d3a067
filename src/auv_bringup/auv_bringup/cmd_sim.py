"""``auv sim``: one offline closed-loop run, written as CSV and the paper's figures."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from auv_bringup.references import parse_reference
from auv_bringup.tools.figures import plot_paper_stack, plot_phase
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_ros.paths import config_file
from auv_sim.simulation import Scenario, simulate

HELP = "offline closed loop (same step code as the nodes): CSV + Figure 2/3 stack + Figure 4 phase plot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=["lq_servo", "smc", "mpc"], default="lq_servo")
    parser.add_argument(
        "--reference", default="step:10", help="step:DEPTH | sine:AMPLITUDE:PERIOD | sea_state:N"
    )
    parser.add_argument("--duration", type=float, default=60.0, help="s")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--vehicle", help="vehicle file (default config/vehicle.yaml)")
    parser.add_argument("--autopilot", help="design file (default config/autopilot.yaml)")
    parser.add_argument("--no-feedforward", action="store_true", help="the paper's laws exactly")
    parser.add_argument(
        "--plane-limit",
        type=float,
        help="rad, command limit, at most the vehicle file's (default: the vehicle file's)",
    )
    parser.add_argument(
        "--depth", type=float, default=10.0, help="cage mean depth for sine / sea_state, m"
    )
    parser.add_argument("--initial-depth", type=float, help="vehicle depth at t = 0, m")
    parser.add_argument(
        "--model", choices=["linear", "nonlinear"], default="linear", help="truth model"
    )
    parser.add_argument("--rate", type=float, default=100.0, help="step rate, Hz")
    parser.add_argument("--seed", type=int, default=0)


def write_csv(path: Path, result) -> None:
    """Columns t, q, theta, w, z, z_ref, delta (s, rad/s, rad, m/s, m, m, rad)."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "q", "theta", "w", "z", "z_ref", "delta"])
        for k in range(len(result.time)):
            q, theta, w, z = result.state[k]
            writer.writerow(
                [
                    f"{result.time[k]:.6f}",
                    repr(float(q)),
                    repr(float(theta)),
                    repr(float(w)),
                    repr(float(z)),
                    repr(float(result.reference[k])),
                    repr(float(result.plane[k])),
                ]
            )


def run(args: argparse.Namespace) -> int:
    model = load_vehicle(args.vehicle or config_file("vehicle.yaml"))
    settings = load_settings(args.autopilot or config_file("autopilot.yaml"))
    if args.plane_limit is not None and not 0 < args.plane_limit <= model.plane_limit:
        raise ValueError(
            f"--plane-limit {args.plane_limit} rad: must be > 0 and at most the vehicle file's "
            f"physical limit {model.plane_limit} rad ({model.source}); for a vehicle with larger "
            "planes, give --vehicle a file with a larger plane_limit"
        )
    settings = settings.with_changes(
        mode=args.mode, feedforward=not args.no_feedforward, plane_limit=args.plane_limit
    )
    motion, start_depth = parse_reference(args.reference, args.depth, args.seed)
    if args.initial_depth is not None:
        start_depth = args.initial_depth
    if args.rate <= 0 or args.duration <= 0:
        raise ValueError("--rate and --duration must be > 0")
    plant = PlantSettings(
        model_kind=args.model,
        step_ns=int(round(1e9 / args.rate)),
        initial_state=(0.0, 0.0, 0.0, start_depth),
    )
    result = simulate(Scenario(model, settings, motion, args.duration, plant=plant))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "sim.csv", result)
    s = result.state
    plot_paper_stack(
        result.time,
        s[:, 0],
        s[:, 1],
        s[:, 2],
        s[:, 3],
        result.reference,
        result.plane,
        out / "response.png",
        title=f"{args.mode}, reference {args.reference}",
    )
    plot_phase(
        result.time,
        result.depth_error,
        out / "phase.png",
        title=f"{args.mode}: error vs change of error",
    )
    err = result.depth_error
    print(f"wrote {out / 'sim.csv'}, {out / 'response.png'}, {out / 'phase.png'}")
    print(
        f"final depth error {err[-1]:+.4f} m, peak |error| {abs(err).max():.3f} m, "
        f"peak |plane| {abs(result.plane).max():.3f} rad"
    )
    return 0
