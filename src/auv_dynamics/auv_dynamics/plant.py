"""The simulated vehicle: model + integrator + plane actuator + sensor noise, one step at a time.

The plant node and the offline simulation both drive this class, so a graph run
under lockstep sim time and :func:`auv_sim.simulation.simulate` follow the
same arithmetic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from auv_dynamics.actuator import limit_plane
from auv_dynamics.dynamics import DivingParams, nonlinear_derivative
from auv_dynamics.integrators import ZeroOrderHold, rk4_step
from auv_dynamics.model import VehicleModel
from auv_dynamics.states import N_STATES, State

MODEL_KINDS = ("linear", "nonlinear")
NOISE_CHUNK = 1024
"""Noise samples drawn per generator call (the stream is the same whatever the chunk)."""
BATCH_NOISE_VALUES = 1 << 19
"""A batch draws about this many noise values per refill (chunk = this / (4·runs), 16 ≤ chunk ≤ NOISE_CHUNK)."""


@dataclass(frozen=True)
class PlantSettings:
    """How the vehicle is simulated.

    Attributes
    ----------
    model_kind : str
        ``"linear"`` (exact zero-order hold) or ``"nonlinear"`` (RK4, eq. 11 and 13).
    step_ns : int
        Integration / publication step, ns (10 000 000 for 100 Hz).
    rk4_substeps : int
        RK4 sub-steps per step for the nonlinear model.
    noise_std : tuple of 4 floats
        Standard deviation of the white sensor noise added to the measured
        [q (rad/s), θ (rad), w (m/s), z (m)]; zeros for none.
    noise_seed : int
        Seed of the noise generator (numpy PCG64).  Run ``i`` of a batch uses the seed
        ``(noise_seed, run_index + i)``; a single vehicle uses ``(noise_seed, run_index)``, so
        run ``i`` of a batch and a single run with ``run_index=i`` see the same noise.
    run_index : int
        Index of a single run (or of a batch's first run) within a Monte-Carlo set (see
        ``noise_seed``): a set split into shards gives every run the noise of the whole set.
    heave_force : float
        Constant heave force disturbance (residual buoyancy), heave-row units of MM·ẋ, down positive.
    pitch_moment : float
        Constant pitch moment disturbance (trim), pitch-row units, nose-up positive.
    initial_state : tuple of 4 floats
        [q, θ, w, z] at t = 0.
    """

    model_kind: str = "linear"
    step_ns: int = 10_000_000
    rk4_substeps: int = 2
    noise_std: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    noise_seed: int = 0
    heave_force: float = 0.0
    pitch_moment: float = 0.0
    initial_state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    run_index: int = 0

    def __post_init__(self) -> None:
        if self.model_kind not in MODEL_KINDS:
            raise ValueError(f"model must be one of {MODEL_KINDS}, got {self.model_kind!r}")
        if self.step_ns <= 0:
            raise ValueError(f"step must be > 0 ns, got {self.step_ns}")
        if len(self.noise_std) != N_STATES or any(
            not np.isfinite(s) or s < 0 for s in self.noise_std
        ):
            raise ValueError(f"noise_std must be 4 finite values >= 0, got {self.noise_std}")

    @property
    def step(self) -> float:
        """Step, s."""
        return self.step_ns * 1e-9


@dataclass
class Plant:
    """One vehicle (or a batch of vehicles) stepped at a fixed rate.

    Parameters
    ----------
    truth : VehicleModel or sequence of VehicleModel
        The model(s) simulated (a sequence gives a batch, one run each).
    settings : PlantSettings
    """

    truth: VehicleModel | Sequence[VehicleModel]
    settings: PlantSettings = field(default_factory=PlantSettings)

    def __post_init__(self) -> None:
        s = self.settings
        self.params = DivingParams.from_models(self.truth, s.heave_force, s.pitch_moment)
        batch = () if isinstance(self.truth, VehicleModel) else (len(self.truth),)
        self.batch_shape: tuple[int, ...] = batch
        first = self.truth if isinstance(self.truth, VehicleModel) else self.truth[0]
        self.plane_limit = first.plane_limit
        self.plane_rate_limit = first.plane_rate_limit
        self._zoh = (
            ZeroOrderHold.from_params(self.params, s.step) if s.model_kind == "linear" else None
        )
        self._noise_std = np.asarray(s.noise_std, dtype=float)
        self.reset()

    def reset(self, initial_state: Sequence[float] | np.ndarray | None = None) -> None:
        """Back to t = 0 at ``initial_state`` (default: the settings'), plane at 0, noise re-seeded."""
        x0 = np.asarray(
            self.settings.initial_state if initial_state is None else initial_state, float
        )
        self.state = np.broadcast_to(x0, self.batch_shape + (N_STATES,)).copy()
        self.plane = np.zeros(self.batch_shape)
        self.step_index = 0
        first = self.settings.run_index
        runs = [first] if not self.batch_shape else range(first, first + self.batch_shape[0])
        self._runs = runs
        self._rngs: list[np.random.Generator] | None = None  # made at the first draw
        self._has_noise = bool(np.any(self._noise_std))
        if self.batch_shape:
            chunk = int(
                min(NOISE_CHUNK, max(16, BATCH_NOISE_VALUES // (N_STATES * self.batch_shape[0])))
            )
        else:
            chunk = NOISE_CHUNK
        # Step-major buffer: a step's noise is the contiguous block [k] (no strided gather
        # across runs per step); each generator fills one run's column
        # [:, i] through a contiguous scratch block, once per chunk.
        self._noise_buffer = np.empty(
            (chunk if self._has_noise else 0,) + self.batch_shape + (N_STATES,)
        )
        self._noise_scratch = (
            np.empty((chunk, N_STATES)) if self.batch_shape and self._has_noise else None
        )
        self._noise_used = self._noise_buffer.shape[0]

    @property
    def zero_order_hold(self) -> ZeroOrderHold | None:
        """The exact discretisation the linear model steps with (None for the nonlinear one)."""
        return self._zoh

    @property
    def time_ns(self) -> int:
        """Simulated time of the current state, ns."""
        return self.step_index * self.settings.step_ns

    def measure(self) -> np.ndarray:
        """The measured state: the true state plus seeded white noise (draws one sample)."""
        if not self._has_noise:
            return self.state.copy()
        buffer = self._noise_buffer
        if self._rngs is None:  # one generator per run, seeded (noise_seed, run index)
            self._rngs = [np.random.default_rng([self.settings.noise_seed, i]) for i in self._runs]
        if self._noise_used == buffer.shape[0]:
            if self.batch_shape:
                scratch = self._noise_scratch
                for run, rng in enumerate(self._rngs):
                    rng.standard_normal(out=scratch)
                    buffer[:, run] = scratch
            else:
                self._rngs[0].standard_normal(out=buffer)
            buffer *= self._noise_std
            self._noise_used = 0
        noise = buffer[self._noise_used]
        self._noise_used += 1
        return self.state + noise

    def step(self, plane_command: np.ndarray | float) -> np.ndarray:
        """Hold ``plane_command`` (rad, through the actuator limits) for one step; return the new state."""
        s = self.settings
        self.plane = limit_plane(
            plane_command, self.plane, self.plane_limit, self.plane_rate_limit, s.step
        )
        if self._zoh is not None:
            self.state = self._zoh.advance(self.state, self.plane)
        else:
            h = s.step / s.rk4_substeps
            t = self.time_ns * 1e-9
            for i in range(s.rk4_substeps):
                self.state = rk4_step(
                    nonlinear_derivative, t + i * h, self.state, self.plane, self.params, h
                )
        self.step_index += 1
        return self.state

    @property
    def depth(self) -> np.ndarray:
        """True depth, m (down positive)."""
        return self.state[..., State.Z]
