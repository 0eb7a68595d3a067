"""``auv run PACKAGE EXECUTABLE [--ros-args ...]``: start one node the way ``ros2 run`` does.

The executable is looked up through the ament index: ``<prefix>/lib/<package>/<executable>``
of the package's prefix (``colcon build`` and ``make setup`` both create that layout).
The process is replaced by the node (same PID), so signals reach it directly.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

from auv_ros.paths import ensure_ament_prefix

HELP = "start one node like `ros2 run PACKAGE EXECUTABLE [--ros-args ...]`"
DEFAULT_DOMAIN_ID = "42"
"""ROS_DOMAIN_ID used when the user has not set one (docs/vehicle.md, "Network exposure")."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("package")
    parser.add_argument("executable")
    parser.add_argument(
        "argv", nargs=argparse.REMAINDER, help="passed to the node (e.g. --ros-args -p a:=1)"
    )


def find_executable(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>`` from the ament index.

    Raises
    ------
    ValueError
        If the package is not in the ament index or has no such executable (the
        message lists the ones it has).
    """
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise ValueError(
            f"package '{package}' not found in the ament index "
            f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r})"
        ) from None
    lib = prefix / "lib" / package
    path = lib / executable
    if not (path.exists() and os.access(path, os.X_OK)):
        have = sorted(p.name for p in lib.iterdir()) if lib.is_dir() else []
        raise ValueError(
            f"no executable '{executable}' in package '{package}' (found: {have or 'none'})"
        )
    return path


def run(args: argparse.Namespace) -> int:
    ensure_ament_prefix()
    path = find_executable(args.package, args.executable)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID)
    sys.stdout.flush()
    os.execv(str(path), [str(path), *args.argv])
    return 0  # not reached
