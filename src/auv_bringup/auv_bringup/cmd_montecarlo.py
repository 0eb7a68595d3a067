"""``auv montecarlo``: the command line of :mod:`auv_sim.montecarlo` (options, progress bar,
figures, summary.json and runs.npz)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import TextIO

import numpy as np
from tqdm import tqdm

from auv_bringup.references import parse_reference
from auv_bringup.sweep_report import plot_axis, sweep_table
from auv_bringup.tools.figures import _pyplot, _save
from auv_cage_target.motions import CageMotion, SineMotion, make_motion
from auv_controllers.design import required_planes
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_ros.paths import config_file
from auv_sim.cluster import open_client
from auv_sim.montecarlo import (
    AUTHORITY_MARGIN,
    DEFAULT_NOISE,
    DIVERGENCE_LIMIT,
    GROWTH_FACTOR,
    GROWTH_FLOOR,
    METRICS,
    MODES,
    Study,
    authority_split,
    corner_truths,
    default_workers,
    draw_truths,
    format_table,
    summarize,
)
from auv_sim.sweep import MOTION_AXES, load_sweep

HELP = "Monte-Carlo robustness study: N perturbed truths + sensor noise, batched; summary.json + figures"


# -- progress bar ---------------------------------------------------------------------
BAR_ROWS = 20
"""Screen rows told to tqdm (its own fallback); one bar uses the first."""


class ProgressBar:
    """``[#####.....]  50.0 %  lq_servo  1.2 s`` on a terminal (stderr), drawn by tqdm; silent otherwise.

    Parameters
    ----------
    label : str
        What runs, shown after the percentage.
    stream : file-like, optional
        Where to draw (default ``sys.stderr``).
    enabled : bool or None
        True: draw; False: never; None: only if ``stream`` is a terminal (``--progress auto``).
    width : int
        Characters of the bar between the brackets.
    """

    def __init__(
        self,
        label: str,
        stream: TextIO | None = None,
        enabled: bool | None = None,
        width: int = 30,
    ) -> None:
        # tqdm's disable=None is "disable unless the stream is a terminal". ncols and nrows
        # given: tqdm then never asks the terminal its size (a 0 x 0 pty made it draw nothing)
        # and never trims the line (40 columns hold percentage, spacing and elapsed time).
        self._bar = tqdm(
            total=1.0,
            desc=label,
            file=sys.stderr if stream is None else stream,
            disable=None if enabled is None else not enabled,
            ascii=".#",
            leave=True,
            bar_format="[{bar:%d}] {percentage:5.1f} %%  {desc}  {elapsed_s:6.1f} s" % width,
            ncols=width + len(label) + 40,
            nrows=BAR_ROWS,
        )

    def __call__(self, fraction: float) -> None:
        """Draw the bar at ``fraction`` (0..1) of the run; at 1 finish the line."""
        if self._bar.disable:
            return
        self._bar.n = fraction
        self._bar.refresh()  # every call draws: about 50 calls over a run
        if fraction >= 1.0:
            self._bar.close()


# -- figures --------------------------------------------------------------------------
def plot_distribution(results: dict[str, dict], path: Path, title: str) -> Path:
    """Histograms of RMS and peak depth error per mode, and the |e|(t) envelope (median, p95, max)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 10))
    bins = {}
    for name in ("rms_depth_error_m", "peak_depth_error_m"):  # common log bins for every mode
        values = np.concatenate([r["metrics"][name][~r["unstable"]] for r in results.values()])
        values = values[np.isfinite(values) & (values > 0)]
        low, high = (values.min(), values.max()) if values.size else (1e-3, 1.0)
        bins[name] = np.geomspace(low / 1.05, high * 1.05 if high > low else low * 2, 41)
    for i, (mode, result) in enumerate(results.items()):
        stable = ~result["unstable"]
        color = f"C{i}"
        for ax, name in zip(axes[:2], ("rms_depth_error_m", "peak_depth_error_m")):
            values = result["metrics"][name][stable]
            if values.size:
                ax.hist(
                    values,
                    bins=bins[name],
                    alpha=0.55,
                    color=color,
                    label=f"{mode} (median {np.median(values):.3g} m, p95 {np.percentile(values, 95):.3g} m)",
                )
            ax.set_xscale("log")
        env = result["envelope"][:, stable]
        if env.shape[1]:
            t = result["envelope_time"]
            median, p95 = np.percentile(env, [50, 95], axis=1)  # one partition for both
            axes[2].fill_between(
                t,
                median,
                p95,
                color=color,
                alpha=0.3,
                label=f"{mode}: median – p95",
            )
            axes[2].plot(t, env.max(axis=1), color=color, linewidth=0.8, label=f"{mode}: worst")
    unstable = ", ".join(f"{m}: {int(r['unstable'].sum())}" for m, r in results.items())
    axes[0].set_title(f"stable runs only (unstable runs: {unstable})", fontsize="small")
    axes[0].set_xlabel("RMS depth error after settling [m]")
    axes[1].set_xlabel("peak |depth error| after settling [m]")
    for ax in axes[:2]:
        ax.set_ylabel("runs")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("|z − z_ref| [m]")
    axes[2].set_yscale("log")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_noisy_run(result: dict, path: Path, title: str, plane_limit: float) -> Path:
    """Figure-5 style: one run with noise, true and measured depth against the reference, and δ."""
    plt = _pyplot()
    kept, t = result["kept"], result["time"]
    state, measured = kept["state"], kept["measured"]
    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(8, 10))
    labels = ("pitch rate q [deg/s]", "pitch θ [deg]", "heave w [m/s]")
    for ax, col, label, scale in zip(
        axes[:3], (0, 1, 2), labels, (np.degrees(1.0), np.degrees(1.0), 1.0)
    ):
        ax.plot(t, measured[:, col] * scale, color="0.7", linewidth=0.6, label="measured")
        ax.plot(t, state[:, col] * scale, color=f"C{col}", label="true")
        ax.set_ylabel(label)
    axes[3].plot(t, measured[:, 3], color="0.7", linewidth=0.6, label="measured z")
    axes[3].plot(t, state[:, 3], color="C3", label="true z")
    axes[3].plot(t, kept["reference"], "k--", label="reference")
    axes[3].set_ylabel("depth [m]")
    axes[3].invert_yaxis()
    axes[4].plot(t, np.degrees(kept["plane"]), color="C4")
    for sign in (-1, 1):
        axes[4].axhline(sign * np.degrees(plane_limit), color="gray", linestyle=":", linewidth=1)
    axes[4].set_ylabel("plane δ [deg]")
    axes[4].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    for ax in axes[:4]:
        ax.legend(loc="upper right", fontsize="x-small")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


# -- command line ---------------------------------------------------------------------
def parse_noise(text: str) -> tuple[float, float, float, float]:
    """``q,theta,w,z`` standard deviations (rad/s, rad, m/s, m), or ``0`` for no noise."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(
            f"--noise {text!r}: expected 4 numbers q,theta,w,z (rad/s, rad, m/s, m) or 0"
        ) from None
    if values == [0.0]:
        values = [0.0] * 4
    if len(values) != 4 or not all(np.isfinite(v) and v >= 0 for v in values):
        raise ValueError(
            f"--noise {text!r}: expected 4 finite values >= 0: q,theta,w,z (rad/s, rad, m/s, m) or 0"
        )
    return tuple(values)  # type: ignore[return-value]


def study_modes(choice: str) -> list[str]:
    """The laws of ``--mode``: ``both`` is the paper's two, ``all`` adds mpc."""
    if choice == "both":
        return list(MODES)
    return [*MODES, "mpc"] if choice == "all" else [choice]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=1000, help="number of runs N (default 1000)")
    parser.add_argument(
        "--mode",
        choices=["lq_servo", "smc", "mpc", "both", "all"],
        default="both",
        help="the law(s) studied: both = lq_servo and smc, all = lq_servo, smc and mpc",
    )
    parser.add_argument(
        "--draw",
        choices=["uniform", "corners"],
        default="uniform",
        help="uniform: N random truths; corners: every corner of the box, 2^10 = 1024 runs "
        "(--runs ignored)",
    )
    parser.add_argument(
        "--uncertainty",
        type=float,
        default=0.2,
        help="each hydrodynamic coefficient of MM and AA is multiplied by 1+U(-u,u) (default 0.2)",
    )
    parser.add_argument(
        "--input-uncertainty",
        type=float,
        help="the same for the plane derivative M_delta (default: --uncertainty)",
    )
    parser.add_argument(
        "--noise",
        default=",".join(repr(v) for v in DEFAULT_NOISE),
        help="sensor noise std q,theta,w,z in rad/s,rad,m/s,m, or 0 (default %(default)s)",
    )
    parser.add_argument(
        "--reference", default="sine:1:8", help="step:DEPTH | sine:AMPLITUDE:PERIOD | sea_state:N"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the draw, the noise and the sea state"
    )
    parser.add_argument("--duration", type=float, default=60.0, help="s (default 60)")
    parser.add_argument("--rate", type=float, default=100.0, help="step rate, Hz (default 100)")
    parser.add_argument(
        "--settle", type=float, default=10.0, help="s left out of the depth-error metrics"
    )
    parser.add_argument(
        "--model",
        choices=["linear", "nonlinear"],
        default="linear",
        help="truth: linear (exact ZOH) or nonlinear (eq. 11, 13, RK4)",
    )
    parser.add_argument("--depth", type=float, default=10.0, help="cage mean depth, m")
    parser.add_argument(
        "--divergence",
        type=float,
        default=DIVERGENCE_LIMIT,
        help="|depth error| (m) above which a run counts as unstable",
    )
    parser.add_argument("--vehicle", help="vehicle file (default config/vehicle.yaml)")
    parser.add_argument("--autopilot", help="design file (default config/autopilot.yaml)")
    parser.add_argument("--no-feedforward", action="store_true", help="the paper's laws exactly")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="summary.json and runs.npz only")
    parser.add_argument(
        "--workers",
        type=int,
        help="processes of the local Dask cluster (default: one per CPU from 200 runs on; "
        "1: no cluster; results are identical for any number)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run the batches on this running Dask scheduler's workers instead of a local "
        "cluster (identical results)",
    )
    _auto_choice(
        parser,
        "--engine",
        ("kernel", "numpy"),
        "kernel: the compiled step (auv_sim.kernel); numpy: the nodes' step code; auto "
        "(default): the kernel where it covers the settings (bit for bit the same result)",
    )
    parser.add_argument(
        "--sweep",
        metavar="SWEEP.yaml",
        help="cross product of the file's axes (sea state, wave heading, ship speed, draw, "
        "seed): one study per point, a summary table and one figure per axis (docs/robustness.md)",
    )
    _auto_choice(
        parser, "--progress", ("on", "off"), "progress bar on stderr (auto: when it is a terminal)"
    )


def _auto_choice(
    parser: argparse.ArgumentParser, flag: str, choices: tuple[str, ...], text: str
) -> None:
    """An option of ``choices`` or ``auto``, its default."""
    parser.add_argument(flag, choices=["auto", *choices], default="auto", help=text)


def build_study(
    args: argparse.Namespace, motion: CageMotion | None = None, start_depth: float = 0.0
) -> Study:
    """Validate the options and build the study (raises ValueError naming the option).

    ``motion`` (with the vehicle's ``start_depth``, m) replaces ``--reference`` (a sweep point).
    """
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if args.workers is not None and not 1 <= args.workers <= 64:
        raise ValueError(f"--workers must be in 1..64, got {args.workers}")
    for name in ("uncertainty", "input_uncertainty"):
        value = getattr(args, name)
        if value is not None and not (np.isfinite(value) and 0.0 <= value < 1.0):
            raise ValueError(
                f"--{name.replace('_', '-')} must be in [0, 1) (a fraction), got {value}"
            )
    if not (args.duration > 0 and np.isfinite(args.duration)):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if not (args.rate > 0 and np.isfinite(args.rate)):
        raise ValueError(f"--rate must be > 0 Hz, got {args.rate}")
    if not (0 <= args.settle < args.duration):
        raise ValueError(f"--settle must be in [0, duration={args.duration}) s, got {args.settle}")
    if not args.divergence > 0:
        raise ValueError(f"--divergence must be > 0 m, got {args.divergence}")
    noise = parse_noise(args.noise)
    model = load_vehicle(args.vehicle or config_file("vehicle.yaml"))
    settings = load_settings(args.autopilot or config_file("autopilot.yaml"))
    settings = settings.with_changes(feedforward=not args.no_feedforward)
    # offline there is no control deadline: an MPC solve cut by its wall-time limit would make
    # a run depend on the machine's load, and the study on its workers
    settings = settings.with_changes(mpc=dataclasses.replace(settings.mpc, time_limit=0.0))
    if motion is None:
        motion, start_depth = parse_reference(args.reference, args.depth, args.seed)
    plant = PlantSettings(
        model_kind=args.model,
        step_ns=int(round(1e9 / args.rate)),
        noise_std=noise,
        noise_seed=args.seed,
        initial_state=(0.0, 0.0, 0.0, start_depth),
    )
    if args.draw == "corners":
        draw = corner_truths(args.uncertainty, args.input_uncertainty)
        args.runs = len(draw.input_factors)
    else:
        draw = draw_truths(args.runs, args.uncertainty, args.seed, args.input_uncertainty)
    return Study(model, settings, motion, args.duration, plant, draw, args.settle, args.divergence)


def run_study(
    study: Study, modes: list[str], client, engine: str, progress: bool | None, label: str = ""
) -> tuple[dict, dict, dict, np.ndarray | None]:
    """Every mode of ``study`` and its paired nominal runs on ``client``: (results, nominals,
    tables, required plane of every truth on a sine cage, rad), the tables with the authority
    split on a sine cage."""
    results, tables, nominals = {}, {}, {}
    required = None
    runs = len(study.truths)
    for stage in study.stages(modes, engine):  # the kernel's modes run together
        bar = ProgressBar(f"{label}{' + '.join(stage)}, {runs} runs", enabled=progress)
        for mode, (result, nominal) in study.run_paired(
            stage, bar, client=client, engine=engine
        ).items():
            results[mode], nominals[mode] = result, nominal
            tables[mode] = summarize(result, nominal)
            for key in ("wall_time_s", "workers", "batches", "engine"):
                tables[mode][key] = result[key]
    if isinstance(study.motion, SineMotion):
        required = required_planes(study.truths, study.motion.amplitude, study.motion.period)
        limit = min(
            study.autopilot.plane_limit or study.design_model.plane_limit,
            study.design_model.plane_limit,
        )
        for mode in modes:
            authority_split(tables[mode], results[mode], nominals[mode], required, limit)
    return results, nominals, tables, required


def run(args: argparse.Namespace) -> int:
    if args.sweep:
        return run_sweep(args)
    study = build_study(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    modes = study_modes(args.mode)
    compiled = study.all_in_kernel(modes, args.engine)
    workers = default_workers(args.runs) if args.workers is None else args.workers
    enabled = None if args.progress == "auto" else args.progress == "on"
    with open_client(args.scheduler, workers, threads=compiled) as client:
        results, nominals, tables, required = run_study(study, modes, client, args.engine, enabled)
    summary = {
        "config": {
            "runs": args.runs,
            "draw": args.draw,
            "modes": modes,
            "uncertainty": args.uncertainty,
            "input_uncertainty": args.uncertainty
            if args.input_uncertainty is None
            else args.input_uncertainty,
            "noise_std": list(study.plant.noise_std),
            "reference": args.reference,
            "seed": args.seed,
            "duration_s": args.duration,
            "rate_hz": args.rate,
            "settle_s": args.settle,
            "model": args.model,
            "feedforward": not args.no_feedforward,
            "divergence_m": args.divergence,
            "growth_factor": GROWTH_FACTOR,
            "growth_floor_m": GROWTH_FLOOR,
        },
        "modes": tables,
    }
    if args.scheduler:
        summary["config"]["scheduler"] = args.scheduler
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    arrays = {"factors": study.draw.factors, "input_factors": study.draw.input_factors}
    for mode, result in results.items():
        for name in METRICS:
            arrays[f"{mode}.{name}"] = result["metrics"][name]
        arrays[f"{mode}.unstable"] = result["unstable"]
        arrays[f"{mode}.nominal_rms_depth_error_m"] = nominals[mode]["metrics"][
            "rms_depth_error_m"
        ]
    if required is not None:
        arrays["required_plane_rad"] = required
    np.savez_compressed(out / "runs.npz", **arrays)
    written = [out / "summary.json", out / "runs.npz"]
    if not args.no_figures:
        title = (
            f"{args.runs} runs, ±{100 * args.uncertainty:g} % coefficients, noise {args.noise}, "
            f"reference {args.reference}"
        )
        written.append(plot_distribution(results, out / "error_distribution.png", title))
        for mode, result in results.items():
            limit = study.autopilot.plane_limit or study.design_model.plane_limit
            written.append(
                plot_noisy_run(
                    result,
                    out / f"noisy_run_{mode}.png",
                    f"{mode}: run 0 with sensor noise {args.noise} (Figure 5 style)",
                    min(limit, study.design_model.plane_limit),
                )
            )
    print(format_table(tables))
    for mode in modes:
        if "authority" in tables[mode]:
            split = tables[mode]["authority"]
            labels = {
                "with_margin": f"needs ≤ {100 * AUTHORITY_MARGIN:.0f} % of the plane limit",
                "near_limit": "needs up to the limit",
                "short_of_authority": "needs more than the limit",
            }
            parts = []
            for name, label in labels.items():
                entry = split[name]
                worst = entry.get("rms_over_nominal_worst")
                parts.append(
                    f"{label}: {entry['runs']} runs"
                    + (
                        ""
                        if not entry["runs"]
                        else f" (worst {'∞' if worst is None else f'{worst:.3g}'}× nominal, "
                        f"{entry['beyond_2x']} beyond 2×)"
                    )
                )
            print(f"{mode}, by the plane the truth needs to follow the cage — " + "; ".join(parts))
    for stage in study.stages(modes, args.engine):
        print(
            f"{' + '.join(stage)} and the paired nominal runs: {args.runs} runs in "
            f"{tables[stage[0]]['wall_time_s']:.2f} s"
        )
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def sweep_motion(args: argparse.Namespace, point: dict, source: str) -> tuple[CageMotion, float]:
    """The cage of a sweep point (the sea-state motion of the cage node) and the start depth, m.

    Without a motion axis the point keeps ``--reference``.
    """
    seed = point.get("seed", args.seed)
    if not any(name in point for name in MOTION_AXES):
        return parse_reference(args.reference, args.depth, seed)
    params = {"motion": "sea_state", "depth": args.depth, "seed": seed}
    if "sea_state" not in point:
        kind, _, level = args.reference.partition(":")
        if kind != "sea_state":
            raise ValueError(
                f"{source}: axes without 'sea_state' need --reference sea_state:N, "
                f"got --reference {args.reference!r}"
            )
        params["sea_state"] = int(level)
    params.update({name: point[name] for name in MOTION_AXES if name in point})
    motion = make_motion(params, source)
    return motion, float(motion.sample(0.0).depth)


def run_sweep(args: argparse.Namespace) -> int:
    """``--sweep``: a study per point of the cross product; sweep.json, sweep.md, a figure per axis."""
    sweep = load_sweep(args.sweep)
    points = sweep.points()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    modes = study_modes(args.mode)
    enabled = None if args.progress == "auto" else args.progress == "on"
    studies = []
    for point in points:
        options = argparse.Namespace(**vars(args))
        options.seed = point.get("seed", args.seed)
        options.draw = point.get("draw", args.draw)
        motion, start_depth = sweep_motion(options, point, sweep.source)
        studies.append(build_study(options, motion, start_depth))
    largest = max(len(study.truths) for study in studies)
    compiled = all(study.all_in_kernel(modes, args.engine) for study in studies)
    workers = default_workers(largest) if args.workers is None else args.workers
    rows = []
    with open_client(args.scheduler, workers, threads=compiled) as client:
        for i, (point, study) in enumerate(zip(points, studies)):
            label = ", ".join(f"{k} {v}" for k, v in point.items()) + ": "
            _, _, tables, _ = run_study(study, modes, client, args.engine, enabled, label)
            rows.append({"point": point, "runs": len(study.truths), "modes": tables})
            print(f"point {i + 1}/{len(points)} ({label[:-2]}) done", file=sys.stderr)
    axes = list(sweep.axes)
    summary = {
        "config": {
            "sweep": sweep.source,
            "axes": {name: list(values) for name, values in sweep.axes.items()},
            "modes": modes,
            "runs": args.runs,
            "uncertainty": args.uncertainty,
            "noise_std": list(studies[0].plant.noise_std),
            "duration_s": args.duration,
            "rate_hz": args.rate,
            "settle_s": args.settle,
            "model": args.model,
            "depth_m": args.depth,
        },
        "points": rows,
    }
    (out / "sweep.json").write_text(json.dumps(summary, indent=2) + "\n")
    table = sweep_table(axes, rows)
    (out / "sweep.md").write_text(table + "\n")
    written = [out / "sweep.json", out / "sweep.md"]
    if not args.no_figures:
        written += [plot_axis(a, rows, modes, out / f"sweep_{a}.png") for a in axes]
    print(table)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
