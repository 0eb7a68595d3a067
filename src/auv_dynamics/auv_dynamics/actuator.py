"""The plane actuator: deflection limit and slew-rate limit, per control step."""

from __future__ import annotations

import math

import numpy as np


def _unbounded(bound: np.ndarray | float) -> bool:
    """True for a scalar +inf bound (a per-run array of bounds is always applied)."""
    return isinstance(bound, float) and bound == math.inf


def limit_plane(
    command: np.ndarray | float,
    previous: np.ndarray | float,
    limit: float,
    rate_limit: float,
    step: float,
) -> np.ndarray:
    """Plane angle reached after one step of ``step`` s from ``previous`` towards ``command``.

    The angle moves at most ``rate_limit·step`` (rad) and stays within ±``limit`` (rad).
    Non-finite commands keep the previous angle.

    Returns
    -------
    ndarray
        The plane angle held over the next step, rad.
    """
    max_move = rate_limit * step
    if getattr(command, "ndim", 0) == 0 and getattr(previous, "ndim", 0) == 0:
        # one vehicle: Python floats (the same IEEE operations as the array path below, so a
        # run of a batch equals the single run bit for bit; much cheaper than 0-d numpy)
        command, previous = float(command), float(previous)
        if not math.isfinite(command):
            command = previous
        moved = previous + min(max(command - previous, -max_move), max_move)
        return np.float64(min(max(moved, -limit), limit))
    command = np.asarray(command, dtype=float)
    previous = np.asarray(previous, dtype=float)
    finite = np.isfinite(command)
    if not np.logical_and.reduce(
        finite, axis=None
    ):  # the ufunc itself: ndarray.all's wrapper costs more here
        command = np.where(finite, command, previous)
    moved = command - previous  # a fresh array: the clamps below work in place on it
    if moved.ndim == 0:
        moved = np.minimum(np.maximum(moved, -max_move), max_move) + previous
        return np.minimum(np.maximum(moved, -limit), limit)
    if not _unbounded(max_move):  # a clamp at ±inf changes nothing (NaN included): skipped
        np.maximum(moved, -max_move, out=moved)
        np.minimum(moved, max_move, out=moved)
    moved += previous
    if not _unbounded(limit):
        np.maximum(moved, -limit, out=moved)
        np.minimum(moved, limit, out=moved)
    return moved
