"""Capture go/no-go: is the vehicle locked on the cage well enough to start the final approach?

Pure core of ``/depth_autopilot/capture_ready`` (no rclpy). The criterion: the vehicle has
been within ``tolerance`` of the cage's depth and within ``rate_tolerance`` of its heave rate
for ``hold`` seconds, the plane has not been at its limit in that window, and the cage
estimate is locked and fresh. Any failing condition makes it false at once and restarts the
window. Depths are NED (positive down), m; rates m/s; times s on the node's clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AT_LIMIT_MARGIN = 1e-3
"""rad: a plane within this of its limit counts as at the limit (the rate limiter's last
step lands exactly on it, a resting command a hair below)."""


@dataclass(frozen=True)
class CaptureCriterion:
    """Thresholds of the go/no-go.

    Attributes
    ----------
    tolerance : float
        m, largest |vehicle depth − cage depth| (default 0.10).
    rate_tolerance : float
        m/s, largest |vehicle depth rate − cage heave rate| (default 0.10).
    hold : float
        s, how long every condition must have held (default 10).
    """

    tolerance: float = 0.10
    rate_tolerance: float = 0.10
    hold: float = 10.0

    def __post_init__(self) -> None:
        for name in ("tolerance", "rate_tolerance"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"capture {name} must be a finite number > 0, got {value!r}")
        if not (np.isfinite(self.hold) and self.hold >= 0):
            raise ValueError(f"capture hold must be a finite number ≥ 0 s, got {self.hold!r}")


@dataclass(frozen=True)
class CaptureStatus:
    """One evaluation of the go/no-go, with the figures behind it."""

    ready: bool
    depth_error: float
    """m, vehicle depth − cage depth."""
    rate_error: float
    """m/s, vehicle depth rate − cage heave rate."""
    held: float
    """s, how long every condition has held (0 when one fails now)."""
    reason: str
    """Why it is false ("" when ready; "holding" while the window fills)."""


class CaptureMonitor:
    """The go/no-go state: the start of the window in which every condition has held."""

    def __init__(self, criterion: CaptureCriterion | None = None) -> None:
        self.criterion = CaptureCriterion() if criterion is None else criterion
        self._since: float | None = None

    def reset(self) -> None:
        """Forget the window (on activation, a mode change of the node, a failsafe)."""
        self._since = None

    def update(
        self,
        time: float,
        depth_error: float,
        rate_error: float,
        plane: float,
        plane_limit: float,
        cage_locked: bool,
        cage_fresh: bool,
    ) -> CaptureStatus:
        """Evaluate the criterion at ``time`` s.

        Parameters
        ----------
        time : float
            s, the node's clock.
        depth_error, rate_error : float
            m and m/s, vehicle minus cage (depth and depth rate, NED).
        plane, plane_limit : float
            rad, the commanded plane and its limit.
        cage_locked, cage_fresh : bool
            The cage estimate's lock and freshness (a sample within ``reference_timeout``).
        """
        c = self.criterion
        reason = ""
        if not cage_fresh:
            reason = "cage estimate stale"
        elif not cage_locked:
            reason = "cage estimate not locked"
        elif not (np.isfinite(depth_error) and abs(depth_error) <= c.tolerance):
            reason = f"depth error {depth_error:+.3f} m beyond {c.tolerance:.3f} m"
        elif not (np.isfinite(rate_error) and abs(rate_error) <= c.rate_tolerance):
            reason = f"rate error {rate_error:+.3f} m/s beyond {c.rate_tolerance:.3f} m/s"
        elif abs(plane) >= plane_limit - AT_LIMIT_MARGIN:
            reason = "plane at its limit"
        if reason:
            self._since = None
            return CaptureStatus(False, float(depth_error), float(rate_error), 0.0, reason)
        if self._since is None:
            self._since = time
        held = time - self._since
        ready = held >= c.hold
        return CaptureStatus(
            ready, float(depth_error), float(rate_error), float(held), "" if ready else "holding"
        )


def capture_series(
    criterion: CaptureCriterion,
    time: np.ndarray,
    depth_error: np.ndarray,
    rate_error: np.ndarray,
    plane: np.ndarray,
    plane_limit: float,
    cage_locked: np.ndarray | bool = True,
    cage_fresh: np.ndarray | bool = True,
) -> np.ndarray:
    """The go/no-go over a recorded run, step by step with :class:`CaptureMonitor`: bool (n,)."""
    n = len(time)
    locked = np.broadcast_to(np.asarray(cage_locked, bool), (n,))
    fresh = np.broadcast_to(np.asarray(cage_fresh, bool), (n,))
    monitor = CaptureMonitor(criterion)
    return np.array(
        [
            monitor.update(
                float(time[k]),
                float(depth_error[k]),
                float(rate_error[k]),
                float(plane[k]),
                plane_limit,
                bool(locked[k]),
                bool(fresh[k]),
            ).ready
            for k in range(n)
        ],
        dtype=bool,
    )
