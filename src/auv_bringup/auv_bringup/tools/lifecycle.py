"""``auv lifecycle nodes|get|list|set``: the ros2 lifecycle verbs, through the standard lifecycle services.

Works on any managed node (lifecycle_msgs GetState / GetAvailableTransitions / ChangeState,
the services a node is found by: ``<node>/get_state`` of type ``lifecycle_msgs/srv/GetState``).
The output is ros2lifecycle's, line for line:

* ``nodes``: the lifecycle nodes' full names, sorted (``-c``: their number);
* ``get [NODE]``: ``active [3]`` (without NODE, ``/name: active [3]`` for every one);
* ``list NODE``: ``- deactivate [4]`` then ``\\tStart: active`` and ``\\tGoal: deactivating``
  per available transition (``-a``: the whole transition graph);
* ``set NODE TRANSITION`` (label or id): ``Transitioning successful``, or ``Transitioning
  failed`` on stderr, followed by the node's own ``<transition> failed: <why>`` log line
  when it gave one on ``/rosout`` (the standard result carries no reason).

Errors go to stderr as ros2's (``Node not found``, ``Unknown transition requested, available
ones are:`` and the list) and end with exit code 1; so does a failed transition (ros2 exits 0
there, which a script cannot tell from success).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from auv_bringup.tools.rosutil import (
    full_name,
    run_stoppable,
    sleep,
    spin_until,
    tool_node,
    wait_for_service,
)

HELP = (
    "Inspect and drive managed (lifecycle) nodes: nodes, get, list, set (like 'ros2 lifecycle')."
)
GET_STATE_TYPE = "lifecycle_msgs/srv/GetState"
SETTLE = 0.5
"""s a listing waits after the first lifecycle node appeared, for the others."""
REASON_WAIT = 2.0
"""s a failed ``set`` waits for the node's log line saying why (``/rosout``, transient local)."""
ROSOUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""The QoS rcl gives ``/rosout``: a late reader still gets the recent lines."""
RESEND = 3.0
"""s without an answer before an idempotent request (GetState, GetAvailableTransitions) is
sent again."""
ANSWER_TIMEOUT = 30.0
"""s, longest wait for a service's answer (a configure builds the designs: a few s at most)."""


class LifecycleError(RuntimeError):
    """What ros2 lifecycle prints on stderr before it exits 1."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Verbs ``nodes``, ``get``, ``list``, ``set`` with ros2lifecycle's arguments."""
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    p = verbs.add_parser("nodes", help="Output a list of nodes with lifecycle")
    p.add_argument("-a", "--all", action="store_true", help="Display all nodes even hidden ones")
    p.add_argument(
        "-c",
        "--count-nodes",
        action="store_true",
        help="Only display the number of nodes discovered",
    )
    p = verbs.add_parser("get", help="Get lifecycle state for one or more nodes")
    p.add_argument(
        "node_name",
        nargs="?",
        help="Name of the ROS node. If no name is provided, then get the state for all nodes.",
    )
    p.add_argument(
        "--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well"
    )
    p = verbs.add_parser("list", help="Output a list of available transitions")
    p.add_argument("node_name", help="Name of the ROS node")
    p.add_argument(
        "--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well"
    )
    p.add_argument("-a", "--all", action="store_true", help="Display all existing transitions")
    p = verbs.add_parser("set", help="Trigger lifecycle state transition")
    p.add_argument("node_name", help="Name of the ROS node")
    p.add_argument(
        "--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well"
    )
    p.add_argument("transition", help="The lifecycle transition")
    for sub in verbs.choices.values():
        sub.add_argument(
            "--timeout",
            type=float,
            default=10.0,
            help="Seconds to wait for the node (or, with none named, any lifecycle node) to be "
            "discovered",
        )


def run(args: argparse.Namespace) -> int:
    """Dispatch to the verb; SIGINT / SIGTERM end it with exit 0 (like Ctrl-C for ros2)."""
    verb = {"nodes": _nodes, "get": _get, "list": _list, "set": _set}[args.verb]
    return run_stoppable(lambda a: _report_errors(verb, a), args)


def _report_errors(verb: Any, args: argparse.Namespace) -> int:
    try:
        return verb(args)
    except LifecycleError as exc:
        print(exc, file=sys.stderr)
        return 1


def lifecycle_node_names(node: Any, include_hidden: bool) -> list[str]:
    """Full names of the nodes that offer ``<name>/get_state`` (lifecycle_msgs GetState), sorted.

    Read from the services alone: the graph reports a node's services before the node
    itself, sometimes by more than a second.
    """
    names = set()
    for service, types in node.get_service_names_and_types():
        if not service.endswith("/get_state") or GET_STATE_TYPE not in types:
            continue
        full = service.removesuffix("/get_state")
        if include_hidden or not full.rsplit("/", 1)[-1].startswith("_"):
            names.add(full)
    return sorted(names)


def _discover(node: Any, args: argparse.Namespace, wanted: str | None) -> list[str]:
    """The lifecycle nodes, once ``wanted`` is among them, or, with no name, :data:`SETTLE` s
    after the first one appeared; at most ``--timeout`` s (a participant whose first
    announcements were missed is heard only at its next one, 3 s later)."""
    hidden = getattr(args, "include_hidden_nodes", False) or getattr(args, "all", False)
    deadline = time.monotonic() + args.timeout
    settled: float | None = None
    seen: set[str] = set()  # a listing keeps what it saw: the graph's service list can flicker
    while True:
        names = lifecycle_node_names(node, hidden)
        seen.update(names)
        now = time.monotonic()
        if wanted is not None and wanted in names:
            return names
        if wanted is None and seen and settled is None:
            settled = now + SETTLE
        if now >= deadline or (settled is not None and now >= settled):
            return sorted(seen) if wanted is None else names
        sleep(0.05)


def _call(node: Any, srv_type: Any, service: str, request: Any, resend: bool = True) -> Any:
    """Call ``service``; the response (LifecycleError as ros2 words it when it fails).

    A request sent just after discovery can lose its answer (the reply path not matched
    yet): an idempotent one is sent again every :data:`RESEND` s.
    ``resend=False`` (a ChangeState, sent once) comes after a GetAvailableTransitions of the
    same node has been answered, by then the node's services are matched.
    """
    client = node.create_client(srv_type, service)
    node_name = service.rsplit("/", 1)[0]
    try:
        if not wait_for_service(client, ANSWER_TIMEOUT):
            raise LifecycleError(
                f"Exception while calling service of node '{node_name}': "
                f"service '{service}' not available"
            )
        deadline = time.monotonic() + ANSWER_TIMEOUT
        while True:
            future = client.call_async(request)
            wait = min(RESEND if resend else ANSWER_TIMEOUT, deadline - time.monotonic())
            spin_until(node, future.done, timeout=max(wait, 0.0))
            if future.done() or not resend or time.monotonic() >= deadline:
                break
            client.remove_pending_request(future)
        if not future.done():
            raise LifecycleError(
                f"Exception while calling service of node '{node_name}': "
                f"no answer from '{service}' in {ANSWER_TIMEOUT:g} s"
            )
        if future.exception() is not None:
            raise LifecycleError(
                f"Exception while calling service of node '{node_name}': {future.exception()}"
            )
        return future.result()
    finally:
        node.destroy_client(client)


def _found(node: Any, args: argparse.Namespace) -> str:
    """The absolute name of ``args.node_name``; LifecycleError ``Node not found`` if it is not a
    lifecycle node of the graph."""
    name = full_name(args.node_name)
    if name not in _discover(node, args, name):
        raise LifecycleError("Node not found")
    return name


def _nodes(args: argparse.Namespace) -> int:
    with tool_node("lifecycle") as node:
        names = _discover(node, args, None)
    if args.count_nodes:
        print(len(names))
    elif names:
        print(*names, sep="\n")
    return 0


def _get(args: argparse.Namespace) -> int:
    with tool_node("lifecycle") as node:
        if args.node_name:
            names = [_found(node, args)]
        else:
            names = _discover(node, args, None)
        states = {
            name: _call(node, GetState, f"{name}/get_state", GetState.Request()).current_state
            for name in names
        }
    for name in sorted(states):
        prefix = "" if args.node_name else f"{name}: "
        print(f"{prefix}{states[name].label} [{states[name].id}]")
    return 0


def _transitions(node: Any, name: str, graph: bool = False) -> list[Any]:
    service = f"{name}/get_transition_graph" if graph else f"{name}/get_available_transitions"
    return list(
        _call(
            node, GetAvailableTransitions, service, GetAvailableTransitions.Request()
        ).available_transitions
    )


def _list(args: argparse.Namespace) -> int:
    with tool_node("lifecycle") as node:
        transitions = _transitions(node, _found(node, args), graph=args.all)
    for t in transitions:
        print(
            f"- {t.transition.label} [{t.transition.id}]\n"
            f"\tStart: {t.start_state.label}\n"
            f"\tGoal: {t.goal_state.label}"
        )
    return 0


def _set(args: argparse.Namespace) -> int:
    with tool_node("lifecycle") as node:
        name = _found(node, args)
        available = [t.transition for t in _transitions(node, name)]
        chosen = next((t for t in available if t.label == args.transition), None)
        if chosen is None:
            chosen = next((t for t in available if str(t.id) == args.transition), None)
        if chosen is None:
            raise LifecycleError(
                "Unknown transition requested, available ones are:"
                + "".join(f"\n- {t.label} [{t.id}]" for t in available)
            )
        reasons: list[str] = []
        logger = name.lstrip("/").replace("/", ".")
        prefix = f"{chosen.label} failed:"
        since_ns = time.time_ns() - 1_000_000_000
        node.create_subscription(
            Log,
            "/rosout",
            lambda m: (
                reasons.append(m.msg)
                if m.name == logger
                and m.msg.startswith(prefix)
                and m.stamp.sec * 1_000_000_000 + m.stamp.nanosec >= since_ns
                else None
            ),
            ROSOUT_QOS,
        )
        request = ChangeState.Request(transition=Transition(id=chosen.id, label=chosen.label))
        success = _call(node, ChangeState, f"{name}/change_state", request, resend=False).success
        if not success:
            spin_until(node, lambda: bool(reasons), timeout=REASON_WAIT)
    if success:
        print("Transitioning successful")
        return 0
    print("Transitioning failed", file=sys.stderr)
    if reasons:
        print(f"[{logger}] {reasons[-1]}", file=sys.stderr)
    return 1
