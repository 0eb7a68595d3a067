"""Where the default configuration files are found."""
from __future__ import annotations

from pathlib import Path

from auv_dynamics.config_values import default_config_dir


def config_file(name: str, config_dir: str | Path | None = None) -> Path:
    """``config_dir/name`` (default directory if None)."""
    return Path(config_dir or default_config_dir()) / name
