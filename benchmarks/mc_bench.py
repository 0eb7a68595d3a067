"""Monte-Carlo benchmarks of `make bench` (sections ``mc`` and ``scaling`` of run.py), issue 21.

Every target is a ratio measured in the same run, on the same machine:

* **step kernel**: runs/s of the compiled kernel (:mod:`auv_sim.kernel` in one process: plant
  and autopilot built, noise drawn, the step loop, metrics, all inside the timing) over runs/s
  of a per-run Python loop of ``control.forced_response`` on the same closed loop (the LTI
  truth + LQ servo, noise and reference as inputs; no limits, no feedforward: it simulates
  less). Target ≥ 100×. Both are handed the cage reference: the baseline its samples, the
  kernel the autopilot's cage estimate of them, one per study. The whole study with that
  estimate inside the clock (``Study.run_mode``) is reported beside it.
* **whole command**: ``auv montecarlo --runs 20000`` at 60 s, 100 Hz, the paper's design
  (the closed loop of the baseline), as a subprocess: start-up, both modes with their paired
  nominal runs, summary and figures, its wall time / 20 000 against the baseline's time per
  run. Target ≥ 80×. A run of the command is four closed loops (:data:`COMMAND_LOOPS`), the
  baseline's one: the ratio per closed loop is reported beside it. Timed in
  :data:`COMMAND_ROUNDS` rounds, each of the baseline, the command (all in the kernel: an
  in-process cluster of 2 threads) and the command with ``--workers 1`` (one thread).
* **cost growth** (``scaling``): wall time of one study (LQ servo, kernel) against N and
  against the horizon, in one process and on a 2-worker Dask cluster (``dask scheduler`` and
  two ``dask worker`` processes on 127.0.0.1, started here; the time counts submission,
  transfer and merge, not the cluster's start-up): ``benchmarks/mc_growth.png``.
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import control
import numpy as np
from distributed import Client
from scipy.integrate import solve_ivp

from auv_bringup.references import parse_reference
from auv_bringup.tools.figures import _pyplot, _save
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.design import design_lq
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_sim.cluster import open_client, process_cluster
from auv_sim.kernel_loops import run_loops
from auv_sim.montecarlo import DEFAULT_NOISE, MetricsRecorder, Study, draw_truths

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
CONFIG = REPO / "src" / "auv_bringup" / "config"
COMMAND_RUNS = 20000
COMMAND_ROUNDS = 3
"""Interleaved rounds of the whole command (each about 35 s: baseline, default, one process)."""
COMMAND_LOOPS = 4
"""Closed loops per run of the default ``auv montecarlo``: lq_servo and smc, each with its
paired nominal run (the design model as truth, the run's own noise)."""
GROWTH_SIZES = (10, 100, 1000, 10000, 100000)
"""N of the growth figure; 100 000 runs of 60 s take about a minute on one core here."""
GROWTH_HORIZONS = (15.0, 30.0, 60.0, 120.0)


def _study(runs: int, duration: float, rate: float = 100.0, seed: int = 0):
    model = load_vehicle(CONFIG / "vehicle.yaml")
    settings = load_settings(CONFIG / "autopilot_paper.yaml")
    motion, z0 = parse_reference("sine:1:8", 10.0, seed)
    plant = PlantSettings(
        step_ns=int(round(1e9 / rate)),
        noise_std=DEFAULT_NOISE,
        noise_seed=seed,
        initial_state=(0.0, 0.0, 0.0, z0),
    )
    return Study(model, settings, motion, duration, plant, draw_truths(runs, 0.2, seed))


def time_batch(
    runs: int, duration: float, engine: str = "kernel", repeat: int = 2, client=None
) -> dict:
    """Best-of-``repeat`` wall time of one LQ-servo study (plant, autopilot built inside it)."""
    study = _study(runs, duration)
    best, cpu, result = np.inf, np.inf, {}
    for _ in range(repeat):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result = study.run_mode("lq_servo", keep_run=None, client=client, engine=engine)
        wall, cpu_used = time.perf_counter() - wall0, time.process_time() - cpu0
        if wall < best:
            best, cpu = wall, cpu_used
    return {
        "runs": runs,
        "duration_s": duration,
        "engine": result["engine"],
        "workers": result["workers"],
        "batches": result["batches"],
        "wall_s": best,
        "cpu_s": cpu,
        "runs_per_s": runs / best,
    }


def time_step_kernel(runs: int, duration: float, repeat: int = 3) -> dict:
    """Best-of-``repeat`` wall time of the step kernel on one LQ-servo batch, the cage reference
    given as the baseline is given it: what ``Study.run_mode`` does in a batch (plant and
    autopilot built, noise drawn, stepped, metrics reduced) without the study's one cage
    estimate (:meth:`Study.references`, computed before the clock starts)."""
    study = _study(runs, duration)
    scenario = study.scenario("lq_servo")
    references = study.references("lq_servo")
    best, result = np.inf, {}
    for _ in range(repeat):
        start = time.perf_counter()
        plant = Plant(study.truths, scenario.plant)
        autopilot = DepthAutopilot(study.design_model, scenario.autopilot, plant.settings.step_ns)
        recorder = MetricsRecorder(study.settle, autopilot.plane_limit, None, study.divergence)
        result = run_loops([plant], [autopilot], study.motion, duration, [recorder], [references])
        best = min(best, time.perf_counter() - start)
    assert result[0]["metrics"]["rms_depth_error_m"].shape == (runs,)
    return {
        "runs": runs,
        "duration_s": duration,
        "engine": "kernel",
        "wall_s": best,
        "runs_per_s": runs / best,
        "note": "the cage reference (one per study, as the baseline's) computed before the clock",
    }


def baseline_forced_response(runs: int, duration: float) -> dict:
    """A loop of control.forced_response per run: LTI closed loop, inputs r and the noise."""
    study = _study(runs, duration)
    gain = np.asarray(design_lq(study.design_model, study.autopilot.rho).gain, float)
    t = np.arange(int(round(duration * 100)) + 1) * 0.01
    reference = study.motion.sample(t).depth
    std = np.asarray(study.plant.noise_std)
    start = time.perf_counter()
    for i, truth in enumerate(study.truths):
        a, b = truth.A, truth.B[:, None]
        closed = control.ss(
            a - b @ gain[None, :], np.hstack([b * gain[3], -b @ gain[None, :]]), np.eye(4), 0
        )
        noise = np.random.default_rng([0, i]).standard_normal((len(t), 4)) * std
        control.forced_response(closed, t, np.vstack([reference, noise.T]), X0=[0, 0, 0, 10.0])
    wall = time.perf_counter() - start
    return {"runs": runs, "duration_s": duration, "wall_s": wall, "runs_per_s": runs / wall}


def baseline_solve_ivp(runs: int, duration: float, full_duration: float) -> dict:
    """Per run, per step: solve_ivp of the truth over 10 ms, plane from the same DepthAutopilot."""
    study = _study(runs, duration)
    std = np.asarray(study.plant.noise_std)
    n = int(round(duration * 100)) + 1
    start = time.perf_counter()
    for i, truth in enumerate(study.truths):
        autopilot = DepthAutopilot(study.design_model, study.autopilot, 10_000_000)
        a, b = truth.A, truth.B
        x = np.array([0.0, 0.0, 0.0, 10.0])
        rng = np.random.default_rng([0, i])
        cage = study.motion.sample(np.arange(n) * 0.01)
        for k in range(n):
            t_ns = k * 10_000_000
            autopilot.update_reference(t_ns, cage.depth[k], cage.heave_rate[k])
            delta = float(autopilot.compute(t_ns, x + rng.standard_normal(4) * std).plane)
            x = solve_ivp(
                lambda _t, s: a @ s + b * delta, (0.0, 0.01), x, rtol=1e-9, atol=1e-12
            ).y[:, -1]
    wall = time.perf_counter() - start
    per_run = wall / runs * (full_duration / duration)
    return {
        "runs_timed": runs,
        "duration_timed_s": duration,
        "wall_s": wall,
        "runs_per_s": 1.0 / per_run,
        "note": f"scaled to {full_duration:g} s runs per run-step",
    }


def whole_command(runs: int, duration: float, extra: tuple[str, ...] = ()) -> dict:
    """``auv montecarlo --runs N`` (paper design, both modes, figures) as a subprocess, timed."""
    with tempfile.TemporaryDirectory() as out:
        command = [str(VENV_BIN / "auv"), "montecarlo", "--runs", str(runs), *extra]
        command += [
            "--duration",
            f"{duration:g}",
            "--autopilot",
            str(CONFIG / "autopilot_paper.yaml"),
        ]
        command += ["--progress", "off", "--out", out]
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - start
        if done.returncode:
            raise RuntimeError(f"{' '.join(command)} failed: {done.stderr[-2000:]}")
    times = [float(m) for m in re.findall(r"runs in ([0-9.]+) s", done.stdout)]
    return {
        "command": " ".join(command[1:-2]),
        "runs": runs,
        "duration_s": duration,
        "wall_s": wall,
        "study_wall_s": times,
        "per_run_s": wall / runs,
        "note": "start-up, both modes and their paired nominal runs, summary, runs.npz, figures",
    }


def interleaved_kernel_rounds(runs: int, duration: float, rounds: int) -> dict:
    """``rounds`` rounds of (baseline, step kernel, whole study), one right after the other: each
    round's ratios share the machine's speed of those seconds (this VM's drifts by ±30 % over
    minutes); the medians of the rounds' ratios are the figures."""
    time_step_kernel(min(runs, 40), duration, repeat=1)  # untimed: numba's cache loaded
    rows = []
    for _ in range(rounds):
        forced = baseline_forced_response(2 if runs < 100 else 20, duration)
        step = time_step_kernel(runs, duration, repeat=1)
        study = time_batch(runs, duration, "kernel", repeat=1)
        rows.append({"forced_response": forced, "step_kernel": step, "study": study})
    ratios = {
        name: [row[name]["runs_per_s"] / row["forced_response"]["runs_per_s"] for row in rows]
        for name in ("step_kernel", "study")
    }
    return {
        "rounds": rows,
        "ratio_step_kernel_by_round": ratios["step_kernel"],
        "ratio_study_by_round": ratios["study"],
        "ratio_step_kernel_median": float(np.median(ratios["step_kernel"])),
        "ratio_study_median": float(np.median(ratios["study"])),
    }


def interleaved_command_rounds(quick: bool, rounds: int, duration: float) -> dict:
    """``rounds`` rounds of (baseline, the whole command, the command with ``--workers 1``):
    each round's ratio to the baseline of its own seconds; ``median`` is the round of the
    median ratio of the default command (its ``forced_response`` and ``command``)."""
    if quick:
        runs, extra = 40, ("--mode", "lq_servo", "--no-figures", "--settle", "1")
    else:
        runs, extra = COMMAND_RUNS, ()
    rows = []
    for _ in range(rounds):
        forced = baseline_forced_response(2 if quick else 20, duration)
        default = whole_command(runs, duration, extra)
        one = whole_command(runs, duration, (*extra, "--workers", "1"))
        per_run = 1.0 / forced["runs_per_s"]
        rows.append(
            {
                "forced_response": forced,
                "command": default,
                "command_one_process": one,
                "ratio": per_run / default["per_run_s"],
                "ratio_one_process": per_run / one["per_run_s"],
            }
        )
    ratios = [row["ratio"] for row in rows]
    return {
        "rounds": rows,
        "ratio_by_round": ratios,
        "ratio_one_process_by_round": [row["ratio_one_process"] for row in rows],
        "median": sorted(rows, key=lambda row: row["ratio"])[len(rows) // 2],
    }


def _median_row(rows: list[dict]) -> dict:
    """The row of median runs/s among ``rows``."""
    return sorted(rows, key=lambda row: row["runs_per_s"])[len(rows) // 2]


def bench_mc(quick: bool) -> dict:
    runs, duration = (20, 5.0) if quick else (1000, 60.0)
    rounds = interleaved_kernel_rounds(runs, duration, 2 if quick else 7)
    forced = _median_row([row["forced_response"] for row in rounds["rounds"]])
    step_kernel = _median_row([row["step_kernel"] for row in rounds["rounds"]])
    kernel = _median_row([row["study"] for row in rounds["rounds"]])
    numpy_engine = time_batch(runs, duration, "numpy", repeat=1 if quick else 2)
    with local_cluster(2) as client:
        time_batch(runs, duration, "kernel", repeat=1, client=client)  # warm the workers
        ours = time_batch(runs, duration, "kernel", repeat=3, client=client)
    with open_client(None, 2, threads=True) as client:
        threads = time_batch(runs, duration, "kernel", repeat=3, client=client)
    ivp = baseline_solve_ivp(1 if quick else 2, 1.0 if quick else 5.0, duration)
    commands = interleaved_command_rounds(quick, 1 if quick else COMMAND_ROUNDS, duration)
    command, again = commands["median"]["command"], commands["median"]["forced_response"]
    loops = 2 if quick else COMMAND_LOOPS
    forced_per_run = 1.0 / max(forced, again, key=lambda row: row["runs_per_s"])["runs_per_s"]
    return {
        "kernel_one_process": kernel,
        "step_kernel": step_kernel,
        "kernel_rounds": rounds,
        "numpy_one_process": numpy_engine,
        "ours": ours,
        "ours_threads": threads,
        "forced_response": forced,
        "forced_response_beside_command": again,
        "solve_ivp": ivp,
        "whole_command": command,
        "ratio_kernel_vs_forced_response": rounds["ratio_step_kernel_median"],
        "target_kernel_vs_forced_response": 100.0,
        "ratio_study_vs_forced_response": rounds["ratio_study_median"],
        "ratio_numpy_vs_forced_response": numpy_engine["runs_per_s"] / forced["runs_per_s"],
        "ratio_vs_forced_response": ours["runs_per_s"] / forced["runs_per_s"],
        "ratio_threads_vs_forced_response": threads["runs_per_s"] / forced["runs_per_s"],
        "command_rounds": commands,
        "ratio_command_vs_forced_response": forced_per_run / command["per_run_s"],
        "command_loops_per_run": loops,
        "ratio_command_per_closed_loop_vs_forced_response": forced_per_run
        * loops
        / command["per_run_s"],
        "target_command_vs_forced_response": 80.0,
        "ratio_vs_solve_ivp": kernel["runs_per_s"] / ivp["runs_per_s"],
        "target": "step kernel >= 100x a per-run loop of forced_response; the whole command "
        "(auv montecarlo --runs 20000, 60 s, 100 Hz) >= 80x that loop's time per run",
    }


# -- a 2-worker cluster ------------------------------------------------------------------
@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator:
    """A Client of :func:`auv_sim.cluster.open_client`'s LocalCluster of ``workers`` processes."""
    with open_client(None, workers) as client:
        yield client


@contextlib.contextmanager
def scratch_cluster(workers: int) -> Iterator[str]:
    """:func:`auv_sim.cluster.process_cluster` in a temporary directory: its address."""
    with (
        tempfile.TemporaryDirectory() as scratch,
        process_cluster(workers, Path(scratch)) as address,
    ):
        yield address


@contextlib.contextmanager
def _client(addresses: contextlib.AbstractContextManager[str]) -> Iterator[Client]:
    with addresses as address, Client(address) as client:
        yield client


def bench_scaling(quick: bool) -> dict:
    """Cost growth: one study's wall time against N and the horizon, here and on 2 workers."""
    sizes = (10, 50) if quick else GROWTH_SIZES
    horizons = (2.0, 4.0) if quick else GROWTH_HORIZONS
    duration, base_n = (4.0, 20) if quick else (60.0, 1000)
    local = {
        "vs_runs": [time_batch(n, duration, repeat=1) for n in sizes],
        "vs_horizon": [time_batch(base_n, h, repeat=1) for h in horizons],
    }
    # quick (the smoke test): the LocalCluster, not two more processes to start
    place = local_cluster(2) if quick else _client(scratch_cluster(2))
    with place as client:
        time_batch(base_n, horizons[0], repeat=1, client=client)  # the workers' first task
        cluster = {
            "vs_runs": [time_batch(n, duration, repeat=1, client=client) for n in sizes],
            "vs_horizon": [time_batch(base_n, h, repeat=1, client=client) for h in horizons],
        }
    figure = (Path(tempfile.gettempdir()) if quick else REPO / "benchmarks") / "mc_growth.png"
    plot_growth(local, cluster, figure)
    return {
        "vs_runs": local["vs_runs"],
        "vs_horizon": local["vs_horizon"],
        "cluster_vs_runs": cluster["vs_runs"],
        "cluster_vs_horizon": cluster["vs_horizon"],
        "figure": str(figure.relative_to(REPO)) if not quick else str(figure),
    }


def plot_growth(local: dict, cluster: dict, path: Path) -> Path:
    """Wall time against N (60 s runs) and against the horizon (N fixed), both places."""
    fig, (by_n, by_h) = _pyplot().subplots(1, 2, figsize=(11, 4.5))
    for rows, label, style in ((local, "one process", "o-"), (cluster, "2-worker cluster", "s--")):
        n = [r["runs"] for r in rows["vs_runs"]]
        by_n.loglog(n, [r["wall_s"] for r in rows["vs_runs"]], style, label=label)
        h = [r["duration_s"] for r in rows["vs_horizon"]]
        by_h.plot(h, [r["wall_s"] for r in rows["vs_horizon"]], style, label=label)
    n = np.array([r["runs"] for r in local["vs_runs"]], float)
    last = local["vs_runs"][-1]
    by_n.loglog(n, last["wall_s"] * n / n[-1], ":", color="0.5", label="∝ N")
    by_n.set_xlabel("runs N")
    by_n.set_ylabel("wall time [s]")
    by_n.set_title(f"{local['vs_runs'][0]['duration_s']:g} s runs at 100 Hz, LQ servo, kernel")
    by_h.set_xlabel("horizon [s]")
    by_h.set_ylabel("wall time [s]")
    by_h.set_title(f"N = {local['vs_horizon'][0]['runs']}")
    for ax in (by_n, by_h):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small")
    fig.tight_layout()
    return _save(fig, path)


def markdown_rows(results: dict) -> list[str]:
    """The Monte-Carlo rows of run.py's table."""
    lines = []
    if "mc" in results:
        r = results["mc"]
        k, o, npy, c = (
            r["kernel_one_process"],
            r["ours"],
            r["numpy_one_process"],
            r["whole_command"],
        )
        f = r["forced_response"]
        sk = r["step_kernel"]
        rounds = r["kernel_rounds"]["ratio_step_kernel_by_round"]
        by_round = ", ".join(f"{x:.0f}" for x in rounds)
        lines += [
            f"| loop of control.forced_response (LTI, no limits), {f['duration_s']:g} s runs "
            f"| {f['runs_per_s']:.1f} runs/s ({1e3 / f['runs_per_s']:.1f} ms per run) | |",
            f"| MC step kernel, {sk['runs']} runs × {sk['duration_s']:g} s, one process, the cage "
            f"reference given (as the baseline's); median of {len(rounds)} rounds interleaved "
            f"with the baseline | {sk['wall_s']:.2f} s, {sk['runs_per_s']:.0f} runs/s → "
            f"**{r['ratio_kernel_vs_forced_response']:.0f}×** (rounds: {by_round}) | ≥ 100× |",
            f"| same, the whole study (`Study.run_mode`: its cage reference inside the clock) "
            f"| {k['wall_s']:.2f} s, {k['runs_per_s']:.0f} runs/s → "
            f"{r['ratio_study_vs_forced_response']:.0f}× | |",
            f"| same, numpy step code (the nodes'), one process | {npy['wall_s']:.2f} s, "
            f"{npy['runs_per_s']:.0f} runs/s → {r['ratio_numpy_vs_forced_response']:.1f}× | |",
            f"| same, kernel on a 2-worker LocalCluster ({o['batches']} batches) | {o['wall_s']:.2f} s, "
            f"{o['runs_per_s']:.0f} runs/s → {r['ratio_vs_forced_response']:.0f}× | |",
        ]
        if "ours_threads" in r:
            t = r["ours_threads"]
            lines.append(
                f"| same, kernel on the in-process LocalCluster of 2 threads ({t['batches']} "
                f"batches) | {t['wall_s']:.2f} s, {t['runs_per_s']:.0f} runs/s → "
                f"{r['ratio_threads_vs_forced_response']:.0f}× | |"
            )
        lines.append(
            f"| whole command `{c['command']}` | {c['wall_s']:.1f} s, "
            f"{1e3 * c['per_run_s']:.2f} ms per run → **{r['ratio_command_vs_forced_response']:.0f}×** "
            f"({r.get('command_loops_per_run', 4)} closed loops per run: "
            f"{r.get('ratio_command_per_closed_loop_vs_forced_response', float('nan')):.0f}× "
            "per closed loop) | ≥ 80× |"
        )
        if "command_rounds" in r:
            cr = r["command_rounds"]
            lines.append(
                "| same, each round against its own baseline: default (2 threads) / "
                "`--workers 1` | "
                + ", ".join(
                    f"{a:.0f}× / {b:.0f}×"
                    for a, b in zip(cr["ratio_by_round"], cr["ratio_one_process_by_round"])
                )
                + " | |"
            )
        lines += [
            f"| vs loop of solve_ivp per step (same autopilot) | {r['solve_ivp']['runs_per_s']:.3f} runs/s → "
            f"{r['ratio_vs_solve_ivp']:.0f}× (kernel) | |",
        ]
    if "scaling" in results:
        s = results["scaling"]
        for place, runs, horizon in (
            ("one process", s["vs_runs"], s["vs_horizon"]),
            ("2-worker cluster", s["cluster_vs_runs"], s["cluster_vs_horizon"]),
        ):
            lines.append(
                f"| MC time vs N, {runs[0]['duration_s']:g} s, {place} | "
                + ", ".join(f"N={r['runs']}: {r['wall_s']:.2f} s" for r in runs)
                + f" | figure {s['figure']} |"
            )
            lines.append(
                f"| MC time vs horizon, N = {horizon[0]['runs']}, {place} | "
                + ", ".join(f"{r['duration_s']:g} s: {r['wall_s']:.2f} s" for r in horizon)
                + " | |"
            )
    return lines
