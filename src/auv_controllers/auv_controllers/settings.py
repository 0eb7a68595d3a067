"""Autopilot settings: the design file (config/autopilot.yaml) and the run-time choices."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from auv_controllers.estimator import DISTURBANCE_NAMES, measured_indices
from auv_controllers.mpc import MpcSettings
from auv_dynamics.config_values import as_array, as_float, load_yaml_mapping, require
from auv_dynamics.errors import ConfigError
from auv_dynamics.states import STATE_NAMES

MODES = ("lq_servo", "smc", "mpc")


@dataclass(frozen=True)
class AutopilotSettings:
    """Everything the depth autopilot needs besides the vehicle model.

    Attributes
    ----------
    mode : str
        ``"lq_servo"``, ``"smc"`` or ``"mpc"`` (the constrained planner of :mod:`auv_controllers.mpc`).
    feedforward : bool
        True: track the reference model's state and plane (model inversion of the cage
        motion). False: the paper's laws exactly, x_com = [0, 0, 0, z_ref].
    depth_offset : float
        m, the vehicle tracks cage depth + depth_offset (negative: above the cage).
    plane_limit : float or None
        rad, command limit; None uses the vehicle file's physical limit (never above it).
    rho : float
        LQ control weight.
    smc_poles : tuple of complex
        Poles for ``control.place`` (one at 0).
    smc_eta : float
        Reaching gain η (sliding-variable units per s).
    smc_boundary_layer : float
        φ > 0, width of the boundary layer of sat(σ/φ).
    ff_bandwidth : float
        rad/s, natural frequency of the reference model's depth-error dynamics.
    ff_damping : float
        Damping ratio of the same.
    ff_plane_share : float
        Fraction (0, 1] of the plane limit the reference model may use.
    ff_tracking_rho : float
        ρ_m of the slow LQR that keeps the feasible reference on the exact inverse.
    accel_filter_tau : float
        s, the cage's acceleration is the slope of a quadratic fit of its heave rate over the
        last 4·τ of samples (:class:`~auv_controllers.reference.CageReferenceEstimator`).
    capture_time : float
        s, when the feasible reference (re)starts (engagement, recovery from a failsafe) the
        depth reference blends from the vehicle's depth to the cage over this time; 0: no blend.
    switch_blend_time : float
        s, after a mode switch the difference between the old and new law fades linearly over this time.
    measured_states : tuple of str
        The states the vehicle measures (names from ``STATE_NAMES``, z required).  All four
        and no disturbance: the law uses the measurement as it is (the paper).  Otherwise a
        Kalman filter (:mod:`auv_controllers.estimator`) supplies the state.
    disturbances : tuple of str
        Constant disturbances to estimate and cancel (``pitch_moment``, ``heave_force``);
        empty: none (the paper's laws).
    noise_std : tuple of 4 floats
        Sensor noise std of [q rad/s, θ rad, w m/s, z m] the filter assumes (R).
    process_noise : tuple of 2 floats
        Process noise densities of q̇ (rad/s²·√s) and ẇ (m/s²·√s) the filter assumes (Q).
    disturbance_walk : tuple of 2 floats
        Random-walk densities of [pitch_moment, heave_force] (plant units per √s).
    disturbance_limit : tuple of 2 floats
        Clamp of |d̂| for [pitch_moment, heave_force] (plant units).
    internal_model_period : float
        s, the cage heave period the internal-model resonator is tuned to
        (:mod:`auv_controllers.internal_model`); 0: no resonator (the paper's laws).
    authority_governor : str
        In which mode to shrink the feasible reference's plane budget while the command sits
        at the angle limit (:mod:`auv_controllers.governor`; ``feedforward.authority_governor``):
        ``off``, ``smc`` or ``always``.
    internal_model_auto : bool
        Tune the resonator to the heave period estimated online from the cage
        (:mod:`auv_controllers.heave_period`; ``period: auto`` in the design file);
        ``internal_model_period`` is then ignored.
    internal_model_damping : float
        ζ_r of the resonator, in (0, 1).
    internal_model_weight : float
        q_r, LQ weight of the resonator state relative to the depth error.
    cage_estimator : str
        How cage samples become the reference (``cage.estimator``): ``"predictor"`` (default)
        the cage-motion predictor (:class:`~auv_controllers.cage_predictor.CagePredictor`), for
        real cage data: sparse, late, noisy, out of order; identical to ``"latest"`` on a dense
        record on time. ``"latest"``: the newest sample extrapolated
        (:class:`~auv_controllers.reference.CageReferenceEstimator`).
    cage_measured : tuple of str
        ``("depth", "rate")`` or ``("depth",)``: whether the cage's heave rate is used (``"predictor"``).
    cage_depth_noise : float
        m, the cage depth noise the predictor allows for (its ``locked`` criterion).
    mpc : MpcSettings
        Horizon, weights and solver limits of ``mode: mpc`` (the ``mpc:`` section).
    source : str
        The design file, for error messages.
    """

    mode: str = "lq_servo"
    feedforward: bool = True
    depth_offset: float = 0.0
    plane_limit: float | None = None
    rho: float = 400.0
    smc_poles: tuple[complex, ...] = (-1.2 + 1.2j, -1.2 - 1.2j, -1.2 + 0j, 0j)
    smc_eta: float = 0.5
    smc_boundary_layer: float = 0.05
    ff_bandwidth: float = 2.0
    ff_damping: float = 1.0
    ff_plane_share: float = 1.0
    ff_tracking_rho: float = 1000.0
    accel_filter_tau: float = 0.05
    capture_time: float = 10.0
    authority_governor: str = "off"
    switch_blend_time: float = 1.0
    measured_states: tuple[str, ...] = STATE_NAMES
    disturbances: tuple[str, ...] = ()
    noise_std: tuple[float, ...] = (0.002, 0.002, 0.02, 0.02)
    process_noise: tuple[float, ...] = (0.01, 0.05)
    disturbance_walk: tuple[float, ...] = (50.0, 50.0)
    disturbance_limit: tuple[float, ...] = (150.0, 150.0)
    internal_model_period: float = 0.0
    internal_model_auto: bool = False
    internal_model_damping: float = 0.05
    internal_model_weight: float = 1.0
    cage_estimator: str = "predictor"
    cage_measured: tuple[str, ...] = ("depth", "rate")
    cage_depth_noise: float = 0.05
    mpc: MpcSettings = MpcSettings()
    source: str = "<defaults>"

    def __post_init__(self) -> None:
        src = self.source
        if self.mode not in MODES:
            raise ConfigError(src, "mode", f"must be one of {list(MODES)}, got {self.mode!r}")
        if self.smc_boundary_layer <= 0:
            raise ConfigError(
                src, "smc.boundary_layer", f"phi must be > 0, got {self.smc_boundary_layer}"
            )
        if self.smc_eta < 0:
            raise ConfigError(src, "smc.eta", f"must be >= 0, got {self.smc_eta}")
        if self.rho <= 0:
            raise ConfigError(src, "lq.rho", f"must be > 0, got {self.rho}")
        if not (np.isfinite(self.internal_model_period) and self.internal_model_period >= 0):
            raise ConfigError(
                src,
                "internal_model.period",
                f"must be >= 0 s (0: off), got {self.internal_model_period}",
            )
        if not 0 < self.internal_model_damping < 1:
            raise ConfigError(
                src,
                "internal_model.damping",
                f"must be in (0, 1), got {self.internal_model_damping}",
            )
        if not (np.isfinite(self.internal_model_weight) and self.internal_model_weight > 0):
            raise ConfigError(
                src, "internal_model.weight", f"must be > 0, got {self.internal_model_weight}"
            )
        if self.authority_governor not in GOVERNOR_CHOICES:
            raise ConfigError(
                src,
                "feedforward.authority_governor",
                f"must be one of {list(GOVERNOR_CHOICES)}, got {self.authority_governor!r}",
            )
        if not 0 < self.ff_plane_share <= 1:
            raise ConfigError(
                src, "feedforward.plane_share", f"must be in (0, 1], got {self.ff_plane_share}"
            )
        if self.plane_limit is not None and self.plane_limit <= 0:
            raise ConfigError(src, "plane_limit", f"must be > 0, got {self.plane_limit}")
        if self.cage_estimator not in CAGE_ESTIMATORS:
            raise ConfigError(
                src,
                "cage.estimator",
                f"must be one of {list(CAGE_ESTIMATORS)}, got {self.cage_estimator!r}",
            )
        object.__setattr__(self, "cage_measured", tuple(str(n) for n in self.cage_measured))
        if self.cage_measured not in CAGE_MEASURED:
            raise ConfigError(
                src,
                "cage.measured",
                f"must be one of {[list(c) for c in CAGE_MEASURED]}, got {list(self.cage_measured)}",
            )
        if not (np.isfinite(self.cage_depth_noise) and self.cage_depth_noise > 0):
            raise ConfigError(
                src, "cage.depth_noise", f"must be > 0 m, got {self.cage_depth_noise}"
            )
        _check_mpc(self.mpc, src)
        object.__setattr__(self, "measured_states", tuple(str(n) for n in self.measured_states))
        object.__setattr__(self, "disturbances", tuple(str(n) for n in self.disturbances))
        measured_indices(self.measured_states, src)
        for name in self.disturbances:
            if name not in DISTURBANCE_NAMES:
                raise ConfigError(
                    src,
                    "estimator.disturbances",
                    f"unknown disturbance {name!r}; expected names from {list(DISTURBANCE_NAMES)}",
                )
        if len(set(self.disturbances)) != len(self.disturbances):
            raise ConfigError(
                src, "estimator.disturbances", f"duplicate names in {list(self.disturbances)}"
            )
        for key, values, size in (
            ("estimator.noise_std", self.noise_std, 4),
            ("estimator.process_noise", self.process_noise, 2),
            ("estimator.disturbance_walk", self.disturbance_walk, 2),
            ("estimator.disturbance_limit", self.disturbance_limit, 2),
        ):
            array = np.asarray(values, dtype=float)
            if array.shape != (size,) or not np.all(np.isfinite(array)) or np.any(array <= 0):
                raise ConfigError(src, key, f"need {size} finite values > 0, got {list(values)}")

    @property
    def uses_internal_model(self) -> bool:
        """True when a resonator is wanted (a fixed period > 0, or ``auto``)."""
        return self.internal_model_auto or self.internal_model_period > 0

    @property
    def uses_estimator(self) -> bool:
        """True when the Kalman filter supplies the state (partial sensing or a disturbance estimate)."""
        return set(self.measured_states) != set(STATE_NAMES) or bool(self.disturbances)

    def with_changes(self, **changes: Any) -> AutopilotSettings:
        """A validated copy with some fields changed."""
        return replace(self, **changes)


SECTIONS = ("lq", "smc", "feedforward", "estimator", "internal_model", "cage", "mpc")
MPC_KEYS = (
    "horizon",
    "knot_step",
    "plane_weight",
    "rate_weight",
    "max_iter",
    "time_limit",
    "eps",
    "gain_time",
)
CAGE_ESTIMATORS = ("latest", "predictor")
CAGE_MEASURED = (("depth", "rate"), ("depth",))
CAGE_KEYS = ("estimator", "measured", "depth_noise")
GOVERNOR_CHOICES = ("off", "smc", "always")
FEEDFORWARD_KEYS = (
    "bandwidth",
    "damping",
    "plane_share",
    "tracking_rho",
    "accel_filter_tau",
    "capture_time",
    "authority_governor",
)


def settings_from_mapping(data: Mapping[str, Any], source: str = "<memory>") -> AutopilotSettings:
    """Read the design file's sections ``lq``, ``smc``, ``feedforward``, ``estimator``,
    ``internal_model``, ``cage``, ``mpc`` (all optional)."""
    lq = _section(data, "lq", source)
    smc = _section(data, "smc", source)
    ff = _section(data, "feedforward", source)
    est = _section(data, "estimator", source)
    internal = _section(data, "internal_model", source)
    cage = _section(data, "cage", source)
    mpc = _section(data, "mpc", source)
    values: dict[str, Any] = {"source": source}
    for name, section, known in (
        ("lq", lq, ("rho",)),
        ("smc", smc, ("poles", "eta", "boundary_layer")),
        ("feedforward", ff, FEEDFORWARD_KEYS),
        ("internal_model", internal, ("period", "damping", "weight")),
        ("cage", cage, CAGE_KEYS),
        ("mpc", mpc, MPC_KEYS),
    ):
        for key in section:
            if key not in known:
                raise ConfigError(
                    source, f"{name}.{key}", f"unknown key (expected {', '.join(known)})"
                )
    if "rho" in lq:
        values["rho"] = as_float(lq["rho"], source, "lq.rho", strictly_positive=True)
    if "poles" in smc:
        raw = as_array(require(smc, "poles", source, "smc."), (4, 2), source, "smc.poles")
        values["smc_poles"] = tuple(complex(re, im) for re, im in raw)
    if "eta" in smc:
        values["smc_eta"] = as_float(smc["eta"], source, "smc.eta", minimum=0.0)
    if "boundary_layer" in smc:
        values["smc_boundary_layer"] = as_float(
            smc["boundary_layer"], source, "smc.boundary_layer", strictly_positive=True
        )
    for key, name, positive in (
        ("bandwidth", "ff_bandwidth", True),
        ("damping", "ff_damping", True),
        ("plane_share", "ff_plane_share", True),
        ("tracking_rho", "ff_tracking_rho", True),
        ("accel_filter_tau", "accel_filter_tau", False),
        ("capture_time", "capture_time", False),
    ):
        if key in ff:
            values[name] = as_float(
                ff[key], source, f"feedforward.{key}", strictly_positive=positive, minimum=0.0
            )
    if "authority_governor" in ff:  # checked with the other fields in AutopilotSettings
        value = ff["authority_governor"]
        values["authority_governor"] = (
            {True: "always", False: "off"}[value] if isinstance(value, bool) else value
        )
    values.update(_estimator_values(est, source))
    if "estimator" in cage:  # the choice itself is checked in AutopilotSettings
        values["cage_estimator"] = cage["estimator"]
    if "measured" in cage:
        value = cage["measured"]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ConfigError(source, "cage.measured", f"must be a list of names, got {value!r}")
        values["cage_measured"] = tuple(value)
    if "depth_noise" in cage:
        values["cage_depth_noise"] = as_float(
            cage["depth_noise"], source, "cage.depth_noise", strictly_positive=True
        )
    for key in internal:
        if key == "period" and isinstance(internal[key], str):
            if internal[key] != "auto":
                raise ConfigError(
                    source,
                    "internal_model.period",
                    f"must be a period in s, 0 (off) or 'auto', got {internal[key]!r}",
                )
            values["internal_model_auto"] = True
            continue
        values[f"internal_model_{key}"] = as_float(
            internal[key],
            source,
            f"internal_model.{key}",
            strictly_positive=key != "period",
            minimum=0.0,
        )
    if mpc:
        changes: dict[str, Any] = {}
        for key in mpc:
            value = as_float(mpc[key], source, f"mpc.{key}", minimum=0.0)
            changes[key] = int(value) if key == "max_iter" else value
        values["mpc"] = replace(MpcSettings(), **changes)
    for key in data:
        if key not in SECTIONS:
            raise ConfigError(
                source, str(key), f"unknown section (expected {', '.join(SECTIONS)})"
            )
    return AutopilotSettings(**values)


def _check_mpc(mpc: MpcSettings, source: str) -> None:
    """Raise :class:`ConfigError` naming the ``mpc.`` key whose value is out of range."""
    checks = (
        ("horizon", mpc.horizon > mpc.knot_step, "must exceed mpc.knot_step (s)"),
        ("knot_step", 0.0 < mpc.knot_step <= 1.0, "must be in (0, 1] s"),
        ("plane_weight", mpc.plane_weight >= 0.0, "must be >= 0"),
        ("rate_weight", mpc.rate_weight >= 0.0, "must be >= 0"),
        ("max_iter", mpc.max_iter >= 1, "must be >= 1"),
        ("time_limit", mpc.time_limit >= 0.0, "must be >= 0 s (0: none)"),
        ("eps", 0.0 < mpc.eps < 1.0, "must be in (0, 1)"),
        ("gain_time", mpc.gain_time >= 0.0, "must be >= 0 s (0: no plane-gain adaptation)"),
    )
    for key, ok, why in checks:
        value = getattr(mpc, key)
        if not (np.isfinite(value) and ok):
            raise ConfigError(source, f"mpc.{key}", f"{why}, got {value!r}")
    if mpc.horizon / mpc.knot_step > 400:
        raise ConfigError(
            source, "mpc.horizon", f"more than 400 knots ({mpc.horizon} s / {mpc.knot_step} s)"
        )


def load_settings(path: str | Path) -> AutopilotSettings:
    """Load config/autopilot.yaml (or another design file)."""
    return settings_from_mapping(load_yaml_mapping(path), str(path))


ESTIMATOR_KEYS = {
    "measured_states": 0,
    "disturbances": 0,
    "noise_std": 4,
    "process_noise": 2,
    "disturbance_walk": 2,
    "disturbance_limit": 2,
}


def _estimator_values(est: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The ``estimator:`` section: name lists and positive float vectors (validated in the settings)."""
    values: dict[str, Any] = {}
    for key, value in est.items():
        if key not in ESTIMATOR_KEYS:
            raise ConfigError(
                source, f"estimator.{key}", f"unknown key (expected {sorted(ESTIMATOR_KEYS)})"
            )
        size = ESTIMATOR_KEYS[key]
        if size == 0:
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ConfigError(
                    source, f"estimator.{key}", f"must be a list of names, got {value!r}"
                )
            values[key] = tuple(value)
        else:
            values[key] = tuple(
                float(v) for v in as_array(value, (size,), source, f"estimator.{key}")
            )
    return values


def _section(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    value = data.get(key, {}) or {}
    if not isinstance(value, Mapping):
        raise ConfigError(source, key, "must be a mapping")
    return value
