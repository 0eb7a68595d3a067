"""The depth_autopilot node's parameter schema and its ROS-free checks (used by ``auv launch`` before any node starts).

:data:`PARAMETERS` holds every parameter once: type, default, unit, range, description and
where it goes in the core (``maps_to``: a field of :class:`~auv_controllers.settings.AutopilotSettings`
or of :class:`~auv_controllers.guards.GuardConfig`) and, for the design values, the key of
the design file the start value is read from (``default_from``: ROS ``lq_rho`` is the design
file's ``lq.rho`` and the settings' ``rho``).  The node builds its descriptors from it.

The node enforces the rules below at run time through its on-set callback (the standard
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
from auv_dynamics.parameter_schema import ParameterSpec, check_values, targets

FAILSAFES = ("neutral", "surface")
REFERENCE_LOSSES = ("hold", "standoff")
_DEFAULTS = AutopilotSettings()


def disturbance_names(value: Any) -> tuple[str, ...]:
    """A ``disturbances`` value as names; None, [], [""] and ["none"] are no names."""
    return tuple(str(v) for v in (value or []) if str(v) not in ("", "none"))


PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "vehicle_file",
        "",
        "-",
        "vehicle YAML (empty: config/vehicle.yaml)",
        read_only=True,
        maps_to="VehicleModel (load_vehicle)",
    ),
    ParameterSpec(
        "autopilot_file",
        "",
        "-",
        "design YAML (empty: config/autopilot.yaml)",
        read_only=True,
        maps_to="AutopilotSettings (load_settings)",
    ),
    ParameterSpec(
        "autostart",
        True,
        "-",
        "configure and activate at start (engaged at once, as before the lifecycle); false: "
        "start unconfigured, engaged by the lifecycle transitions (auv lifecycle set)",
        read_only=True,
        maps_to="lifecycle: configure + activate in the constructor",
    ),
    ParameterSpec(
        "mode",
        _DEFAULTS.mode,
        "-",
        "control law: lq_servo, smc or mpc (bumpless switch at run time)",
        choices=MODES,
        maps_to="AutopilotSettings.mode",
    ),
    ParameterSpec(
        "feedforward",
        _DEFAULTS.feedforward,
        "-",
        "track the feasible inverse of the cage motion; false: the paper's laws exactly",
        maps_to="AutopilotSettings.feedforward",
    ),
    ParameterSpec(
        "depth_offset",
        _DEFAULTS.depth_offset,
        "m",
        "track cage depth + this (negative: above)",
        -100.0,
        100.0,
        maps_to="AutopilotSettings.depth_offset",
    ),
    ParameterSpec(
        "plane_limit",
        0.4,
        "rad",
        "command limit; never above the vehicle file's plane_limit",
        0.01,
        math.pi / 2,
        maps_to="AutopilotSettings.plane_limit, GuardConfig.plane_limit",
        default_from="vehicle_file plane_limit",
    ),
    ParameterSpec(
        "lq_rho",
        _DEFAULTS.rho,
        "-",
        "LQ control weight rho",
        1e-3,
        1e6,
        maps_to="AutopilotSettings.rho",
        default_from="autopilot_file lq.rho",
    ),
    ParameterSpec(
        "smc_eta",
        _DEFAULTS.smc_eta,
        "1/s",
        "SMC reaching gain eta (sigma units per s)",
        0.0,
        100.0,
        maps_to="AutopilotSettings.smc_eta",
        default_from="autopilot_file smc.eta",
    ),
    ParameterSpec(
        "smc_boundary_layer",
        _DEFAULTS.smc_boundary_layer,
        "-",
        "SMC boundary layer phi (> 0, sigma units)",
        1e-6,
        100.0,
        maps_to="AutopilotSettings.smc_boundary_layer",
        default_from="autopilot_file smc.boundary_layer",
    ),
    ParameterSpec(
        "internal_model_period",
        _DEFAULTS.internal_model_period,
        "s",
        "cage heave period of the internal-model resonator (0: off)",
        0.0,
        600.0,
        maps_to="AutopilotSettings.internal_model_period",
        default_from="autopilot_file internal_model.period",
    ),
    ParameterSpec(
        "internal_model_auto",
        _DEFAULTS.internal_model_auto,
        "-",
        "tune the internal model to the heave period estimated from the cage "
        "(internal_model_period ignored)",
        maps_to="AutopilotSettings.internal_model_auto",
        default_from="autopilot_file internal_model.period: auto",
    ),
    ParameterSpec(
        "reference_sync",
        False,
        "-",
        "lockstep sim time: compute only when the cage sample with the odometry's stamp arrived",
        read_only=True,
        maps_to="GuardedAutopilot.sync",
    ),
    ParameterSpec(
        "odometry_reliability",
        "reliable",
        "-",
        "QoS reliability of the /auv/odometry subscription: reliable or best_effort",
        choices=("reliable", "best_effort"),
        read_only=True,
        maps_to="subscription QoS",
    ),
    ParameterSpec(
        "cage_reliability",
        "reliable",
        "-",
        "QoS reliability of the /cage/odometry subscription: reliable, or best_effort for a "
        "cage across a link that drops (no backlog of stale samples after an outage)",
        choices=("reliable", "best_effort"),
        read_only=True,
        maps_to="subscription QoS",
    ),
    ParameterSpec(
        "input_timeout",
        0.5,
        "s",
        "time without odometry before the failsafe",
        0.02,
        60.0,
        maps_to="GuardConfig.input_timeout",
    ),
    ParameterSpec(
        "failsafe",
        "neutral",
        "-",
        "neutral (0 rad) or surface (surface_plane_angle)",
        choices=FAILSAFES,
        maps_to="GuardConfig.failsafe",
    ),
    ParameterSpec(
        "surface_plane_angle",
        -0.2,
        "rad",
        "failsafe 'surface' plane; negative = nose-up with M_delta < 0",
        -math.pi / 2,
        math.pi / 2,
        maps_to="GuardConfig.surface_plane_angle",
    ),
    ParameterSpec(
        "reference_timeout",
        2.0,
        "s",
        "time without a cage sample before holding",
        0.05,
        600.0,
        maps_to="GuardConfig.reference_timeout",
    ),
    ParameterSpec(
        "capture_tolerance",
        0.10,
        "m",
        "capture go/no-go: largest |depth − reference|",
        0.0,
        100.0,
        positive=True,
        maps_to="GuardConfig.capture_tolerance",
    ),
    ParameterSpec(
        "capture_rate_tolerance",
        0.10,
        "m/s",
        "capture go/no-go: largest |depth rate − reference rate|",
        0.0,
        100.0,
        positive=True,
        maps_to="GuardConfig.capture_rate_tolerance",
    ),
    ParameterSpec(
        "capture_hold",
        10.0,
        "s",
        "capture go/no-go: how long both must have held (plane off "
        "its limit, cage locked and fresh)",
        0.0,
        3600.0,
        maps_to="GuardConfig.capture_hold",
    ),
    ParameterSpec(
        "reference_loss",
        "hold",
        "-",
        "hold (last cage depth) or standoff (standoff_depth)",
        choices=REFERENCE_LOSSES,
        maps_to="GuardConfig.reference_loss",
    ),
    ParameterSpec(
        "standoff_depth",
        5.0,
        "m",
        "safe depth while the cage is lost",
        -10.0,
        6000.0,
        maps_to="GuardConfig.standoff_depth",
    ),
    ParameterSpec(
        "depth_envelope_min",
        -5.0,
        "m",
        "odometry depth below this is rejected",
        -1e4,
        1e4,
        maps_to="GuardConfig.depth_envelope_min",
    ),
    ParameterSpec(
        "depth_envelope_max",
        1000.0,
        "m",
        "odometry depth above this is rejected",
        -1e4,
        1e5,
        maps_to="GuardConfig.depth_envelope_max",
    ),
    ParameterSpec(
        "max_pitch",
        math.radians(60.0),
        "rad",
        "odometry with a larger |pitch| is rejected",
        0.01,
        math.pi / 2,
        maps_to="GuardConfig.max_pitch",
    ),
    ParameterSpec(
        "measured_states",
        _DEFAULTS.measured_states,
        "-",
        "states the vehicle measures, from "
        "[q, theta, w, z], z required; not all four (or a disturbance estimate): a Kalman filter "
        "supplies the rest",
        maps_to="AutopilotSettings.measured_states",
        default_from="autopilot_file estimator.measured_states",
    ),
    ParameterSpec(
        "disturbances",
        _DEFAULTS.disturbances,
        "-",
        "constant disturbances estimated and "
        "cancelled: pitch_moment, heave_force; unset/[none]: none",
        maps_to="AutopilotSettings.disturbances",
        default_from="autopilot_file estimator.disturbances",
    ),
    ParameterSpec(
        "cage_measured",
        _DEFAULTS.cage_measured,
        "-",
        "cage fields used: [depth, rate] or [depth] (a non-finite rate is never used)",
        read_only=True,
        maps_to="AutopilotSettings.cage_measured",
        default_from="autopilot_file cage.measured",
    ),
)
"""Every parameter of ``depth_autopilot``, in declaration order (the first two are read first)."""

FILE_PARAMETERS = ("vehicle_file", "autopilot_file")
"""Declared and read before the others, whose start values come from these files."""
SETTINGS_FIELDS: dict[str, str] = targets(PARAMETERS, "AutopilotSettings")
"""Parameter name → :class:`AutopilotSettings` field (``lq_rho`` → ``rho``)."""
GUARD_FIELDS: dict[str, str] = targets(PARAMETERS, "GuardConfig")
"""Parameter name → :class:`~auv_controllers.guards.GuardConfig` field."""
CHOICES = {spec.name: spec.choices for spec in PARAMETERS if spec.choices is not None}


def to_settings_value(name: str, value: Any) -> Any:
    """A parameter value as the settings field holds it (arrays as tuples; ``disturbances`` names)."""
    if name == "disturbances":
        return disturbance_names(value)
    if isinstance(value, (list, tuple)):
        return tuple(str(v) for v in value)
    return value


def settings_changes(values: Mapping[str, Any]) -> dict[str, Any]:
    """The :class:`AutopilotSettings` changes of some parameter values (other names are left out)."""
    return {
        SETTINGS_FIELDS[name]: to_settings_value(name, value)
        for name, value in values.items()
        if name in SETTINGS_FIELDS
    }


def start_values(model: VehicleModel, settings: AutopilotSettings) -> dict[str, Any]:
    """The start values the vehicle and design files give the ``default_from`` parameters."""
    values = {
        name: getattr(settings, field)
        for name, field in SETTINGS_FIELDS.items()
        if name in {spec.name for spec in PARAMETERS if spec.default_from}
    }
    values["plane_limit"] = model.plane_limit
    return values


def check_choices(params: Mapping[str, Any], source: str) -> None:
    """Raise ConfigError for a string parameter outside its choices (needs no vehicle)."""
    for key, choices in CHOICES.items():
        if key in params and params[key] not in choices:
            raise ConfigError(
                source, key, f"{key} must be one of {list(choices)}, got {params[key]!r}"
            )


def check_parameters(params: Mapping[str, Any], model: VehicleModel, source: str) -> None:
    """Raise ConfigError (source, key, problem) for a bad or inconsistent depth_autopilot parameter set.

    ``auv launch`` applies it to the merged parameter files before any node starts; the
    node applies it in its on-set callback to its current values overlaid with the change.
    """
    check_choices(params, source)
    for key in (
        "plane_limit",
        "surface_plane_angle",
        "input_timeout",
        "reference_timeout",
        "max_pitch",
        "depth_envelope_min",
        "depth_envelope_max",
        "standoff_depth",
    ):
        if key in params and (
            isinstance(params[key], bool)
            or not isinstance(params[key], (int, float))
            or not math.isfinite(params[key])
        ):
            raise ConfigError(source, key, f"must be a finite number, got {params[key]!r}")
    limit = float(params.get("plane_limit", model.plane_limit))
    if limit > model.plane_limit:
        raise ConfigError(
            source,
            "plane_limit",
            f"{limit} rad is above the vehicle file's physical limit "
            f"{model.plane_limit} rad ({model.source})",
        )
    if limit <= 0:
        raise ConfigError(source, "plane_limit", f"must be > 0, got {limit}")
    surface = float(params.get("surface_plane_angle", -0.2))
    if abs(surface) > limit:
        raise ConfigError(
            source, "surface_plane_angle", f"{surface} rad is outside plane_limit {limit} rad"
        )
    low, high = (
        float(params.get("depth_envelope_min", -5.0)),
        float(params.get("depth_envelope_max", 1000.0)),
    )
    if low >= high:
        raise ConfigError(
            source, "depth_envelope_min", f"{low} m must be below depth_envelope_max {high} m"
        )
    for key in ("input_timeout", "reference_timeout"):
        if key in params and float(params[key]) <= 0:
            raise ConfigError(source, key, f"must be > 0 s, got {params[key]}")
    if "measured_states" in params or "disturbances" in params:
        measured = params.get("measured_states", ["q", "theta", "w", "z"])
        if not isinstance(measured, (list, tuple)):
            raise ConfigError(
                source, "measured_states", f"must be a list of state names, got {measured!r}"
            )
        names = disturbance_names(params.get("disturbances"))
        check_observable(model, [str(m) for m in measured], names, source)
        AutopilotSettings(
            measured_states=tuple(str(m) for m in measured), disturbances=names, source=source
        )
    check_values(PARAMETERS, params, source)  # type, range and choices of the schema
