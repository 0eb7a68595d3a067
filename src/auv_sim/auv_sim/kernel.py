"""The Monte-Carlo step kernel: the closed loops of a block of runs compiled with numba.

The same arithmetic as the nodes' numpy step code (:func:`auv_sim.simulation.run_loop` with
:class:`~auv_dynamics.plant.Plant` and :class:`~auv_controllers.autopilot.DepthAutopilot`),
in compiled loops over a block of runs (SIMD lanes) instead of a batch of numpy calls per step.
A run's loops that share its start, noise and feasible reference (each mode of a study and its
paired nominal run) step together in one call (:func:`run_block`), each with its own truth and
law:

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
What a study hands the kernel, and the loop over blocks, is :mod:`auv_sim.kernel_loops`.
Its entry points (:func:`draw_noise`, :func:`run_block`) release the GIL, so threads of one
process run blocks side by side (:func:`auv_sim.cluster.open_client` with ``threads``).
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import numpy as np

from auv_dynamics.einsum import einsum
from auv_dynamics.states import State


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
    """:func:`auv_dynamics.actuator.limit_plane` of one vehicle (``max_move`` = rate · step).

    An infinite limit clamps nothing: the comparisons are false for every finite or NaN value,
    so no branch is needed for it (branch-free code is what the compiler vectorises)."""
    if not np.isfinite(command):
        command = previous
    moved = command - previous
    if moved < -max_move:
        moved = -max_move
    if moved > max_move:
        moved = max_move
    moved += previous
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


@numba.njit(cache=True, inline="always")
def _lane_row(x: np.ndarray, lane: int, matrix: np.ndarray, i: int) -> float:
    """:func:`_row` of lane ``lane`` of ``x`` (4, lanes): the same sum, the same bits."""
    return (x[0, lane] * matrix[i, 0] + x[2, lane] * matrix[i, 2]) + (
        x[1, lane] * matrix[i, 1] + x[3, lane] * matrix[i, 3]
    )


@numba.njit(cache=True, inline="always")
def _lane_gap_row(a: np.ndarray, b: np.ndarray, lane: int, matrix: np.ndarray, i: int) -> float:
    """(a − b)·matrix[i] of lane ``lane`` of ``a`` and ``b`` (4, lanes), summed as :func:`_row`."""
    gap_0 = a[0, lane] - b[0, lane]
    gap_1 = a[1, lane] - b[1, lane]
    gap_2 = a[2, lane] - b[2, lane]
    gap_3 = a[3, lane] - b[3, lane]
    return (gap_0 * matrix[i, 0] + gap_2 * matrix[i, 2]) + (
        gap_1 * matrix[i, 1] + gap_3 * matrix[i, 3]
    )


@numba.njit(cache=True, inline="always")
def _advance(x: np.ndarray, lane: int, matrix: np.ndarray, plane: float) -> None:
    """Lane ``lane`` of ``x`` (4, lanes) one step on: rows 0–3 of ``matrix`` · x + row 4 ·
    plane, each row summed as :func:`_row`."""
    x_0, x_1, x_2, x_3 = x[0, lane], x[1, lane], x[2, lane], x[3, lane]
    for i in range(4):
        x[i, lane] = (
            (x_0 * matrix[i, 0] + x_2 * matrix[i, 2])
            + (x_1 * matrix[i, 1] + x_3 * matrix[i, 3])
            + matrix[4, i] * plane
        )


@numba.njit(cache=True, error_model="numpy", nogil=True)
def draw_noise(rng, noise_std: np.ndarray, noise: np.ndarray, lane: int) -> None:
    """``noise[k, :, lane]``: one sample of 4 per step from the run's generator, times the
    standard deviations (the stream of :meth:`~auv_dynamics.plant.Plant.measure`; numba's
    ``standard_normal`` is numpy's, bit for bit)."""
    for k in range(noise.shape[0]):
        for j in range(4):
            noise[k, j, lane] = rng.standard_normal() * noise_std[j]


LANES = 32
"""Runs per :func:`run_block` call, a constant of the compiled code: with a known trip count and
known offsets the compiler vectorises every loop over the lanes (2.4× faster than the same code
with the lanes counted at run time, measured). A last block of fewer runs is padded."""


@numba.njit(cache=True, error_model="numpy", nogil=True)
def run_block(state0, noise, shared, loops, out, kept):
    """A block of runs ("lanes"), each of L closed loops that share the run's start, noise and
    feasible reference.

    The loops of a run differ only in their truth and their law (a mode and its paired nominal
    run, each law of a study: :func:`~auv_sim.kernel_loops.run_loops`). Every quantity of a run
    is a lane of an array whose last axis is the block's runs, and every step is a sequence of
    loops over the lanes:
    the same arithmetic in the same order as the numpy step code of one run, which the compiler
    does for several lanes at once (SIMD). The feasible reference, which after the first step does
    not depend on the vehicle, is computed once per run and step for all its loops.

    R is :data:`LANES`. state0 (4, R): each run's start. noise (n, 4, R): :func:`draw_noise`
    of each run (unread without noise).
    shared: (reference (3, n): the cage reference depth, rate, acceleration at each step;
    capture (6, n): the capture blend's terms that do not depend on the run
    (:func:`~auv_sim.kernel_loops.capture_terms`); reference_model (10, 4): A_d (4 rows), b_d,
    c·A, c·A², K_m, B, A[z] of the reference model).
    loops: (truths (L, 6, 4, R): rows 0–3 A_d, row 4 b_d, row 5 d_d of each loop's truth in each
    run (ZOH over one step); law (L, 7, 4): LQ gain G, SMC surface s, sᵀA, A rows 0–3 of the
    design model; scalars (L, 16), indices (L, 9): see
    :func:`~auv_sim.kernel_loops.loop_arrays`; the feasible reference's are loop 0's, equal in
    every loop of a group).
    out: (accumulators (L, 8, R), envelope (L, steps // 10 + …, R), last_state (L, 4, R)), filled.
    kept: (lane (L,): the lane whose history loop v keeps, −1 for none; state (L, n, 4),
    measured (L, n, 4), plane (L, n)).
    """
    reference, capture, reference_model = shared
    truths, law, scalars, indices = loops
    accumulators, envelope, last_state = out
    kept_lane, kept_state, kept_measured, kept_plane = kept
    n_loops = truths.shape[0]
    lanes = LANES
    if state0.shape[1] != lanes or noise.shape[2] != lanes or truths.shape[3] != lanes:
        raise ValueError("run_block: every lane axis must have LANES entries")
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
    any_smc = False
    for v in range(n_loops):
        if indices[v, 1] == 1:
            any_smc = True
    keep_envelope = envelope.shape[1] > 0

    x = np.empty((n_loops, 4, lanes))
    for v in range(n_loops):
        for j in range(4):
            for r in range(lanes):
                x[v, j, r] = state0[j, r]
    measured = np.empty((4, lanes))  # of the loop being stepped
    x_m = np.empty((4, lanes))  # feasible reference x_m, and the inverse x_i
    x_i = np.empty((4, lanes))
    ref_state = np.zeros((4, lanes))
    ref_rate = np.zeros((4, lanes))
    plane_ff = np.zeros(lanes)
    plane_m = np.zeros(lanes)
    plane_i = np.zeros(lanes)
    depth0 = np.zeros(lanes)
    rate0 = np.zeros(lanes)
    depth_c = np.zeros(lanes)  # the captured reference
    rate_c = np.zeros(lanes)
    accel_c = np.zeros(lanes)
    plant_plane = np.zeros((n_loops, lanes))
    last_plane = np.zeros((n_loops, lanes))
    previous_command = np.zeros((n_loops, lanes))
    sums = np.zeros((n_loops, 8, lanes))  # the order of ACCUMULATORS
    model_step = step
    capturing = capture_time > 0.0
    for k in range(n):
        depth_ref = reference[0, k]
        # -- DepthAutopilot.compute: the reference trajectory (x_ref, ẋ_ref, δ_ff)
        if feedforward:
            if k == 0:  # FeasibleReference.reset at the vehicle's state, capture origin there
                for j in range(4):  # the start and the noise are the run's: loop 0's
                    for r in range(lanes):
                        value = x[0, j, r] + noise[0, j, r] if has_noise else x[0, j, r]
                        x_i[j, r] = value
                        x_m[j, r] = value
                for r in range(lanes):
                    plane_i[r] = last_plane[0, r]
                    plane_m[r] = last_plane[0, r]
                    depth0[r] = x_i[State.Z, r]
                    rate0[r] = _lane_row(x_i, r, reference_model, 9)
                model_step = 0.01
            else:  # both copies advance over the step, planes held
                for r in range(lanes):
                    _advance(x_i, r, reference_model, plane_i[r])
                    _advance(x_m, r, reference_model, plane_m[r])
                model_step = step
            rate_ref = reference[1, k]
            accel_ref = reference[2, k]
            if capturing and capture[0, k] == 0.0:
                capturing = False
            if capturing:  # DepthAutopilot._captured
                fade = capture[1, k]
                blend = capture[3, k]
                blend_rate = capture[4, k]
                blend_accel = capture[5, k]
                for r in range(lanes):
                    origin = depth0[r] + rate0[r] * decay * capture[2, k]
                    origin_rate = rate0[r] * fade
                    origin_accel = -rate0[r] * fade / decay
                    gap = depth_ref - origin
                    gap_rate = rate_ref - origin_rate
                    gap_accel = accel_ref - origin_accel
                    depth_c[r] = origin + blend * gap
                    rate_c[r] = origin_rate + blend * gap_rate + blend_rate * gap
                    accel_c[r] = (
                        origin_accel
                        + blend * gap_accel
                        + 2 * blend_rate * gap_rate
                        + blend_accel * gap
                    )
            else:
                for r in range(lanes):
                    depth_c[r] = depth_ref
                    rate_c[r] = rate_ref
                    accel_c[r] = accel_ref
            # ReferenceModel.plane_for (no limits on the inverse), then the tracker
            max_move = ff_rate * model_step
            for r in range(lanes):
                error = depth_c[r] - x_i[State.Z, r]
                rate_command = rate_c[r] + position_gain * error
                accel = accel_c[r] + rate_gain * (
                    rate_command - _lane_row(x_i, r, reference_model, 5)
                )
                wanted = (accel - _lane_row(x_i, r, reference_model, 6)) / c_ab
                plane_i[r] = _limit(wanted, plane_i[r], np.inf, np.inf)
                wanted = plane_i[r] + _lane_gap_row(x_i, x_m, r, reference_model, 7)
                plane_m[r] = _limit(wanted, plane_m[r], ff_limit, max_move)
                plane_ff[r] = plane_m[r]
            for j in range(4):
                for r in range(lanes):
                    ref_state[j, r] = x_m[j, r]
            if any_smc:
                design = law[0]  # rows 3–6: the design model's A (every loop's)
                for i in range(4):
                    for r in range(lanes):
                        ref_rate[i, r] = (
                            _lane_row(ref_state, r, design, 3 + i)
                            + reference_model[8, i] * plane_ff[r]
                        )
        else:
            for r in range(lanes):
                for j in range(State.Z):
                    ref_state[j, r] = 0.0
                    ref_rate[j, r] = 0.0
                ref_state[State.Z, r] = depth_ref
                ref_rate[State.Z, r] = reference[1, k]
                plane_ff[r] = 0.0
        for v in range(n_loops):
            for j in range(4):  # Plant.measure
                if has_noise:
                    for r in range(lanes):
                        measured[j, r] = x[v, j, r] + noise[k, j, r]
                else:
                    for r in range(lanes):
                        measured[j, r] = x[v, j, r]
            # -- the law, then the command limits
            limit, max_move = scalars[v, 2], scalars[v, 3]
            gains = law[v]  # rows: G, s, sᵀA
            if indices[v, 1] == 0:
                for r in range(lanes):
                    command = plane_ff[r] - _lane_gap_row(measured, ref_state, r, gains, 0)
                    last_plane[v, r] = _limit(command, last_plane[v, r], limit, max_move)
            else:
                gain, eta, layer = scalars[v, 11], scalars[v, 12], scalars[v, 13]
                for r in range(lanes):
                    sigma = _lane_gap_row(measured, ref_state, r, gains, 1)
                    drift = _lane_row(measured, r, gains, 2) - _lane_row(ref_rate, r, gains, 1)
                    ratio = sigma / layer
                    if ratio < -1.0:
                        ratio = -1.0
                    if ratio > 1.0:
                        ratio = 1.0
                    command = -(drift + eta * ratio) / gain
                    last_plane[v, r] = _limit(command, last_plane[v, r], limit, max_move)
            # -- MetricsRecorder.record
            settled = k >= indices[v, 4]
            last_quarter = k >= indices[v, 6]
            third_quarter = not last_quarter and k >= indices[v, 5]
            counted = k < n - 1
            saturation = scalars[v, 14]
            for r in range(lanes):
                plane = last_plane[v, r]
                e = x[v, State.Z, r] - depth_ref
                abs_e = abs(e)
                sums[v, 4, r] = _peak(sums[v, 4, r], abs_e)
                if settled:
                    sums[v, 0, r] += e * e
                    sums[v, 1, r] = _peak(sums[v, 1, r], abs_e)
                if last_quarter:
                    sums[v, 3, r] = _peak(sums[v, 3, r], abs_e)
                if third_quarter:
                    sums[v, 2, r] = _peak(sums[v, 2, r], abs_e)
                sums[v, 5, r] += plane * plane
                if counted and abs(plane) >= saturation:
                    sums[v, 6, r] += 1.0
                if k > 0:
                    rate = plane - previous_command[v, r]
                    sums[v, 7, r] += rate * rate
                previous_command[v, r] = plane
            if k % every == 0 and keep_envelope:
                for r in range(lanes):
                    envelope[v, k // every, r] = abs(x[v, State.Z, r] - depth_ref)
            lane = kept_lane[v]
            if lane >= 0:
                for j in range(4):
                    kept_state[v, k, j] = x[v, j, lane]
                    kept_measured[v, k, j] = measured[j, lane]
                kept_plane[v, k] = last_plane[v, lane]
            if k == n - 1:
                continue  # the state the last step recorded (MetricsRecorder.last_state)
            # -- Plant.step: the actuator, then the exact ZOH of the truth
            limit, max_move = scalars[v, 0], scalars[v, 1]
            for r in range(lanes):
                plant_plane[v, r] = _limit(last_plane[v, r], plant_plane[v, r], limit, max_move)
            for r in range(lanes):
                x_0, x_1, x_2, x_3 = x[v, 0, r], x[v, 1, r], x[v, 2, r], x[v, 3, r]
                for i in range(4):
                    x[v, i, r] = (
                        (x_0 * truths[v, i, 0, r] + x_2 * truths[v, i, 2, r])
                        + (x_1 * truths[v, i, 1, r] + x_3 * truths[v, i, 3, r])
                        + truths[v, 4, i, r] * plant_plane[v, r]
                        + truths[v, 5, i, r]
                    )
    for v in range(n_loops):
        for j in range(8):
            for r in range(lanes):
                accumulators[v, j, r] = sums[v, j, r]
        for j in range(4):
            for r in range(lanes):
                last_state[v, j, r] = x[v, j, r]
