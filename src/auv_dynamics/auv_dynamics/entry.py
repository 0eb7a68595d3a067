"""Console-script entry of the node executables: a Ctrl-C while the node module imports is a stop, not a traceback.

Importing a node module takes 1-3 s (scipy, python-control and the matplotlib it imports).
A SIGINT in that window (Ctrl-C right after start, or ``auv launch`` stopping the graph
because another node failed) raised ``KeyboardInterrupt`` out of the generated
console script's ``from … import main`` with a 30-line traceback per node.  The
executables therefore point to a small ``entry`` module per package (``plant =
auv_dynamics.entry:main``, ``depth_autopilot = auv_controllers.entry:main``, ``cage =
auv_cage_target.entry:main``) that calls :func:`run_node_module`; none imports anything heavy.
"""
from __future__ import annotations

import importlib
import sys


def run_node_module(module: str, args: list[str] | None = None) -> int:
    """Import ``module`` and return its ``main(args)``; 0 if interrupted before it spins.

    (Once spinning, ``main`` handles Ctrl-C itself: :func:`auv_dynamics.ros_shell.spin_nodes`.)
    """
    try:
        return importlib.import_module(module).main(args)
    except KeyboardInterrupt:
        print(f"{module}: stopped while starting", file=sys.stderr)
        return 0


def main(args: list[str] | None = None) -> int:
    """The ``plant`` executable of auv_dynamics."""
    return run_node_module("auv_dynamics.node", args)
