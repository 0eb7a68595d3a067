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


def run_loop(plant: Plant, autopilot: DepthAutopilot, motion: CageMotion, duration: float,
             switches: Sequence[ModeSwitch] = ()) -> SimulationResult:
    """The step loop shared by :func:`simulate` and the Monte-Carlo batch."""
    step_ns = plant.settings.step_ns
    n_steps = int(round(duration / (step_ns * 1e-9))) + 1
    batch = plant.batch_shape
    times = np.arange(n_steps) * step_ns
    cage = motion.sample(times * 1e-9)
    states = np.empty((n_steps,) + batch + (4,))
    measured = np.empty_like(states)
    reference = np.empty((n_steps,) + batch)
    plane = np.empty_like(reference)
    sigma = np.empty_like(reference)
    saturated = np.empty(reference.shape, dtype=bool)
    pending = sorted(switches, key=lambda s: s.time)
    for k in range(n_steps):
        t_ns = int(times[k])
        while pending and pending[0].time * 1e9 <= t_ns:
            autopilot.set_mode(pending.pop(0).mode)
        autopilot.update_reference(t_ns, cage.depth[k], cage.heave_rate[k])
        states[k] = plant.state
        measured[k] = plant.measure()
        out = autopilot.compute(t_ns, measured[k])
        plane[k], reference[k], sigma[k], saturated[k] = out.plane, out.reference.depth, out.sigma, out.saturated
        plant.step(out.plane)
    return SimulationResult(times * 1e-9, states, measured, reference, np.asarray(cage.depth), plane, sigma,
                            saturated)
