"""What the benchmark scripts share: the venv's bin and a ROS environment of their own."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from auv_bringup.runner import set_dds_profile

VENV_BIN = Path(sys.executable).parent
"""The venv's bin: the ``auv`` command and the node executables' interpreter."""


def ros_env(domain: int) -> dict:
    env = dict(os.environ)
    env.update(
        {
            "ROS_DOMAIN_ID": str(domain),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "AMENT_PREFIX_PATH": str(VENV_BIN.parent),
            "PYTHONUNBUFFERED": "1",
            "PATH": f"{VENV_BIN}:{env.get('PATH', '')}",
        }
    )
    set_dds_profile(env)  # what `auv launch` gives its nodes: the baselines run on it too
    return env


def _domain() -> int:
    return 101 + os.getpid() % 100  # (ROS_DOMAIN_ID ≤ 232 on Linux)
