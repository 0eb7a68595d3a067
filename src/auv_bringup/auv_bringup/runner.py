"""``auv run PACKAGE EXECUTABLE [--ros-args ...]``: start one node the way ``ros2 run`` does.

The executable is looked up through the ament index: ``<prefix>/lib/<package>/<executable>``
of the package's prefix (``colcon build`` and ``make setup`` both create that layout).
The process is replaced by the node (same PID), so signals reach it directly. Unless the user
chose otherwise it runs on LOCALHOST discovery, domain :data:`DEFAULT_DOMAIN_ID` and the Fast
DDS timing of ``config/fastdds_graph.xml`` (:func:`set_dds_profile`).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import MutableMapping
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

from auv_ros.paths import default_config_dir, ensure_ament_prefix

HELP = "start one node like `ros2 run PACKAGE EXECUTABLE [--ros-args ...]`"
DEFAULT_DOMAIN_ID = "42"
"""ROS_DOMAIN_ID used when the user has not set one (docs/vehicle.md, "Network exposure")."""
DDS_PROFILE = "fastdds_graph.xml"
"""Fast DDS profile of the config folder: quick matching of nodes started together, quick
acknowledgements at a node's end (docs/deployment.md, "Start-up and stop")."""
DDS_PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
"""Environment variables naming a Fast DDS XML profile: a user's choice is kept."""
DDS_DEFAULT_FILES = ("DEFAULT_FASTDDS_PROFILES.xml", "DEFAULT_FASTRTPS_PROFILES.xml")
"""Files Fast DDS loads from the working directory when no variable names one."""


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


def set_dds_profile(env: MutableMapping[str, str], cwd: Path | None = None) -> None:
    """Point Fast DDS at :data:`DDS_PROFILE` in ``env`` unless a profile is chosen already.

    Left alone: a profile named by either variable of :data:`DDS_PROFILE_VARIABLES`, a Fast DDS
    default file in the working directory ``cwd``, or another RMW than Fast DDS.
    """
    if not (env.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp").startswith("rmw_fastrtps"):
        return  # unset or empty: ROS's default, Fast DDS (static or dynamic type support)
    if any(env.get(name) for name in DDS_PROFILE_VARIABLES):
        return
    folder = Path.cwd() if cwd is None else cwd
    if any((folder / name).exists() for name in DDS_DEFAULT_FILES):
        return
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(default_config_dir() / DDS_PROFILE)


def run(args: argparse.Namespace) -> int:
    ensure_ament_prefix()
    path = find_executable(args.package, args.executable)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID)
    set_dds_profile(os.environ)
    sys.stdout.flush()
    os.execv(str(path), [str(path), *args.argv])
    return 0  # not reached
