"""Declarative node parameter schemas (no rclpy): one :class:`ParameterSpec` row per parameter.

Each node keeps one table of specs (``auv_dynamics.plant_parameters``,
``auv_controllers.parameters``, ``auv_cage_target.motions``). From it come the ROS
descriptors (``auv_ros.ros_parameters``), the type/range/choice checks of
:func:`check_values` (parameter files before a launch), the check of the shipped
``config/<node>.yaml`` against the defaults (:func:`yaml_mismatches`) and the parameter
tables of ``docs/interfaces.md`` (:func:`markdown_table`, :func:`replace_table`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from auv_dynamics.errors import ConfigError

Value = bool | int | float | str | tuple[str, ...]
"""A parameter value: the ROS types the nodes use (string arrays as tuples)."""

TYPE_NAMES: dict[type, str] = {
    bool: "bool",
    int: "int",
    float: "double",
    str: "string",
    tuple: "string[]",
}
"""Python type of a default → the ROS parameter type's name in the docs."""


@dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: everything the descriptor, the checks and the docs need.

    Attributes
    ----------
    name : str
        ROS parameter name (also the key under ``ros__parameters`` of ``config/<node>.yaml``).
    default : bool, int, float, str or tuple of str
        Typed default (floats are floats); its type is the parameter's type.
    unit : str
        SI unit, ``"-"`` if none.
    description : str
        What it is, in one line (the descriptor's description, without the unit).
    low, high : float or None
        Inclusive bounds (the descriptor's ``floating_point_range`` / ``integer_range``).
    positive : bool
        Strictly greater than 0 (checked beyond ``low``; not expressible in a descriptor).
    choices : tuple or None
        Allowed values of a string or integer parameter.
    read_only : bool
        Read at start only (the descriptor's ``read_only``).
    maps_to : str
        Where the value goes in the core: ``"Class.field"``, several separated by ``", "``
        (``"AutopilotSettings.rho"``); free text if it is not a field (``"subscription QoS"``).
    default_from : str
        Where the node reads the start value from instead of ``default``, as
        ``"<file parameter> <key>"`` (``"autopilot_file lq.rho"``); empty: ``default``.
    """

    name: str
    default: Value
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    positive: bool = False
    choices: tuple[str | int, ...] | None = None
    read_only: bool = False
    maps_to: str = ""
    default_from: str = ""

    def __post_init__(self) -> None:
        if type(self.default) not in TYPE_NAMES:
            raise TypeError(
                f"parameter {self.name!r}: default {self.default!r} is not one of "
                f"{[t.__name__ for t in TYPE_NAMES]}"
            )
        if (self.low is not None or self.high is not None) and self.kind not in (int, float):
            raise TypeError(f"parameter {self.name!r}: a range needs an int or double parameter")

    @property
    def kind(self) -> type:
        """``bool``, ``int``, ``float``, ``str`` or ``tuple`` (string array)."""
        return type(self.default)

    @property
    def type_name(self) -> str:
        """ROS type name: bool, int, double, string, string[]."""
        return TYPE_NAMES[self.kind]

    def targets(self, core: str) -> list[str]:
        """Fields of class ``core`` this parameter maps to (``maps_to`` entries ``core.field``)."""
        prefix = f"{core}."
        return [t[len(prefix) :] for t in self.maps_to.split(", ") if t.startswith(prefix)]


def by_name(specs: Iterable[ParameterSpec]) -> dict[str, ParameterSpec]:
    """Name → spec."""
    return {spec.name: spec for spec in specs}


def targets(specs: Iterable[ParameterSpec], core: str) -> dict[str, str]:
    """Parameter name → field of ``core`` for the parameters that map to one (the first)."""
    return {spec.name: spec.targets(core)[0] for spec in specs if spec.targets(core)}


def check_value(spec: ParameterSpec, value: Any, source: str) -> Value:
    """``value`` checked against ``spec``'s type, range and choices (an int is taken for a double).

    Raises
    ------
    ConfigError
        Naming ``source``, the parameter and the problem.
    """
    kind = spec.kind
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, spec.name, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(source, spec.name, f"must be finite, got {value}")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, spec.name, f"must be an integer, got {value!r}")
    elif kind is tuple:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ConfigError(source, spec.name, f"must be a list of strings, got {value!r}")
        value = tuple(value)
    elif type(value) is not kind:
        raise ConfigError(source, spec.name, f"must be a {spec.type_name}, got {value!r}")
    if spec.choices is not None and value not in spec.choices:
        raise ConfigError(source, spec.name, f"must be one of {list(spec.choices)}, got {value!r}")
    if spec.positive and value <= 0:
        raise ConfigError(source, spec.name, f"must be > 0, got {value}")
    if (spec.low is not None and value < spec.low) or (
        spec.high is not None and value > spec.high
    ):
        raise ConfigError(
            source, spec.name, f"must be in [{spec.low:g}, {spec.high:g}] {spec.unit}, got {value}"
        )
    return value


def check_values(specs: Iterable[ParameterSpec], params: Mapping[str, Any], source: str) -> None:
    """:func:`check_value` for every key of ``params`` in the schema (others pass; None: unset)."""
    table = by_name(specs)
    for key, value in params.items():
        if key in table and value is not None:
            check_value(table[key], value, source)


def yaml_mismatches(
    specs: Sequence[ParameterSpec],
    params: Mapping[str, Any],
    defaults: Mapping[str, Any] | None = None,
) -> list[str]:
    """Where a parameter file that should hold the defaults disagrees with the schema.

    Parameters
    ----------
    specs : sequence of ParameterSpec
        The node's schema.
    params : Mapping
        The file's ``<node>: ros__parameters:`` mapping.
    defaults : Mapping, optional
        Start values that replace ``spec.default`` (those of ``default_from`` files).

    Returns
    -------
    list of str
        One line per unknown key, wrong type or value other than the default; empty if none.
    """
    table = by_name(specs)
    defaults = dict(defaults or {})
    problems = []
    for key, value in params.items():
        if key not in table:
            problems.append(f"{key}: not a parameter of the schema")
            continue
        spec = table[key]
        expected = defaults.get(key, spec.default)
        value = tuple(value) if isinstance(value, list) else value
        if type(value) is not type(expected) or value != expected:
            problems.append(f"{key}: {value!r} in the file, the schema's default is {expected!r}")
    return problems


def _format(value: Any) -> str:
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    if isinstance(value, tuple):
        return f"`[{', '.join(value)}]`"
    if isinstance(value, float):
        return f"{value:.1f}" if value.is_integer() and abs(value) < 1e6 else f"{value:.6g}"
    return str(value)


def _range(spec: ParameterSpec) -> str:
    parts = []
    if spec.choices is not None:
        parts.append(" \\| ".join(_format(c) for c in spec.choices))
    if spec.low is not None or spec.high is not None:
        parts.append(f"[{_format(spec.low)}, {_format(spec.high)}]")
    if spec.positive:
        parts.append("> 0")
    return ", ".join(parts)


def markdown_table(specs: Iterable[ParameterSpec], maps_to: str = "–") -> str:
    """The docs' parameter table of a schema, one row per parameter (ends with a newline).

    ``maps_to`` is the text of the last column for a spec without ``maps_to``.
    """
    rows = [
        "| parameter | type | default | unit | range | description | maps to |",
        "|---|---|---|---|---|---|---|",
    ]
    for spec in specs:
        kind = spec.type_name + (", read-only" if spec.read_only else "")
        default = _format(spec.default)
        if spec.default_from:
            default += f" (from {spec.default_from})"
        maps = ", ".join(f"`{t}`" for t in spec.maps_to.split(", ")) if spec.maps_to else maps_to
        rows.append(
            f"| `{spec.name}` | {kind} | {default} | {spec.unit} | {_range(spec)} | "
            f"{spec.description.replace('|', chr(92) + '|')} | {maps} |"
        )
    return "\n".join(rows) + "\n"


def table_markers(node: str) -> tuple[str, str]:
    """The comment lines around a generated table in a Markdown page."""
    return f"<!-- parameters: {node} (generated from the schema) -->", "<!-- /parameters -->"


def replace_table(text: str, node: str, table: str) -> str:
    """``text`` with the generated table of ``node`` (between its markers) replaced by ``table``.

    Raises
    ------
    ValueError
        If the page has no markers for ``node``.
    """
    begin, end = table_markers(node)
    pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.DOTALL)
    if not pattern.search(text):
        raise ValueError(f"no '{begin}' ... '{end}' block in the page")
    return pattern.sub(lambda _: f"{begin}\n{table}{end}", text, count=1)
