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
    command = np.where(np.isfinite(command), command, previous)
    max_move = rate_limit * step
    moved = previous + np.minimum(np.maximum(command - previous, -max_move), max_move)
    return np.minimum(np.maximum(moved, -limit), limit)  # (np.clip is 3x slower on scalars)
