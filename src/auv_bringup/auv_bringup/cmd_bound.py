"""``auv bound``: the best RMS depth error any plane within the limits reaches on a cage.

``--reference sine:A:T``: the periodic bound (periodic steady state, one period; checked by the
frequency-domain form). ``--reference sea_state:N --seed S --duration D``: the oracle of that
irregular record, the full-knowledge constrained optimum over the whole record (RMS over
``--settle`` s to D; checked by the same QP without limits, whose exact inverse tracks to ~0).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from auv_bringup.references import parse_reference
from auv_controllers.bound import fourier_bound, periodic_bound, record_bound
from auv_dynamics.model import load_vehicle
from auv_ros.paths import config_file

HELP = "the physical bound of the depth error: sine:A:T (periodic) or sea_state:N (the oracle of the record)"
RECORD_STEP = 0.01
"""s, the sampling of the sea-state record handed to the oracle (the autopilot's step)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--reference", default="sine:2:8", help="sine:AMPLITUDE:PERIOD (m, s) or sea_state:N"
    )
    parser.add_argument(
        "--vehicle", help="vehicle file (default config/vehicle.yaml): the model and its limits"
    )
    parser.add_argument(
        "--knots",
        type=int,
        default=200,
        help="sine: plane knots per period (finer: closer to the infimum)",
    )
    parser.add_argument("--seed", type=int, default=0, help="sea_state: the record's seed")
    parser.add_argument(
        "--duration", type=float, default=600.0, help="sea_state: record length, s (default 600)"
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=30.0,
        help="sea_state: RMS from this time on, s (default 30, as the benchmarks score)",
    )
    parser.add_argument(
        "--knot-step",
        type=float,
        default=0.1,
        help="sea_state: plane knot spacing, s (default 0.1; finer: closer to the infimum)",
    )
    parser.add_argument("--depth", type=float, default=10.0, help="sea_state: cage mean depth, m")
    parser.add_argument("--json", action="store_true", help="one JSON object instead of a line")


def _sine(args: argparse.Namespace, parts: list[str], model, vehicle: str) -> dict:
    try:
        amplitude, period = float(parts[1]), float(parts[2])
    except ValueError:
        raise ValueError(
            f"--reference: amplitude and period must be numbers, got {args.reference!r}"
        ) from None
    if not (amplitude > 0 and period > 0):
        raise ValueError(f"--reference: amplitude and period must be > 0, got {args.reference!r}")
    if args.knots < 8:
        raise ValueError(f"--knots: must be >= 8, got {args.knots}")
    limit, rate = model.plane_limit, model.plane_rate_limit
    bound = periodic_bound(model, amplitude, period, limit, rate, knots=args.knots)
    check = fourier_bound(model, amplitude, period, limit, rate)
    return {
        "reference": args.reference,
        "vehicle_file": vehicle,
        "plane_limit_rad": limit,
        "plane_rate_limit_rad_s": rate,
        "exact_plane_rad": round(bound.exact_plane, 4),
        "bound_rms_m": round(bound.rms, 5),
        "fourier_check_rms_m": round(check.rms, 5),
        "converged": bound.converged and check.converged,
    }


def _sea(args: argparse.Namespace, model, vehicle: str) -> dict:
    if not (args.duration > 0 and np.isfinite(args.duration)):
        raise ValueError(f"--duration: must be > 0 s, got {args.duration}")
    if not (0 <= args.settle < args.duration):
        raise ValueError(
            f"--settle: must be in [0, duration={args.duration}) s, got {args.settle}"
        )
    if not (RECORD_STEP <= args.knot_step <= args.duration - args.settle):
        raise ValueError(
            f"--knot-step: must be in [{RECORD_STEP}, duration − settle] s, got {args.knot_step}"
        )
    motion, _ = parse_reference(args.reference, args.depth, args.seed)
    times = np.arange(int(round(args.duration / RECORD_STEP)) + 1) * RECORD_STEP
    depth = np.asarray(motion.sample(times).depth, float)
    limit, rate = model.plane_limit, model.plane_rate_limit
    window = (args.settle, float(times[-1]))
    oracle = record_bound(model, times, depth, limit, rate, window, args.knot_step)
    check = record_bound(model, times, depth, 1e3, 1e4, window, args.knot_step)
    scored = times >= args.settle
    return {
        "reference": args.reference,
        "seed": args.seed,
        "duration_s": float(times[-1]),
        "window_s": list(window),
        "vehicle_file": vehicle,
        "plane_limit_rad": limit,
        "plane_rate_limit_rad_s": rate,
        "cage_std_m": round(float(np.std(depth[scored])), 5),
        "oracle_rms_m": round(oracle.rms, 5),
        "oracle_peak_plane_rad": round(float(np.abs(oracle.plane).max()), 4),
        "unlimited_check_rms_m": round(check.rms, 6),
        "unlimited_peak_plane_rad": round(float(np.abs(check.plane).max()), 4),
        "converged": oracle.status == "solved" and check.status == "solved",
    }


def run(args: argparse.Namespace) -> int:
    parts = args.reference.split(":")
    vehicle = args.vehicle or str(config_file("vehicle.yaml"))
    if parts[0] == "sine" and len(parts) == 3:
        model = load_vehicle(vehicle)
        report = _sine(args, parts, model, vehicle)
        line = (
            f"{args.reference}: exact tracking needs {report['exact_plane_rad']:.3f} rad; bound "
            f"(|δ| ≤ {model.plane_limit:g} rad, |δ̇| ≤ {model.plane_rate_limit:g} rad/s) "
            f"{report['bound_rms_m']:.4f} m RMS (Fourier check {report['fourier_check_rms_m']:.4f} m)"
        )
    elif parts[0] == "sea_state" and len(parts) == 2:
        model = load_vehicle(vehicle)
        report = _sea(args, model, vehicle)
        line = (
            f"{args.reference} seed {args.seed}, {report['duration_s']:g} s (cage std "
            f"{report['cage_std_m']:.3f} m): oracle (|δ| ≤ {model.plane_limit:g} rad, |δ̇| ≤ "
            f"{model.plane_rate_limit:g} rad/s) {report['oracle_rms_m']:.4f} m RMS over "
            f"{args.settle:g}–{report['duration_s']:g} s (without limits "
            f"{report['unlimited_check_rms_m']:.2g} m, peak plane "
            f"{report['unlimited_peak_plane_rad']:.3f} rad)"
        )
    else:
        raise ValueError(
            f"--reference: expected sine:AMPLITUDE:PERIOD or sea_state:N, got {args.reference!r}"
        )
    print(json.dumps(report) if args.json else line)
    return 0
