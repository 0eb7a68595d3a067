"""The Monte-Carlo step kernel: the closed loops of one run compiled with numba.

The same arithmetic as the nodes' numpy step code (:func:`auv_sim.simulation.run_loop` with
:class:`~auv_dynamics.plant.Plant` and :class:`~auv_controllers.autopilot.DepthAutopilot`),
one run at a time in compiled loops instead of a batch of numpy calls per step. A run's loops
that share its start, noise and feasible reference (each mode of a study and its paired nominal
run) step together in one call (:func:`run_group`), each with its own truth and law:

* the plant: exact ZOH of the run's truth, the plane actuator's angle and rate limits, white
  sensor noise drawn from the run's own generator (``default_rng([noise_seed, run])``, the
  stream :meth:`~auv_dynamics.plant.Plant.measure` uses);
* the autopilot: the feasible reference (the inverse and its LQ tracker, limited), the capture
  blend, the LQ servo or the SMC law, the command limits;
* the metrics of :class:`~auv_sim.montecarlo.MetricsRecorder`, reduced step by step.

The cage reference does not depend on the run: it comes from the autopilot's own cage
estimator, fed once per batch in numpy. The kernel covers the settings of :func:`supports`
(the paper's design, ``config/autopilot_paper.yaml``, with the linear model); the others
(Kalman filter, internal model, authority governor, MPC, nonlinear model) run the numpy
step code. ``tests/test_kernel.py`` checks that both give the same trajectories (1e-12 m).
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import numpy as np

from auv_controllers.reference import smoothstep
from auv_dynamics.einsum import einsum
from auv_dynamics.integrators import ZeroOrderHold
from auv_dynamics.states import N_STATES, State


def _cache_dir() -> str:
    """A writable place for numba's compiled cache: the venv's (``sys.prefix``), else ~/.cache."""
    for base in (Path(sys.prefix) / "var" / "cache", Path.home() / ".cache"):
        path = base / "auv_numba"
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK):
            return str(path)
    return str(Path.cwd() / ".numba_cache")


# numba reads NUMBA_CACHE_DIR when it is imported: set before (a user's own setting wins)
os.environ.setdefault("NUMBA_CACHE_DIR", _cache_dir())

import numba  # noqa: E402  (after NUMBA_CACHE_DIR)

MODE_CODES = {"lq_servo": 0, "smc": 1}
ENVELOPE_EVERY = 10
"""Keep |e| of every run every this many steps for the error-envelope figure."""
ACCUMULATORS = (
    "sum_e2",
    "peak_settled",
    "peak_q3",
    "peak_q4",
    "peak_all",
    "sum_d2",
    "saturated_steps",
    "sum_rate2",
)
"""The running sums of :class:`~auv_sim.montecarlo.MetricsRecorder`, in the kernel's order."""


def supports(scenario) -> bool:
    """True when the kernel computes what the numpy step code does for ``scenario``, bit for bit.

    Linear truth, LQ servo or SMC, no Kalman filter, no internal model, no authority governor,
    no mode switch; and numpy's einsum sums as the kernel does (:func:`sums_like_einsum`).
    """
    settings = scenario.autopilot
    return (
        scenario.plant.model_kind == "linear"
        and settings.mode in MODE_CODES
        and not settings.uses_estimator
        and not settings.uses_internal_model
        and settings.authority_governor == "off"
        and not scenario.switches
        and sums_like_einsum()
    )


@numba.njit(cache=True, inline="always")
def _limit(command: float, previous: float, limit: float, max_move: float) -> float:
    """:func:`auv_dynamics.actuator.limit_plane` of one vehicle (``max_move`` = rate · step)."""
    if not np.isfinite(command):
        command = previous
    moved = command - previous
    if max_move != np.inf:
        if moved < -max_move:
            moved = -max_move
        if moved > max_move:
            moved = max_move
    moved += previous
    if limit != np.inf:
        if moved < -limit:
            moved = -limit
        if moved > limit:
            moved = limit
    return moved


@numba.njit(cache=True, inline="always")
def _row(x: np.ndarray, matrix: np.ndarray, i: int) -> float:
    """x·matrix[i], summed as numpy's einsum sums four terms on x86-64 builds with AVX
    ((0 + 2) + (1 + 3), two SIMD lanes): the nodes' arithmetic bit for bit
    (:func:`sums_like_einsum`). Indexed, not a row view (a view costs a reference count)."""
    return (x[0] * matrix[i, 0] + x[2] * matrix[i, 2]) + (
        x[1] * matrix[i, 1] + x[3] * matrix[i, 3]
    )


@numba.njit(cache=True, inline="always")
def _stacked_row(x: np.ndarray, stack: np.ndarray, v: int, i: int) -> float:
    """:func:`_row` of ``stack[v]`` (the same sum), indexed."""
    return (x[0] * stack[v, i, 0] + x[2] * stack[v, i, 2]) + (
        x[1] * stack[v, i, 1] + x[3] * stack[v, i, 3]
    )


@numba.njit(cache=True)
def _rows(x: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    out = np.empty(matrix.shape[0])
    for i in range(matrix.shape[0]):
        out[i] = _row(x, matrix, i)
    return out


@functools.cache
def sums_like_einsum() -> bool:
    """True when :func:`_row` gives numpy's ``einsum("...j,ij->...i")`` bit for bit here
    (checked on random data once per process); otherwise ``engine="auto"`` keeps numpy."""
    rng = np.random.default_rng(0)
    x, matrix = rng.standard_normal(4) * 1e3, rng.standard_normal((256, 4))
    return bool(np.array_equal(_rows(x, matrix), einsum("...j,ij->...i", x, matrix)))


@numba.njit(cache=True, inline="always")
def _peak(peak: float, value: float) -> float:
    """``np.maximum``: NaN wins."""
    if np.isnan(peak) or np.isnan(value):
        return np.nan
    return value if value > peak else peak


@numba.njit(cache=True)
def run_group(state0, rng, noise_std, shared, loops, out, kept):
    """One run of L closed loops that share the run's start, noise and feasible reference.

    The loops of a group differ only in their truth and their law (a mode and its paired
    nominal run, each law of a study: :func:`run_loops`). Per step the run's generator draws
    one sample of 4 (the stream of :meth:`~auv_dynamics.plant.Plant.measure`; numba's
    ``standard_normal`` is numpy's, bit for bit), and the feasible reference, which after the
    first step does not depend on the vehicle, is computed once; each loop then does the
    arithmetic of one run of the numpy step code.

    state0 (4,): the start, common to the loops. noise_std (4,).
    shared: (reference (3, n): the cage reference depth, rate, acceleration at each step;
    capture (6, n): the capture blend's terms that do not depend on the run
    (:func:`capture_terms`); reference_model (10, 4): A_d (4 rows), b_d, c·A, c·A², K_m, B,
    A[z] of the reference model).
    loops: (truths (L, 6, 4): rows 0–3 A_d, row 4 b_d, row 5 d_d of each loop's truth (ZOH over
    one step); law (L, 7, 4): LQ gain G, SMC surface s, sᵀA, A rows 0–3 of the design model;
    scalars (L, 16), indices (L, 9): see :func:`loop_arrays`; the feasible reference's are
    loop 0's, equal in every loop of a group). Loop ``v`` is the group's vehicle ``v``.
    out: (accumulators (L, 8), envelope (L, steps // 10 + …), last_state (L, 4)), filled.
    kept: (state (L, n, 4), measured (L, n, 4), plane (L, n)): the run's history when they
    have rows.
    """
    reference, capture, reference_model = shared
    truths, law, scalars, indices = loops
    accumulators, envelope, last_state = out
    kept_state, kept_measured, kept_plane = kept
    n_loops = truths.shape[0]
    feedforward = indices[0, 2]
    n = indices[0, 3]
    every = indices[0, 8]
    ff_limit = scalars[0, 4]
    ff_rate = scalars[0, 5]
    c_ab = scalars[0, 6]
    position_gain = scalars[0, 7]
    rate_gain = scalars[0, 8]
    capture_time = scalars[0, 9]
    decay = scalars[0, 10]
    step = scalars[0, 15]
    has_noise = indices[0, 7] != 0
    keep = kept_state.shape[1] > 0
    any_smc = False
    for v in range(n_loops):
        if indices[v, 1] == 1:
            any_smc = True

    x = np.empty((n_loops, 4))
    for v in range(n_loops):
        for j in range(4):
            x[v, j] = state0[j]
    measured = np.empty(4)  # of the loop being stepped
    state = np.empty(4)
    noise = np.zeros(4)
    next_x = np.empty(4)
    x_m = np.empty(4)  # feasible reference x_m, and the inverse x_i
    x_i = np.empty(4)
    scratch = np.empty(4)
    ref_state = np.zeros(4)
    ref_rate = np.zeros(4)
    plant_plane = np.zeros(n_loops)
    last_plane = np.zeros(n_loops)
    previous_command = np.zeros(n_loops)
    sums = np.zeros((n_loops, 8))  # the order of ACCUMULATORS
    plane_m = 0.0
    plane_i = 0.0
    depth0 = 0.0
    rate0 = 0.0
    capturing = capture_time > 0.0
    for k in range(n):
        if has_noise:  # Plant.measure: the run's generator, one sample of 4 per step
            for j in range(4):
                noise[j] = rng.standard_normal() * noise_std[j]
        depth_ref = reference[0, k]
        # -- DepthAutopilot.compute: the reference trajectory (x_ref, ẋ_ref, δ_ff)
        if feedforward:
            if k == 0:  # FeasibleReference.reset at the vehicle's state, capture origin there
                for j in range(4):  # the start and the noise are the group's: loop 0's
                    measured[j] = x[0, j] + noise[j] if has_noise else x[0, j]
                for j in range(4):
                    x_i[j] = measured[j]
                    x_m[j] = measured[j]
                plane_i = last_plane[0]
                plane_m = last_plane[0]
                depth0 = measured[State.Z]
                rate0 = _row(measured, reference_model, 9)
                model_step = 0.01
            else:  # both copies advance over the step, planes held
                for i in range(4):
                    scratch[i] = _row(x_i, reference_model, i) + reference_model[4, i] * plane_i
                for i in range(4):
                    x_i[i] = scratch[i]
                for i in range(4):
                    scratch[i] = _row(x_m, reference_model, i) + reference_model[4, i] * plane_m
                for i in range(4):
                    x_m[i] = scratch[i]
                model_step = step
            rate_ref = reference[1, k]
            accel_ref = reference[2, k]
            if capturing:  # DepthAutopilot._captured
                if capture[0, k] == 0.0:
                    capturing = False
                else:
                    fade = capture[1, k]
                    origin = depth0 + rate0 * decay * capture[2, k]
                    origin_rate = rate0 * fade
                    origin_accel = -rate0 * fade / decay
                    blend = capture[3, k]
                    blend_rate = capture[4, k]
                    blend_accel = capture[5, k]
                    gap = depth_ref - origin
                    gap_rate = rate_ref - origin_rate
                    gap_accel = accel_ref - origin_accel
                    depth_c = origin + blend * gap
                    rate_c = origin_rate + blend * gap_rate + blend_rate * gap
                    accel_c = (
                        origin_accel
                        + blend * gap_accel
                        + 2 * blend_rate * gap_rate
                        + blend_accel * gap
                    )
                    depth_ref_c, rate_ref_c, accel_ref_c = depth_c, rate_c, accel_c
            if not capturing:
                depth_ref_c, rate_ref_c, accel_ref_c = depth_ref, rate_ref, accel_ref
            # ReferenceModel.plane_for (no limits on the inverse), then the tracker
            error = depth_ref_c - x_i[State.Z]
            rate_command = rate_ref_c + position_gain * error
            accel = accel_ref_c + rate_gain * (rate_command - _row(x_i, reference_model, 5))
            wanted = (accel - _row(x_i, reference_model, 6)) / c_ab
            plane_i = _limit(wanted, plane_i, np.inf, np.inf * model_step)
            for j in range(4):
                scratch[j] = x_i[j] - x_m[j]
            wanted = plane_i + _row(scratch, reference_model, 7)
            plane_m = _limit(wanted, plane_m, ff_limit, ff_rate * model_step)
            plane_ff = plane_m
            for j in range(4):
                ref_state[j] = x_m[j]
            if any_smc:
                for i in range(4):
                    ref_rate[i] = (
                        _stacked_row(ref_state, law, 0, 3 + i) + reference_model[8, i] * plane_ff
                    )
        else:
            for j in range(4):
                ref_state[j] = 0.0
                ref_rate[j] = 0.0
            ref_state[State.Z] = depth_ref
            ref_rate[State.Z] = reference[1, k]
            plane_ff = 0.0
        for v in range(n_loops):
            for j in range(4):  # Plant.measure
                state[j] = x[v, j]
                measured[j] = state[j] + noise[j] if has_noise else state[j]
            # -- the law, then the command limits
            for j in range(4):
                scratch[j] = measured[j] - ref_state[j]
            if indices[v, 1] == 0:
                command = plane_ff - _stacked_row(scratch, law, v, 0)
            else:
                sigma = _stacked_row(scratch, law, v, 1)
                drift = _stacked_row(measured, law, v, 2) - _stacked_row(ref_rate, law, v, 1)
                ratio = sigma / scalars[v, 13]
                if ratio < -1.0:
                    ratio = -1.0
                if ratio > 1.0:
                    ratio = 1.0
                command = -(drift + scalars[v, 12] * ratio) / scalars[v, 11]
            plane = _limit(command, last_plane[v], scalars[v, 2], scalars[v, 3])
            last_plane[v] = plane
            # -- MetricsRecorder.record
            e = state[State.Z] - depth_ref
            abs_e = abs(e)
            sums[v, 4] = _peak(sums[v, 4], abs_e)
            if k >= indices[v, 4]:
                sums[v, 0] += e * e
                sums[v, 1] = _peak(sums[v, 1], abs_e)
            if k >= indices[v, 6]:
                sums[v, 3] = _peak(sums[v, 3], abs_e)
            elif k >= indices[v, 5]:
                sums[v, 2] = _peak(sums[v, 2], abs_e)
            sums[v, 5] += plane * plane
            if k < n - 1 and abs(plane) >= scalars[v, 14]:
                sums[v, 6] += 1.0
            if k > 0:
                rate = plane - previous_command[v]
                sums[v, 7] += rate * rate
            previous_command[v] = plane
            if k % every == 0 and envelope.shape[1]:
                envelope[v, k // every] = abs_e
            if keep:
                for j in range(4):
                    kept_state[v, k, j] = state[j]
                    kept_measured[v, k, j] = measured[j]
                kept_plane[v, k] = plane
            if k == n - 1:
                continue  # the state the last step recorded (MetricsRecorder.last_state)
            # -- Plant.step: the actuator, then the exact ZOH of the truth
            plant_plane[v] = _limit(plane, plant_plane[v], scalars[v, 0], scalars[v, 1])
            for i in range(4):
                next_x[i] = (
                    _stacked_row(state, truths, v, i)
                    + truths[v, 4, i] * plant_plane[v]
                    + truths[v, 5, i]
                )
            for i in range(4):
                x[v, i] = next_x[i]
    for v in range(n_loops):
        for j in range(8):
            accumulators[v, j] = sums[v, j]
        for j in range(4):
            last_state[v, j] = x[v, j]


def cage_reference(autopilot, cage, times_ns: np.ndarray) -> np.ndarray:
    """(3, n): depth, rate, acceleration of the reference the autopilot computes at each step.

    The autopilot's own cage estimator fed as :func:`~auv_sim.simulation.run_loop` feeds it
    (one sample per step, then the reference at the step's stamp): it does not depend on the run.
    """
    depth, rate = np.asarray(cage.depth, float), np.asarray(cage.heave_rate, float)
    out = np.empty((3, len(times_ns)))
    estimator = autopilot.reference_estimator
    offset = autopilot.settings.depth_offset
    for k, t_ns in enumerate(times_ns.tolist()):
        autopilot.update_reference(t_ns, depth[k], rate[k])
        signal = estimator.at(t_ns, offset)
        out[0, k] = float(signal.depth)
        out[1, k] = float(signal.rate)
        out[2, k] = float(signal.acceleration)
    return out


def capture_terms(autopilot, times_ns: np.ndarray) -> np.ndarray:
    """(6, n): for each step, [capturing, fade, 1 − fade, s(τ), ṡ, s̈] of
    :meth:`~auv_controllers.autopilot.DepthAutopilot._captured`, the same expressions (so the
    same bits), from the first step (where the capture starts) until τ ≥ 1."""
    duration = autopilot.settings.capture_time
    decay = autopilot.CAPTURE_RATE_DECAY
    out = np.zeros((6, len(times_ns)))
    if duration <= 0:
        return out
    start_ns = int(times_ns[0])
    for k, now_ns in enumerate(times_ns.tolist()):
        elapsed = (now_ns - start_ns) * 1e-9
        tau = elapsed / duration
        if tau >= 1.0:
            break
        fade = np.exp(-elapsed / decay)
        out[:, k] = (
            1.0,
            fade,
            1.0 - fade,
            smoothstep(tau),
            30 * tau**2 * (1 - tau) ** 2 / duration,
            60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2,
        )
    return out


def loop_arrays(plant, autopilot, recorder) -> tuple[np.ndarray, ...]:
    """The arrays of :func:`run_group` for one loop: truths (runs, 6, 4), law (7, 4),
    reference_model (10, 4), scalars (16,), indices (9,).

    ``plant`` a batch :class:`~auv_dynamics.plant.Plant` (fresh), ``autopilot`` (fresh, of the
    batch's settings, :func:`supports`), ``recorder`` a started
    :class:`~auv_sim.montecarlo.MetricsRecorder`.
    """
    settings = plant.settings
    zoh = ZeroOrderHold.from_params(plant.params, settings.step)
    truths = np.empty((plant.batch_shape[0], 6, N_STATES))
    truths[:, :4] = zoh.state_matrix
    truths[:, 4] = zoh.input_vector
    truths[:, 5] = zoh.disturbance_offset
    model = autopilot.model
    feasible = autopilot.reference_model
    inverse = feasible.inverse
    a, b = np.asarray(model.A, float), np.asarray(model.B, float)
    c = np.zeros(N_STATES)
    c[State.Z] = 1.0
    c_a = c @ a
    c_a2 = c_a @ a
    inverse_ad, inverse_bd = inverse.discrete(settings.step_ns)
    surface = np.asarray(autopilot.smc.surface, float)
    law = np.vstack([np.asarray(autopilot.lq.gain, float), surface, surface @ a, a])
    reference_model = np.vstack(
        [inverse_ad, inverse_bd, c_a, c_a2, feasible.tracking_gain, b, a[State.Z]]
    )
    s = autopilot.settings
    scalars = np.array(
        [
            plant.plane_limit,
            plant.plane_rate_limit * settings.step,
            autopilot.plane_limit,
            model.plane_rate_limit * settings.step,
            feasible.plane_limit * float(feasible.budget),
            feasible.plane_rate_limit,
            float(c_a @ b),
            inverse.position_gain,
            inverse.rate_gain,
            s.capture_time,
            autopilot.CAPTURE_RATE_DECAY,
            float(autopilot.smc.surface_input_gain),
            s.smc_eta,
            s.smc_boundary_layer,
            recorder.saturation_level,
            settings.step,
        ]
    )
    indices = np.array(
        [
            settings.step_ns,
            MODE_CODES[s.mode],
            int(s.feedforward),
            recorder.n_steps,
            recorder.first_settled,
            recorder.quarters[0],
            recorder.quarters[1],
            int(bool(np.any(settings.noise_std))),  # as Plant: no noise, no draws
            ENVELOPE_EVERY,
        ],
        dtype=np.int64,
    )
    return truths, law, reference_model, scalars, indices


SHARED_SCALARS = (4, 5, 6, 7, 8, 9, 10, 15)
"""Columns of the scalars that the feasible reference reads (loop 0's in :func:`run_group`)."""
SHARED_INDICES = (0, 2, 3, 7, 8)
"""Columns of the indices that every loop of a group reads from loop 0."""


def _sharing_key(plant, reference, capture, arrays) -> bytes:
    """What the loops of one :func:`run_group` call must have in common, as bytes."""
    _, law, reference_model, scalars, indices = arrays
    settings = plant.settings
    parts = (
        np.asarray(plant.state, float),
        np.asarray(settings.noise_std, float),
        np.array([settings.noise_seed, settings.run_index], dtype=np.int64),
        reference,
        capture,
        reference_model,
        law[3:],
        scalars[list(SHARED_SCALARS)],
        indices[list(SHARED_INDICES)],
    )
    return b"".join(
        np.ascontiguousarray(p).tobytes() + bytes(str(p.shape), "ascii") for p in parts
    )


def run_loops(plants, autopilots, motion, duration: float, recorders, references=None) -> list:
    """:func:`~auv_sim.simulation.run_loop` for several loops over the same runs, run by run in
    the kernel; ``recorders[v].finish()`` of each.

    Loop ``v`` is ``plants[v]`` (a batch :class:`~auv_dynamics.plant.Plant`, fresh; the same
    runs in every loop), ``autopilots[v]`` (fresh, :func:`supports`) and ``recorders[v]`` (a
    :class:`~auv_sim.montecarlo.MetricsRecorder`). Loops with the same start, noise stream and
    feasible reference (a mode and its nominal run, the modes of one design) go through one
    :func:`run_group` call per run; each gets what it would alone, bit for bit.
    ``references[v]``: (:func:`cage_reference`, :func:`capture_terms`) of loop ``v``, when
    computed already (they do not depend on the runs).
    """
    step_ns = plants[0].settings.step_ns
    n = int(round(duration / (step_ns * 1e-9))) + 1
    times = np.arange(n) * step_ns
    cage = motion.sample(times * 1e-9)
    runs = plants[0].batch_shape[0]
    arrays, groups = [], {}
    for v, (plant, autopilot, recorder) in enumerate(zip(plants, autopilots, recorders)):
        if plant.batch_shape != (runs,) or plant.settings.step_ns != step_ns:
            raise ValueError(
                f"loop {v}: batch {plant.batch_shape} at {plant.settings.step_ns} ns, "
                f"loop 0: {(runs,)} at {step_ns} ns (a group runs the same runs)"
            )
        recorder.start(times, cage, (runs,))
        if references is None or references[v] is None:
            reference = (cage_reference(autopilot, cage, times), capture_terms(autopilot, times))
        else:
            reference = references[v]
        arrays.append(loop_arrays(plant, autopilot, recorder))
        key = _sharing_key(plant, *reference, arrays[-1])
        groups.setdefault(key, (reference, []))[1].append(v)
    m = max(len(recorder.envelope) for recorder in recorders)
    tick = max(1, runs // 50)
    calls = []
    for (reference, capture), members in groups.values():
        loops = tuple(
            np.ascontiguousarray(np.stack([arrays[v][part] for v in members]))
            for part in (1, 3, 4)
        )
        truths = np.stack([arrays[v][0] for v in members], axis=1)  # (runs, L, 6, 4)
        shared = (reference, capture, arrays[members[0]][2])
        out = (np.empty((runs, len(members), 8)), np.empty((runs, len(members), m)))
        none = (np.empty((len(members), 0, N_STATES)),) * 2 + (np.empty((len(members), 0)),)
        calls.append(
            (members, truths, shared, loops, out, np.empty((runs, len(members), 4)), none)
        )
    for i in range(runs):
        for members, truths, shared, loops, (sums, envelope), last, none in calls:
            settings = plants[members[0]].settings
            rng = np.random.default_rng([settings.noise_seed, settings.run_index + i])
            keepers = [v for v in members if recorders[v].keep_run == i]
            size = len(members)
            kept = (
                (np.empty((size, n, N_STATES)), np.empty((size, n, N_STATES)), np.empty((size, n)))
                if keepers
                else none
            )
            run_group(
                plants[members[0]].state[i],
                rng,
                np.asarray(settings.noise_std, float),
                shared,
                (truths[i], *loops),
                (sums[i], envelope[i], last[i]),
                kept,
            )
            for v in keepers:
                j = members.index(v)
                for name, values in zip(("state", "measured", "plane"), kept):
                    recorders[v].kept[name][:] = values[j]
        if i % tick == 0:
            for recorder in recorders:
                if recorder.progress is not None:
                    recorder.progress(i / runs)
    results = [None] * len(plants)
    for members, _, shared, _, (sums, envelope), last, _ in calls:
        for j, v in enumerate(members):
            recorder = recorders[v]
            for a, name in enumerate(ACCUMULATORS):
                getattr(recorder, name)[:] = sums[:, j, a]
            recorder.envelope[:] = envelope[:, j, : len(recorder.envelope)].T
            if recorder.kept is not None:
                recorder.kept["reference"][:] = shared[0][0]
            recorder.previous_plane = None
            recorder.last_state = last[:, j].copy()
            results[v] = recorder.finish()
    return results


def run_kernel(plant, autopilot, motion, duration: float, recorder):
    """:func:`~auv_sim.simulation.run_loop` for a batch, run by run in the kernel.

    ``plant`` (a batch :class:`~auv_dynamics.plant.Plant`, fresh), ``autopilot`` (fresh, of the
    batch's settings, :func:`supports`) and ``recorder`` (a
    :class:`~auv_sim.montecarlo.MetricsRecorder`) as for ``run_loop``; returns
    ``recorder.finish()``.
    """
    return run_loops([plant], [autopilot], motion, duration, [recorder])[0]
