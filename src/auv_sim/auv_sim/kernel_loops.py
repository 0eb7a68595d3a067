"""The Python side of the Monte-Carlo kernel (:mod:`auv_sim.kernel`): what a study hands it.

The run-independent inputs, computed once per study in numpy with the nodes' own code (the
autopilot's cage estimate, the capture blend's terms); the arrays of each closed loop; the
grouping of loops that share a run's start, noise and feasible reference; and the loop over
blocks of :data:`~auv_sim.kernel.LANES` runs that draws each run's noise, pads the last block,
calls :func:`~auv_sim.kernel.run_block` and hands the results to the recorders.
"""

from __future__ import annotations

import numpy as np

from auv_controllers.reference import smoothstep
from auv_dynamics.states import N_STATES, State
from auv_sim.kernel import ACCUMULATORS, ENVELOPE_EVERY, LANES, MODE_CODES, draw_noise, run_block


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
    """The arrays of :func:`~auv_sim.kernel.run_block` for one loop: truths (runs, 6, 4), law
    (7, 4), reference_model (10, 4), scalars (16,), indices (9,).

    ``plant`` a batch :class:`~auv_dynamics.plant.Plant` (fresh), ``autopilot`` (fresh, of the
    batch's settings, :func:`~auv_sim.kernel.supports`), ``recorder`` a started
    :class:`~auv_sim.montecarlo.MetricsRecorder`.
    """
    settings = plant.settings
    zoh = plant.zero_order_hold  # a linear plant's (supports): its own matrices, not recomputed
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
"""Columns of the scalars that the feasible reference reads (loop 0's in
:func:`~auv_sim.kernel.run_block`)."""
SHARED_INDICES = (0, 2, 3, 7, 8)
"""Columns of the indices that every loop of a group reads from loop 0."""


def _sharing_key(plant, reference, capture, arrays) -> bytes:
    """What the loops of one :func:`~auv_sim.kernel.run_block` call must share, as bytes."""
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


def _run_block(plants, recorders, members, bounds, call) -> None:
    """:func:`~auv_sim.kernel.run_block` of runs ``bounds`` = (first, stop) of one group of
    loops ``members``.

    ``call`` = (truths, shared, loops, out, last, noise) of :func:`run_loops`: the runs' rows of
    ``out`` = (sums (runs, L, 8), envelope (runs, L, m)) and ``last`` (runs, L, 4) are filled,
    ``noise`` (n, 4, LANES) is the group's buffer; the kept history goes to its recorders."""
    truths, shared, loops, out, last, noise = call
    first, stop = bounds
    width, size = stop - first, len(members)  # the block's runs; lanes past them are padding
    settings = plants[members[0]].settings
    n = shared[0].shape[1]
    if np.any(settings.noise_std):  # as Plant: no noise, no draws (and the buffer unread)
        noise_std = np.asarray(settings.noise_std, float)
        for lane in range(width):
            seed = [settings.noise_seed, settings.run_index + first + lane]
            draw_noise(np.random.default_rng(seed), noise_std, noise, lane)
        noise[:, :, width:] = 0.0
    kept_lane = np.array(
        [
            recorders[v].keep_run - first
            if recorders[v].keep_run is not None and first <= recorders[v].keep_run < stop
            else -1
            for v in members
        ],
        dtype=np.int64,
    )
    steps = n if np.any(kept_lane >= 0) else 0
    kept = (
        kept_lane,
        np.empty((size, steps, N_STATES)),
        np.empty((size, steps, N_STATES)),
        np.empty((size, steps)),
    )
    sums, envelope = out
    block_out = (
        np.empty((size, len(ACCUMULATORS), LANES)),
        np.empty((size, envelope.shape[2], LANES)),
        np.empty((size, N_STATES, LANES)),
    )
    padding = [(0, 0)] * (truths.ndim - 1) + [(0, LANES - width)]
    state0 = np.ascontiguousarray(  # C order always: one compiled signature
        np.pad(plants[members[0]].state[first:stop].T, padding[-2:], mode="edge")
    )
    block_loops = (
        np.ascontiguousarray(np.pad(truths[..., first:stop], padding, mode="edge")),
        *loops,
    )
    run_block(state0, noise, shared, block_loops, block_out, kept)
    sums[first:stop] = block_out[0][..., :width].transpose(2, 0, 1)
    envelope[first:stop] = block_out[1][..., :width].transpose(2, 0, 1)
    last[first:stop] = block_out[2][..., :width].transpose(2, 0, 1)
    for j, v in enumerate(members):
        if kept_lane[j] >= 0:
            for name, values in zip(("state", "measured", "plane"), kept[1:]):
                recorders[v].kept[name][:] = values[j]


def run_loops(plants, autopilots, motion, duration: float, recorders, references=None) -> list:
    """:func:`~auv_sim.simulation.run_loop` for several loops over the same runs, in blocks of
    :data:`~auv_sim.kernel.LANES` runs in the kernel; ``recorders[v].finish()`` of each.

    Loop ``v`` is ``plants[v]`` (a batch :class:`~auv_dynamics.plant.Plant`, fresh; the same
    runs in every loop), ``autopilots[v]`` (fresh, :func:`~auv_sim.kernel.supports`) and
    ``recorders[v]`` (a :class:`~auv_sim.montecarlo.MetricsRecorder`). Loops with the same start,
    noise stream and
    feasible reference (a mode and its nominal run, the modes of one design) go through one
    :func:`~auv_sim.kernel.run_block` call per block of runs; each gets what it would alone, bit
    for bit.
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
    calls = []
    for (reference, capture), members in groups.values():
        loops = tuple(
            np.ascontiguousarray(np.stack([arrays[v][part] for v in members]))
            for part in (1, 3, 4)
        )
        truths = np.stack([arrays[v][0] for v in members]).transpose(0, 2, 3, 1)  # (L, 6, 4, runs)
        # C-ordered and writeable (a reference that came over the wire may be read-only): the
        # compiled kernel then has one signature, the one make setup compiles
        shared = tuple(
            np.require(a, float, ("C", "W")) for a in (reference, capture, arrays[members[0]][2])
        )
        out = (
            np.empty((runs, len(members), len(ACCUMULATORS))),
            np.empty((runs, len(members), m)),
        )
        last = np.empty((runs, len(members), N_STATES))
        calls.append((members, (truths, shared, loops, out, last, np.empty((n, N_STATES, LANES)))))
    tick = max(1, runs // 50)
    for first in range(0, runs, LANES):
        stop = min(first + LANES, runs)
        for members, call in calls:
            _run_block(plants, recorders, members, (first, stop), call)
        if first == 0 or first // tick != stop // tick:
            for recorder in recorders:
                if recorder.progress is not None:
                    recorder.progress(first / runs)
    results = [None] * len(plants)
    for members, (_, shared, _, (sums, envelope), last, _) in calls:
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
    """:func:`~auv_sim.simulation.run_loop` for a batch, in the kernel.

    ``plant`` (a batch :class:`~auv_dynamics.plant.Plant`, fresh), ``autopilot`` (fresh, of the
    batch's settings, :func:`~auv_sim.kernel.supports`) and ``recorder`` (a
    :class:`~auv_sim.montecarlo.MetricsRecorder`) as for ``run_loop``; returns
    ``recorder.finish()``.
    """
    return run_loops([plant], [autopilot], motion, duration, [recorder])[0]
