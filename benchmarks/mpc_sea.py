"""``make bench`` section ``mpc_sea``: mode mpc under irregular seas beside the oracle, and in the ±20 % corners.

* ``sea``: sea states 3, 4 and 5, seeds 0–2, each with the project's own cage (100 Hz, on time)
  and a foreign cage (2 Hz samples delivered 0.5 s late, fed to the cage predictor as the
  node receives them: tests/test_cage_predictor.py's closed loop, as in benchmarks/cage_table.py).
  RMS depth error over 30 s – end against the true cage, for ``mpc`` and the LQ servo with
  feedforward (the default design, config/autopilot.yaml), beside the oracle of the same record
  (:func:`auv_controllers.bound.record_bound`: the full-knowledge constrained optimum on the
  linear model, same window). Targets (issue 18): MPC ≤ 1.3 × oracle and < LQ; where the
  oracle is ~0 (within authority) ≤ 5 mm (:data:`FEASIBLE_FLOOR`) instead of the ratio.
* ``corners``: the 2 m / 8 s and 1 m / 8 s heaves with the truth's hydrodynamic entries all ×0.8
  or all ×1.2 and its plane derivatives ×0.8 or ×1.2 (the four "uniform" corners of the
  robustness study's box, the extremes of ``auv montecarlo --draw corners``) and nominal, for
  ``lq_servo``, ``smc`` and ``mpc`` (:func:`auv_sim.simulation.simulate`, linear plant, own cage).

The MPC runs without its solve time limit (``mpc.time_limit: 0``), so that the figures do not
depend on the machine's load (the solve times are the ``mpc`` section's).

    python benchmarks/mpc_sea.py [--duration 600] [--seeds 0 1 2] [--states 3 4 5] [--out FILE]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from foreign_cage import ForeignSampler, RecordedHeave  # noqa: E402
from test_cage_predictor import DESIGN, closed_loop  # noqa: E402

from auv_bringup.references import parse_reference  # noqa: E402
from auv_cage_target.motions import SineMotion  # noqa: E402
from auv_controllers.bound import periodic_bound, record_bound  # noqa: E402
from auv_controllers.mpc import MpcSettings  # noqa: E402
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle  # noqa: E402
from auv_dynamics.plant import PlantSettings  # noqa: E402
from auv_sim.montecarlo import corner_truths  # noqa: E402
from auv_sim.simulation import Scenario, simulate  # noqa: E402

FEASIBLE_FLOOR = 0.005
"""m: where the oracle is below this (the record is within the plane's authority, the oracle
~0) the ratio has no meaning; the issue's feasible row's target (≤ 5 mm) applies instead."""
ORACLE_ZERO = 1e-4
"""m: an oracle below this is the oracle QP's own floor (a few µm): the record is within the
plane's authority and MPC / oracle is not reported."""
SETTLE = 30.0
"""s, the start of the scored window (the capture and the predictor's first fit are over)."""
SOURCES = {
    "own": ForeignSampler(100.0),
    "foreign_2hz_0.5s": ForeignSampler(2.0, latency=0.5),
}
CORNERS = {  # name: (hydrodynamic factor, plane-derivative factor)
    "nominal": (1.0, 1.0),
    "hydro x0.8, plane x0.8": (0.8, 0.8),
    "hydro x0.8, plane x1.2": (0.8, 1.2),
    "hydro x1.2, plane x0.8": (1.2, 0.8),
    "hydro x1.2, plane x1.2": (1.2, 1.2),
}
CORNER_HEAVES = ((2.0, 8.0), (1.0, 8.0))


def design():
    """The default design, no solve time limit."""
    return DESIGN.with_changes(mpc=MpcSettings(time_limit=0.0))


def sea(duration: float, states=(3, 4, 5), seeds=(0, 1, 2), sources=tuple(SOURCES)) -> dict:
    """The ``sea`` rows (see the module docstring) and a summary of the targets."""
    model = load_vehicle(REPO / "src" / "auv_bringup" / "config" / "vehicle.yaml")
    settings = design()
    rows = []
    for state in states:
        for seed in seeds:
            motion, _ = parse_reference(f"sea_state:{state}", seed=seed)
            heave = RecordedHeave(motion, duration + 5)
            selected = heave.t <= duration + 1e-9
            start = time.process_time()
            oracle = record_bound(
                model,
                heave.t[selected],
                heave.z[selected],
                model.plane_limit,
                model.plane_rate_limit,
                window=(SETTLE, duration),
            )
            oracle_cpu = time.process_time() - start
            cage_std = float(np.std(heave.z[selected & (heave.t >= SETTLE)]))
            for source in sources:
                samples = SOURCES[source].samples(heave, duration + 5)
                row = {
                    "sea_state": state,
                    "seed": seed,
                    "source": source,
                    "cage_std_m": round(cage_std, 4),
                    "oracle_m": round(oracle.rms, 7),
                    "oracle_status": oracle.status,
                    "oracle_cpu_s": round(oracle_cpu, 2),
                }
                for mode in ("mpc", "lq_servo"):
                    start = time.process_time()
                    rms, autopilot = closed_loop(
                        mode, heave, samples, settings, duration, (SETTLE, duration)
                    )
                    row[f"{mode}_m"] = round(rms, 7)
                    row[f"{mode}_cpu_s"] = round(time.process_time() - start, 1)
                    if mode == "mpc":
                        figures = autopilot.mpc_figures()
                        row["mpc_fallback_plan"] = figures["mpc_fallback_plan"]
                        row["mpc_fallback_lq"] = figures["mpc_fallback_lq"]
                rows.append(row)
                print(row, file=sys.stderr, flush=True)
    return {"duration_s": duration, "window_s": [SETTLE, duration], **summary(rows)}


def summary(rows: list[dict]) -> dict:
    """The rows with their ratios (MPC / oracle only where the oracle is above
    :data:`ORACLE_ZERO`), the worst ratio and whether every row meets issue 18's targets."""
    for row in rows:
        oracle = row["oracle_m"]
        row["mpc_vs_oracle"] = round(row["mpc_m"] / oracle, 3) if oracle > ORACLE_ZERO else None
        row["mpc_vs_lq"] = round(row["mpc_m"] / row["lq_servo_m"], 3)
    ratios = [r["mpc_vs_oracle"] for r in rows if r["mpc_vs_oracle"] is not None]
    return {
        "rows": rows,
        "worst_mpc_vs_oracle": max(ratios) if ratios else None,
        "all_within_1.3x_oracle_or_floor": all(
            r["mpc_m"] <= max(1.3 * r["oracle_m"], FEASIBLE_FLOOR) for r in rows
        ),
        "all_better_than_lq": all(r["mpc_m"] < r["lq_servo_m"] for r in rows),
    }


def corners(duration: float) -> dict:
    """The ``corners`` rows: RMS over 30 s – end per heave, corner and mode, beside the bound."""
    model = load_vehicle(REPO / "src" / "auv_bringup" / "config" / "vehicle.yaml")
    settings = design()
    rows = []
    for amplitude, period in CORNER_HEAVES:
        for name, (hydro, plane) in CORNERS.items():
            truth = model.scaled(np.full(len(HYDRODYNAMIC_ENTRIES), hydro), plane)
            bound = periodic_bound(
                truth, amplitude, period, model.plane_limit, model.plane_rate_limit, knots=100
            )
            row = {
                "heave": f"{amplitude:g} m / {period:g} s",
                "corner": name,
                "truth_bound_m": round(bound.rms, 4),
            }
            for mode in ("lq_servo", "smc", "mpc"):
                result = simulate(
                    Scenario(
                        model,
                        settings.with_changes(mode=mode),
                        SineMotion(10.0, amplitude, period),
                        duration,
                        plant=PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)),
                        truth=truth,
                    )
                )
                scored = result.time >= SETTLE
                error = result.depth_error[scored]
                row[f"{mode}_m"] = round(float(np.sqrt(np.mean(error**2))), 4)
                row[f"{mode}_peak_m"] = round(float(np.abs(error).max()), 4)
            rows.append(row)
            print(row, file=sys.stderr, flush=True)
    return {"duration_s": duration, "window_s": [SETTLE, duration], "rows": rows}


def box_corners(duration: float, heaves=CORNER_HEAVES, every: int = 16, worst: int = 8) -> dict:
    """Every corner of the ±20 % box (``auv montecarlo --draw corners``: 1024 sign sets) for
    ``lq_servo`` and ``smc`` (one batch each); ``mpc`` on every ``every``-th corner plus the
    ``worst`` of each of the other two (its QP is per vehicle: the whole box is ~25 min CPU).
    RMS over 30 s – end; a run is unstable past 5 m or non-finite."""
    model = load_vehicle(REPO / "src" / "auv_bringup" / "config" / "vehicle.yaml")
    settings = design()
    draw = corner_truths(0.2)
    truths = draw.truths(model)
    out = {}
    for amplitude, period in heaves:
        motion = SineMotion(10.0, amplitude, period)

        def batch(mode: str, index: np.ndarray) -> np.ndarray:
            result = simulate(
                Scenario(
                    model,
                    settings.with_changes(mode=mode),
                    motion,
                    duration,
                    plant=PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)),
                    truth=[truths[i] for i in index],
                )
            )
            error = result.depth_error[result.time >= SETTLE]
            with np.errstate(invalid="ignore", over="ignore"):
                rms = np.sqrt(np.mean(error**2, axis=0))
            return np.where(np.isfinite(rms), rms, np.inf)

        everything = np.arange(len(truths))
        rms = {mode: batch(mode, everything) for mode in ("lq_servo", "smc")}
        chosen = set(everything[::every].tolist())
        for mode in ("lq_servo", "smc"):
            chosen |= set(np.argsort(rms[mode])[-worst:].tolist())
        subset = np.array(sorted(chosen))
        start = time.process_time()
        rms_mpc = batch("mpc", subset)
        cpu = time.process_time() - start

        def summary(values: np.ndarray) -> dict:
            return {
                "median_m": round(float(np.median(values)), 4),
                "max_m": round(float(np.max(values)), 4),
                "unstable": int(np.sum(values > 5.0)),
            }

        out[f"{amplitude:g} m / {period:g} s"] = {
            "corners": len(truths),
            "all_corners": {mode: summary(rms[mode]) for mode in rms},
            "mpc_subset": subset.tolist(),
            "mpc_cpu_s": round(cpu, 1),
            "subset": {
                "lq_servo": summary(rms["lq_servo"][subset]),
                "smc": summary(rms["smc"][subset]),
                "mpc": summary(rms_mpc),
            },
            "mpc_worst_corner": int(subset[np.argmax(rms_mpc)]),
            "mpc_over_lq_max": round(float(np.max(rms_mpc / rms["lq_servo"][subset])), 3),
            "per_corner": {
                int(i): {
                    "factors": [round(float(f), 2) for f in draw.factors[i]],
                    "plane_factor": round(float(draw.input_factors[i]), 2),
                    "lq_servo_m": round(float(rms["lq_servo"][i]), 4),
                    "smc_m": round(float(rms["smc"][i]), 4),
                    "mpc_m": round(float(m), 4),
                }
                for i, m in zip(subset, rms_mpc)
            },
        }
        print(
            {k: v for k, v in out[f"{amplitude:g} m / {period:g} s"].items() if k != "per_corner"},
            file=sys.stderr,
            flush=True,
        )
    return {"duration_s": duration, "window_s": [SETTLE, duration], "heaves": out}


def bench_mpc_sea(quick: bool) -> dict:
    """The ``mpc_sea`` section of results.json (quick: one 60 s record, the corners for 60 s)."""
    if quick:
        return {
            "sea": sea(60.0, states=(4,), seeds=(0,), sources=("own",)),
            "corners": corners(40.0),
        }
    return {"sea": sea(600.0), "corners": corners(90.0), "box": box_corners(60.0)}


def markdown_rows(results: dict) -> list[str]:
    """Rows of the bench table for the ``mpc_sea`` section."""
    lines = []
    window = results["sea"]["window_s"]
    for r in results["sea"]["rows"]:
        ratio = f"{r['mpc_vs_oracle']}× " if r["oracle_m"] >= FEASIBLE_FLOOR else ""
        lines.append(
            f"| MPC sea state {r['sea_state']} seed {r['seed']}, {r['source']} cage, RMS "
            f"{window[0]:g}–{window[1]:g} s | {r['mpc_m']:.4f} m ({ratio}oracle "
            f"{r['oracle_m']:.4f} m; LQ {r['lq_servo_m']:.4f} m) | ≤ 1.3 × oracle (≤ 5 mm "
            f"where it is ~0), < LQ |"
        )
    for r in results["corners"]["rows"]:
        lines.append(
            f"| corner {r['heave']}, {r['corner']} | MPC {r['mpc_m']:.4f} m, LQ "
            f"{r['lq_servo_m']:.4f} m, SMC {r['smc_m']:.4f} m (bound {r['truth_bound_m']:.4f} m) "
            f"| stable |"
        )
    for heave, b in results.get("box", {}).get("heaves", {}).items():
        sub = b["subset"]
        lines.append(
            f"| ±20 % box {heave}, {len(b['mpc_subset'])} of {b['corners']} corners, worst RMS | "
            f"MPC {sub['mpc']['max_m']:.4f} m, LQ {sub['lq_servo']['max_m']:.4f} m, SMC "
            f"{sub['smc']['max_m']:.4f} m (all corners: LQ {b['all_corners']['lq_servo']['max_m']:.4f},"
            f" SMC {b['all_corners']['smc']['max_m']:.4f} m); unstable MPC {sub['mpc']['unstable']} "
            f"| stable in all |"
        )
    return lines


if __name__ == "__main__":
    import argparse
    import json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="s per sea-state record")
    parser.add_argument("--states", type=int, nargs="+", default=[3, 4, 5])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--sources", nargs="+", default=list(SOURCES), choices=list(SOURCES))
    parser.add_argument("--corners", type=float, default=90.0, help="s per corner run (0: skip)")
    parser.add_argument("--box", type=float, default=60.0, help="s per box-corner run (0: skip)")
    parser.add_argument("--skip-sea", action="store_true")
    parser.add_argument("--out", help="JSON file (default: stdout)")
    args = parser.parse_args()
    out: dict = {}
    if not args.skip_sea:
        out["sea"] = sea(args.duration, tuple(args.states), tuple(args.seeds), tuple(args.sources))
    if args.corners > 0:
        out["corners"] = corners(args.corners)
    if args.box > 0:
        out["box"] = box_corners(args.box)
    text = json.dumps(out, indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)
