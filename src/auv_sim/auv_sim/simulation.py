"""The one closed-loop simulation: cage → autopilot → plant, step by step.

Used by the tests, ``auv sim``, ``auv montecarlo`` (a batch of vehicles at once) and
as the reference the ROS graph must reproduce under lockstep sim time: the plant
node, the autopilot node and the cage node make exactly these calls in this order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from auv_cage_target.motions import CageMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.settings import AutopilotSettings
from auv_dynamics.model import VehicleModel
from auv_dynamics.plant import Plant, PlantSettings


@dataclass
class SimulationResult:
    """Time histories of one run (or a batch: arrays get a run axis after the time axis).

    Attributes
    ----------
    time : ndarray (n,)
        s, the stamp of each step.
    state : ndarray (n, ..., 4)
        True state [q, θ, w, z] at each step, before the step's plane acts.
    measured : ndarray (n, ..., 4)
        What the autopilot received.
    reference : ndarray (n, ...)
        Depth reference z_ref (cage depth + offset), m.
    cage_depth : ndarray (n,)
        Cage depth, m.
    plane : ndarray (n, ...)
        Commanded plane δ, rad (the plant then applies its own limits).
    sigma : ndarray (n, ...)
        SMC sliding variable.
    saturated : ndarray (n, ...) of bool
    """

    time: np.ndarray
    state: np.ndarray
    measured: np.ndarray
    reference: np.ndarray
    cage_depth: np.ndarray
    plane: np.ndarray
    sigma: np.ndarray
    saturated: np.ndarray

    @property
    def depth_error(self) -> np.ndarray:
        """z − z_ref, m."""
        return self.state[..., 3] - self.reference


@dataclass
class ModeSwitch:
    """Switch the autopilot to ``mode`` at ``time`` s."""

    time: float
    mode: str


@dataclass
class Scenario:
    """Everything one closed-loop run needs."""

    design_model: VehicleModel
    autopilot: AutopilotSettings
    motion: CageMotion
    duration: float
    plant: PlantSettings = field(default_factory=PlantSettings)
    truth: VehicleModel | Sequence[VehicleModel] | None = None
    switches: Sequence[ModeSwitch] = ()


def simulate(scenario: Scenario) -> SimulationResult:
    """Run the closed loop for ``scenario.duration`` s at the plant's step."""
    truth = scenario.design_model if scenario.truth is None else scenario.truth
    plant = Plant(truth, scenario.plant)
    autopilot = DepthAutopilot(scenario.design_model, scenario.autopilot, scenario.plant.step_ns)
    return run_loop(plant, autopilot, scenario.motion, scenario.duration, scenario.switches)


class HistoryRecorder:
    """Keeps every step of :func:`run_loop` in arrays: what it returns by default.

    A recorder is any object with ``start(times_ns, cage, batch_shape)``,
    ``record(k, state, measured, output)`` (called once per step, ``output`` the
    :class:`~auv_controllers.autopilot.AutopilotOutput`) and ``finish()`` whose value
    :func:`run_loop` returns.  The Monte-Carlo study passes one that reduces each step
    to running metrics instead of keeping (steps × runs × 4) arrays.
    """

    def start(self, times_ns: np.ndarray, cage, batch_shape: tuple[int, ...]) -> None:
        n_steps = len(times_ns)
        self.times_ns, self.cage = times_ns, cage
        self.states = np.empty((n_steps,) + batch_shape + (4,))
        self.measured = np.empty_like(self.states)
        self.reference = np.empty((n_steps,) + batch_shape)
        self.plane = np.empty_like(self.reference)
        self.sigma = np.empty_like(self.reference)
        self.saturated = np.empty(self.reference.shape, dtype=bool)

    def record(self, k: int, state: np.ndarray, measured: np.ndarray, out) -> None:
        self.states[k] = state
        self.measured[k] = measured
        self.plane[k] = out.plane
        self.reference[k] = out.reference.depth
        self.sigma[k] = out.sigma
        self.saturated[k] = out.saturated

    def finish(self) -> SimulationResult:
        return SimulationResult(
            self.times_ns * 1e-9,
            self.states,
            self.measured,
            self.reference,
            np.asarray(self.cage.depth),
            self.plane,
            self.sigma,
            self.saturated,
        )


def run_loop(
    plant: Plant,
    autopilot: DepthAutopilot,
    motion: CageMotion,
    duration: float,
    switches: Sequence[ModeSwitch] = (),
    *,
    recorder=None,
) -> SimulationResult:
    """The step loop shared by :func:`simulate` and the Monte-Carlo batch.

    ``recorder`` (default :class:`HistoryRecorder`) receives every step; its
    ``finish()`` is returned.
    """
    step_ns = plant.settings.step_ns
    n_steps = int(round(duration / (step_ns * 1e-9))) + 1
    times = np.arange(n_steps) * step_ns
    cage = motion.sample(times * 1e-9)
    recorder = HistoryRecorder() if recorder is None else recorder
    recorder.start(times, cage, plant.batch_shape)
    record = recorder.record
    cage_depth, cage_rate = np.asarray(cage.depth), np.asarray(cage.heave_rate)
    pending = sorted(switches, key=lambda s: s.time)
    update_reference, compute = autopilot.update_reference, autopilot.compute
    measure, step = plant.measure, plant.step
    for k, t_ns in enumerate(times.tolist()):
        while pending and pending[0].time * 1e9 <= t_ns:
            autopilot.set_mode(pending.pop(0).mode)
        update_reference(t_ns, cage_depth[k], cage_rate[k])
        state = plant.state
        measured = measure()
        out = compute(t_ns, measured)
        record(k, state, measured, out)
        step(out.plane)
    return recorder.finish()
