"""``auv montecarlo``: robustness of the depth autopilot (the paper's section 4.4, and beyond).

N closed-loop runs, each with its own *truth*: the design (vehicle-file) model with every
hydrodynamic entry of MM and AA (:data:`~auv_dynamics.model.HYDRODYNAMIC_ENTRIES`)
multiplied by ``1 + U(−u, u)`` and the plane derivative M_δ by ``1 + U(−u_δ, u_δ)``,
white sensor noise on the measured [q, θ, w, z], and the autopilot designed on the
nominal model.  All N runs go through :func:`auv_bringup.simulation.run_loop` at once
(one batch of N vehicles, the same step code as ``auv sim`` and the ROS graph), so run
``i`` of the batch equals :func:`~auv_bringup.simulation.simulate` of the single scenario
with truth ``i`` and ``PlantSettings(run_index=i)``.

Per-run metrics (reduced step by step, so no (steps × runs × 4) history is kept):

* ``rms_depth_error_m``, ``peak_depth_error_m``: of e = z − z_ref after the settling
  window (``--settle``), true depth (not the measured one);
* ``plane_rms_rad``, ``saturation_fraction`` (time with |δ| ≥ 0.999·limit),
  ``plane_rate_rms_rad_s`` (RMS of Δδ/Δt): of the commanded plane over the whole run.
  Same definitions as :mod:`auv_bringup.tools.metrics`.

A run is **unstable** when, at any step, its state is not finite or |e| exceeds
``--divergence`` (50 m), or when its error grows: the peak |e| of the last quarter of
the run is more than twice that of the third quarter and above 0.5 m.  Unstable runs
are masked: the table's median / 95th percentile / worst are over the stable runs, and
``unstable_fraction`` counts the others.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TextIO

import numpy as np
from tqdm import tqdm

from auv_cage_target.motions import SineMotion

HELP = "Monte-Carlo robustness study: N perturbed truths + sensor noise, batched; summary.json + figures"

MODES = ("lq_servo", "smc")
DEFAULT_NOISE = (0.001, 0.001, 0.005, 0.02)
"""Default sensor-noise standard deviations: q rad/s, θ rad, w m/s, z m."""
DIVERGENCE_LIMIT = 50.0
"""m: |z − z_ref| above this at any step makes a run unstable."""
GROWTH_FACTOR = 2.0
"""Peak |e| of the last quarter above this times that of the third quarter (and above
GROWTH_FLOOR) makes a run unstable."""
GROWTH_FLOOR = 0.5
"""m, see GROWTH_FACTOR."""
METRICS = ("rms_depth_error_m", "peak_depth_error_m", "plane_rms_rad", "saturation_fraction",
           "plane_rate_rms_rad_s")
ENVELOPE_EVERY = 10
"""Keep |e| of every run every this many steps for the error-envelope figure."""


# -- the draw -------------------------------------------------------------------------
@dataclass(frozen=True)
class Draw:
    """The N truths of a study: multipliers of the hydrodynamic entries and of M_δ.

    Attributes
    ----------
    factors : ndarray (N, len(HYDRODYNAMIC_ENTRIES))
    input_factors : ndarray (N,)
    """

    factors: np.ndarray
    input_factors: np.ndarray

    def truths(self, model):
        """The perturbed models, one per run."""
        return [model.scaled(f, float(g)) for f, g in zip(self.factors, self.input_factors)]


def draw_truths(runs: int, uncertainty: float, seed: int, input_uncertainty: float | None = None) -> Draw:
    """Uniform multipliers ``1 + U(−u, u)`` from ``numpy.random.default_rng(seed)``.

    Run 0 of a draw does not depend on N: factors are drawn run by run (row-major).
    """
    from auv_dynamics.model import HYDRODYNAMIC_ENTRIES

    u_input = uncertainty if input_uncertainty is None else input_uncertainty
    rng = np.random.default_rng(seed)
    raw = rng.uniform(-1.0, 1.0, (runs, len(HYDRODYNAMIC_ENTRIES) + 1))
    return Draw(1.0 + uncertainty * raw[:, :-1], 1.0 + u_input * raw[:, -1])


def corner_truths(uncertainty: float, input_uncertainty: float | None = None) -> Draw:
    """Every corner of the uncertainty box: each hydrodynamic entry and M_δ at 1 ± u.

    2^(n+1) runs (1024 for the nine entries and M_δ) in ``itertools.product`` order of the
    signs (−1 before +1, the last column M_δ): the extremes a uniform draw rarely reaches.
    """
    import itertools

    from auv_dynamics.model import HYDRODYNAMIC_ENTRIES

    u_input = uncertainty if input_uncertainty is None else input_uncertainty
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=len(HYDRODYNAMIC_ENTRIES) + 1)))
    return Draw(1.0 + uncertainty * signs[:, :-1], 1.0 + u_input * signs[:, -1])


# -- streaming metrics ----------------------------------------------------------------
class MetricsRecorder:
    """A :func:`run_loop` recorder that reduces every step to per-run metrics.

    Parameters
    ----------
    settle : float
        s; depth-error metrics use the samples with t ≥ settle.
    plane_limit : float
        rad, the autopilot's command limit (saturation counts |δ| ≥ 0.999·limit).
    keep_run : int or None
        Keep the full history of this run (for the Figure-5-style plot).
    divergence : float
        m, see :data:`DIVERGENCE_LIMIT`.
    progress : callable(fraction) or None
        Called about 50 times over the run.
    """

    def __init__(self, settle: float, plane_limit: float, keep_run: int | None = 0,
                 divergence: float = DIVERGENCE_LIMIT, progress=None) -> None:
        self.settle = float(settle)
        self.plane_limit = float(plane_limit)
        self.keep_run = keep_run
        self.divergence = float(divergence)
        self.progress = progress

    def start(self, times_ns: np.ndarray, cage, batch_shape: tuple[int, ...]) -> None:
        from auv_bringup.tools.metrics import SATURATION_TOLERANCE

        n = len(times_ns)
        shape = batch_shape
        self.n_steps = n
        self.times = times_ns * 1e-9
        self.cage_depth = np.asarray(cage.depth, float)
        self.dt = float(self.times[1] - self.times[0]) if n > 1 else 1.0
        self.first_settled = int(np.searchsorted(self.times - self.times[0], self.settle, side="left"))
        self.quarters = (n // 2, (3 * n) // 4)
        self.saturation_level = SATURATION_TOLERANCE * self.plane_limit
        self.sum_e2 = np.zeros(shape)
        self.peak_settled = np.zeros(shape)
        self.peak_q3 = np.zeros(shape)
        self.peak_q4 = np.zeros(shape)
        self.peak_all = np.zeros(shape)
        self.sum_d2 = np.zeros(shape)
        self.saturated_steps = np.zeros(shape)
        self.sum_rate2 = np.zeros(shape)
        self.last_state = np.zeros(shape + (4,))
        self.previous_plane: np.ndarray | None = None
        self.envelope_steps = np.arange(0, n, ENVELOPE_EVERY)
        self.envelope = np.empty((len(self.envelope_steps),) + shape)
        keep = self.keep_run is not None
        self.kept = {name: np.empty((n, 4) if name in ("state", "measured") else n)
                     for name in ("state", "measured", "reference", "plane")} if keep else None
        self._tick = max(1, n // 50)

    def record(self, k: int, state: np.ndarray, measured: np.ndarray, out) -> None:
        error = state[..., 3] - out.reference.depth
        abs_error = np.abs(error)
        # np.maximum propagates NaN: a run that ever goes non-finite keeps a non-finite peak
        # (and the linear dynamics keep its state non-finite), so no per-step isfinite is needed.
        np.maximum(self.peak_all, abs_error, out=self.peak_all)
        self.last_state = state
        if k >= self.first_settled:
            self.sum_e2 += error * error
            np.maximum(self.peak_settled, abs_error, out=self.peak_settled)
        if k >= self.quarters[1]:
            np.maximum(self.peak_q4, abs_error, out=self.peak_q4)
        elif k >= self.quarters[0]:
            np.maximum(self.peak_q3, abs_error, out=self.peak_q3)
        plane = out.plane
        self.sum_d2 += plane * plane
        if k < self.n_steps - 1:
            self.saturated_steps += np.abs(plane) >= self.saturation_level
        if self.previous_plane is not None:
            rate = plane - self.previous_plane
            self.sum_rate2 += rate * rate
        self.previous_plane = plane
        if k % ENVELOPE_EVERY == 0:
            self.envelope[k // ENVELOPE_EVERY] = abs_error
        if self.kept is not None:
            i = self.keep_run
            self.kept["state"][k] = state[i]
            self.kept["measured"][k] = measured[i]
            reference = np.asarray(out.reference.depth)
            self.kept["reference"][k] = reference[i] if reference.ndim else reference
            self.kept["plane"][k] = plane[i]
        if self.progress is not None and k % self._tick == 0:
            self.progress(k / self.n_steps)

    def finish(self) -> dict:
        n = self.n_steps
        settled = n - self.first_settled
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            metrics = {
                "rms_depth_error_m": np.sqrt(self.sum_e2 / settled) if settled else np.full_like(self.sum_e2, np.nan),
                "peak_depth_error_m": self.peak_settled if settled else np.full_like(self.sum_e2, np.nan),
                "plane_rms_rad": np.sqrt(self.sum_d2 / n),
                "saturation_fraction": self.saturated_steps / max(1, n - 1),
                "plane_rate_rms_rad_s": np.sqrt(self.sum_rate2 / max(1, n - 1)) / self.dt,
            }
            growing = (self.peak_q4 > GROWTH_FACTOR * self.peak_q3) & (self.peak_q4 > GROWTH_FLOOR)
            finite = np.isfinite(self.last_state).all(axis=-1) & np.isfinite(self.peak_all)
            diverged = ~finite | (self.peak_all > self.divergence)
        if self.progress is not None:
            self.progress(1.0)
        return {"metrics": metrics, "unstable": diverged | growing, "diverged": diverged, "growing": growing,
                "envelope_time": self.times[self.envelope_steps], "envelope": self.envelope,
                "kept": self.kept, "time": self.times}


# -- one study ------------------------------------------------------------------------
@dataclass
class Study:
    """Everything a Monte-Carlo study needs (see ``auv montecarlo --help``)."""

    design_model: object
    autopilot: object
    motion: object
    duration: float
    plant: object
    draw: Draw
    settle: float = 10.0
    divergence: float = DIVERGENCE_LIMIT
    truths: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.truths:
            self.truths = self.draw.truths(self.design_model)

    def scenario(self, mode: str, run: int | None = None):
        """The :class:`~auv_bringup.simulation.Scenario` of the batch, or of run ``run`` alone."""
        from auv_bringup.simulation import Scenario

        settings = self.autopilot.with_changes(mode=mode)
        if run is None:
            return Scenario(self.design_model, settings, self.motion, self.duration, plant=self.plant,
                            truth=self.truths)
        return Scenario(self.design_model, settings, self.motion, self.duration,
                        plant=replace(self.plant, run_index=run), truth=self.truths[run])

    def run_mode(self, mode: str, progress=None, keep_run: int | None = 0, workers: int = 1) -> dict:
        """All runs of one mode at once; per-run metrics and flags (see :class:`MetricsRecorder`).

        ``workers`` > 1 splits the runs into that many contiguous shards, each a batch in its
        own forked process (this one runs the first); every run keeps its truth and its noise
        stream (``run_index`` offset), so the result is identical to one batch.

        BLAS runs single-threaded meanwhile (:data:`BLAS_THREADS`): the parallelism is the
        processes.
        """
        from threadpoolctl import threadpool_limits

        start = time.perf_counter()
        shards = shard_bounds(len(self.truths), workers)
        with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):  # inherited by the forked workers
            if len(shards) == 1:
                result = self._run_shard(mode, 0, len(self.truths), progress, keep_run)
            else:
                result = _run_forked(self, mode, shards, progress, keep_run)
        result["wall_time_s"] = time.perf_counter() - start
        result["workers"] = len(shards)
        return result

    def run_nominal(self, mode: str, workers: int = 1) -> dict:
        """Every run again with the design model as its truth and the run's own noise stream:
        the paired yardstick of "within 2× of nominal" (the ratio then measures the model
        error alone, not one noise realization against another)."""
        nominal = replace(self, truths=[self.design_model] * len(self.truths))
        return nominal.run_mode(mode, keep_run=None, workers=workers)

    def _run_shard(self, mode: str, first: int, stop: int, progress, keep_run: int | None) -> dict:
        """Runs ``first`` … ``stop − 1`` as one batch."""
        from auv_bringup.simulation import run_loop
        from auv_controllers.autopilot import DepthAutopilot
        from auv_dynamics.plant import Plant

        scenario = self.scenario(mode)
        plant = Plant(self.truths[first:stop], replace(scenario.plant, run_index=first))
        autopilot = DepthAutopilot(scenario.design_model, scenario.autopilot, scenario.plant.step_ns)
        local_keep = keep_run - first if keep_run is not None and first <= keep_run < stop else None
        recorder = MetricsRecorder(self.settle, autopilot.plane_limit, local_keep, self.divergence, progress)
        with np.errstate(all="ignore"):  # a diverging run overflows; it is masked, not fatal
            return run_loop(plant, autopilot, scenario.motion, scenario.duration, recorder=recorder)


def default_workers(runs: int) -> int:
    """Processes for ``runs`` runs: one per CPU (at most 8), one below 200 runs (a fork costs more)."""
    import os

    return 1 if runs < MIN_RUNS_PER_WORKER * 2 else max(1, min(8, os.cpu_count() or 1, runs // MIN_RUNS_PER_WORKER))


MIN_RUNS_PER_WORKER = 100
"""Runs below which a shard is not worth its own process."""

BLAS_THREADS = 1
"""OpenBLAS threads per process during a study. With its default (one per CPU) the pools of
two forked workers spun against the workers' own threads: 1000 runs × 60 s took 4.2–6.3 s
with both CPUs 100 % busy (12.6 CPU-s) in 3 of 4 tries, against 1.40–1.47 s at one thread
(Intel Xeon); on a slower AMD EPYC, 4.0–6.2 s (7.6–12.3 CPU-s) against 3.6–4.0 s (7.2–7.8)."""


def shard_bounds(runs: int, workers: int) -> list[tuple[int, int]]:
    """Contiguous (first, stop) run ranges, ``workers`` of them at most, sizes within one."""
    workers = max(1, min(int(workers), runs))
    edges = np.linspace(0, runs, workers + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _run_forked(study: Study, mode: str, shards: list[tuple[int, int]], progress, keep_run: int | None) -> dict:
    """Shard 0 here (with the progress bar), the others in forked children; results merged in run order."""
    import multiprocessing
    import pickle
    import warnings

    context = multiprocessing.get_context("fork")  # the study and its imports are inherited, not re-imported
    children = []
    for first, stop in shards[1:]:
        reader, writer = context.Pipe(duplex=False)
        with warnings.catch_warnings():  # Python ≥ 3.12 warns about fork with threads (BLAS pools, limited to BLAS_THREADS)
            warnings.simplefilter("ignore", DeprecationWarning)
            child = context.Process(target=_shard_child, args=(study, mode, first, stop, keep_run, writer), daemon=True)
            child.start()
        writer.close()
        children.append((child, reader))
    try:
        parts = [study._run_shard(mode, shards[0][0], shards[0][1], progress, keep_run)]
        for (first, stop), (child, reader) in zip(shards[1:], children):
            try:
                status, payload = pickle.loads(reader.recv_bytes())
            except EOFError:
                raise RuntimeError(f"Monte-Carlo worker for runs {first}..{stop - 1} died "
                                   f"(exit code {child.exitcode})") from None
            if status != "ok":
                raise RuntimeError(f"Monte-Carlo worker for runs {first}..{stop - 1} failed: {payload}")
            parts.append(payload)
    finally:
        for child, reader in children:
            reader.close()
            child.join(timeout=5)
            if child.is_alive():
                child.kill()
                child.join()
    return merge_shards(parts)


def _shard_child(study: Study, mode: str, first: int, stop: int, keep_run: int | None, writer) -> None:
    import pickle
    import traceback

    try:
        payload = ("ok", study._run_shard(mode, first, stop, None, keep_run))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises
        payload = ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
    writer.send_bytes(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))
    writer.close()


def merge_shards(parts: list[dict]) -> dict:
    """Concatenate shard results (run axis last for the envelope, first elsewhere)."""
    first = parts[0]
    kept = next((p["kept"] for p in parts if p["kept"] is not None), None)
    return {"metrics": {name: np.concatenate([p["metrics"][name] for p in parts]) for name in first["metrics"]},
            "unstable": np.concatenate([p["unstable"] for p in parts]),
            "diverged": np.concatenate([p["diverged"] for p in parts]),
            "growing": np.concatenate([p["growing"] for p in parts]),
            "envelope_time": first["envelope_time"],
            "envelope": np.concatenate([p["envelope"] for p in parts], axis=1),
            "kept": kept, "time": first["time"]}


def nominal_ratio(result: dict, nominal: dict) -> np.ndarray:
    """Each run's RMS depth error over its paired nominal run's (∞ for an unstable run)."""
    rms = np.asarray(result["metrics"]["rms_depth_error_m"], float)
    reference = np.asarray(nominal["metrics"]["rms_depth_error_m"], float)
    return np.where(np.asarray(result["unstable"], bool) | ~np.isfinite(rms), np.inf, rms / reference)


def summarize(result: dict, nominal: dict | None = None) -> dict:
    """Median, 95th percentile and worst of every metric over the stable runs, and the unstable fraction.

    With ``nominal`` (:meth:`Study.run_nominal`'s result): the nominal RMS depth error, and
    every run's RMS over its paired nominal run's (median/p95/worst over all runs; an
    unstable run is ∞) with the count beyond 2×.
    """
    table = _summarize(result)
    if nominal is not None:
        reference = np.asarray(nominal["metrics"]["rms_depth_error_m"], float)
        table["nominal_rms_depth_error_m"] = {"median": float(np.median(reference)),
                                              "p95": float(np.percentile(reference, 95)),
                                              "worst": float(np.max(reference))}
        ratio = nominal_ratio(result, nominal)
        with np.errstate(invalid="ignore"):  # interpolating between two unstable (∞) runs
            p95 = float(np.percentile(ratio, 95, method="higher"))
        finite = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731  (JSON has no ∞: an unstable run)
        table["rms_over_nominal"] = {"median": finite(np.median(ratio)), "p95": finite(p95),
                                     "worst": finite(np.max(ratio)), "beyond_2x": int(np.count_nonzero(ratio > 2.0))}
    return table


AUTHORITY_MARGIN = 0.8
"""A truth is "within authority" of a sine cage when following it perfectly needs at most this
share of the plane limit (:func:`~auv_controllers.design.required_plane`)."""


def authority_split(table: dict, result: dict, nominal: dict, required: np.ndarray, limit: float) -> None:
    """Add ``table["authority"]``: the RMS / paired nominal ratio over the runs whose truth can
    follow the cage with a margin (required plane ≤ AUTHORITY_MARGIN × limit), those within
    the limit without it, and those short of authority (required > limit)."""
    rms = np.asarray(result["metrics"]["rms_depth_error_m"], float)
    ratio = nominal_ratio(result, nominal)
    classes = {"with_margin": required <= AUTHORITY_MARGIN * limit,
               "near_limit": (required > AUTHORITY_MARGIN * limit) & (required <= limit),
               "short_of_authority": required > limit}
    split = {"margin": AUTHORITY_MARGIN, "plane_limit_rad": limit,
             "required_plane_rad": {"median": float(np.median(required)), "worst": float(np.max(required))}}
    for name, selected in classes.items():
        values = ratio[selected]
        entry = {"runs": int(selected.sum())}
        if values.size:
            worst = float(np.max(values))
            entry.update({"rms_over_nominal_median": float(np.median(values)),
                          "rms_over_nominal_worst": worst if np.isfinite(worst) else None,
                          "beyond_2x": int(np.count_nonzero(values > 2.0)),
                          "rms_worst_m": float(np.max(rms[selected]))})
        split[name] = entry
    table["authority"] = split


def _summarize(result: dict) -> dict:
    unstable = np.asarray(result["unstable"], bool)
    stable = ~unstable
    table: dict = {"runs": int(unstable.size), "unstable_runs": int(unstable.sum()),
                   "unstable_fraction": float(unstable.mean()) if unstable.size else float("nan")}
    for name in METRICS:
        values = np.asarray(result["metrics"][name], float)[stable]
        if values.size:
            table[name] = {"median": float(np.median(values)), "p95": float(np.percentile(values, 95)),
                           "worst": float(np.max(values))}
        else:
            table[name] = {"median": None, "p95": None, "worst": None}
    return table


def format_table(tables: dict[str, dict]) -> str:
    """The per-mode tables as one markdown table."""
    lines = ["| mode | metric | median | p95 | worst |", "|---|---|---|---|---|"]
    for mode, table in tables.items():
        for name in METRICS:
            row = table[name]
            cells = ["—" if row[k] is None else f"{row[k]:.4g}" for k in ("median", "p95", "worst")]
            lines.append(f"| {mode} | {name} | " + " | ".join(cells) + " |")
        lines.append(f"| {mode} | unstable runs | {table['unstable_runs']} / {table['runs']} "
                     f"({100 * table['unstable_fraction']:.1f} %) | | |")
        if "rms_over_nominal" in table:
            ratio = table["rms_over_nominal"]
            cells = ["∞ (unstable)" if ratio[k] is None else f"{ratio[k]:.3g}" for k in ("median", "p95", "worst")]
            nominal = table["nominal_rms_depth_error_m"]
            lines.append(f"| {mode} | nominal RMS (design model, same noise) | {nominal['median']:.4g} | "
                         f"{nominal['p95']:.4g} | {nominal['worst']:.4g} |")
            lines.append(f"| {mode} | RMS / paired nominal | " + " | ".join(cells) + " |")
            lines.append(f"| {mode} | beyond 2× nominal | {ratio['beyond_2x']} / {table['runs']} | | |")
    return "\n".join(lines)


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

    def __init__(self, label: str, stream: TextIO | None = None, enabled: bool | None = None,
                 width: int = 30) -> None:
        # tqdm's disable=None is "disable unless the stream is a terminal". ncols and nrows
        # given: tqdm then never asks the terminal its size (a 0 x 0 pty made it draw nothing)
        # and never trims the line (40 columns hold percentage, spacing and elapsed time).
        self._bar = tqdm(total=1.0, desc=label, file=sys.stderr if stream is None else stream,
                         disable=None if enabled is None else not enabled, ascii=".#", leave=True,
                         bar_format="[{bar:%d}] {percentage:5.1f} %%  {desc}  {elapsed_s:6.1f} s" % width,
                         ncols=width + len(label) + 40, nrows=BAR_ROWS)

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
    from auv_bringup.tools.figures import _pyplot, _save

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
                ax.hist(values, bins=bins[name], alpha=0.55, color=color,
                        label=f"{mode} (median {np.median(values):.3g} m, p95 {np.percentile(values, 95):.3g} m)")
            ax.set_xscale("log")
        env = result["envelope"][:, stable]
        if env.shape[1]:
            t = result["envelope_time"]
            axes[2].fill_between(t, np.median(env, axis=1), np.percentile(env, 95, axis=1), color=color,
                                 alpha=0.3, label=f"{mode}: median – p95")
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
    from auv_bringup.tools.figures import _pyplot, _save

    plt = _pyplot()
    kept, t = result["kept"], result["time"]
    state, measured = kept["state"], kept["measured"]
    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(8, 10))
    labels = ("pitch rate q [deg/s]", "pitch θ [deg]", "heave w [m/s]")
    for ax, col, label, scale in zip(axes[:3], (0, 1, 2), labels, (np.degrees(1.0), np.degrees(1.0), 1.0)):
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
        raise ValueError(f"--noise {text!r}: expected 4 numbers q,theta,w,z (rad/s, rad, m/s, m) or 0") from None
    if values == [0.0]:
        values = [0.0] * 4
    if len(values) != 4 or not all(np.isfinite(v) and v >= 0 for v in values):
        raise ValueError(f"--noise {text!r}: expected 4 finite values >= 0: q,theta,w,z (rad/s, rad, m/s, m) or 0")
    return tuple(values)  # type: ignore[return-value]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=1000, help="number of runs N (default 1000)")
    parser.add_argument("--mode", choices=["lq_servo", "smc", "both"], default="both")
    parser.add_argument("--draw", choices=["uniform", "corners"], default="uniform",
                        help="uniform: N random truths; corners: every corner of the box, 2^10 = 1024 runs "
                             "(--runs ignored)")
    parser.add_argument("--uncertainty", type=float, default=0.2,
                        help="each hydrodynamic coefficient of MM and AA is multiplied by 1+U(-u,u) (default 0.2)")
    parser.add_argument("--input-uncertainty", type=float,
                        help="the same for the plane derivative M_delta (default: --uncertainty)")
    parser.add_argument("--noise", default=",".join(repr(v) for v in DEFAULT_NOISE),
                        help="sensor noise std q,theta,w,z in rad/s,rad,m/s,m, or 0 (default %(default)s)")
    parser.add_argument("--reference", default="sine:1:8", help="step:DEPTH | sine:AMPLITUDE:PERIOD | sea_state:N")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draw, the noise and the sea state")
    parser.add_argument("--duration", type=float, default=60.0, help="s (default 60)")
    parser.add_argument("--rate", type=float, default=100.0, help="step rate, Hz (default 100)")
    parser.add_argument("--settle", type=float, default=10.0, help="s left out of the depth-error metrics")
    parser.add_argument("--model", choices=["linear", "nonlinear"], default="linear",
                        help="truth: linear (exact ZOH) or nonlinear (eq. 11, 13, RK4)")
    parser.add_argument("--depth", type=float, default=10.0, help="cage mean depth, m")
    parser.add_argument("--divergence", type=float, default=DIVERGENCE_LIMIT,
                        help="|depth error| (m) above which a run counts as unstable")
    parser.add_argument("--vehicle", help="vehicle file (default config/vehicle.yaml)")
    parser.add_argument("--autopilot", help="design file (default config/autopilot.yaml)")
    parser.add_argument("--no-feedforward", action="store_true", help="the paper's laws exactly")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="summary.json and runs.npz only")
    parser.add_argument("--workers", type=int,
                        help="processes sharing the runs (default: one per CPU from 200 runs on; "
                             "results are identical for any number)")
    parser.add_argument("--progress", choices=["auto", "on", "off"], default="auto",
                        help="progress bar on stderr (auto: when it is a terminal)")


def build_study(args: argparse.Namespace) -> Study:
    """Validate the options and build the study (raises ValueError naming the option)."""
    from auv_bringup.paths import config_file
    from auv_bringup.references import parse_reference
    from auv_controllers.settings import load_settings
    from auv_dynamics.model import load_vehicle
    from auv_dynamics.plant import PlantSettings

    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if args.workers is not None and not 1 <= args.workers <= 64:
        raise ValueError(f"--workers must be in 1..64, got {args.workers}")
    for name in ("uncertainty", "input_uncertainty"):
        value = getattr(args, name)
        if value is not None and not (np.isfinite(value) and 0.0 <= value < 1.0):
            raise ValueError(f"--{name.replace('_', '-')} must be in [0, 1) (a fraction), got {value}")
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
    motion, start_depth = parse_reference(args.reference, args.depth, args.seed)
    plant = PlantSettings(model_kind=args.model, step_ns=int(round(1e9 / args.rate)), noise_std=noise,
                          noise_seed=args.seed, initial_state=(0.0, 0.0, 0.0, start_depth))
    if args.draw == "corners":
        draw = corner_truths(args.uncertainty, args.input_uncertainty)
        args.runs = len(draw.input_factors)
    else:
        draw = draw_truths(args.runs, args.uncertainty, args.seed, args.input_uncertainty)
    return Study(model, settings, motion, args.duration, plant, draw, args.settle, args.divergence)


def run(args: argparse.Namespace) -> int:
    study = build_study(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    modes = list(MODES) if args.mode == "both" else [args.mode]
    workers = default_workers(args.runs) if args.workers is None else args.workers
    enabled = None if args.progress == "auto" else args.progress == "on"
    results, tables, nominals = {}, {}, {}
    for mode in modes:
        bar = ProgressBar(f"{mode}, {args.runs} runs", enabled=enabled)
        results[mode] = study.run_mode(mode, progress=bar, workers=workers)
        nominals[mode] = study.run_nominal(mode, workers)
        tables[mode] = summarize(results[mode], nominals[mode])
        tables[mode]["wall_time_s"] = results[mode]["wall_time_s"]
        tables[mode]["workers"] = results[mode]["workers"]
    if isinstance(study.motion, SineMotion):
        from auv_controllers.design import required_plane

        required = np.array([required_plane(t, study.motion.amplitude, study.motion.period) for t in study.truths])
        limit = min(study.autopilot.plane_limit or study.design_model.plane_limit, study.design_model.plane_limit)
        for mode in modes:
            authority_split(tables[mode], results[mode], nominals[mode], required, limit)
    summary = {
        "config": {"runs": args.runs, "draw": args.draw, "modes": modes, "uncertainty": args.uncertainty,
                   "input_uncertainty": args.uncertainty if args.input_uncertainty is None else args.input_uncertainty,
                   "noise_std": list(study.plant.noise_std), "reference": args.reference, "seed": args.seed,
                   "duration_s": args.duration, "rate_hz": args.rate, "settle_s": args.settle,
                   "model": args.model, "feedforward": not args.no_feedforward,
                   "divergence_m": args.divergence, "growth_factor": GROWTH_FACTOR, "growth_floor_m": GROWTH_FLOOR},
        "modes": tables,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    arrays = {"factors": study.draw.factors, "input_factors": study.draw.input_factors}
    for mode, result in results.items():
        for name in METRICS:
            arrays[f"{mode}.{name}"] = result["metrics"][name]
        arrays[f"{mode}.unstable"] = result["unstable"]
        arrays[f"{mode}.nominal_rms_depth_error_m"] = nominals[mode]["metrics"]["rms_depth_error_m"]
    if isinstance(study.motion, SineMotion):
        arrays["required_plane_rad"] = required
    np.savez_compressed(out / "runs.npz", **arrays)
    written = [out / "summary.json", out / "runs.npz"]
    if not args.no_figures:
        title = (f"{args.runs} runs, ±{100 * args.uncertainty:g} % coefficients, noise {args.noise}, "
                 f"reference {args.reference}")
        written.append(plot_distribution(results, out / "error_distribution.png", title))
        for mode, result in results.items():
            limit = study.autopilot.plane_limit or study.design_model.plane_limit
            written.append(plot_noisy_run(result, out / f"noisy_run_{mode}.png",
                                          f"{mode}: run 0 with sensor noise {args.noise} (Figure 5 style)",
                                          min(limit, study.design_model.plane_limit)))
    print(format_table(tables))
    for mode in modes:
        if "authority" in tables[mode]:
            split = tables[mode]["authority"]
            labels = {"with_margin": f"needs ≤ {100 * AUTHORITY_MARGIN:.0f} % of the plane limit",
                      "near_limit": "needs up to the limit", "short_of_authority": "needs more than the limit"}
            parts = []
            for name, label in labels.items():
                entry = split[name]
                worst = entry.get("rms_over_nominal_worst")
                parts.append(f"{label}: {entry['runs']} runs" + (
                    "" if not entry["runs"] else f" (worst {'∞' if worst is None else f'{worst:.3g}'}× nominal, "
                    f"{entry['beyond_2x']} beyond 2×)"))
            print(f"{mode}, by the plane the truth needs to follow the cage — " + "; ".join(parts))
        print(f"{mode}: {args.runs} runs in {tables[mode]['wall_time_s']:.2f} s")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
