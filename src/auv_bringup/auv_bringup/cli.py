"""The ``auv`` command: one entry point, one module per sub-command.

Each sub-command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``; heavy imports (rclpy, matplotlib) happen inside ``run`` so
that ``auv --help`` stays fast.
"""
from __future__ import annotations

import argparse
import faulthandler
import importlib
import signal
import sys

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
    "bag": "auv_bringup.tools.bag",
    "report": "auv_bringup.tools.report",
    "cage": "auv_cage_target.cli",
    "montecarlo": "auv_bringup.montecarlo",
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command whose module is installed."""
    parser = argparse.ArgumentParser(prog="auv", description="AUV depth autopilot: design, simulation, "
                                     "ROS 2 graph runner and tools.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and module_name.startswith(exc.name):
                continue  # sub-command not built yet
            raise
        command_parser = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command_parser)
        command_parser.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``auv COMMAND ...``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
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
