"""Where the default configuration files are found."""
from __future__ import annotations

import os
from pathlib import Path


def default_config_dir() -> Path:
    """The ``config/`` directory: ``$AUV_CONFIG_DIR``, the source tree's, or the installed share dir."""
    env = os.environ.get("AUV_CONFIG_DIR")
    if env:
        return Path(env)
    source_tree = Path(__file__).resolve().parents[3] / "config"
    if (source_tree / "vehicle.yaml").exists():
        return source_tree
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("auv_bringup")) / "config"
    except (ImportError, LookupError, OSError):
        return source_tree


def config_file(name: str, config_dir: str | Path | None = None) -> Path:
    """``config_dir/name`` (default directory if None)."""
    return Path(config_dir or default_config_dir()) / name
