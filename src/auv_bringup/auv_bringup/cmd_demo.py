"""``auv demo`` (what ``make demo`` runs): the graph tracking a heaving cage, recorded, then the report.

1. ``auv launch --sim-time --duration 60 --mode smc --record OUT/bag`` with the cage heaving
   1 m at 8 s about 10 m and the vehicle starting at 10 m;
2. ``auv report OUT/bag -o OUT/report`` (figures + summary.json);
3. ``auv sim`` of the same scenario offline (OUT/offline), for comparison.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

HELP = "run the graph (SMC, 60 s sim time, heaving cage), record it, and write the report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="demo_out", help="output directory (replaced)")
    parser.add_argument("--mode", choices=["lq_servo", "smc"], default="smc")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated s")
    parser.add_argument("--amplitude", type=float, default=1.0, help="cage heave amplitude, m")
    parser.add_argument("--period", type=float, default=8.0, help="cage heave period, s")


def run(args: argparse.Namespace) -> int:
    auv = str(Path(sys.prefix) / "bin" / "auv")
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    bag = out / "bag"
    launch = [
        auv,
        "launch",
        "--sim-time",
        "--duration",
        str(args.duration),
        "--mode",
        args.mode,
        "--record",
        str(bag),
        "-p",
        "cage_target.motion:=sine",
        "-p",
        "cage_target.depth:=10.0",
        "-p",
        f"cage_target.heave_amplitude:={float(args.amplitude)}",
        "-p",
        f"cage_target.heave_period:={float(args.period)}",
        "-p",
        "auv_plant.initial_depth:=10.0",
        "-p",
        f"auv_plant.truth_log:={out / 'truth.csv'}",
    ]
    print("$ " + " ".join(launch), flush=True)
    code = subprocess.call(launch)
    if code != 0:
        print(f"auv demo: the graph run failed (exit {code})", file=sys.stderr)
        return code
    report = [auv, "report", str(bag), "-o", str(out / "report")]
    print("$ " + " ".join(report), flush=True)
    code = subprocess.call(report)
    if code != 0:
        return code
    offline = [
        auv,
        "sim",
        "--mode",
        args.mode,
        "--reference",
        f"sine:{args.amplitude}:{args.period}",
        "--duration",
        str(args.duration),
        "--out",
        str(out / "offline"),
    ]
    print("$ " + " ".join(offline), flush=True)
    code = subprocess.call(offline)
    print(
        f"\nauv demo: bag in {bag}, report (PNGs, summary.json) in {out / 'report'}, "
        f"offline simulation in {out / 'offline'}"
    )
    return code
