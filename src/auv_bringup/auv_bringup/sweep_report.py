"""The outputs of ``auv montecarlo --sweep``: one summary table of every point, one figure per axis.

Inputs are the per-point tables of :func:`auv_sim.montecarlo.summarize` (plain dicts), so the
table and the figures are recomputable from ``sweep.json`` alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from auv_bringup.tools.figures import _pyplot, _save

AXIS_LABELS = {
    "sea_state": "sea state",
    "wave_heading": "wave heading [deg] (180 head seas)",
    "ship_speed": "ship speed [m/s]",
    "draw": "draw of the truths",
    "seed": "seed",
}


def _cell(value: float | None, form: str = ".4g") -> str:
    return "—" if value is None else format(value, form)


def sweep_table(axes: list[str], points: list[dict]) -> str:
    """Markdown: a row per point and mode, the point's axis values, RMS depth error median /
    p95 / worst over the stable runs, the unstable runs and the p95 of RMS / paired nominal."""
    head = [*axes, "mode", "runs", "unstable", "RMS median [m]", "RMS p95 [m]", "RMS worst [m]"]
    head.append("RMS / nominal p95")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for point in points:
        for mode, table in point["modes"].items():
            rms = table["rms_depth_error_m"]
            ratio = table.get("rms_over_nominal", {}).get("p95")
            cells = [str(point["point"][a]) for a in axes] + [
                mode,
                str(table["runs"]),
                f"{table['unstable_runs']} ({100 * table['unstable_fraction']:.1f} %)",
                _cell(rms["median"]),
                _cell(rms["p95"]),
                _cell(rms["worst"]),
                "∞ (unstable)"
                if ratio is None and table["unstable_runs"]
                else _cell(ratio, ".3g"),
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def axis_summary(axis: str, points: list[dict], mode: str) -> dict[str, list]:
    """For each value of ``axis``: over the points with that value, the median of their RMS
    medians, the largest RMS p95 and the largest unstable fraction."""
    values = []
    for point in points:
        if point["point"][axis] not in values:
            values.append(point["point"][axis])
    out: dict[str, list] = {"values": values, "median": [], "p95": [], "unstable": []}
    for value in values:
        tables = [p["modes"][mode] for p in points if p["point"][axis] == value]
        medians = [t["rms_depth_error_m"]["median"] for t in tables]
        p95 = [t["rms_depth_error_m"]["p95"] for t in tables]
        known = [m for m in medians if m is not None]
        out["median"].append(float(np.median(known)) if known else np.nan)
        out["p95"].append(max((v for v in p95 if v is not None), default=np.nan))
        out["unstable"].append(max(t["unstable_fraction"] for t in tables))
    return out


def plot_axis(axis: str, points: list[dict], modes: list[str], path: Path) -> Path:
    """RMS depth error (median of the points' medians, worst p95) and the unstable fraction
    against the values of ``axis``, one line per mode."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for i, mode in enumerate(modes):
        summary = axis_summary(axis, points, mode)
        x = np.arange(len(summary["values"]))
        top.plot(x, summary["median"], "o-", color=f"C{i}", label=f"{mode}: median")
        top.plot(x, summary["p95"], "s--", color=f"C{i}", label=f"{mode}: p95 (worst point)")
        bottom.plot(x, 100 * np.asarray(summary["unstable"]), "o-", color=f"C{i}", label=mode)
    top.set_yscale("log")
    top.set_ylabel("RMS depth error [m]\n(stable runs)")
    bottom.set_ylabel("unstable runs [%]\n(worst point)")
    bottom.set_xticks(x, [str(v) for v in summary["values"]])
    bottom.set_xlabel(AXIS_LABELS.get(axis, axis))
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    others = len(points) // max(1, len(summary["values"]))
    fig.suptitle(f"sweep over {axis}: each value over {others} point(s) of the other axes")
    fig.tight_layout()
    return _save(fig, path)
