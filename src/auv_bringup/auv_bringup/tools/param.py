"""``auv param list|get|set|describe|dump``: the ros2 param verbs, through the standard parameter services.

Works on any ROS 2 node (rcl_interfaces ListParameters / GetParameters /
SetParameters / DescribeParameters). ``set`` parses VALUE as YAML like ros2, and
converts integers to floats when the parameter is currently a double (ros2 would
send an integer, which rclpy rejects for a double parameter). ``dump`` prints the
node's parameters as a ROS parameter file (``ros2 param dump``'s layout), which
``--ros-args --params-file`` accepts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

from auv_bringup.tools.rosutil import run_stoppable, sleep, spin_until, tool_node, wait_for_service

HELP = "Inspect and change node parameters: list, get, set, describe, dump (like 'ros2 param')."

_LABELS = {  # ParameterType value → ros2 param get label
    1: "Boolean value is:",
    2: "Integer value is:",
    3: "Double value is:",
    4: "String value is:",
    5: "Byte values are:",
    6: "Boolean values are:",
    7: "Integer values are:",
    8: "Double values are:",
    9: "String values are:",
}
_TYPE_NAMES = {
    0: "not set",
    1: "boolean",
    2: "integer",
    3: "double",
    4: "string",
    5: "byte array",
    6: "boolean array",
    7: "integer array",
    8: "double array",
    9: "string array",
}


DISCOVERY_TIMEOUT = 8.0
"""Default ``--timeout`` of every verb: s to wait for the node (discovery)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-verbs ``list``, ``get``, ``set``, ``describe``, ``dump``, each with ``--timeout``."""
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    listing = verbs.add_parser(
        "list", help="Output a list of the parameters of a node (or of all nodes)"
    )
    listing.add_argument(
        "node_name", nargs="?", default=None, help="e.g. /depth_autopilot or depth_autopilot"
    )
    get = verbs.add_parser("get", help="Get a parameter")
    get.add_argument("node_name")
    get.add_argument("parameter_name")
    set_ = verbs.add_parser("set", help="Set a parameter (VALUE is parsed as YAML)")
    set_.add_argument("node_name")
    set_.add_argument("parameter_name")
    set_.add_argument("value")
    describe = verbs.add_parser("describe", help="Show the descriptor of a parameter")
    describe.add_argument("node_name")
    describe.add_argument("parameter_name")
    dump = verbs.add_parser(
        "dump",
        help="Output the parameters of a node as a ROS parameter file (YAML), "
        "loadable with --ros-args --params-file",
    )
    dump.add_argument("node_name")
    dump.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="FILE",
        help="Write the parameter file to FILE instead of stdout",
    )
    for verb in (listing, get, set_, describe, dump):
        verb.add_argument(
            "--timeout",
            type=float,
            default=DISCOVERY_TIMEOUT,
            help="Seconds to wait for the node (discovery)",
        )


def run(args: argparse.Namespace) -> int:
    """Dispatch to the verb; SIGINT / SIGTERM end it with exit 0 (like Ctrl-C for ros2)."""
    return run_stoppable(
        {"list": _list, "get": _get, "set": _set, "describe": _describe, "dump": _dump}[args.verb],
        args,
    )


class ServiceError(RuntimeError):
    """The node's parameter service is not there or did not answer."""


def _call(
    node: Any, srv_type: Any, node_name: str, service: str, request: Any, timeout: float
) -> Any:
    client = node.create_client(srv_type, f"{node_name}/{service}")
    try:
        if not wait_for_service(client, timeout):
            raise ServiceError(
                f"node '{node_name}' not found (no '{node_name}/{service}' service "
                f"after {timeout:g} s)"
            )
        future = client.call_async(request)
        spin_until(node, future.done, timeout=max(timeout, 2.0))
        if not future.done() or future.result() is None:
            raise ServiceError(f"'{node_name}/{service}' did not answer")
        return future.result()
    finally:
        node.destroy_client(client)


def value_of(pv: Any) -> Any:
    """The Python value of an ``rcl_interfaces/msg/ParameterValue``."""
    t = pv.type
    return {
        1: lambda: pv.bool_value,
        2: lambda: pv.integer_value,
        3: lambda: pv.double_value,
        4: lambda: pv.string_value,
        5: lambda: [b[0] if isinstance(b, bytes) else b for b in pv.byte_array_value],
        6: lambda: list(pv.bool_array_value),
        7: lambda: list(pv.integer_array_value),
        8: lambda: list(pv.double_array_value),
        9: lambda: list(pv.string_array_value),
    }.get(t, lambda: None)()


def parameter_value(text: str, current_type: int | None = None) -> Any:
    """``ParameterValue`` of a command-line VALUE: YAML like ros2, int → float for a double parameter."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if value is None:
        value = text if text.strip() else ""
    pv = ParameterValue()
    wants_double = current_type == ParameterType.PARAMETER_DOUBLE
    wants_double_array = current_type == ParameterType.PARAMETER_DOUBLE_ARRAY
    if isinstance(value, bool):
        pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int) and wants_double:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    elif isinstance(value, int):
        pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, list) and value and all(isinstance(v, bool) for v in value):
        pv.type, pv.bool_array_value = ParameterType.PARAMETER_BOOL_ARRAY, value
    elif (
        isinstance(value, list)
        and value
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        and not wants_double_array
    ):
        pv.type, pv.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
    elif (
        isinstance(value, list)
        and value
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        pv.type, pv.double_array_value = (
            ParameterType.PARAMETER_DOUBLE_ARRAY,
            [float(v) for v in value],
        )
    elif isinstance(value, list) and all(isinstance(v, str) for v in value):
        pv.type, pv.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, value
    else:
        pv.type, pv.string_value = (
            ParameterType.PARAMETER_STRING,
            text if not isinstance(value, str) else value,
        )
    return pv


def _node_name(name: str) -> str:
    name = name.strip()
    return name if name.startswith("/") else "/" + name


def _fail(verb: str, text: str) -> int:
    print(f"auv param {verb}: {text}", file=sys.stderr)
    return 1


def _list_names(node: Any, node_name: str, timeout: float) -> list[str]:
    req = ListParameters.Request()
    req.depth = ListParameters.Request.DEPTH_RECURSIVE
    return sorted(
        _call(node, ListParameters, node_name, "list_parameters", req, timeout).result.names
    )


def _list(args: argparse.Namespace) -> int:
    with tool_node("param") as node:
        try:
            if args.node_name is not None:
                for name in _list_names(node, _node_name(args.node_name), args.timeout):
                    print(f"  {name}")
                return 0
            sleep(1.0)  # discovery
            for name, ns in sorted(
                node.get_node_names_and_namespaces(), key=lambda x: (x[1], x[0])
            ):
                if name.startswith("_"):
                    continue
                full = ns.rstrip("/") + "/" + name
                try:
                    names = _list_names(node, full, args.timeout)
                except ServiceError:
                    continue
                print(f"{full}:")
                for p in names:
                    print(f"  {p}")
        except ServiceError as exc:
            return _fail("list", str(exc))
    return 0


def _get_values(node: Any, node_name: str, names: list[str], timeout: float) -> list[Any]:
    req = GetParameters.Request(names=names)
    return list(_call(node, GetParameters, node_name, "get_parameters", req, timeout).values)


def _declared(node: Any, node_name: str, name: str, timeout: float) -> bool:
    """Whether the node lists ``name`` (a declared parameter without a value is listed)."""
    return name in _list_names(node, node_name, timeout)


def _no_parameter(verb: str, node_name: str, name: str) -> int:
    return _fail(
        verb,
        f"node '{node_name}' has no parameter '{name}' "
        f"(list them with: auv param list {node_name})",
    )


def _get(args: argparse.Namespace) -> int:
    node_name = _node_name(args.node_name)
    with tool_node("param") as node:
        try:
            values = _get_values(node, node_name, [args.parameter_name], args.timeout)
            # an empty answer: not declared, or (rclpy) declared without a value
            declared = bool(values) or _declared(
                node, node_name, args.parameter_name, args.timeout
            )
        except ServiceError as exc:
            return _fail("get", str(exc))
    if not declared:
        return _no_parameter("get", node_name, args.parameter_name)
    if not values or values[0].type == 0:
        print("Parameter not set.")
        return 1
    pv = values[0]
    value = value_of(pv)
    print(f"{_LABELS[pv.type]} {value}")
    return 0


_UNDECLARED_REASON = "Invalid access to undeclared parameter"
"""Start of rclpy's reason for a set of an undeclared parameter (it lists none of them)."""


def _set(args: argparse.Namespace) -> int:
    node_name = _node_name(args.node_name)
    with tool_node("param") as node:
        try:
            current = _get_values(node, node_name, [args.parameter_name], args.timeout)
            # rclpy's own reason names no parameter ("undeclared parameter(s): []"): check first
            if not current and not _declared(node, node_name, args.parameter_name, args.timeout):
                return _no_parameter("set", node_name, args.parameter_name)
            current_type = current[0].type if current else None
            req = SetParameters.Request(
                parameters=[
                    Parameter(
                        name=args.parameter_name, value=parameter_value(args.value, current_type)
                    )
                ]
            )
            result = _call(node, SetParameters, node_name, "set_parameters", req, args.timeout)
        except ServiceError as exc:
            return _fail("set", str(exc))
    res = result.results[0]
    if res.successful:
        print("Set parameter successful")
        return 0
    if res.reason.startswith(_UNDECLARED_REASON):  # undeclared since the check
        return _no_parameter("set", node_name, args.parameter_name)
    print(f"Setting parameter failed: {res.reason}", file=sys.stderr)
    return 1


def _describe(args: argparse.Namespace) -> int:
    node_name = _node_name(args.node_name)
    with tool_node("param") as node:
        try:
            req = DescribeParameters.Request(names=[args.parameter_name])
            result = _call(
                node, DescribeParameters, node_name, "describe_parameters", req, args.timeout
            )
        except ServiceError as exc:
            return _fail("describe", str(exc))
    if not result.descriptors:
        return _no_parameter("describe", node_name, args.parameter_name)
    d = result.descriptors[0]
    print(f"Parameter name: {d.name}")
    print(f"  Type: {_TYPE_NAMES.get(d.type, d.type)}")
    if d.description:
        print(f"  Description: {d.description}")
    constraints = []
    if d.additional_constraints:
        constraints.append(f"    {d.additional_constraints}")
    if d.read_only:
        constraints.append("    Read only: true")
    for r in d.floating_point_range:
        constraints += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}"]
        if r.step:
            constraints.append(f"    Step: {r.step}")
    for r in d.integer_range:
        constraints += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}"]
        if r.step:
            constraints.append(f"    Step: {r.step}")
    if constraints:
        print("  Constraints:")
        print("\n".join(constraints))
    return 0


def parameter_file_text(node_name: str, parameters: dict[str, Any]) -> str:
    """One node's ROS parameter file, in ``ros2 param dump``'s layout (PyYAML block style).

    Parameters
    ----------
    node_name : str
        Fully qualified node name, e.g. ``/depth_autopilot`` (the file's top-level key).
    parameters : dict
        {parameter name: Python value}. Names are nested at each ``.``, as ros2 does
        (``limits.max: 1.0`` becomes ``limits:`` / ``max: 1.0``); keys are sorted.

    Returns
    -------
    str
        ``/<node>:`` / ``  ros__parameters:`` / ``    name: value`` lines; strings that
        read as another type are quoted, so ``--params-file`` restores every type.

    Raises
    ------
    ValueError
        Two names that cannot both be written (``a`` and ``a.b``).
    """
    tree: dict[str, Any] = {}
    for name in sorted(parameters):
        *parents, leaf = name.split(".")
        level = tree
        for i, part in enumerate(parents):
            level = level.setdefault(part, {})
            if not isinstance(level, dict):
                raise ValueError(
                    f"parameters '{'.'.join(parents[: i + 1])}' and '{name}' cannot both "
                    f"be written to a parameter file"
                )
        if isinstance(level.get(leaf), dict):
            raise ValueError(
                f"parameter '{name}' and the parameters under '{name}.' cannot both "
                f"be written to a parameter file"
            )
        level[leaf] = parameters[name]
    return yaml.dump({node_name: {"ros__parameters": tree}}, default_flow_style=False)


def _dump(args: argparse.Namespace) -> int:
    """``ros2 param dump``: every listed parameter with its value, as a parameter file.

    A declared parameter without a value is left out with a warning: ros2 writes ``null``,
    which rcl reads back as the string ``"null"``.
    """
    node_name = _node_name(args.node_name)
    with tool_node("param") as node:
        try:
            names = _list_names(node, node_name, args.timeout)
            values = _get_values(node, node_name, names, args.timeout) if names else []
            if len(values) != len(names):
                # rclpy answers nothing at all if one of them has no value: ask one by one
                values = [
                    (_get_values(node, node_name, [name], args.timeout) or [None])[0]
                    for name in names
                ]
        except ServiceError as exc:
            return _fail("dump", str(exc))
    parameters: dict[str, Any] = {}
    for name, pv in zip(names, values):
        if pv is None or pv.type == 0:
            print(
                f"auv param dump: [WARN] parameter '{name}' of '{node_name}' has no value; "
                f"left out of the file",
                file=sys.stderr,
            )
            continue
        parameters[name] = value_of(pv)
    try:
        text = parameter_file_text(node_name, parameters)
    except ValueError as exc:
        return _fail("dump", f"{node_name}: {exc}")
    if args.output is None:
        print(text)  # ros2 param dump prints yaml.dump's text the same way (blank line after)
        return 0
    try:
        Path(args.output).write_text(text)
    except OSError as exc:
        return _fail("dump", f"cannot write '{args.output}': {exc}")
    print(
        f"Wrote {len(parameters)} parameters of '{node_name}' to '{args.output}'", file=sys.stderr
    )
    return 0
