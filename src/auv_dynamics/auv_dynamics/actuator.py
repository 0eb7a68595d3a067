"""The plane actuator: deflection limit and slew-rate limit, per control step."""
from __future__ import annotations

import numpy as np


def limit_plane(command: np.ndarray | float, previous: np.ndarray | float, limit: float,
                rate_limit: float, step: float) -> np.ndarray:
    """Plane angle reached after one step of ``step`` s from ``previous`` towards ``command``.

    The angle moves at most ``rate_limit·step`` (rad) and stays within ±``limit`` (rad).
    Non-finite commands keep the previous angle.

    Returns
    -------
    ndarray
        The plane angle held over the next step, rad.
    """
    command = np.asarray(command, dtype=float)
    previous = np.asarray(previous, dtype=float)
    max_move = rate_limit * step
    if command.ndim == 0 and previous.ndim == 0:  # one vehicle: the scalar path is the fastest
        command = np.where(np.isfinite(command), command, previous)
        moved = previous + np.minimum(np.maximum(command - previous, -max_move), max_move)
        return np.minimum(np.maximum(moved, -limit), limit)  # (np.clip is 3x slower on scalars)
    bad = ~np.isfinite(command)
    if bad.any():
        command = np.where(bad, previous, command)
    moved = command - previous  # a fresh array: the clamps below work in place on it
    if moved.ndim == 0:
        moved = np.minimum(np.maximum(moved, -max_move), max_move) + previous
        return np.minimum(np.maximum(moved, -limit), limit)
    np.maximum(moved, -max_move, out=moved)
    np.minimum(moved, max_move, out=moved)
    moved += previous
    np.maximum(moved, -limit, out=moved)
    np.minimum(moved, limit, out=moved)
    return moved
