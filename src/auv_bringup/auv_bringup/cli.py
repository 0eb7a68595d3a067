"""The ``auv`` command: one entry point, one module per sub-command.

Each sub-command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``, and imports what it needs at its top. The dispatcher imports only
the module of the command given, by name (:data:`COMMANDS`, the one deliberately lazy
import of the package, in :func:`load_command`), and does so under
:func:`~auv_bringup.tools.stopping.stop_on_signals`: importing a module that brings rclpy,
scipy or python-control takes 1-3 s, and a Ctrl-C or SIGTERM in that window ends the
command with exit 0 and ``stopped while starting`` instead of a traceback. The ROS tools
(:data:`STOPPABLE`) stay under those handlers while they run, so their waits end on the
signal. ``auv --help`` (or an unknown command) lists the commands from :data:`HELPS`
without importing them (``tests/test_cli_sim.py`` checks each line against its ``HELP``).
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import signal
import sys
from types import ModuleType

from auv_bringup.tools.stopping import stop_on_signals, stop_requested

COMMANDS: dict[str, str] = {
    "design": "auv_bringup.cmd_design",
    "bound": "auv_bringup.cmd_bound",
    "sim": "auv_bringup.cmd_sim",
    "demo": "auv_bringup.cmd_demo",
    "run": "auv_bringup.runner",
    "launch": "auv_bringup.launcher",
    "compose": "auv_bringup.composition",
    "topic": "auv_bringup.tools.topic",
    "param": "auv_bringup.tools.param",
    "lifecycle": "auv_bringup.tools.lifecycle",
    "bag": "auv_bringup.tools.bag",
    "report": "auv_bringup.tools.report",
    "foxglove": "auv_bringup.cmd_foxglove",
    "cage": "auv_cage_target.cli",
    "montecarlo": "auv_bringup.cmd_montecarlo",
}
HELPS: dict[str, str] = {
    "design": "print the open-loop analysis and the LQ / SMC designs (paper section 4)",
    "bound": "the physical bound of the depth error: sine:A:T (periodic) or sea_state:N (the oracle of the record)",
    "sim": "offline closed loop (same step code as the nodes): CSV + Figure 2/3 stack + Figure 4 phase plot",
    "demo": "run the graph (SMC, 60 s sim time, heaving cage), record it, and write the report",
    "run": "start one node like `ros2 run PACKAGE EXECUTABLE [--ros-args ...]`",
    "launch": "start the node graph (config/graph.yaml): plant, autopilot, cage",
    "compose": "run several nodes in one process (composition): --node PACKAGE EXECUTABLE [--ros-args ...] ...",
    "topic": "Inspect topics: list, info, hz, echo (like 'ros2 topic').",
    "param": "Inspect and change node parameters: list, get, set, describe, dump (like 'ros2 param').",
    "bag": "Record, inspect and play rosbag2 bags (like 'ros2 bag'), crash-safe recording.",
    "report": "Figures (paper Fig. 2/3/4 style, tracking error) and summary.json of a recorded run.",
    "foxglove": "serve the graph's topics to Foxglove over its WebSocket protocol (foxglove-sdk)",
    "cage": "cage heave from a sea state (or any cage motion): CSV, PNG and per-sea-state table",
    "montecarlo": "Monte-Carlo robustness study: N perturbed truths + sensor noise, batched; summary.json + figures",
    "lifecycle": "Inspect and drive managed (lifecycle) nodes: nodes, get, list, set (like 'ros2 lifecycle').",
}
"""Each command's one-line ``HELP``, for ``auv --help`` without importing every command."""
STOPPABLE = frozenset({"topic", "param", "lifecycle"})
"""Commands whose ``run`` works under :func:`~auv_bringup.tools.stopping.stop_on_signals`
(its waits raise ``KeyboardInterrupt`` on a stop signal); the others restore the handlers
they found before ``run`` (``auv bag record`` and ``auv launch`` install their own)."""


def load_command(name: str) -> ModuleType | None:
    """The module of sub-command ``name``; None if its package is not installed."""
    module_name = COMMANDS[name]
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            return None  # sub-command not built yet
        raise


def build_parser(names: list[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of the sub-commands ``names`` (None: the list of every command)."""
    parser = argparse.ArgumentParser(
        prog="auv",
        description="AUV depth autopilot: design, simulation, ROS 2 graph runner and tools.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    if names is None:  # the list only: a command given later is parsed with its module
        for name, line in HELPS.items():
            sub.add_parser(name, help=line, description=line, add_help=False)
        return parser
    for name in names:
        module = load_command(name)
        if module is None:
            continue
        command_parser = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command_parser)
        command_parser.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``auv COMMAND ...``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    name = argv[0] if argv and argv[0] in COMMANDS else None
    try:
        with stop_on_signals(keep=name in STOPPABLE):
            args = build_parser(None if name is None else [name]).parse_args(argv)
            if name in STOPPABLE:
                return _run(args)  # a signal noted meanwhile ends it at its first wait, exit 0
            if stop_requested():
                print(f"auv {args.command}: stopped while starting", file=sys.stderr)
                return 0
        return _run(args)
    except KeyboardInterrupt:
        return 130


def _run(args: argparse.Namespace) -> int:
    # `kill -USR1 <pid>` prints every thread's Python stack to stderr (diagnosing a hang)
    try:
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
    except (AttributeError, OSError, ValueError):  # no real stderr (embedded, captured): no dump
        pass
    try:
        return int(args._module.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `auv topic echo ... | head`
        sys.stderr.close()
        return 0
    except ValueError as exc:  # ConfigError and other bad input: say what, exit non-zero
        print(f"auv {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
