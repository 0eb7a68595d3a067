"""ROS parameter descriptors and declarations built from :mod:`auv_dynamics.parameter_schema`."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from auv_dynamics.parameter_schema import ParameterSpec

EMPTY_ARRAY_TYPES = {tuple: Parameter.Type.STRING_ARRAY}
"""An empty list has no ROS type: such a parameter is declared by its type, without a value."""


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The descriptor of ``spec``: description with the unit, range, choices, read-only."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    result = ParameterDescriptor(description=f"{spec.description}{unit}", read_only=spec.read_only)
    if spec.choices is not None:
        result.additional_constraints = f"one of {list(spec.choices)}"
    if spec.kind is float and spec.low is not None and spec.high is not None:
        result.floating_point_range = [
            FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
        ]
    elif spec.kind is int and spec.low is not None and spec.high is not None:
        result.integer_range = [
            IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
        ]
    return result


def declaration(
    spec: ParameterSpec, value: Any | None = None
) -> tuple[str, Any, ParameterDescriptor]:
    """``(name, value, descriptor)`` for ``Node.declare_parameters``; ``value`` None: the default.

    Tuples become lists (rclpy's arrays); an empty array is declared by its type (no value).
    """
    value = spec.default if value is None else value
    if isinstance(value, (tuple, list)):
        value = list(value) or EMPTY_ARRAY_TYPES[spec.kind]
    return spec.name, value, descriptor(spec)


def declare(
    node: Node, specs: Iterable[ParameterSpec], values: Mapping[str, Any] | None = None
) -> None:
    """Declare ``specs`` on ``node`` in order; ``values[name]``, if given, replaces the default."""
    values = values or {}
    for spec in specs:
        node.declare_parameter(*declaration(spec, values.get(spec.name)))


def array_value(node: Node, name: str) -> tuple[str, ...]:
    """The string-array parameter ``name``; ``()`` while it is declared by type only (empty)."""
    try:
        return tuple(node.get_parameter(name).value or ())
    except ParameterUninitializedException:
        return ()


def values(node: Node, specs: Iterable[ParameterSpec]) -> dict[str, Any]:
    """{name: current value} of ``specs`` on ``node`` (an empty array: ``()``)."""
    return {
        spec.name: array_value(node, spec.name)
        if spec.kind is tuple
        else node.get_parameter(spec.name).value
        for spec in specs
    }
