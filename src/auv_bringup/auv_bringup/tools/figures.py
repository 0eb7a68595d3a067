"""Figures of a depth-autopilot run, as PNG files. matplotlib (Agg) only, no ROS import.

Units on the plots: velocities in m/s, angles and rates in degrees, depths in m
(positive down, axis drawn downwards). Inputs are SI (rad, rad/s).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib  # noqa: PLC0415 (matplotlib only where a figure is drawn: 1 s of import)

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def plot_paper_stack(
    t: Sequence[float],
    q: Sequence[float],
    theta: Sequence[float],
    w: Sequence[float],
    z: Sequence[float],
    z_ref: Sequence[float],
    delta: Sequence[float],
    path: str | Path,
    *,
    title: str | None = None,
    plane_limit: float | None = None,
) -> Path:
    """The paper's Figure 2/3 stack: w, q, θ, z with z_ref, δ against time.

    Parameters
    ----------
    t : s; q : rad/s; theta : rad; w : m/s; z, z_ref : m (down); delta : rad.
    path : where the PNG goes.
    plane_limit : rad; drawn as dashed lines on the plane plot if given.
    """
    plt = _pyplot()
    t = np.asarray(t, float)
    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(8, 10))
    axes[0].plot(t, np.asarray(w, float), color="C0")
    axes[0].set_ylabel("heave w [m/s]")
    axes[1].plot(t, np.degrees(np.asarray(q, float)), color="C1")
    axes[1].set_ylabel("pitch rate q [deg/s]")
    axes[2].plot(t, np.degrees(np.asarray(theta, float)), color="C2")
    axes[2].set_ylabel("pitch θ [deg]")
    axes[3].plot(t, np.asarray(z, float), color="C3", label="vehicle z")
    axes[3].plot(t, np.asarray(z_ref, float), color="k", linestyle="--", label="cage / reference")
    axes[3].set_ylabel("depth [m]")
    axes[3].invert_yaxis()
    axes[3].legend(loc="best", fontsize="small")
    axes[4].plot(t, np.degrees(np.asarray(delta, float)), color="C4")
    if plane_limit is not None:
        for sign in (-1, 1):
            axes[4].axhline(
                sign * np.degrees(plane_limit), color="gray", linestyle=":", linewidth=1
            )
    axes[4].set_ylabel("plane δ [deg]")
    axes[4].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_phase(
    t: Sequence[float], error: Sequence[float], path: str | Path, *, title: str | None = None
) -> Path:
    """Figure 4: the depth error e (m) against its rate de/dt (m/s), start and end marked."""
    plt = _pyplot()
    t, e = np.asarray(t, float), np.asarray(error, float)
    if t.size >= 2:  # de/dt needs increasing times: a repeated sample (a CSV with one) is left out
        rising = np.concatenate(([True], np.diff(t) > 0))
        t, e = t[rising], e[rising]
    de = np.gradient(e, t) if e.size >= 2 else np.zeros_like(e)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(e, de, color="C0", linewidth=1)
    if e.size:
        ax.plot(e[0], de[0], "o", color="C2", label="start")
        ax.plot(e[-1], de[-1], "s", color="C3", label="end")
        ax.legend(loc="best", fontsize="small")
    ax.axhline(0, color="gray", linewidth=0.5)
    ax.axvline(0, color="gray", linewidth=0.5)
    ax.set_xlabel("depth error e = z − z_ref [m]")
    ax.set_ylabel("de/dt [m/s]")
    ax.grid(True, alpha=0.3)
    ax.set_title(title or "phase plot of the depth error")
    fig.tight_layout()
    return _save(fig, path)


def plot_error(
    t: Sequence[float],
    error: Sequence[float],
    path: str | Path,
    *,
    settle: float | None = None,
    title: str | None = None,
) -> Path:
    """Tracking error e = z − z_ref (m) against time; the settling window shaded if given."""
    plt = _pyplot()
    t, e = np.asarray(t, float), np.asarray(error, float)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, e, color="C3")
    if settle is not None and t.size:
        ax.axvspan(
            t[0],
            min(t[0] + settle, t[-1]),
            color="gray",
            alpha=0.15,
            label=f"settling window ({settle:g} s, not in the metrics)",
        )
        ax.legend(loc="best", fontsize="small")
    ax.axhline(0, color="gray", linewidth=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("depth error [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title(title or "depth tracking error")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
