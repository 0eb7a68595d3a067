"""``auv compose``: several nodes in one process and one executor (ROS 2 composition).

``auv compose --node PACKAGE EXECUTABLE [--ros-args ...] --node PACKAGE EXECUTABLE ...``
builds each node with its own ``--ros-args`` (``--params-file``, ``-p``, remaps) — the
arguments its ``auv run PACKAGE EXECUTABLE`` would get — and spins them together in one
EventsExecutor, the way a ``component_container`` holds rclcpp components.  The nodes,
topics, parameters and QoS are the same as one process per node; only the transport
changes: messages between them stay inside the process (Fast DDS intra-process delivery,
no shared memory hop, no process wake-up), which is what makes the lockstep loop faster
(benchmarks/README.md).

A composable node is a ``Node`` subclass registered under the entry-point group
:data:`GROUP` with its executable's name (``plant = auv_dynamics.plant_node:PlantNode`` in
``setup.py``); its constructor accepts ``rclpy.node.Node`` keyword arguments.

The process ends (exit 0) on SIGINT/SIGTERM or when a node finishes (the lockstep plant at
``end_time``); a node that fails to start ends it with exit 1 and a message naming it.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata

from auv_bringup.procfs import pin_to_cpu
from auv_bringup.runner import DEFAULT_DOMAIN_ID
from auv_ros.paths import ensure_ament_prefix
from auv_ros.ros_shell import spin_nodes

HELP = "run several nodes in one process (composition): --node PACKAGE EXECUTABLE [--ros-args ...] ..."
GROUP = "auv_bringup.components"
"""Entry-point group of the composable nodes: name = executable, value = module:NodeClass."""
NODE_FLAG = "--node"


@dataclass(frozen=True)
class ComponentSpec:
    """One node of the container: where its class is registered and its own ROS arguments."""

    package: str
    executable: str
    ros_args: list[str]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cpu",
        type=int,
        metavar="N",
        help="pin the process and all its threads to CPU N (a faster lockstep loop: benchmarks/README.md)",
    )
    # REMAINDER from the first --node on (later --node flags included): parse_components splits it
    parser.add_argument(
        NODE_FLAG,
        dest="nodes",
        nargs=argparse.REMAINDER,
        default=[],
        required=True,
        metavar="PACKAGE EXECUTABLE [--ros-args ...]",
        help="a node to hold and its own ROS arguments; repeat for each node",
    )


def parse_components(argv: list[str]) -> list[ComponentSpec]:
    """Split ``--node PKG EXE ARGS... --node ...`` into one spec per node.

    Raises
    ------
    ValueError
        If the list is empty, does not start with ``--node``, or a ``--node`` lacks its
        package and executable.
    """
    if not argv:
        raise ValueError(
            f"no node given: {NODE_FLAG} PACKAGE EXECUTABLE [--ros-args ...], once per node"
        )
    if argv[0] != NODE_FLAG:
        raise ValueError(f"expected {NODE_FLAG} PACKAGE EXECUTABLE first, got {argv[0]!r}")
    specs: list[ComponentSpec] = []
    groups: list[list[str]] = []
    for token in argv:
        if token == NODE_FLAG:
            groups.append([])
        else:
            groups[-1].append(token)
    for group in groups:
        if len(group) < 2 or group[0].startswith("-") or group[1].startswith("-"):
            raise ValueError(f"{NODE_FLAG} needs PACKAGE EXECUTABLE, got {group[:2]}")
        specs.append(ComponentSpec(group[0], group[1], group[2:]))
    return specs


def find_component(package: str, executable: str) -> Callable[..., object]:
    """The Node class registered for ``executable`` of ``package`` (entry point :data:`GROUP`).

    Raises
    ------
    ValueError
        Naming the package or executable, and the composable nodes the package has.
    """
    try:
        distribution = metadata.distribution(package)
    except metadata.PackageNotFoundError:
        raise ValueError(f"package '{package}' is not installed") from None
    entries = {e.name: e for e in distribution.entry_points if e.group == GROUP}
    if executable not in entries:
        raise ValueError(
            f"'{executable}' of package '{package}' is not a composable node "
            f"(composable: {sorted(entries) or 'none'})"
        )
    return entries[executable].load()


def factories(specs: list[ComponentSpec]) -> list[tuple[str, Callable[[], object]]]:
    """(label, factory) per node; each factory builds its node with its own ``cli_args``."""
    out = []
    for spec in specs:
        cls = find_component(spec.package, spec.executable)
        out.append(
            (
                f"{spec.package}/{spec.executable}",
                lambda cls=cls, ros_args=list(spec.ros_args): cls(cli_args=ros_args),
            )
        )
    return out


def run(args: argparse.Namespace) -> int:
    ensure_ament_prefix()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID)
    specs = parse_components([NODE_FLAG, *args.nodes])
    built = factories(specs)  # unknown components: fail before rclpy starts
    if args.cpu is not None:
        pin_to_cpu(args.cpu)

    sys.stdout.flush()
    # no global ROS arguments: each node's --ros-args are its own (cli_args), not the process's
    return spin_nodes(built, args=[], executor_kind="events")
