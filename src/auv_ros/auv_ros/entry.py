"""Console-script entry of the node executables: a Ctrl-C while the node module imports is a stop, not a traceback.

Importing a node module takes 1-3 s (scipy, python-control and the matplotlib it imports).
A SIGINT in that window (Ctrl-C right after start, or ``auv launch`` stopping the graph
because another node failed) raised ``KeyboardInterrupt`` out of the generated
console script's ``from … import main`` with a 30-line traceback per node.  The
executables therefore point here (``plant = auv_ros.entry:plant``, ``depth_autopilot =
auv_ros.entry:depth_autopilot``, ``cage = auv_ros.entry:cage`` in each package's
``setup.py``): each calls :func:`run_node_module` with its node module; none imports
anything heavy.
"""

from __future__ import annotations

import importlib
import sys


def run_node_module(module: str, args: list[str] | None = None) -> int:
    """Import ``module`` and return its ``main(args)``; 0 if interrupted before it spins.

    (Once spinning, ``main`` handles Ctrl-C itself: :func:`auv_ros.ros_shell.spin_nodes`.)
    """
    try:
        return importlib.import_module(module).main(args)
    except KeyboardInterrupt:
        print(f"{module}: stopped while starting", file=sys.stderr)
        return 0


NODE_MODULES = {
    "plant": "auv_dynamics.plant_node",
    "depth_autopilot": "auv_controllers.autopilot_node",
    "cage": "auv_cage_target.cage_node",
}
"""Executable name -> the module whose ``main(args)`` runs the node."""


def plant(args: list[str] | None = None) -> int:
    """The ``plant`` executable of auv_dynamics."""
    return run_node_module(NODE_MODULES["plant"], args)


def depth_autopilot(args: list[str] | None = None) -> int:
    """The ``depth_autopilot`` executable of auv_controllers."""
    return run_node_module(NODE_MODULES["depth_autopilot"], args)


def cage(args: list[str] | None = None) -> int:
    """The ``cage`` executable of auv_cage_target."""
    return run_node_module(NODE_MODULES["cage"], args)
