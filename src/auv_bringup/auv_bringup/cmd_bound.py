"""``auv bound``: the best RMS depth error any plane within the limits reaches on a periodic cage."""

from __future__ import annotations

import argparse
import json

from auv_controllers.bound import fourier_bound, periodic_bound
from auv_dynamics.model import load_vehicle
from auv_ros.paths import config_file

HELP = "the physical bound of the depth error on a periodic cage (issue 18's table; --reference sine:A:T)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--reference", default="sine:2:8", help="sine:AMPLITUDE:PERIOD (m, s)")
    parser.add_argument(
        "--vehicle", help="vehicle file (default config/vehicle.yaml): the model and its limits"
    )
    parser.add_argument(
        "--knots",
        type=int,
        default=200,
        help="plane knots per period (finer: closer to the infimum)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object instead of a line")


def run(args: argparse.Namespace) -> int:
    parts = args.reference.split(":")
    if parts[0] != "sine" or len(parts) != 3:
        raise ValueError(
            f"--reference: expected sine:AMPLITUDE:PERIOD, got {args.reference!r} "
            "(the sea-state oracle is not built yet)"
        )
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
    vehicle = args.vehicle or str(config_file("vehicle.yaml"))
    model = load_vehicle(vehicle)
    limit, rate = model.plane_limit, model.plane_rate_limit
    bound = periodic_bound(model, amplitude, period, limit, rate, knots=args.knots)
    check = fourier_bound(model, amplitude, period, limit, rate)
    report = {
        "reference": args.reference,
        "vehicle_file": vehicle,
        "plane_limit_rad": limit,
        "plane_rate_limit_rad_s": rate,
        "exact_plane_rad": round(bound.exact_plane, 4),
        "bound_rms_m": round(bound.rms, 5),
        "fourier_check_rms_m": round(check.rms, 5),
        "converged": bound.converged and check.converged,
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"{args.reference}: exact tracking needs {bound.exact_plane:.3f} rad; bound (|δ| ≤ {limit:g} rad, "
            f"|δ̇| ≤ {rate:g} rad/s) {bound.rms:.4f} m RMS (Fourier check {check.rms:.4f} m)"
        )
    return 0
