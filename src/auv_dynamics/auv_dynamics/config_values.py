"""Checked reading of numbers, matrices and YAML files (no rclpy).

Every reader raises :class:`~auv_dynamics.errors.ConfigError` naming the file,
the key and the problem, so a bad file never gets as far as a NaN.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from auv_dynamics.errors import ConfigError


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), "<file>", f"cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), "<file>", f"not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(
            str(path), "<file>", f"top level must be a mapping, got {type(data).__name__}"
        )
    return dict(data)


def require(data: Mapping[str, Any], key: str, source: str, prefix: str = "") -> Any:
    """Return ``data[key]`` or raise a ConfigError saying it is missing."""
    if key not in data:
        raise ConfigError(source, prefix + key, "missing")
    return data[key]


def as_float(
    value: Any,
    source: str,
    key: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    strictly_positive: bool = False,
) -> float:
    """Convert ``value`` to a finite float within the given bounds."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(source, key, f"must be a number, got {value!r}")
    number = float(value)
    if not np.isfinite(number):
        raise ConfigError(source, key, f"must be finite, got {number}")
    if strictly_positive and number <= 0.0:
        raise ConfigError(source, key, f"must be > 0, got {number}")
    if minimum is not None and number < minimum:
        raise ConfigError(source, key, f"must be >= {minimum}, got {number}")
    if maximum is not None and number > maximum:
        raise ConfigError(source, key, f"must be <= {maximum}, got {number}")
    return number


def as_array(value: Any, shape: tuple[int, ...], source: str, key: str) -> np.ndarray:
    """Convert ``value`` to a finite float array of exactly ``shape``."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(
            source, key, f"must be numbers of shape {shape}, got {value!r}"
        ) from None
    if array.shape != shape:
        raise ConfigError(source, key, f"must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ConfigError(source, key, "must contain only finite numbers")
    return array
