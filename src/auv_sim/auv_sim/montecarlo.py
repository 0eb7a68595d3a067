"""Monte-Carlo robustness study of the depth autopilot (the paper's section 4.4, and beyond).

N closed-loop runs, each with its own *truth*: the design (vehicle-file) model with every
hydrodynamic entry of MM and AA (:data:`~auv_dynamics.model.HYDRODYNAMIC_ENTRIES`)
multiplied by ``1 + U(−u, u)`` and the plane derivative M_δ by ``1 + U(−u_δ, u_δ)``,
white sensor noise on the measured [q, θ, w, z], and the autopilot designed on the
nominal model.  The runs go in batches through :func:`auv_sim.simulation.run_loop` (a batch
of vehicles, the same step code as ``auv sim`` and the ROS graph) or through its compiled copy
(:mod:`auv_sim.kernel`, bit for bit the same), here or on a Dask cluster
(:mod:`auv_sim.cluster`); run ``i`` equals :func:`~auv_sim.simulation.simulate` of the single
scenario with truth ``i`` and ``PlantSettings(run_index=i)`` whatever batch it is in.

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
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from distributed import Client
from threadpoolctl import threadpool_limits

from auv_controllers.autopilot import DepthAutopilot
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES
from auv_dynamics.plant import Plant
from auv_sim.cluster import (
    BLAS_THREADS,
    TASK_RUN_STEPS,
    batch_bounds,
    steps_of,
    stream_batches,
    worker_count,
)
from auv_sim.kernel import ENVELOPE_EVERY
from auv_sim.kernel import supports as kernel_supports
from auv_sim.kernel_loops import cage_reference, capture_terms, run_kernel, run_loops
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

    def part(self, first: int, stop: int) -> Draw:
        """Runs ``first`` … ``stop − 1`` of the draw."""
        return Draw(self.factors[first:stop], self.input_factors[first:stop])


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
    envelope : bool
        Keep |e| of every run every :data:`ENVELOPE_EVERY` steps (the envelope figure).
    """

    def __init__(
        self,
        settle: float,
        plane_limit: float,
        keep_run: int | None = 0,
        divergence: float = DIVERGENCE_LIMIT,
        progress=None,
        envelope: bool = True,
    ) -> None:
        self.keep_envelope = envelope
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
        self.envelope_steps = np.arange(0, n if self.keep_envelope else 0, ENVELOPE_EVERY)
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
        if k % ENVELOPE_EVERY == 0 and self.keep_envelope:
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
    """Everything a Monte-Carlo study needs (see ``auv montecarlo --help``).

    ``truths`` left empty are the draw's (:meth:`Draw.truths` of ``design_model``), and
    ``truths_from_draw`` is then true: pickled, such a study sends the draw only.
    """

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
        self.truths_from_draw = not self.truths
        if self.truths_from_draw:
            self.truths = self.draw.truths(self.design_model)

    def __getstate__(self) -> dict:
        # drawn truths are drawn again where the study is unpickled (a task's worker): a task
        # carries the draw's factors, not the matrices of every model
        state = self.__dict__.copy()
        if self.truths_from_draw:
            state["truths"] = []
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.truths_from_draw:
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
        self,
        mode: str,
        progress=None,
        keep_run: int | None = 0,
        client: Client | None = None,
        engine: str = "auto",
        envelope: bool = True,
    ) -> dict:
        """All runs of one mode; per-run metrics and flags (see :class:`MetricsRecorder`).

        Parameters
        ----------
        mode : str
            ``"lq_servo"`` or ``"smc"``.
        progress : callable(fraction) or None
            Called as batches complete (or along the one batch run here).
        keep_run : int or None
            Keep the full history of this run (the Figure-5-style plot).
        client : distributed.Client or None
            The Dask cluster that runs the batches (:func:`auv_sim.cluster.open_client`);
            None runs them in this process.
        engine : str
            ``"kernel"`` (the compiled step, :mod:`auv_sim.kernel`), ``"numpy"`` (the step code
            of the nodes, :func:`~auv_sim.simulation.run_loop`) or ``"auto"`` (the kernel where it
            covers the settings, :func:`auv_sim.kernel.supports`).
        envelope : bool
            Keep the |e|(t) envelope of every run (False: an empty one, less to send back).

        Every run keeps its truth and its noise stream (``run_index``), and the batches are
        merged in run order, so the result does not depend on the batches, the workers or the
        cluster, bit for bit. BLAS runs single-threaded in every batch (:data:`BLAS_THREADS`).
        """
        start = time.perf_counter()
        engine = self.engine(mode) if engine == "auto" else engine
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        runs = len(self.truths)
        workers = worker_count(client)
        steps = steps_of(self.duration, self.plant.step_ns)
        min_run_steps = TASK_RUN_STEPS if engine == "kernel" else NUMPY_TASK_RUN_STEPS
        batches = batch_bounds(runs, steps, workers, min_run_steps)
        if client is None and len(batches) == 1:
            with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
                result = self._run_shard(mode, 0, runs, progress, keep_run, engine, envelope)
        else:
            done = batch_progress(batches, runs, progress)
            arguments = [
                (self.batch(first, stop), mode, first, keep_run, engine, envelope)
                for first, stop in batches
            ]
            labels = [f"Monte-Carlo batch of runs {a}..{b - 1}" for a, b in batches]
            result = merge_shards(stream_batches(client, _run_batch, arguments, labels, done))
        result["wall_time_s"] = time.perf_counter() - start
        result["workers"] = workers
        result["batches"] = len(batches)
        result["engine"] = engine
        return result

    def engine(self, mode: str) -> str:
        """The engine ``"auto"`` picks for ``mode``: the kernel where it covers the settings."""
        return "kernel" if kernel_supports(self.scenario(mode)) else "numpy"

    def batch(self, first: int, stop: int) -> Study:
        """The study of runs ``first`` … ``stop − 1`` alone (what a task is sent)."""
        part = replace(self, truths=self.truths[first:stop], draw=self.draw.part(first, stop))
        part.truths_from_draw = self.truths_from_draw  # the same models, drawn again
        return part

    def run_nominal(self, mode: str, client: Client | None = None, engine: str = "auto") -> dict:
        """Every run again with the design model as its truth and the run's own noise stream:
        the paired yardstick of "within 2× of nominal" (the ratio then measures the model
        error alone, not one noise realization against another)."""
        nominal = replace(self, truths=[self.design_model] * len(self.truths))
        return nominal.run_mode(mode, keep_run=None, client=client, engine=engine, envelope=False)

    def run_paired(
        self,
        modes: Sequence[str],
        progress=None,
        keep_run: int | None = 0,
        client: Client | None = None,
        engine: str = "auto",
    ) -> dict[str, tuple[dict, dict]]:
        """Every mode and its paired nominal runs: ``{mode: (run_mode(mode), run_nominal(mode))}``.

        The same results, bit for bit, as :meth:`run_mode` and :meth:`run_nominal` mode by mode
        (``wall_time_s`` apart: here the time of the mode's stage, its nominal runs included).
        The modes the kernel runs go together (:meth:`stages`): one set of tasks, each a batch of
        runs with every such mode and its nominal run, the closed loops of a run in one
        :func:`~auv_sim.kernel.run_block` call (they share its start, its noise stream and its
        feasible reference). The other modes run one by one, as :meth:`run_mode` runs them.
        """
        paired = {}
        for stage in self.stages(modes, engine):
            if len(stage) > 1 or self._engine_of(stage[0], engine) == "kernel":
                paired.update(self._run_together(stage, progress, keep_run, client))
            else:
                mode, start = stage[0], time.perf_counter()
                kind = self._engine_of(mode, engine)
                result = self.run_mode(mode, progress, keep_run, client, kind)
                nominal = self.run_nominal(mode, client, kind)
                result["wall_time_s"] = time.perf_counter() - start  # with the nominal runs
                paired[mode] = (result, nominal)
        return {mode: paired[mode] for mode in modes}

    def stages(self, modes: Sequence[str], engine: str = "auto") -> list[list[str]]:
        """The order :meth:`run_paired` runs ``modes`` in: the kernel's modes together first,
        then each of the others alone."""
        together = [mode for mode in modes if self._engine_of(mode, engine) == "kernel"]
        return ([together] if together else []) + [[m] for m in modes if m not in together]

    def _engine_of(self, mode: str, engine: str) -> str:
        return self.engine(mode) if engine == "auto" else engine

    def all_in_kernel(self, modes: Sequence[str], engine: str = "auto") -> bool:
        """True when each of ``modes`` runs in the kernel (``engine``, or what ``auto`` picks)."""
        return all(self._engine_of(mode, engine) == "kernel" for mode in modes)

    def _run_together(
        self, modes: list[str], progress, keep_run: int | None, client: Client | None
    ) -> dict[str, tuple[dict, dict]]:
        """:meth:`run_paired` of the kernel's modes: batches of runs with every mode and its
        nominal run each."""
        start = time.perf_counter()
        runs = len(self.truths)
        workers = worker_count(client)
        loops = 2 * len(modes)
        steps = loops * steps_of(self.duration, self.plant.step_ns)  # a run's closed loops
        batches = batch_bounds(runs, steps, workers, TASK_RUN_STEPS)
        references = {mode: self.references(mode) for mode in modes}
        if client is None and len(batches) == 1:
            with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
                parts = [self._run_together_shard(modes, 0, runs, keep_run, references, progress)]
        else:
            done = batch_progress(batches, runs, progress)
            arguments = [
                (self.batch(first, stop), modes, first, keep_run, references)
                for first, stop in batches
            ]
            labels = [
                f"Monte-Carlo batch of runs {a}..{b - 1} ({', '.join(modes)})" for a, b in batches
            ]
            parts = stream_batches(client, _run_together_batch, arguments, labels, done)
        wall = time.perf_counter() - start
        paired = {}
        for mode in modes:
            result = merge_shards([part[mode][0] for part in parts])
            nominal = merge_shards([part[mode][1] for part in parts])
            for merged in (result, nominal):
                merged.update(wall_time_s=wall, workers=workers, batches=len(batches))
                merged["engine"] = "kernel"
            paired[mode] = (result, nominal)
        return paired

    def references(self, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's run-independent reference of ``mode``, computed once for every batch:
        (:func:`~auv_sim.kernel_loops.cage_reference`,
        :func:`~auv_sim.kernel_loops.capture_terms`)."""
        scenario = self.scenario(mode)
        step_ns = scenario.plant.step_ns
        times = np.arange(steps_of(self.duration, step_ns)) * step_ns
        autopilot = DepthAutopilot(scenario.design_model, scenario.autopilot, step_ns)
        cage = scenario.motion.sample(times * 1e-9)
        return cage_reference(autopilot, cage, times), capture_terms(autopilot, times)

    def _run_together_shard(
        self,
        modes: list[str],
        first: int,
        stop: int,
        keep_run: int | None,
        references: dict[str, tuple[np.ndarray, np.ndarray]],
        progress=None,
    ) -> dict[str, tuple[dict, dict]]:
        """Runs ``first`` … ``stop − 1`` of every mode and of its nominal run, in the kernel."""
        settings = replace(self.plant, run_index=self.plant.run_index + first)
        nominal_truths = [self.design_model] * (stop - first)
        local_keep = (
            keep_run - first if keep_run is not None and first <= keep_run < stop else None
        )
        plants, autopilots, recorders, loop_references = [], [], [], []
        for mode in modes:
            scenario = self.scenario(mode)
            for truths, keep, envelope in (
                (self.truths[first:stop], local_keep, True),
                (nominal_truths, None, False),
            ):
                autopilot = DepthAutopilot(
                    scenario.design_model, scenario.autopilot, scenario.plant.step_ns
                )
                plants.append(Plant(truths, settings))
                autopilots.append(autopilot)
                recorders.append(
                    MetricsRecorder(
                        self.settle, autopilot.plane_limit, keep, self.divergence, None, envelope
                    )
                )
                loop_references.append(references[mode])
        recorders[0].progress = progress
        with np.errstate(all="ignore"):  # a diverging run overflows; it is masked, not fatal
            results = run_loops(
                plants, autopilots, self.motion, self.duration, recorders, loop_references
            )
        return {mode: (results[2 * i], results[2 * i + 1]) for i, mode in enumerate(modes)}

    def _run_shard(
        self,
        mode: str,
        first: int,
        stop: int,
        progress,
        keep_run: int | None,
        engine: str = "numpy",
        envelope: bool = True,
    ) -> dict:
        """Runs ``first`` … ``stop − 1`` (indices of the whole study) as one batch."""
        scenario = self.scenario(mode)
        plant = Plant(
            self.truths[first:stop],
            replace(scenario.plant, run_index=self.plant.run_index + first),
        )
        autopilot = DepthAutopilot(
            scenario.design_model, scenario.autopilot, scenario.plant.step_ns
        )
        local_keep = (
            keep_run - first if keep_run is not None and first <= keep_run < stop else None
        )
        recorder = MetricsRecorder(
            self.settle, autopilot.plane_limit, local_keep, self.divergence, progress, envelope
        )
        with np.errstate(all="ignore"):  # a diverging run overflows; it is masked, not fatal
            if engine == "kernel":
                return run_kernel(plant, autopilot, scenario.motion, scenario.duration, recorder)
            return run_loop(
                plant, autopilot, scenario.motion, scenario.duration, recorder=recorder
            )


ENGINES = ("kernel", "numpy")
NUMPY_TASK_RUN_STEPS = 6_000_000
"""Run-steps per task at least with the numpy engine: its fixed cost per batched step
(~0.3 ms) is paid by every task, so a task of fewer than ~1000 runs of 60 s is mostly overhead."""


def batch_progress(batches: list[tuple[int, int]], runs: int, progress) -> Callable[[int], None]:
    """The callback of :func:`stream_batches`: batch ``i`` done → ``progress(runs done / runs)``."""
    finished = [0]

    def done(i: int) -> None:
        finished[0] += batches[i][1] - batches[i][0]
        if progress is not None:
            progress(finished[0] / runs)

    return done


def default_workers(runs: int) -> int:
    """Local workers for ``runs`` runs: one per CPU (at most 8), one below 200 runs (starting
    the cluster costs more). Processes, or threads of this process where every stage runs in
    the compiled kernel (:func:`~auv_sim.cluster.open_client`)."""
    cpus = os.cpu_count() or 1
    return (
        1 if runs < MIN_RUNS_PER_WORKER * 2 else max(1, min(8, cpus, runs // MIN_RUNS_PER_WORKER))
    )


MIN_RUNS_PER_WORKER = 100
"""Runs below which a worker process is not worth starting."""


def _run_batch(
    study: Study, mode: str, first: int, keep_run: int | None, engine: str, envelope: bool
) -> dict:
    """One task: the runs of ``study`` (a :meth:`Study.batch`), ``first`` the index of its
    first run in the whole study (its noise streams)."""
    study = replace(study, plant=replace(study.plant, run_index=study.plant.run_index + first))
    local_keep = None if keep_run is None else keep_run - first
    if local_keep is not None and not 0 <= local_keep < len(study.truths):
        local_keep = None
    with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
        return study._run_shard(mode, 0, len(study.truths), None, local_keep, engine, envelope)


def _run_together_batch(
    study: Study,
    modes: list[str],
    first: int,
    keep_run: int | None,
    references: dict[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, tuple[dict, dict]]:
    """One task of :meth:`Study.run_paired`: the runs of ``study`` (a :meth:`Study.batch`),
    ``first`` the index of its first run in the whole study."""
    study = replace(study, plant=replace(study.plant, run_index=study.plant.run_index + first))
    local_keep = None if keep_run is None else keep_run - first
    with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
        return study._run_together_shard(modes, 0, len(study.truths), local_keep, references)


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
