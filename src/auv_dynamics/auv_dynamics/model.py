"""The linearized diving model of the paper (eq. 14), loaded from a vehicle file.

``MM · ẋ = AA · x + BB · δ`` with ``x = [q, θ, w, z]`` (see :mod:`auv_dynamics.states`)
and ``δ`` the plane angle (rad).  ``A = MM⁻¹·AA`` and ``B = MM⁻¹·BB``.

A vehicle file gives the matrices directly (``mass_matrix``, ``system_matrix``,
``input_matrix``) or the physical coefficients of eq. (14) under ``coefficients``:

=========================  ==============================================
key                        meaning (paper's symbol)
=========================  ==============================================
``m``                      mass m
``Iyy``                    pitch moment of inertia I_yy
``M_qdot``, ``M_wdot``     added-mass pitch derivatives M_q̇, M_ẇ
``Z_qdot``, ``Z_wdot``     added-mass heave derivatives Z_q̇, Z_ẇ
``M_q``, ``M_w``           pitch damping derivatives M_q, M_w
``Z_q``, ``Z_w``           heave damping derivatives Z_q, Z_w
``restoring_moment``       z_B·B − z_G·W (negative for a bottom-heavy hull)
``M_delta``                plane moment derivative M_δ
``Z_delta`` (optional)     plane heave derivative Z_δ (0 for equal, opposite planes)
=========================  ==============================================

so that ``MM = [[Iyy−M_q̇, 0, −M_ẇ, 0], [0, 1, 0, 0], [−Z_q̇, 0, m−Z_ẇ, 0], [0, 0, 0, 1]]``,
``AA = [[M_q, z_B·B−z_G·W, M_w, 0], [1, 0, 0, 0], [m·U0+Z_q, 0, Z_w, 0], [0, −U0, 1, 0]]``
and ``BB = [M_δ, 0, Z_δ, 0]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from auv_dynamics.config_values import as_array, as_float, load_yaml_mapping, require
from auv_dynamics.errors import ConfigError
from auv_dynamics.states import N_STATES, State

DEFAULT_PLANE_LIMIT = 0.4
"""rad; used when the vehicle file has no ``plane_limit``."""
DEFAULT_PLANE_RATE_LIMIT = 1.0
"""rad/s; used when the vehicle file has no ``plane_rate_limit``."""

COEFFICIENT_KEYS: tuple[str, ...] = (
    "m",
    "Iyy",
    "M_qdot",
    "M_wdot",
    "Z_qdot",
    "Z_wdot",
    "M_q",
    "M_w",
    "Z_q",
    "Z_w",
    "restoring_moment",
    "M_delta",
)

HYDRODYNAMIC_ENTRIES: tuple[tuple[str, int, int], ...] = (
    ("mass_matrix", State.Q, State.Q),
    ("mass_matrix", State.Q, State.W),
    ("mass_matrix", State.W, State.Q),
    ("mass_matrix", State.W, State.W),
    ("system_matrix", State.Q, State.Q),
    ("system_matrix", State.Q, State.THETA),
    ("system_matrix", State.Q, State.W),
    ("system_matrix", State.W, State.Q),
    ("system_matrix", State.W, State.W),
)
"""The entries of MM and AA that are hydrodynamic coefficients (the others are kinematics)."""


@dataclass(frozen=True)
class VehicleModel:
    """A diving model in the paper's form, with the plane actuator's limits.

    Attributes
    ----------
    forward_speed : float
        U0, m/s, the constant forward speed of the linearization.
    mass_matrix : ndarray, shape (4, 4)
        MM, rigid-body plus added mass, state order [q, θ, w, z].
    system_matrix : ndarray, shape (4, 4)
        AA.
    input_matrix : ndarray, shape (4,)
        BB, the plane's force/moment per radian.
    plane_limit : float
        Physical plane deflection limit, rad (|δ| ≤ plane_limit).
    plane_rate_limit : float
        Physical plane slew-rate limit, rad/s.
    source : str
        Where the model came from (file path), for error messages.
    """

    forward_speed: float
    mass_matrix: np.ndarray
    system_matrix: np.ndarray
    input_matrix: np.ndarray
    plane_limit: float = DEFAULT_PLANE_LIMIT
    plane_rate_limit: float = DEFAULT_PLANE_RATE_LIMIT
    source: str = "<memory>"
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @cached_property
    def A(self) -> np.ndarray:  # noqa: N802 - the paper's name
        """State matrix A = MM⁻¹·AA (1/s), shape (4, 4)."""
        return np.linalg.solve(self.mass_matrix, self.system_matrix)

    @cached_property
    def B(self) -> np.ndarray:  # noqa: N802 - the paper's name
        """Input vector B = MM⁻¹·BB (state units per rad per s), shape (4,)."""
        return np.linalg.solve(self.mass_matrix, self.input_matrix)

    @cached_property
    def mass_matrix_inverse(self) -> np.ndarray:
        """MM⁻¹, used to turn forces/moments into accelerations."""
        return np.linalg.inv(self.mass_matrix)

    @property
    def restoring_moment(self) -> float:
        """z_B·B − z_G·W, the coefficient of sin θ in the pitch equation (11)."""
        return float(self.system_matrix[State.Q, State.THETA])

    def with_matrices(
        self, mass_matrix: np.ndarray, system_matrix: np.ndarray, input_matrix: np.ndarray
    ) -> VehicleModel:
        """A copy with other matrices (limits and speed kept), e.g. a perturbed truth model."""
        return VehicleModel(
            self.forward_speed,
            np.asarray(mass_matrix, float),
            np.asarray(system_matrix, float),
            np.asarray(input_matrix, float),
            self.plane_limit,
            self.plane_rate_limit,
            self.source + " (modified)",
        )

    def scaled(
        self, factors: Mapping[tuple[str, int, int], float] | np.ndarray, input_factor: float = 1.0
    ) -> VehicleModel:
        """A copy with each hydrodynamic entry multiplied by its factor.

        Parameters
        ----------
        factors : array of len(HYDRODYNAMIC_ENTRIES) or mapping entry -> factor
            Multipliers of the entries listed in :data:`HYDRODYNAMIC_ENTRIES`.
        input_factor : float
            Multiplier of the plane derivatives (BB).
        """
        mats = {"mass_matrix": self.mass_matrix.copy(), "system_matrix": self.system_matrix.copy()}
        if isinstance(factors, Mapping):
            items = factors.items()
        else:
            items = zip(HYDRODYNAMIC_ENTRIES, np.asarray(factors, float))
        for (name, row, col), factor in items:
            mats[name][row, col] *= factor
        return self.with_matrices(
            mats["mass_matrix"], mats["system_matrix"], self.input_matrix * input_factor
        )


def matrices_from_coefficients(
    coefficients: Mapping[str, Any], forward_speed: float, source: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Build MM, AA, BB of eq. (14) from the physical coefficients (see module doc)."""
    c = {}
    for key in COEFFICIENT_KEYS:
        c[key] = as_float(
            require(coefficients, key, source, "coefficients."), source, f"coefficients.{key}"
        )
    z_delta = as_float(coefficients.get("Z_delta", 0.0), source, "coefficients.Z_delta")
    u0 = forward_speed
    mass = np.array(
        [
            [c["Iyy"] - c["M_qdot"], 0.0, -c["M_wdot"], 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [-c["Z_qdot"], 0.0, c["m"] - c["Z_wdot"], 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    system = np.array(
        [
            [c["M_q"], c["restoring_moment"], c["M_w"], 0.0],
            [1.0, 0.0, 0.0, 0.0],
            [c["m"] * u0 + c["Z_q"], 0.0, c["Z_w"], 0.0],
            [0.0, -u0, 1.0, 0.0],
        ]
    )
    inputs = np.array([c["M_delta"], 0.0, z_delta, 0.0])
    return mass, system, inputs


def vehicle_from_mapping(data: Mapping[str, Any], source: str = "<memory>") -> VehicleModel:
    """Validate a vehicle description and build the model.

    Raises
    ------
    ConfigError
        Naming ``source``, the key and the problem: missing key, wrong shape,
        non-finite number, singular mass matrix, uncontrollable (A, B).
    """
    u0 = as_float(
        require(data, "forward_speed", source), source, "forward_speed", strictly_positive=True
    )
    if "coefficients" in data:
        coefficients = data["coefficients"]
        if not isinstance(coefficients, Mapping):
            raise ConfigError(
                source, "coefficients", "must be a mapping of coefficient names to numbers"
            )
        mass, system, inputs = matrices_from_coefficients(coefficients, u0, source)
        matrix_key = "coefficients"
    else:
        shape = (N_STATES, N_STATES)
        mass = as_array(require(data, "mass_matrix", source), shape, source, "mass_matrix")
        system = as_array(require(data, "system_matrix", source), shape, source, "system_matrix")
        inputs = as_array(
            require(data, "input_matrix", source), (N_STATES,), source, "input_matrix"
        )
        matrix_key = "mass_matrix"
    plane_limit = as_float(
        data.get("plane_limit", DEFAULT_PLANE_LIMIT),
        source,
        "plane_limit",
        strictly_positive=True,
        maximum=np.pi / 2,
    )
    plane_rate_limit = as_float(
        data.get("plane_rate_limit", DEFAULT_PLANE_RATE_LIMIT),
        source,
        "plane_rate_limit",
        strictly_positive=True,
    )
    cond = np.linalg.cond(mass)
    if not np.isfinite(cond) or cond > 1e12:
        raise ConfigError(
            source, matrix_key, f"mass matrix is singular (condition number {cond:.3g})"
        )
    model = VehicleModel(u0, mass, system, inputs, plane_limit, plane_rate_limit, source)
    controllability = np.column_stack(
        [np.linalg.matrix_power(model.A, k) @ model.B for k in range(N_STATES)]
    )
    rank = np.linalg.matrix_rank(
        controllability, tol=1e-9 * max(1.0, np.abs(controllability).max())
    )
    if rank < N_STATES:
        key = "coefficients" if matrix_key == "coefficients" else "input_matrix"
        raise ConfigError(
            source, key, f"(A, B) is not controllable (controllability rank {rank} < {N_STATES})"
        )
    return model


def load_vehicle(path: str | Path) -> VehicleModel:
    """Load and validate a vehicle file (see module doc for its keys)."""
    return vehicle_from_mapping(load_yaml_mapping(path), str(path))
