"""The Monte-Carlo step kernel: the closed loop of one run compiled with numba.

The same arithmetic as the nodes' numpy step code (:func:`auv_sim.simulation.run_loop` with
:class:`~auv_dynamics.plant.Plant` and :class:`~auv_controllers.autopilot.DepthAutopilot`),
one run at a time in compiled loops instead of a batch of numpy calls per step:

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
def run_one(
    state0,
    rng,
    noise_std,
    truth,
    reference,
    capture,
    law,
    reference_model,
    scalars,
    indices,
    accumulators,
    envelope,
    kept_state,
    kept_measured,
    kept_plane,
):
    """One run of the closed loop; fills ``accumulators`` (8,), ``envelope`` (steps // 10 + …),
    and, when ``kept_state`` has rows, the run's history.

    truth (6, 4): rows 0–3 A_d, row 4 b_d, row 5 d_d of the run's truth (ZOH over one step).
    reference (3, n): the cage reference depth, rate, acceleration at each step.
    capture (6, n): the capture blend's terms that do not depend on the run (:func:`capture_terms`).
    law (7, 4): LQ gain G, SMC surface s, sᵀA, A rows 0–3 (design model) … see :func:`run_kernel`.
    reference_model (10, 4): A_d (4 rows), b_d, c·A, c·A², K_m, B, A[z] of the reference model.
    scalars: see :func:`run_kernel`; indices: step_ns, mode, feedforward, steps, first settled
    step, quarter starts, noise on, envelope stride. ``rng``: the run's numpy Generator, drawn
    here (numba's ``standard_normal`` is numpy's, bit for bit: the stream of
    :meth:`~auv_dynamics.plant.Plant.measure`), times ``noise_std``.
    """
    mode = indices[1]
    feedforward = indices[2]
    n = indices[3]
    first_settled = indices[4]
    q3 = indices[5]
    q4 = indices[6]
    every = indices[8]
    plant_limit = scalars[0]
    plant_move = scalars[1]
    limit = scalars[2]
    move = scalars[3]
    ff_limit = scalars[4]
    ff_rate = scalars[5]
    c_ab = scalars[6]
    position_gain = scalars[7]
    rate_gain = scalars[8]
    capture_time = scalars[9]
    decay = scalars[10]
    surface_input_gain = scalars[11]
    eta = scalars[12]
    boundary_layer = scalars[13]
    saturation_level = scalars[14]
    step = scalars[15]
    has_noise = indices[7] != 0
    keep = kept_state.shape[0] > 0

    x = state0.copy()
    measured = np.empty(4)
    next_x = np.empty(4)
    x_m = np.empty(4)  # feasible reference x_m, and the inverse x_i
    x_i = np.empty(4)
    scratch = np.empty(4)
    ref_state = np.zeros(4)
    ref_rate = np.zeros(4)
    plant_plane = 0.0
    last_plane = 0.0
    plane_m = 0.0
    plane_i = 0.0
    depth0 = 0.0
    rate0 = 0.0
    capturing = capture_time > 0.0
    sum_e2 = 0.0
    peak_settled = 0.0
    peak_q3 = 0.0
    peak_q4 = 0.0
    peak_all = 0.0
    sum_d2 = 0.0
    saturated = 0.0
    sum_rate2 = 0.0
    previous_command = 0.0
    for k in range(n):
        for j in range(4):  # Plant.measure: the run's generator, one sample of 4 per step
            measured[j] = x[j] + rng.standard_normal() * noise_std[j] if has_noise else x[j]
        depth_ref = reference[0, k]
        # -- DepthAutopilot.compute: the reference trajectory (x_ref, ẋ_ref, δ_ff)
        if feedforward:
            if k == 0:  # FeasibleReference.reset at the vehicle's state, capture origin there
                for j in range(4):
                    x_i[j] = measured[j]
                    x_m[j] = measured[j]
                plane_i = last_plane
                plane_m = last_plane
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
            if mode == 1:
                for i in range(4):
                    ref_rate[i] = _row(ref_state, law, 3 + i) + reference_model[8, i] * plane_ff
        else:
            for j in range(4):
                ref_state[j] = 0.0
                ref_rate[j] = 0.0
            ref_state[State.Z] = depth_ref
            ref_rate[State.Z] = reference[1, k]
            plane_ff = 0.0
        # -- the law, then the command limits
        for j in range(4):
            scratch[j] = measured[j] - ref_state[j]
        if mode == 0:
            command = plane_ff - _row(scratch, law, 0)
        else:
            sigma = _row(scratch, law, 1)
            drift = _row(measured, law, 2) - _row(ref_rate, law, 1)
            ratio = sigma / boundary_layer
            if ratio < -1.0:
                ratio = -1.0
            if ratio > 1.0:
                ratio = 1.0
            command = -(drift + eta * ratio) / surface_input_gain
        plane = _limit(command, last_plane, limit, move)
        last_plane = plane
        # -- MetricsRecorder.record
        e = x[State.Z] - depth_ref
        abs_e = abs(e)
        peak_all = _peak(peak_all, abs_e)
        if k >= first_settled:
            sum_e2 += e * e
            peak_settled = _peak(peak_settled, abs_e)
        if k >= q4:
            peak_q4 = _peak(peak_q4, abs_e)
        elif k >= q3:
            peak_q3 = _peak(peak_q3, abs_e)
        sum_d2 += plane * plane
        if k < n - 1 and abs(plane) >= saturation_level:
            saturated += 1.0
        if k > 0:
            rate = plane - previous_command
            sum_rate2 += rate * rate
        previous_command = plane
        if k % every == 0 and envelope.shape[0]:
            envelope[k // every] = abs_e
        if keep:
            for j in range(4):
                kept_state[k, j] = x[j]
                kept_measured[k, j] = measured[j]
            kept_plane[k] = plane
        if k == n - 1:
            break  # the state the last step recorded (MetricsRecorder.last_state)
        # -- Plant.step: the actuator, then the exact ZOH of the truth
        plant_plane = _limit(plane, plant_plane, plant_limit, plant_move)
        for i in range(4):
            next_x[i] = _row(x, truth, i) + truth[4, i] * plant_plane + truth[5, i]
        for i in range(4):
            x[i] = next_x[i]
    accumulators[0] = sum_e2
    accumulators[1] = peak_settled
    accumulators[2] = peak_q3
    accumulators[3] = peak_q4
    accumulators[4] = peak_all
    accumulators[5] = sum_d2
    accumulators[6] = saturated
    accumulators[7] = sum_rate2
    return x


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
            tau**3 * (10 - 15 * tau + 6 * tau**2),
            30 * tau**2 * (1 - tau) ** 2 / duration,
            60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2,
        )
    return out


def run_kernel(plant, autopilot, motion, duration: float, recorder):
    """:func:`~auv_sim.simulation.run_loop` for a batch, run by run in the kernel.

    ``plant`` (a batch :class:`~auv_dynamics.plant.Plant`, fresh), ``autopilot`` (fresh, of the
    batch's settings, :func:`supports`) and ``recorder`` (a
    :class:`~auv_sim.montecarlo.MetricsRecorder`) as for ``run_loop``; returns
    ``recorder.finish()``.
    """
    settings = plant.settings
    step_ns = settings.step_ns
    n = int(round(duration / (step_ns * 1e-9))) + 1
    times = np.arange(n) * step_ns
    cage = motion.sample(times * 1e-9)
    runs = plant.batch_shape[0]
    recorder.start(times, cage, (runs,))
    reference = cage_reference(autopilot, cage, times)
    capture = capture_terms(autopilot, times)
    zoh = ZeroOrderHold.from_params(plant.params, settings.step)
    truth = np.empty((runs, 6, N_STATES))
    truth[:, :4] = zoh.state_matrix
    truth[:, 4] = zoh.input_vector
    truth[:, 5] = zoh.disturbance_offset
    model = autopilot.model
    feasible = autopilot.reference_model
    inverse = feasible.inverse
    a, b = np.asarray(model.A, float), np.asarray(model.B, float)
    c = np.zeros(N_STATES)
    c[State.Z] = 1.0
    c_a = c @ a
    c_a2 = c_a @ a
    inverse_ad, inverse_bd = inverse.discrete(step_ns)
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
    keep = recorder.keep_run
    std = np.asarray(settings.noise_std, float)
    has_noise = bool(np.any(std))  # as Plant: no noise, no draws
    indices = np.array(
        [
            step_ns,
            MODE_CODES[s.mode],
            int(s.feedforward),
            n,
            recorder.first_settled,
            recorder.quarters[0],
            recorder.quarters[1],
            int(has_noise),
            ENVELOPE_EVERY,
        ],
        dtype=np.int64,
    )
    x0 = np.asarray(plant.state, float)
    accumulators = np.empty(len(ACCUMULATORS))
    envelope = np.empty(recorder.envelope.shape[0])
    none = np.empty((0, N_STATES))
    last_state = np.empty((runs, N_STATES))
    sums = {name: getattr(recorder, name) for name in ACCUMULATORS}
    kept = recorder.kept
    tick = max(1, runs // 50)
    for i in range(runs):
        rng = np.random.default_rng([settings.noise_seed, settings.run_index + i])
        keeping = keep is not None and i == keep
        last_state[i] = run_one(
            x0[i],
            rng,
            std,
            truth[i],
            reference,
            capture,
            law,
            reference_model,
            scalars,
            indices,
            accumulators,
            envelope,
            kept["state"] if keeping else none,
            kept["measured"] if keeping else none,
            kept["plane"] if keeping else np.empty(0),
        )
        for j, name in enumerate(ACCUMULATORS):
            sums[name][i] = accumulators[j]
        recorder.envelope[:, i] = envelope
        if recorder.progress is not None and i % tick == 0:
            recorder.progress(i / runs)
    if kept is not None:
        kept["reference"][:] = reference[0]
    recorder.previous_plane = None
    recorder.last_state = last_state
    return recorder.finish()
