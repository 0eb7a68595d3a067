"""Console-script entry of ``cage`` (see :mod:`auv_dynamics.entry`: a Ctrl-C while starting is a stop)."""
from __future__ import annotations

from auv_dynamics.entry import run_node_module


def main(args: list[str] | None = None) -> int:
    """The ``cage`` executable of auv_cage_target."""
    return run_node_module("auv_cage_target.node", args)
