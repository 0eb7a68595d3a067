"""Every module of the four packages compiles and imports (the nodes import rclpy lazily-safe)."""
from __future__ import annotations

import importlib
import pkgutil

import pytest

PACKAGES = ["auv_ros", "auv_dynamics", "auv_controllers", "auv_cage_target", "auv_sim", "auv_bringup"]


def _modules():
    for name in PACKAGES:
        package = importlib.import_module(name)
        yield name
        for info in pkgutil.walk_packages(package.__path__, prefix=name + "."):
            yield info.name


@pytest.mark.parametrize("module", sorted(_modules()))
def test_module_imports(module):
    importlib.import_module(module)


def test_core_has_no_rclpy():
    """The functional core (model, designs, laws, wave model, simulation) never imports rclpy."""
    import subprocess
    import sys

    core = ["auv_dynamics.model", "auv_dynamics.dynamics", "auv_dynamics.integrators", "auv_dynamics.plant",
            "auv_dynamics.odometry", "auv_controllers.design", "auv_controllers.laws", "auv_controllers.autopilot",
            "auv_controllers.estimator", "auv_controllers.reference", "auv_cage_target.motions",
            "auv_cage_target.sea_state", "auv_sim.simulation", "auv_sim.montecarlo"]
    code = "import sys\n" + "".join(f"import {m}\n" for m in core) + "print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
