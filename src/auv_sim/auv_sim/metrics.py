"""Run metrics of a depth-autopilot run: arrays in, floats / dicts out. No ROS import.

Used by ``auv report`` and reusable by the launcher, the offline simulation and
Monte-Carlo studies. Sign convention: depth error e = z − z_ref, m, positive when
the vehicle is deeper than the reference (z positive down).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

SATURATION_TOLERANCE = 0.999
"""|δ| ≥ 0.999 · limit counts as saturated."""


def _arr(x: Sequence[float] | np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=float).ravel()


def rms(x: Sequence[float] | np.ndarray) -> float:
    """Root mean square; NaN for an empty array."""
    a = _arr(x)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def hold(
    t_src: Sequence[float],
    x_src: Sequence[float],
    t: Sequence[float],
    before: float = float("nan"),
) -> np.ndarray:
    """Zero-order hold: at each time of ``t``, the last ``x_src`` sample at or before it.

    Times before the first source sample get ``before``. ``t_src`` must be non-decreasing.
    """
    ts, xs, tq = _arr(t_src), _arr(x_src), _arr(t)
    idx = np.searchsorted(ts, tq, side="right") - 1
    out = np.full(tq.shape, before, dtype=float)
    ok = idx >= 0
    out[ok] = xs[idx[ok]]
    return out


def depth_error_metrics(
    t: Sequence[float], z: Sequence[float], z_ref: Sequence[float], settle: float = 30.0
) -> dict[str, float]:
    """RMS and peak |e| of the depth error e = z − z_ref after a settling window.

    Parameters
    ----------
    t : array of float
        Sample times, s (the window is counted from ``t[0]``).
    z, z_ref : arrays of float
        Vehicle depth and reference depth, m, positive down.
    settle : float
        Samples with ``t − t[0] < settle`` are left out, s.

    Returns
    -------
    dict
        ``rms_depth_error_m``, ``peak_depth_error_m`` (NaN if no sample is left),
        ``settle_s``, ``samples_after_settle``.
    """
    tt, e = _arr(t), _arr(z) - _arr(z_ref)
    keep = (tt - tt[0] >= settle) & np.isfinite(e) if tt.size else np.zeros(0, bool)
    ek = e[keep]
    return {
        "rms_depth_error_m": rms(ek),
        "peak_depth_error_m": float(np.max(np.abs(ek))) if ek.size else float("nan"),
        "settle_s": float(settle),
        "samples_after_settle": int(ek.size),
    }


def plane_metrics(
    t: Sequence[float], delta: Sequence[float], limit: float = 0.4
) -> dict[str, float]:
    """Plane-angle metrics over the whole run.

    Returns
    -------
    dict
        ``plane_rms_rad``; ``saturation_fraction``: fraction of the time with
        |δ| ≥ 0.999 · ``limit``, each sample held until the next one (the last
        sample has no duration); ``plane_rate_rms_rad_s``: RMS of Δδ/Δt between
        successive samples (chattering); ``plane_limit_rad``.
    """
    if limit <= 0:
        raise ValueError(f"plane limit must be > 0 rad, got {limit}")
    tt, d = _arr(t), _arr(delta)
    ok = np.isfinite(d)
    tt, d = tt[ok], d[ok]
    out = {
        "plane_rms_rad": rms(d),
        "saturation_fraction": float("nan"),
        "plane_rate_rms_rad_s": float("nan"),
        "plane_limit_rad": float(limit),
    }
    if d.size >= 2:
        dt = np.diff(tt)
        saturated = np.abs(d[:-1]) >= SATURATION_TOLERANCE * limit
        total = float(np.sum(dt))
        if total > 0:
            out["saturation_fraction"] = float(np.sum(dt[saturated]) / total)
        good = dt > 0
        out["plane_rate_rms_rad_s"] = rms(np.diff(d)[good] / dt[good])
    return out


def topic_stats(stamps_s: Sequence[float]) -> dict[str, float]:
    """Message count, mean rate (Hz, (n − 1) / span), largest gap (s) and span (s) of one topic."""
    ts = np.sort(_arr(stamps_s))
    n = int(ts.size)
    span = float(ts[-1] - ts[0]) if n >= 2 else 0.0
    return {
        "count": n,
        "rate_hz": (n - 1) / span if span > 0 else float("nan"),
        "max_gap_s": float(np.max(np.diff(ts))) if n >= 2 else float("nan"),
        "duration_s": span,
    }


def run_summary(
    t: Sequence[float],
    z: Sequence[float],
    z_ref: Sequence[float],
    delta: Sequence[float],
    *,
    settle: float = 30.0,
    plane_limit: float = 0.4,
    topics: Mapping[str, Sequence[float]] | None = None,
) -> dict:
    """All metrics of a run in one flat dict (plus ``topics``: {name: :func:`topic_stats`})."""
    tt = _arr(t)
    out: dict = {"duration_s": float(tt[-1] - tt[0]) if tt.size else 0.0, "samples": int(tt.size)}
    out.update(depth_error_metrics(t, z, z_ref, settle))
    out.update(plane_metrics(t, delta, plane_limit))
    if topics is not None:
        out["topics"] = {name: topic_stats(s) for name, s in topics.items()}
    return out
