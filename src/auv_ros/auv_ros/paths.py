"""Where the configuration files are found: one lookup, the same for a colcon install and the source tree.

``config/`` is package data of ``auv_bringup``: ``colcon build`` installs it to
``<prefix>/share/auv_bringup/config`` (``auv_bringup/setup.py``), and ``make setup``
(:mod:`auv_bringup.ament_register`) links the source tree's ``src/auv_bringup/config``
there in the venv prefix, so both are found through the ament index.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

CONFIG_ENV = "AUV_CONFIG_DIR"
"""Environment variable that overrides the directory (``auv launch --config-dir`` sets it for its nodes)."""
CONFIG_PACKAGE = "auv_bringup"
"""The package whose share directory holds ``config/``."""


def ensure_ament_prefix() -> None:
    """Set AMENT_PREFIX_PATH to this interpreter's prefix when it is not set (PyPI wheels need it)."""
    if not os.environ.get("AMENT_PREFIX_PATH"):
        os.environ["AMENT_PREFIX_PATH"] = sys.prefix


def default_config_dir() -> Path:
    """``$AUV_CONFIG_DIR`` if set, else ``share/auv_bringup/config`` found through the ament index.

    AMENT_PREFIX_PATH defaults to this interpreter's prefix (:func:`ensure_ament_prefix`).

    Raises
    ------
    ValueError
        If ``auv_bringup`` is not in the ament index (the message names AMENT_PREFIX_PATH
        and the variable that overrides the lookup).
    """
    env = os.environ.get(CONFIG_ENV)
    if env:
        return Path(env)
    ensure_ament_prefix()
    try:
        share = Path(get_package_share_directory(CONFIG_PACKAGE))
    except PackageNotFoundError:
        raise ValueError(
            f"package '{CONFIG_PACKAGE}' not found in the ament index "
            f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}): "
            f"run `make setup` or `colcon build`, or set {CONFIG_ENV}"
        ) from None
    return (share / "config").resolve()  # make setup links it: name the source tree's files


def config_file(name: str, config_dir: str | Path | None = None) -> Path:
    """``config_dir/name`` (:func:`default_config_dir` if None)."""
    return Path(config_dir or default_config_dir()) / name
