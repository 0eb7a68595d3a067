"""Cage motions: the cage's depth, heave rate and heave acceleration as functions of time.

Every motion is a pure, vectorised function of time ``t`` (s, float or array):
``motion.sample(t)`` returns a :class:`CageSample` whose fields have ``t``'s shape.
Depth is NED, positive down (m); heave rate and acceleration are d/dt of it.

:func:`make_motion` builds a motion from the flat parameter mapping of the node
(:data:`PARAMETERS`), validating every value; :class:`ReplayMotion` replays a CSV;
the sea-state motion lives in :mod:`auv_cage_target.sea_state`.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from auv_cage_target.sample import CageMotion, CageSample
from auv_cage_target.sea_state import SeaConditions, SeaStateMotion
from auv_cage_target.ship import BoxHull
from auv_cage_target.spectrum import sea_state_parameters
from auv_cage_target.tether import Tether
from auv_dynamics.config_values import as_float
from auv_dynamics.errors import ConfigError
from auv_dynamics.parameter_schema import ParameterSpec


@dataclass(frozen=True)
class FixedMotion:
    """The cage holds ``depth`` (m)."""

    depth: float

    def sample(self, t: np.ndarray | float) -> CageSample:
        zeros = np.zeros_like(np.asarray(t, dtype=float))
        return CageSample(zeros + self.depth, zeros, zeros)


@dataclass(frozen=True)
class StepMotion:
    """The cage is at ``depth`` until ``step_time`` (s), then at ``depth + step_size`` (m)."""

    depth: float
    step_size: float
    step_time: float

    def sample(self, t: np.ndarray | float) -> CageSample:
        t = np.asarray(t, dtype=float)
        zeros = np.zeros_like(t)
        return CageSample(
            self.depth + np.where(t >= self.step_time, self.step_size, 0.0) + zeros, zeros, zeros
        )


@dataclass(frozen=True)
class SineMotion:
    """``depth + amplitude·sin(2π t / period)``: a single-frequency heave.

    Attributes
    ----------
    depth : float
        Mean depth, m.
    amplitude : float
        Heave amplitude, m.
    period : float
        Heave period, s (> 0).
    """

    depth: float
    amplitude: float
    period: float

    def sample(self, t: np.ndarray | float) -> CageSample:
        t = np.asarray(t, dtype=float)
        omega = 2.0 * np.pi / self.period
        phase = omega * t
        return CageSample(
            self.depth + self.amplitude * np.sin(phase),
            self.amplitude * omega * np.cos(phase),
            -self.amplitude * omega**2 * np.sin(phase),
        )


class ReplayMotion:
    """A recorded depth series ``(time, depth)``, interpolated by a cubic spline.

    Depth, heave rate and acceleration come from the same ``scipy.interpolate.CubicSpline``
    (not-a-knot ends) and its first two derivatives, so they are consistent and
    continuous inside the record.  Outside ``[time[0], time[-1]]`` the end depth is
    held with zero rate and acceleration.

    Parameters
    ----------
    time : array_like
        Sample times, s, strictly increasing, at least 2.
    depth : array_like
        Cage depth at those times, m (NED, down positive).
    """

    def __init__(self, time: np.ndarray, depth: np.ndarray) -> None:
        self.time = np.asarray(time, dtype=float)
        self.depth = np.asarray(depth, dtype=float)
        if self.time.ndim != 1 or self.time.shape != self.depth.shape or self.time.size < 2:
            raise ValueError("replay needs two equally long 1-D series of at least 2 samples")
        if not np.all(np.diff(self.time) > 0.0):
            raise ValueError("replay times must be strictly increasing")
        self._spline = CubicSpline(self.time, self.depth)
        self._rate = self._spline.derivative(1)
        self._accel = self._spline.derivative(2)

    @classmethod
    def from_csv(cls, path: str | Path, source: str = "<replay>") -> ReplayMotion:
        """Read a CSV of time (s) and depth (m) and build the motion.

        The file may start with a header row; then the first column whose name starts
        with ``t`` is the time and the first whose name starts with ``depth`` (or is
        ``z``) the depth — so the CSV written by ``auv cage`` replays as it is.  Without
        a header the first two columns are time and depth.  Lines starting with ``#``
        are skipped.

        Raises
        ------
        ConfigError
            Naming ``source``, key ``replay_file`` and what is wrong (row numbers included).
        """
        key = "replay_file"
        try:
            lines = Path(path).read_text().splitlines()
        except OSError as exc:
            raise ConfigError(source, key, f"cannot read {path}: {exc.strerror or exc}") from None
        rows = [
            (n, next(csv.reader([line])))
            for n, line in enumerate(lines, start=1)
            if line.strip() and not line.lstrip().startswith("#")
        ]
        if not rows:
            raise ConfigError(source, key, f"{path} has no data rows")
        time_col, depth_col = 0, 1
        first = [cell.strip().lower() for cell in rows[0][1]]
        if not all(_is_number(cell) for cell in first):
            time_col = next((i for i, name in enumerate(first) if name.startswith("t")), -1)
            depth_col = next(
                (i for i, name in enumerate(first) if name.startswith("depth") or name == "z"), -1
            )
            if time_col < 0 or depth_col < 0:
                raise ConfigError(
                    source,
                    key,
                    f"{path}: header {rows[0][1]} names no time "
                    "('t...') and depth ('depth...' or 'z') column",
                )
            rows = rows[1:]
        times, depths = [], []
        for number, cells in rows:
            try:
                t_value, d_value = float(cells[time_col]), float(cells[depth_col])
            except (IndexError, ValueError):
                raise ConfigError(
                    source,
                    key,
                    f"{path}: line {number}: expected numbers in "
                    f"columns {time_col + 1} and {depth_col + 1}, got {cells}",
                ) from None
            if not (np.isfinite(t_value) and np.isfinite(d_value)):
                raise ConfigError(source, key, f"{path}: line {number}: non-finite value")
            times.append(t_value)
            depths.append(d_value)
        if len(times) < 2:
            raise ConfigError(source, key, f"{path}: needs at least 2 samples, got {len(times)}")
        bad = np.flatnonzero(np.diff(times) <= 0.0)
        if bad.size:
            raise ConfigError(
                source,
                key,
                f"{path}: times must increase strictly; sample "
                f"{bad[0] + 2} (t={times[bad[0] + 1]}) does not",
            )
        return cls(np.array(times), np.array(depths))

    def sample(self, t: np.ndarray | float) -> CageSample:
        t_arr = np.asarray(t, dtype=float)
        clipped = np.clip(t_arr, self.time[0], self.time[-1])
        inside = (t_arr >= self.time[0]) & (t_arr <= self.time[-1])
        depth = self._spline(clipped)
        rate = np.where(inside, self._rate(clipped), 0.0)
        accel = np.where(inside, self._accel(clipped), 0.0)
        if t_arr.ndim == 0:
            return CageSample(float(depth), float(rate), float(accel))
        return CageSample(depth, rate, accel)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------- parameters

MOTIONS: tuple[str, ...] = ("fixed", "step", "sine", "sea_state", "replay")
"""Values of the ``motion`` parameter."""
TIME_ORIGINS: tuple[str, ...] = ("clock", "start")
"""Values of the ``time_origin`` parameter (node only)."""

# The cage's parameter schema (:class:`auv_dynamics.parameter_schema.ParameterSpec` rows): node
# parameters, ``auv cage`` options and the keys of ``cage.yaml``.
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "motion",
        "sine",
        "-",
        "cage motion: fixed | step | sine | sea_state | replay",
        choices=MOTIONS,
    ),
    ParameterSpec(
        "depth", 10.0, "m", "nominal (mean) cage depth, NED, down positive", 0.0, 11000.0
    ),
    ParameterSpec("heave_amplitude", 1.0, "m", "sine: heave amplitude", 0.0, 50.0),
    ParameterSpec("heave_period", 8.0, "s", "sine: heave period", 0.0, 1000.0, positive=True),
    ParameterSpec("step_size", 1.0, "m", "step: depth change (down positive)", -1000.0, 1000.0),
    ParameterSpec(
        "step_time",
        10.0,
        "s",
        "step: motion time of the step (with time_origin clock: sim time, or epoch seconds in "
        "real time)",
        -1.0e10,
        1.0e10,
    ),
    ParameterSpec("replay_file", "", "-", "replay: CSV of time (s), depth (m)"),
    ParameterSpec(
        "sea_state",
        4,
        "-",
        "sea_state: North Atlantic sea state 2-5 (Faltinsen 1990 "
        "Table 2.3), or 0 to use significant_wave_height and modal_period",
        0,
        5,
        choices=(0, 2, 3, 4, 5),
    ),
    ParameterSpec(
        "significant_wave_height",
        1.88,
        "m",
        "sea_state 0: significant wave height Hs",
        0.0,
        20.0,
        positive=True,
    ),
    ParameterSpec("modal_period", 8.8, "s", "sea_state 0: modal (peak) period T0", 2.0, 30.0),
    ParameterSpec(
        "spectrum",
        "ittc",
        "-",
        "wave spectrum: ittc (Pierson-Moskowitz) | jonswap",
        choices=("ittc", "jonswap"),
    ),
    ParameterSpec("gamma", 3.3, "-", "JONSWAP peak enhancement factor", 1.0, 10.0),
    ParameterSpec("ship_speed", 0.0, "m/s", "ship speed through the water", 0.0, 15.0),
    ParameterSpec(
        "wave_heading",
        180.0,
        "deg",
        "wave heading relative to the ship's course, 180 = head seas, 90 = beam, 0 = following",
        0.0,
        360.0,
    ),
    ParameterSpec(
        "lever_arm",
        -33.75,
        "m",
        "crane/A-frame tip position forward of midships "
        "(stern A-frame about -L/2); tip heave = heave - lever_arm*pitch",
        -400.0,
        400.0,
    ),
    ParameterSpec(
        "ship_length", 75.0, "m", "ship length L (box-like hull, Jensen et al. 2004)", 10.0, 400.0
    ),
    ParameterSpec("ship_beam", 17.0, "m", "ship beam B", 2.0, 80.0),
    ParameterSpec("ship_draft", 6.0, "m", "ship draught T", 0.5, 30.0),
    ParameterSpec("block_coefficient", 0.7, "-", "block coefficient Cb", 0.3, 1.0),
    ParameterSpec(
        "tether_length", 10.0, "m", "cable length from tip to cage", 0.0, 12000.0, positive=True
    ),
    ParameterSpec(
        "tether_ea", 3.0e7, "N", "axial stiffness EA of the cable", 0.0, 1.0e11, positive=True
    ),
    ParameterSpec("cage_mass", 2000.0, "kg", "cage mass in air", 0.0, 1.0e6, positive=True),
    ParameterSpec(
        "cage_added_mass_coefficient", 0.5, "-", "cage heave added mass / cage mass", 0.0, 10.0
    ),
    ParameterSpec(
        "tether_damping_ratio", 0.05, "-", "damping ratio of the cable's axial mode", 0.0, 2.0
    ),
    ParameterSpec("n_components", 300, "-", "sea_state: number of wave components", 16, 5000),
    ParameterSpec(
        "seed", 0, "-", "sea_state: random seed of frequencies and phases", 0, 2**31 - 1
    ),
    ParameterSpec(
        "publish_rate_hz",
        100.0,
        "Hz",
        "real time: publication rate (sim time: one sample per /clock message)",
        0.0,
        1000.0,
        positive=True,
    ),
    ParameterSpec(
        "time_origin",
        "clock",
        "-",
        "where the motion's time 0 falls: clock (clock time 0: sim time 0, or the epoch in "
        "real time, so cages on two hosts are in phase) | start (the first whole second of the "
        "clock from the node's first tick: a record replayed from its beginning in real "
        "time; logged)",
        choices=TIME_ORIGINS,
    ),
    ParameterSpec(
        "lookahead_steps",
        1,
        "-",
        "sim time: 1 also publishes the next step's sample "
        "(the clock's last step ahead, once two steps in a row were equal) so a lockstep "
        "autopilot holds it before the plant's odometry; 0 answers each /clock only",
        0,
        1,
    ),
)
"""Every parameter, in the order of ``config/cage.yaml``."""

PARAMETER_SPECS: dict[str, ParameterSpec] = {spec.name: spec for spec in PARAMETERS}
DEFAULTS: dict[str, float | int | str] = {spec.name: spec.default for spec in PARAMETERS}
"""Parameter name → typed default."""


def validate_parameters(
    params: Mapping[str, Any], source: str, *, combinations: bool = True
) -> dict[str, Any]:
    """Check a flat parameter mapping and complete it with the defaults.

    Keys not in :data:`PARAMETERS` are ignored (the node passes ``use_sim_time`` too).
    Floats accept ints (YAML ``10`` for ``10.0``); ints and strings must be exactly that.

    Parameters
    ----------
    params : Mapping
        Parameter name → value.
    source : str
        Where the values came from, for the error message.
    combinations : bool
        Also check the rules between parameters (``|lever_arm| ≤ ship_length``,
        ``ship_draft < ship_beam``, ``replay`` needs ``replay_file``); False checks each
        value alone (the node does that while it declares its parameters one by one).

    Returns
    -------
    dict
        Every parameter of :data:`PARAMETERS`, typed (floats as float).

    Raises
    ------
    ConfigError
        Naming ``source``, the key and the problem.
    """
    values: dict[str, Any] = {}
    for spec in PARAMETERS:
        value = params.get(spec.name, spec.default)
        if spec.kind is float:
            number = as_float(
                value,
                source,
                spec.name,
                minimum=spec.low,
                maximum=spec.high,
                strictly_positive=spec.positive,
            )
            values[spec.name] = number
        elif spec.kind is int:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(source, spec.name, f"must be an integer, got {value!r}")
            value = int(value)
            if spec.choices is not None and value not in spec.choices:
                raise ConfigError(
                    source,
                    spec.name,
                    f"must be one of {list(spec.choices)}, "
                    f"got {value}"
                    + (
                        " (0: use significant_wave_height and modal_period)"
                        if spec.name == "sea_state"
                        else ""
                    ),
                )
            if (spec.low is not None and value < spec.low) or (
                spec.high is not None and value > spec.high
            ):
                raise ConfigError(
                    source,
                    spec.name,
                    f"must be in [{int(spec.low)}, {int(spec.high)}], got {value}",
                )
            values[spec.name] = value
        else:
            if not isinstance(value, str):
                raise ConfigError(source, spec.name, f"must be a string, got {value!r}")
            if spec.choices is not None and value not in spec.choices:
                raise ConfigError(
                    source, spec.name, f"must be one of {list(spec.choices)}, got {value!r}"
                )
            values[spec.name] = value
    if not combinations:
        return values
    if abs(values["lever_arm"]) > values["ship_length"]:
        raise ConfigError(
            source,
            "lever_arm",
            f"|lever_arm| = {abs(values['lever_arm'])} m is "
            f"beyond the ship (ship_length {values['ship_length']} m)",
        )
    if values["ship_draft"] >= values["ship_beam"]:
        raise ConfigError(
            source,
            "ship_draft",
            f"must be less than ship_beam "
            f"({values['ship_beam']} m) for the box-hull formulas, "
            f"got {values['ship_draft']}",
        )
    if values["motion"] == "replay" and not values["replay_file"]:
        raise ConfigError(source, "replay_file", "motion 'replay' needs a CSV file of time, depth")
    return values


def make_motion(params: Mapping[str, Any], source: str) -> CageMotion:
    """Build the cage motion described by a flat parameter mapping (the node's parameters).

    Parameters
    ----------
    params : Mapping
        Parameter name → value, keys of :data:`PARAMETERS`; missing keys take
        :data:`DEFAULTS`, unknown keys are ignored.
    source : str
        Origin of the values (file name, ``"cage_target parameters"``, ``"auv cage"``).

    Returns
    -------
    CageMotion
        :class:`FixedMotion`, :class:`StepMotion`, :class:`SineMotion`,
        :class:`~auv_cage_target.sea_state.SeaStateMotion` or :class:`ReplayMotion`.

    Raises
    ------
    ConfigError
        For any invalid value (naming source, key and problem), even of a parameter
        the chosen motion does not use.
    """
    values = validate_parameters(params, source)
    motion = values["motion"]
    depth = values["depth"]
    if motion == "fixed":
        return FixedMotion(depth)
    if motion == "step":
        return StepMotion(depth, values["step_size"], values["step_time"])
    if motion == "sine":
        return SineMotion(depth, values["heave_amplitude"], values["heave_period"])
    if motion == "replay":
        return ReplayMotion.from_csv(values["replay_file"], source)
    return SeaStateMotion(
        depth, sea_conditions(values, source), values["n_components"], values["seed"]
    )


def sea_conditions(params: Mapping[str, Any], source: str) -> SeaConditions:
    """The :class:`~auv_cage_target.sea_state.SeaConditions` of a (validated) parameter mapping."""
    values = validate_parameters(params, source)
    if values["sea_state"] == 0:
        hs, t0 = values["significant_wave_height"], values["modal_period"]
    else:
        hs, t0 = sea_state_parameters(values["sea_state"])
    return SeaConditions(
        significant_wave_height=hs,
        modal_period=t0,
        spectrum=values["spectrum"],
        gamma=values["gamma"],
        ship_speed=values["ship_speed"],
        wave_heading=float(np.radians(values["wave_heading"])),
        lever_arm=values["lever_arm"],
        hull=BoxHull(
            values["ship_length"],
            values["ship_beam"],
            values["ship_draft"],
            values["block_coefficient"],
        ),
        tether=Tether(
            values["tether_length"],
            values["tether_ea"],
            values["cage_mass"],
            values["cage_added_mass_coefficient"],
            values["tether_damping_ratio"],
        ),
    )
