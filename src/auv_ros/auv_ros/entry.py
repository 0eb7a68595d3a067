"""Console-script entry of the node executables: a Ctrl-C while the node module imports is a stop, not a traceback.

Importing a node module takes 1-3 s (scipy, python-control and the matplotlib it imports).
A SIGINT in that window (Ctrl-C right after start, or ``auv launch`` stopping the graph
because another node failed) would raise ``KeyboardInterrupt`` out of the generated
console script's ``from … import main`` with a traceback per node.  The
executables therefore point here (``plant = auv_ros.entry:plant``, ``depth_autopilot =
auv_ros.entry:depth_autopilot``, ``cage = auv_ros.entry:cage`` in each package's
``setup.py``): each calls :func:`run_node_module` with its node module; none imports
anything heavy.

The import runs under a handler that ends the process at once (exit 0, one line on
stderr): a ``KeyboardInterrupt`` raised inside an extension module's initialisation can
come out as an unrelated ``ImportError`` (numpy's ``PyCapsule_Import could not import
module "datetime"``), so no exception is raised there at all. Nothing is open yet: no ROS
context, no file, no thread of ours.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from types import FrameType

IMPORT_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Signals that end a node while its module imports (Ctrl-C, ``kill``, the launcher's stop)."""


def _stopped_while_starting(module: str) -> None:
    print(f"{module}: stopped while starting", file=sys.stderr, flush=True)
    sys.stdout.flush()


def run_node_module(module: str, args: list[str] | None = None) -> int:
    """Import ``module`` and return its ``main(args)``; 0 if interrupted before it spins.

    (Once spinning, ``main`` handles Ctrl-C itself: :func:`auv_ros.ros_shell.spin_nodes`.)
    """

    def stop_now(_signum: int, _frame: FrameType | None) -> None:
        _stopped_while_starting(module)
        os._exit(0)

    saved = {signum: signal.getsignal(signum) for signum in IMPORT_STOP_SIGNALS}
    for signum in IMPORT_STOP_SIGNALS:
        signal.signal(signum, stop_now)
    try:
        node_main = importlib.import_module(module).main
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
    try:
        return node_main(args)
    except KeyboardInterrupt:  # before main's own handlers are in place
        _stopped_while_starting(module)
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
