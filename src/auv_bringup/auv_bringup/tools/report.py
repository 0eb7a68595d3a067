"""``auv report BAG_OR_CSV -o DIR``: the figures and the summary of a run.

Input: a rosbag2 bag directory (recorded by ``auv bag record``) or the CSV of
``auv sim`` (columns ``t,q,theta,w,z,z_ref,delta`` in s, rad/s, rad, m/s, m, m, rad).

From a bag: the vehicle state is /auv/odometry at its header stamps (θ from the
quaternion about body y: θ = 2·atan2(qy, qw)); z_ref is the /cage/odometry depth
(interpolated at the vehicle's stamps) + ``--depth-offset``; δ at each odometry sample
is the plane command held over the step that ended there (Float64 has no stamp):

- a real-time bag: the last /auv/plane_angle_cmd *received* before the odometry was
  received, i.e. the bag's message order (the recorder's receive order, also among
  messages of equal receive time);
- a lockstep bag (``/clock`` recorded, one command per odometry step): the command that
  answered the previous step, counted along the command topic. Receive order across two
  topics is not reliable there: a recorder that falls behind takes one topic's queue
  ahead of the other's, which skews the plane statistics (docs/tools.md). The count is
  anchored at the receive order's most common pairing.

A stamp seen again (the lockstep plant re-sends an unanswered step) counts once.

Writes ``paper_stack.png`` (Figure 2/3), ``phase.png`` (Figure 4),
``tracking_error.png`` and ``summary.json``; prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from auv_bringup.tools import figures
from auv_sim.metrics import run_summary

HELP = "Figures (paper Fig. 2/3/4 style, tracking error) and summary.json of a recorded run."

CSV_COLUMNS = ("t", "q", "theta", "w", "z", "z_ref", "delta")
ODOMETRY = "/auv/odometry"
CAGE = "/cage/odometry"
PLANE = "/auv/plane_angle_cmd"
CLOCK = "/clock"
LOCKSTEP_COUNT_SLACK = 2
"""A bag with /clock is paired as lockstep when its command count is within this of its
odometry steps (the first and last steps of a recording may lack their counterpart)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``auv report SOURCE -o DIR [--settle S] [--plane-limit RAD] [--depth-offset M]``."""
    parser.add_argument("source", help="bag directory or CSV file of 'auv sim'")
    parser.add_argument(
        "-o", "--output", required=True, help="directory for the PNGs and summary.json"
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=30.0,
        help="settling window left out of the depth-error metrics, s (default: %(default)s)",
    )
    parser.add_argument(
        "--plane-limit",
        type=float,
        default=0.4,
        help="plane angle limit for the saturation fraction, rad (default: %(default)s)",
    )
    parser.add_argument(
        "--depth-offset",
        type=float,
        default=0.0,
        help="reference depth = cage depth + this offset, m (bags only; default: %(default)s)",
    )


def load_csv(path: str | Path) -> dict[str, Any]:
    """The columns of an ``auv sim`` CSV as numpy arrays (``topics`` is None)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    missing = [c for c in CSV_COLUMNS if c not in (data.dtype.names or ())]
    if missing:
        raise ValueError(
            f"{path}: CSV lacks the columns {missing} (needs {','.join(CSV_COLUMNS)})"
        )
    run = {c: np.atleast_1d(np.asarray(data[c], float)) for c in CSV_COLUMNS}
    run["topics"] = None
    return run


def load_bag(path: str | Path, depth_offset: float = 0.0) -> dict[str, Any]:
    """Vehicle state, reference and plane angle aligned on the /auv/odometry samples of a bag.

    Returns t (s from the first odometry stamp), q, theta, w, z, z_ref, delta
    (numpy arrays), ``topics``: {topic: bag receive times, s from the bag's first message}
    and ``header_stamps``: {topic: header stamps, s, sorted} of the stamped topics read
    (/auv/odometry, /cage/odometry).
    """
    odom: list[tuple[int, float, float, float, float]] = []
    commands_before: list[int] = []  # how many commands the bag holds before each odometry
    cage: list[tuple[int, float]] = []
    commands: list[float] = []
    topics: dict[str, list[int]] = {}
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn in reader.connections:
            topics.setdefault(conn.topic, [])
        for conn, stamp, raw in reader.messages():
            topics[conn.topic].append(stamp)
            if conn.topic not in (ODOMETRY, CAGE, PLANE):
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == ODOMETRY:
                hs = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                o = msg.pose.pose.orientation
                odom.append(
                    (
                        hs,
                        msg.twist.twist.angular.y,
                        2.0 * math.atan2(o.y, o.w),
                        msg.twist.twist.linear.z,
                        msg.pose.pose.position.z,
                    )
                )
                commands_before.append(len(commands))
            elif conn.topic == CAGE:
                hs = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                cage.append((hs, msg.pose.pose.position.z))
            else:
                commands.append(float(msg.data))
    if not odom:
        raise ValueError(f"{path}: no {ODOMETRY} messages in the bag")
    # times as int64 ns, made relative before any conversion to float (1.8e18 ns in a
    # float64 would keep only ~256 ns)
    stamps_ns = np.array([o[0] for o in odom], dtype=np.int64)
    order = first_of_each_stamp(stamps_ns)
    t0 = int(stamps_ns[order[0]])
    t = (stamps_ns[order] - t0) * 1e-9
    o = np.array([o[1:] for o in odom], dtype=float)[order]
    repeated = {ODOMETRY: len(odom) - len(order)}
    rx0 = min(min(s) for s in topics.values() if s)
    if cage:
        cage_ns = np.array([c[0] for c in cage], dtype=np.int64)
        keep = first_of_each_stamp(cage_ns)
        repeated[CAGE] = len(cage) - len(keep)
        c_t = (cage_ns[keep] - t0) * 1e-9
        z_ref = np.interp(t, c_t, np.array([c[1] for c in cage], dtype=float)[keep]) + depth_offset
    else:
        print(
            f"auv report: warning: no {CAGE} in the bag; depth error not computed", file=sys.stderr
        )
        z_ref = np.full(t.shape, np.nan)
    has_clock = bool(topics.get(CLOCK))
    lockstep = has_clock and abs(len(commands) - len(order)) <= LOCKSTEP_COUNT_SLACK
    if commands and has_clock and not lockstep:
        print(
            f"auv report: warning: {path}: {CLOCK} is recorded but {PLANE} holds {len(commands)} messages "
            f"for {len(order)} {ODOMETRY} steps (not one per step: lost messages, or not a lockstep "
            "run); δ paired in receive order",
            file=sys.stderr,
        )
    if commands:
        delta, alignment = plane_at_odometry(
            np.asarray(commands_before, dtype=np.int64)[order],
            np.asarray(commands, dtype=float),
            lockstep=lockstep,
        )
    else:
        print(f"auv report: warning: no {PLANE} in the bag", file=sys.stderr)
        delta, alignment = np.full(t.shape, np.nan), {"method": "none"}
    return {
        "t": t,
        "q": o[:, 0],
        "theta": o[:, 1],
        "w": o[:, 2],
        "z": o[:, 3],
        "z_ref": z_ref,
        "delta": delta,
        "topics": {
            name: (np.asarray(s, dtype=np.int64) - rx0) * 1e-9 for name, s in topics.items()
        },
        "header_stamps": {ODOMETRY: t, CAGE: c_t if cage else np.zeros(0)},
        "repeated_stamps": repeated,
        "plane_alignment": alignment,
    }


def plane_at_odometry(
    commands_before: np.ndarray, commands: np.ndarray, *, lockstep: bool
) -> tuple[np.ndarray, dict[str, Any]]:
    """δ held at each odometry sample (rad; NaN where no command is known).

    Parameters
    ----------
    commands_before : ndarray of int
        For each odometry sample (sorted by stamp, one per stamp): how many plane
        commands precede it in the bag.
    commands : ndarray
        The plane commands in bag order, rad (one publisher: its own order).
    lockstep : bool
        Exactly one command lies between two odometry steps (the lockstep plant waits
        for the answer to step k before it publishes k + 1).

    Returns
    -------
    delta, alignment
        ``alignment``: ``method`` (``receive_order`` or ``lockstep``) and, for lockstep,
        ``lag`` (the anchor: the most common k − commands_before[k]) and
        ``differs_from_receive_order`` (samples the receive order pairs with another command).
    """
    padded = np.concatenate(([np.nan], commands))
    received = padded[commands_before]  # the last command before each odometry, in bag order
    if not lockstep or commands_before.size == 0:
        return received, {"method": "receive_order"}
    step = np.arange(commands_before.size)
    lags, counts = np.unique(step - commands_before, return_counts=True)
    lag = int(lags[np.argmax(counts)])
    index = step - lag  # into padded: command k - 1 - lag answers step k - 1 - lag
    valid = (index >= 0) & (index < padded.size)
    delta = np.full(step.shape, np.nan)
    delta[valid] = padded[index[valid]]
    differs = int(np.count_nonzero(step - commands_before != lag))  # paired off the anchor
    return delta, {"method": "lockstep", "lag": lag, "differs_from_receive_order": differs}


def first_of_each_stamp(stamps_ns: np.ndarray) -> np.ndarray:
    """Indices that sort ``stamps_ns`` (int64 ns), keeping only the first message of each stamp.

    A stamp received twice is the same sample again: the lockstep plant re-sends an
    unanswered odometry after ``resend_period`` (a slow step), and a recorder logs both.
    Both copies would give the time series a zero interval (a NaN in de/dt).
    """
    order = np.argsort(stamps_ns, kind="stable")
    sorted_ns = stamps_ns[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = sorted_ns[1:] != sorted_ns[:-1]
    return order[first]


def load_run(source: str | Path, depth_offset: float = 0.0) -> dict[str, Any]:
    """A bag directory (or its .mcap / .db3 file's directory) or a CSV file."""
    src = Path(source)
    if src.is_dir():
        return load_bag(src, depth_offset)
    if src.suffix in (".mcap", ".db3") and (src.parent / "metadata.yaml").exists():
        return load_bag(src.parent, depth_offset)
    if src.is_file():
        return load_csv(src)
    raise ValueError(f"{source}: no such bag directory or CSV file")


def make_report(
    source: str | Path,
    out: str | Path,
    *,
    settle: float = 30.0,
    plane_limit: float = 0.4,
    depth_offset: float = 0.0,
) -> dict[str, Any]:
    """Write the figures and summary.json of a run into ``out``; return the summary."""
    run = load_run(source, depth_offset)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = run_summary(
        run["t"],
        run["z"],
        run["z_ref"],
        run["delta"],
        settle=settle,
        plane_limit=plane_limit,
        topics=run["topics"],
    )
    summary = {"source": str(source), "depth_offset_m": depth_offset, **summary}
    for topic, stamps in (run.get("header_stamps") or {}).items():
        if topic in summary.get("topics", {}) and len(stamps) >= 2:
            # receive times bunch up when the recorder lags (a lockstep run): the stamps say
            # whether the publisher skipped a step
            summary["topics"][topic]["stamp_max_gap_s"] = float(np.max(np.diff(np.sort(stamps))))
    for topic, count in (run.get("repeated_stamps") or {}).items():
        if topic in summary.get("topics", {}):
            summary["topics"][topic]["repeated_stamps"] = int(count)  # left out of the time series
    if run.get("plane_alignment") is not None:
        summary["plane_alignment"] = run["plane_alignment"]
    error = run["z"] - run["z_ref"]
    title = Path(source).name
    files = {
        "paper_stack": figures.plot_paper_stack(
            run["t"],
            run["q"],
            run["theta"],
            run["w"],
            run["z"],
            run["z_ref"],
            run["delta"],
            out / "paper_stack.png",
            title=title,
            plane_limit=plane_limit,
        ),
        "phase": figures.plot_phase(
            run["t"], error, out / "phase.png", title=f"{title}: e vs de/dt"
        ),
        "tracking_error": figures.plot_error(
            run["t"],
            error,
            out / "tracking_error.png",
            settle=settle,
            title=f"{title}: depth error",
        ),
    }
    summary["figures"] = {k: str(v) for k, v in files.items()}
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    if summary["samples_after_settle"] == 0:
        print(
            f"auv report: warning: the run ({summary['duration_s']:.1f} s) is not longer than the "
            f"settling window ({settle:g} s); use --settle",
            file=sys.stderr,
        )
    return summary


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def format_table(summary: dict[str, Any]) -> str:
    """The printed table of a summary."""

    def f(v: Any, fmt: str) -> str:
        return (
            "n/a"
            if v is None or (isinstance(v, float) and not math.isfinite(v))
            else format(v, fmt)
        )

    s = summary
    rows = [
        (f"RMS depth error after {s['settle_s']:g} s [m]", f(s["rms_depth_error_m"], ".4f")),
        (f"peak |depth error| after {s['settle_s']:g} s [m]", f(s["peak_depth_error_m"], ".4f")),
        ("plane RMS [deg]", f(s["plane_rms_rad"] * 180 / math.pi, ".3f")),
        (
            f"time saturated (|δ| ≥ 0.999·{s['plane_limit_rad']:g} rad) [%]",
            f(
                s["saturation_fraction"] * 100
                if s["saturation_fraction"] == s["saturation_fraction"]
                else float("nan"),
                ".1f",
            ),
        ),
        (
            "plane-rate RMS (chattering) [deg/s]",
            f(s["plane_rate_rms_rad_s"] * 180 / math.pi, ".3f"),
        ),
        ("duration [s] / samples", f"{s['duration_s']:.2f} / {s['samples']}"),
    ]
    width = max(len(r[0]) for r in rows)
    lines = [f"{name:<{width}}  {value}" for name, value in rows]
    if s.get("topics"):
        lines.append("")
        tw = max(len(t) for t in s["topics"])
        lines.append(
            f"{'topic':<{tw}}  {'count':>7}  {'rate [Hz]':>9}  {'max gap [s]':>11}  "
            f"{'max stamp gap [s]':>17}"
        )
        for name, st in sorted(s["topics"].items()):
            lines.append(
                f"{name:<{tw}}  {st['count']:>7}  {f(st['rate_hz'], '9.2f'):>9}  "
                f"{f(st['max_gap_s'], '11.4f'):>11}  {f(st.get('stamp_max_gap_s'), '17.4f'):>17}"
            )
        alignment = s.get("plane_alignment") or {}
        if alignment.get("method") == "lockstep":
            lines.append(
                f"{PLANE}: paired one command per odometry step (lockstep); the receive order "
                f"would have paired {alignment['differs_from_receive_order']} sample(s) differently"
            )
        for name, st in sorted(s["topics"].items()):
            if st.get("repeated_stamps"):
                lines.append(
                    f"{name}: {st['repeated_stamps']} message(s) with a stamp already seen "
                    "(a re-send), left out of the figures and metrics"
                )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Write the report and print the table."""
    try:
        summary = make_report(
            args.source,
            args.output,
            settle=args.settle,
            plane_limit=args.plane_limit,
            depth_offset=args.depth_offset,
        )
    except (ValueError, OSError) as exc:
        print(f"auv report: error: {exc}", file=sys.stderr)
        return 1
    print(f"Report of {args.source} (depth metrics after a settling window of {args.settle:g} s)")
    print(format_table(summary))
    print(f"Figures and summary.json in {args.output}")
    return 0
