"""Errors that say which file, which key and what was wrong."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value is missing or invalid.

    Parameters
    ----------
    source : str
        The file (or other origin) the value came from.
    key : str
        The key, dotted for nested keys (``"smc.boundary_layer"``).
    problem : str
        What is wrong with it.
    """

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: key '{key}': {problem}")
