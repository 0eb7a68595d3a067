"""Monte-Carlo robustness study of the depth autopilot (the paper's section 4.4, and beyond).

N closed-loop runs, each with its own *truth*: the design (vehicle-file) model with every
hydrodynamic entry of MM and AA (:data:`~auv_dynamics.model.HYDRODYNAMIC_ENTRIES`)
multiplied by ``1 + U(−u, u)`` and the plane derivative M_δ by ``1 + U(−u_δ, u_δ)``,
white sensor noise on the measured [q, θ, w, z], and the autopilot designed on the
nominal model.  All N runs go through :func:`auv_sim.simulation.run_loop` at once
(one batch of N vehicles, the same step code as ``auv sim`` and the ROS graph), so run
``i`` of the batch equals :func:`~auv_sim.simulation.simulate` of the single scenario
with truth ``i`` and ``PlantSettings(run_index=i)``.

Per-run metrics (reduced step by step, so no (steps × runs × 4) history is kept):

* ``rms_depth_error_m``, ``peak_depth_error_m``: of e = z − z_ref after the settling
  window (``--settle``), true depth (not the measured one);
* ``plane_rms_rad``, ``saturation_fraction`` (time with |δ| ≥ 0.999·limit),
  ``plane_rate_rms_rad_s`` (RMS of Δδ/Δt): of the commanded plane over the whole run.
  Same definitions as :mod:`auv_sim.metrics`.

A run is **unstable** when, at any step, its state is not finite or |e| exceeds
``--divergence`` (50 m), or when its error grows: the peak |e| of the last quarter of
the run is more than twice that of the third quarter and above 0.5 m.  Unstable runs
are masked: the table's median / 95th percentile / worst are over the stable runs, and
``unstable_fraction`` counts the others.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import pickle
import time
import traceback
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from auv_controllers.autopilot import DepthAutopilot
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES
from auv_dynamics.plant import Plant
from auv_sim.metrics import SATURATION_TOLERANCE
from auv_sim.simulation import Scenario, run_loop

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
METRICS = (
    "rms_depth_error_m",
    "peak_depth_error_m",
    "plane_rms_rad",
    "saturation_fraction",
    "plane_rate_rms_rad_s",
)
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


def draw_truths(
    runs: int, uncertainty: float, seed: int, input_uncertainty: float | None = None
) -> Draw:
    """Uniform multipliers ``1 + U(−u, u)`` from ``numpy.random.default_rng(seed)``.

    Run 0 of a draw does not depend on N: factors are drawn run by run (row-major).
    """
    u_input = uncertainty if input_uncertainty is None else input_uncertainty
    rng = np.random.default_rng(seed)
    raw = rng.uniform(-1.0, 1.0, (runs, len(HYDRODYNAMIC_ENTRIES) + 1))
    return Draw(1.0 + uncertainty * raw[:, :-1], 1.0 + u_input * raw[:, -1])


def corner_truths(uncertainty: float, input_uncertainty: float | None = None) -> Draw:
    """Every corner of the uncertainty box: each hydrodynamic entry and M_δ at 1 ± u.

    2^(n+1) runs (1024 for the nine entries and M_δ) in ``itertools.product`` order of the
    signs (−1 before +1, the last column M_δ): the extremes a uniform draw rarely reaches.
    """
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

    def __init__(
        self,
        settle: float,
        plane_limit: float,
        keep_run: int | None = 0,
        divergence: float = DIVERGENCE_LIMIT,
        progress=None,
    ) -> None:
        self.settle = float(settle)
        self.plane_limit = float(plane_limit)
        self.keep_run = keep_run
        self.divergence = float(divergence)
        self.progress = progress

    def start(self, times_ns: np.ndarray, cage, batch_shape: tuple[int, ...]) -> None:
        n = len(times_ns)
        shape = batch_shape
        self.n_steps = n
        self.times = times_ns * 1e-9
        self.cage_depth = np.asarray(cage.depth, float)
        self.dt = float(self.times[1] - self.times[0]) if n > 1 else 1.0
        self.first_settled = int(
            np.searchsorted(self.times - self.times[0], self.settle, side="left")
        )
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
        self.kept = (
            {
                name: np.empty((n, 4) if name in ("state", "measured") else n)
                for name in ("state", "measured", "reference", "plane")
            }
            if keep
            else None
        )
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
                "rms_depth_error_m": np.sqrt(self.sum_e2 / settled)
                if settled
                else np.full_like(self.sum_e2, np.nan),
                "peak_depth_error_m": self.peak_settled
                if settled
                else np.full_like(self.sum_e2, np.nan),
                "plane_rms_rad": np.sqrt(self.sum_d2 / n),
                "saturation_fraction": self.saturated_steps / max(1, n - 1),
                "plane_rate_rms_rad_s": np.sqrt(self.sum_rate2 / max(1, n - 1)) / self.dt,
            }
            growing = (self.peak_q4 > GROWTH_FACTOR * self.peak_q3) & (self.peak_q4 > GROWTH_FLOOR)
            finite = np.isfinite(self.last_state).all(axis=-1) & np.isfinite(self.peak_all)
            diverged = ~finite | (self.peak_all > self.divergence)
        if self.progress is not None:
            self.progress(1.0)
        return {
            "metrics": metrics,
            "unstable": diverged | growing,
            "diverged": diverged,
            "growing": growing,
            "envelope_time": self.times[self.envelope_steps],
            "envelope": self.envelope,
            "kept": self.kept,
            "time": self.times,
        }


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
        """The :class:`~auv_sim.simulation.Scenario` of the batch, or of run ``run`` alone."""
        settings = self.autopilot.with_changes(mode=mode)
        if run is None:
            return Scenario(
                self.design_model,
                settings,
                self.motion,
                self.duration,
                plant=self.plant,
                truth=self.truths,
            )
        return Scenario(
            self.design_model,
            settings,
            self.motion,
            self.duration,
            plant=replace(self.plant, run_index=run),
            truth=self.truths[run],
        )

    def run_mode(
        self, mode: str, progress=None, keep_run: int | None = 0, workers: int = 1
    ) -> dict:
        """All runs of one mode at once; per-run metrics and flags (see :class:`MetricsRecorder`).

        ``workers`` > 1 splits the runs into that many contiguous shards, each a batch in its
        own forked process (this one runs the first); every run keeps its truth and its noise
        stream (``run_index`` offset), so the result is identical to one batch.

        BLAS runs single-threaded meanwhile (:data:`BLAS_THREADS`): the parallelism is the
        processes.
        """
        start = time.perf_counter()
        shards = shard_bounds(len(self.truths), workers)
        with threadpool_limits(
            limits=BLAS_THREADS, user_api="blas"
        ):  # inherited by the forked workers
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
        scenario = self.scenario(mode)
        plant = Plant(self.truths[first:stop], replace(scenario.plant, run_index=first))
        autopilot = DepthAutopilot(
            scenario.design_model, scenario.autopilot, scenario.plant.step_ns
        )
        local_keep = (
            keep_run - first if keep_run is not None and first <= keep_run < stop else None
        )
        recorder = MetricsRecorder(
            self.settle, autopilot.plane_limit, local_keep, self.divergence, progress
        )
        with np.errstate(all="ignore"):  # a diverging run overflows; it is masked, not fatal
            return run_loop(
                plant, autopilot, scenario.motion, scenario.duration, recorder=recorder
            )


def default_workers(runs: int) -> int:
    """Processes for ``runs`` runs: one per CPU (at most 8), one below 200 runs (a fork costs more)."""
    return (
        1
        if runs < MIN_RUNS_PER_WORKER * 2
        else max(1, min(8, os.cpu_count() or 1, runs // MIN_RUNS_PER_WORKER))
    )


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


def _run_forked(
    study: Study, mode: str, shards: list[tuple[int, int]], progress, keep_run: int | None
) -> dict:
    """Shard 0 here (with the progress bar), the others in forked children; results merged in run order."""
    context = multiprocessing.get_context(
        "fork"
    )  # the study and its imports are inherited, not re-imported
    children = []
    for first, stop in shards[1:]:
        reader, writer = context.Pipe(duplex=False)
        with (
            warnings.catch_warnings()
        ):  # Python ≥ 3.12 warns about fork with threads (BLAS pools, limited to BLAS_THREADS)
            warnings.simplefilter("ignore", DeprecationWarning)
            child = context.Process(
                target=_shard_child, args=(study, mode, first, stop, keep_run, writer), daemon=True
            )
            child.start()
        writer.close()
        children.append((child, reader))
    try:
        parts = [study._run_shard(mode, shards[0][0], shards[0][1], progress, keep_run)]
        for (first, stop), (child, reader) in zip(shards[1:], children):
            try:
                status, payload = pickle.loads(reader.recv_bytes())
            except EOFError:
                raise RuntimeError(
                    f"Monte-Carlo worker for runs {first}..{stop - 1} died "
                    f"(exit code {child.exitcode})"
                ) from None
            if status != "ok":
                raise RuntimeError(
                    f"Monte-Carlo worker for runs {first}..{stop - 1} failed: {payload}"
                )
            parts.append(payload)
    finally:
        for child, reader in children:
            reader.close()
            child.join(timeout=5)
            if child.is_alive():
                child.kill()
                child.join()
    return merge_shards(parts)


def _shard_child(
    study: Study, mode: str, first: int, stop: int, keep_run: int | None, writer
) -> None:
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
    return {
        "metrics": {
            name: np.concatenate([p["metrics"][name] for p in parts]) for name in first["metrics"]
        },
        "unstable": np.concatenate([p["unstable"] for p in parts]),
        "diverged": np.concatenate([p["diverged"] for p in parts]),
        "growing": np.concatenate([p["growing"] for p in parts]),
        "envelope_time": first["envelope_time"],
        "envelope": np.concatenate([p["envelope"] for p in parts], axis=1),
        "kept": kept,
        "time": first["time"],
    }


def nominal_ratio(result: dict, nominal: dict) -> np.ndarray:
    """Each run's RMS depth error over its paired nominal run's (∞ for an unstable run)."""
    rms = np.asarray(result["metrics"]["rms_depth_error_m"], float)
    reference = np.asarray(nominal["metrics"]["rms_depth_error_m"], float)
    return np.where(
        np.asarray(result["unstable"], bool) | ~np.isfinite(rms), np.inf, rms / reference
    )


def summarize(result: dict, nominal: dict | None = None) -> dict:
    """Median, 95th percentile and worst of every metric over the stable runs, and the unstable fraction.

    With ``nominal`` (:meth:`Study.run_nominal`'s result): the nominal RMS depth error, and
    every run's RMS over its paired nominal run's (median/p95/worst over all runs; an
    unstable run is ∞) with the count beyond 2×.
    """
    table = _summarize(result)
    if nominal is not None:
        reference = np.asarray(nominal["metrics"]["rms_depth_error_m"], float)
        table["nominal_rms_depth_error_m"] = {
            "median": float(np.median(reference)),
            "p95": float(np.percentile(reference, 95)),
            "worst": float(np.max(reference)),
        }
        ratio = nominal_ratio(result, nominal)
        with np.errstate(invalid="ignore"):  # interpolating between two unstable (∞) runs
            p95 = float(np.percentile(ratio, 95, method="higher"))
        finite = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731  (JSON has no ∞: an unstable run)
        table["rms_over_nominal"] = {
            "median": finite(np.median(ratio)),
            "p95": finite(p95),
            "worst": finite(np.max(ratio)),
            "beyond_2x": int(np.count_nonzero(ratio > 2.0)),
        }
    return table


AUTHORITY_MARGIN = 0.8
"""A truth is "within authority" of a sine cage when following it perfectly needs at most this
share of the plane limit (:func:`~auv_controllers.design.required_plane`)."""


def authority_split(
    table: dict, result: dict, nominal: dict, required: np.ndarray, limit: float
) -> None:
    """Add ``table["authority"]``: the RMS / paired nominal ratio over the runs whose truth can
    follow the cage with a margin (required plane ≤ AUTHORITY_MARGIN × limit), those within
    the limit without it, and those short of authority (required > limit)."""
    rms = np.asarray(result["metrics"]["rms_depth_error_m"], float)
    ratio = nominal_ratio(result, nominal)
    classes = {
        "with_margin": required <= AUTHORITY_MARGIN * limit,
        "near_limit": (required > AUTHORITY_MARGIN * limit) & (required <= limit),
        "short_of_authority": required > limit,
    }
    split = {
        "margin": AUTHORITY_MARGIN,
        "plane_limit_rad": limit,
        "required_plane_rad": {
            "median": float(np.median(required)),
            "worst": float(np.max(required)),
        },
    }
    for name, selected in classes.items():
        values = ratio[selected]
        entry = {"runs": int(selected.sum())}
        if values.size:
            worst = float(np.max(values))
            entry.update(
                {
                    "rms_over_nominal_median": float(np.median(values)),
                    "rms_over_nominal_worst": worst if np.isfinite(worst) else None,
                    "beyond_2x": int(np.count_nonzero(values > 2.0)),
                    "rms_worst_m": float(np.max(rms[selected])),
                }
            )
        split[name] = entry
    table["authority"] = split


def _summarize(result: dict) -> dict:
    unstable = np.asarray(result["unstable"], bool)
    stable = ~unstable
    table: dict = {
        "runs": int(unstable.size),
        "unstable_runs": int(unstable.sum()),
        "unstable_fraction": float(unstable.mean()) if unstable.size else float("nan"),
    }
    for name in METRICS:
        values = np.asarray(result["metrics"][name], float)[stable]
        if values.size:
            table[name] = {
                "median": float(np.median(values)),
                "p95": float(np.percentile(values, 95)),
                "worst": float(np.max(values)),
            }
        else:
            table[name] = {"median": None, "p95": None, "worst": None}
    return table


def format_table(tables: dict[str, dict]) -> str:
    """The per-mode tables as one markdown table."""
    lines = ["| mode | metric | median | p95 | worst |", "|---|---|---|---|---|"]
    for mode, table in tables.items():
        for name in METRICS:
            row = table[name]
            cells = [
                "—" if row[k] is None else f"{row[k]:.4g}" for k in ("median", "p95", "worst")
            ]
            lines.append(f"| {mode} | {name} | " + " | ".join(cells) + " |")
        lines.append(
            f"| {mode} | unstable runs | {table['unstable_runs']} / {table['runs']} "
            f"({100 * table['unstable_fraction']:.1f} %) | | |"
        )
        if "rms_over_nominal" in table:
            ratio = table["rms_over_nominal"]
            cells = [
                "∞ (unstable)" if ratio[k] is None else f"{ratio[k]:.3g}"
                for k in ("median", "p95", "worst")
            ]
            nominal = table["nominal_rms_depth_error_m"]
            lines.append(
                f"| {mode} | nominal RMS (design model, same noise) | {nominal['median']:.4g} | "
                f"{nominal['p95']:.4g} | {nominal['worst']:.4g} |"
            )
            lines.append(f"| {mode} | RMS / paired nominal | " + " | ".join(cells) + " |")
            lines.append(
                f"| {mode} | beyond 2× nominal | {ratio['beyond_2x']} / {table['runs']} | | |"
            )
    return "\n".join(lines)
