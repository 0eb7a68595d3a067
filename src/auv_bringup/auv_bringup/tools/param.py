"""``auv param list|get|set|describe``: the ros2 param verbs, through the standard parameter services.

Works on any ROS 2 node (rcl_interfaces ListParameters / GetParameters /
SetParameters / DescribeParameters). ``set`` parses VALUE as YAML like ros2, and
converts integers to floats when the parameter is currently a double (ros2 would
send an integer, which rclpy rejects for a double parameter).
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

HELP = "Inspect and change node parameters: list, get, set, describe (like 'ros2 param')."

_LABELS = {  # ParameterType value → ros2 param get label
    1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:", 4: "String value is:",
    5: "Byte values are:", 6: "Boolean values are:", 7: "Integer values are:",
    8: "Double values are:", 9: "String values are:",
}
_TYPE_NAMES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array",
               6: "boolean array", 7: "integer array", 8: "double array", 9: "string array"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-verbs ``list``, ``get``, ``set``, ``describe``."""
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    p = verbs.add_parser("list", help="Output a list of the parameters of a node (or of all nodes)")
    p.add_argument("node_name", nargs="?", default=None, help="e.g. /depth_autopilot or depth_autopilot")
    p.add_argument("--timeout", type=float, default=8.0, help="Seconds to wait for the node (discovery)")
    p = verbs.add_parser("get", help="Get a parameter")
    p.add_argument("node_name")
    p.add_argument("parameter_name")
    p.add_argument("--timeout", type=float, default=8.0, help="Seconds to wait for the node (discovery)")
    p = verbs.add_parser("set", help="Set a parameter (VALUE is parsed as YAML)")
    p.add_argument("node_name")
    p.add_argument("parameter_name")
    p.add_argument("value")
    p.add_argument("--timeout", type=float, default=8.0, help="Seconds to wait for the node (discovery)")
    p = verbs.add_parser("describe", help="Show the descriptor of a parameter")
    p.add_argument("node_name")
    p.add_argument("parameter_name")
    p.add_argument("--timeout", type=float, default=8.0, help="Seconds to wait for the node (discovery)")


def run(args: argparse.Namespace) -> int:
    """Dispatch to the verb."""
    return {"list": _list, "get": _get, "set": _set, "describe": _describe}[args.verb](args)


class ServiceError(RuntimeError):
    """The node's parameter service is not there or did not answer."""


def _call(node: Any, srv_type: Any, node_name: str, service: str, request: Any, timeout: float) -> Any:
    import rclpy

    client = node.create_client(srv_type, f"{node_name}/{service}")
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise ServiceError(f"node '{node_name}' not found (no '{node_name}/{service}' service "
                               f"after {timeout:g} s)")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=max(timeout, 2.0))
        if not future.done() or future.result() is None:
            raise ServiceError(f"'{node_name}/{service}' did not answer")
        return future.result()
    finally:
        node.destroy_client(client)


def value_of(pv: Any) -> Any:
    """The Python value of an ``rcl_interfaces/msg/ParameterValue``."""
    t = pv.type
    return {1: lambda: pv.bool_value, 2: lambda: pv.integer_value, 3: lambda: pv.double_value,
            4: lambda: pv.string_value, 5: lambda: [b[0] if isinstance(b, bytes) else b for b in pv.byte_array_value],
            6: lambda: list(pv.bool_array_value), 7: lambda: list(pv.integer_array_value),
            8: lambda: list(pv.double_array_value), 9: lambda: list(pv.string_array_value)}.get(
                t, lambda: None)()


def parameter_value(text: str, current_type: int | None = None) -> Any:
    """``ParameterValue`` of a command-line VALUE: YAML like ros2, int → float for a double parameter."""
    import yaml
    from rcl_interfaces.msg import ParameterType, ParameterValue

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
    elif isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool)
                                                   for v in value) and not wants_double_array:
        pv.type, pv.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
    elif isinstance(value, list) and value and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                   for v in value):
        pv.type, pv.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, [float(v) for v in value]
    elif isinstance(value, list) and all(isinstance(v, str) for v in value):
        pv.type, pv.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, value
    else:
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, text if not isinstance(value, str) else value
    return pv


def _node_name(name: str) -> str:
    name = name.strip()
    return name if name.startswith("/") else "/" + name


def _fail(verb: str, text: str) -> int:
    print(f"auv param {verb}: {text}", file=sys.stderr)
    return 1


def _list_names(node: Any, node_name: str, timeout: float) -> list[str]:
    from rcl_interfaces.srv import ListParameters

    req = ListParameters.Request()
    req.depth = ListParameters.Request.DEPTH_RECURSIVE
    return sorted(_call(node, ListParameters, node_name, "list_parameters", req, timeout).result.names)


def _list(args: argparse.Namespace) -> int:
    import time

    from auv_bringup.tools.rosutil import tool_node

    with tool_node("param") as node:
        try:
            if args.node_name is not None:
                for name in _list_names(node, _node_name(args.node_name), args.timeout):
                    print(f"  {name}")
                return 0
            time.sleep(1.0)  # discovery
            for name, ns in sorted(node.get_node_names_and_namespaces(), key=lambda x: (x[1], x[0])):
                if name.startswith("_"):
                    continue
                full = (ns.rstrip("/") + "/" + name)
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
    from rcl_interfaces.srv import GetParameters

    req = GetParameters.Request(names=names)
    return list(_call(node, GetParameters, node_name, "get_parameters", req, timeout).values)


def _get(args: argparse.Namespace) -> int:
    from auv_bringup.tools.rosutil import tool_node

    with tool_node("param") as node:
        try:
            values = _get_values(node, _node_name(args.node_name), [args.parameter_name], args.timeout)
        except ServiceError as exc:
            return _fail("get", str(exc))
    if not values or values[0].type == 0:
        print("Parameter not set.")
        return 1
    pv = values[0]
    value = value_of(pv)
    print(f"{_LABELS[pv.type]} {value}")
    return 0


def _set(args: argparse.Namespace) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters

    from auv_bringup.tools.rosutil import tool_node

    node_name = _node_name(args.node_name)
    with tool_node("param") as node:
        try:
            current = _get_values(node, node_name, [args.parameter_name], args.timeout)
            current_type = current[0].type if current else None
            req = SetParameters.Request(parameters=[Parameter(
                name=args.parameter_name, value=parameter_value(args.value, current_type))])
            result = _call(node, SetParameters, node_name, "set_parameters", req, args.timeout)
        except ServiceError as exc:
            return _fail("set", str(exc))
    res = result.results[0]
    if res.successful:
        print("Set parameter successful")
        return 0
    print(f"Setting parameter failed: {res.reason}", file=sys.stderr)
    return 1


def _describe(args: argparse.Namespace) -> int:
    from rcl_interfaces.srv import DescribeParameters

    from auv_bringup.tools.rosutil import tool_node

    with tool_node("param") as node:
        try:
            req = DescribeParameters.Request(names=[args.parameter_name])
            result = _call(node, DescribeParameters, _node_name(args.node_name), "describe_parameters",
                           req, args.timeout)
        except ServiceError as exc:
            return _fail("describe", str(exc))
    if not result.descriptors:
        return _fail("describe", f"parameter '{args.parameter_name}' not declared")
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
