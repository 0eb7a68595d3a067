"""ROS-free checks of the depth_autopilot node's parameter values (used by ``auv launch`` before any node starts).

The node enforces the same rules at run time through its on-set callback (the standard
parameter service answers ``successful=False`` with the reason); here they are applied
to the merged parameter files and ``-p`` overrides so that a bad file fails the launch
with the file, the key and the problem.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from auv_controllers.estimator import check_observable
from auv_controllers.settings import MODES, AutopilotSettings
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import VehicleModel

FAILSAFES = ("neutral", "surface")
REFERENCE_LOSSES = ("hold", "standoff")
CHOICES = {"mode": MODES, "failsafe": FAILSAFES, "reference_loss": REFERENCE_LOSSES,
           "odometry_reliability": ("reliable", "best_effort")}


def disturbance_names(value: Any) -> tuple[str, ...]:
    """A ``disturbances`` value as names; None, [], [""] and ["none"] are no names."""
    return tuple(str(v) for v in (value or []) if str(v) not in ("", "none"))


def check_choices(params: Mapping[str, Any], source: str) -> None:
    """Raise ConfigError for a string parameter outside its choices (needs no vehicle)."""
    for key, choices in CHOICES.items():
        if key in params and params[key] not in choices:
            raise ConfigError(source, key, f"{key} must be one of {list(choices)}, got {params[key]!r}")


def check_parameters(params: Mapping[str, Any], model: VehicleModel, source: str) -> None:
    """Raise ConfigError (source, key, problem) for a bad or inconsistent depth_autopilot parameter set.

    ``auv launch`` applies it to the merged parameter files before any node starts; the
    node applies it in its on-set callback to its current values overlaid with the change.
    """
    check_choices(params, source)
    for key in ("plane_limit", "surface_plane_angle", "input_timeout", "reference_timeout", "max_pitch",
                "depth_envelope_min", "depth_envelope_max", "standoff_depth"):
        if key in params and (isinstance(params[key], bool) or not isinstance(params[key], (int, float))
                              or not math.isfinite(params[key])):
            raise ConfigError(source, key, f"must be a finite number, got {params[key]!r}")
    limit = float(params.get("plane_limit", model.plane_limit))
    if limit > model.plane_limit:
        raise ConfigError(source, "plane_limit", f"{limit} rad is above the vehicle file's physical limit "
                          f"{model.plane_limit} rad ({model.source})")
    if limit <= 0:
        raise ConfigError(source, "plane_limit", f"must be > 0, got {limit}")
    surface = float(params.get("surface_plane_angle", -0.2))
    if abs(surface) > limit:
        raise ConfigError(source, "surface_plane_angle", f"{surface} rad is outside plane_limit {limit} rad")
    low, high = float(params.get("depth_envelope_min", -5.0)), float(params.get("depth_envelope_max", 1000.0))
    if low >= high:
        raise ConfigError(source, "depth_envelope_min", f"{low} m must be below depth_envelope_max {high} m")
    for key in ("input_timeout", "reference_timeout"):
        if key in params and float(params[key]) <= 0:
            raise ConfigError(source, key, f"must be > 0 s, got {params[key]}")
    if "measured_states" in params or "disturbances" in params:
        measured = params.get("measured_states", ["q", "theta", "w", "z"])
        if not isinstance(measured, (list, tuple)):
            raise ConfigError(source, "measured_states", f"must be a list of state names, got {measured!r}")
        names = disturbance_names(params.get("disturbances"))
        check_observable(model, [str(m) for m in measured], names, source)
        AutopilotSettings(measured_states=tuple(str(m) for m in measured), disturbances=names, source=source)
