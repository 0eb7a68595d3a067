"""Console-script entry of ``depth_autopilot`` (see :mod:`auv_dynamics.entry`: a Ctrl-C while starting is a stop)."""
from __future__ import annotations

from auv_dynamics.entry import run_node_module


def main(args: list[str] | None = None) -> int:
    """The ``depth_autopilot`` executable of auv_controllers."""
    return run_node_module("auv_controllers.node", args)
