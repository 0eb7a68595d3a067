"""Where one lockstep step goes: the loop's critical path, segment by segment.

``run.trace_critical_path`` runs ``auv launch --sim-time`` with ``AUV_TRACE_FILE`` set, so
the plant and the autopilot record their trace points (:mod:`auv_ros.trace`, steady clock, comparable across
processes), and pairs each point with the latest point before it on the path::

    plant.command_in → plant.odometry_out → plant.odometry_sent
                       plant.odometry_out → autopilot.odometry_in → autopilot.law_in
    → autopilot.law_out → autopilot.command_sent → plant.command_in (next step)

The segments' medians add up to about the median step (they are medians, not means).
Tracing costs about 1 µs per point.

Messages per step: every message a node sends on a per-step path marks a point
(``publish:<topic>`` from :func:`auv_ros.publishing.send`; the plant's odometry and the
autopilot's command by their own points, :data:`MESSAGE_POINTS`), counted over the
same window and divided by the steps in it.
"""

from __future__ import annotations

import glob
import json
from pathlib import Path

import numpy as np

SEGMENTS = (
    ("plant: command in → odometry publish call", "plant.command_in", "plant.odometry_out"),
    ("plant: odometry publish call", "plant.odometry_out", "plant.odometry_sent"),
    ("odometry: publish call → autopilot callback", "plant.odometry_out", "autopilot.odometry_in"),
    ("autopilot: callback → law", "autopilot.odometry_in", "autopilot.law_in"),
    ("autopilot: law (DepthAutopilot.compute)", "autopilot.law_in", "autopilot.law_out"),
    (
        "autopilot: law → command publish call returned",
        "autopilot.law_out",
        "autopilot.command_sent",
    ),
    (
        "command: publish call returned → plant callback",
        "autopilot.command_sent",
        "plant.command_in",
    ),
)
"""(label, from point, to point) of each segment of the path."""
ON_PATH = (0, 2, 3, 4, 5, 6)
"""Indices of :data:`SEGMENTS` that follow each other along the loop (their sum is one step)."""
PUBLISH_POINT = "publish:"
"""Prefix of the points :func:`auv_ros.publishing.send` marks (then the topic)."""
MESSAGE_POINTS = {
    "plant.odometry_sent": "/auv/odometry",
    "autopilot.command_sent": "/auv/plane_angle_cmd",
}
"""Points that stand for one message sent, other than ``publish:<topic>``."""


def analyze(events: list[tuple[str, int]], trim: float = 0.1) -> dict:
    """Median / mean / p90 (µs) of every segment and of the step, from merged trace points.

    ``events``: (name, ns) from all processes; the first and last ``trim`` of the
    time-ordered points are left out (start-up and end).
    """
    events = sorted(events, key=lambda e: e[1])
    cut = int(len(events) * trim)
    events = events[cut : len(events) - cut] if cut else events
    last: dict[str, int] = {}
    durations: dict[str, list[int]] = {label: [] for label, _, _ in SEGMENTS}
    steps: list[int] = []
    messages: dict[str, int] = {}
    for name, t in events:
        topic = MESSAGE_POINTS.get(name) or (
            name[len(PUBLISH_POINT) :] if name.startswith(PUBLISH_POINT) else None
        )
        if topic is not None:
            messages[topic] = messages.get(topic, 0) + 1
        for label, start, end in SEGMENTS:
            if name == end and start in last:
                durations[label].append(t - last[start])
        if name == "plant.command_in" and name in last:
            steps.append(t - last[name])
        last[name] = t

    def stats(values: list[int]) -> dict:
        if not values:
            return {"median_us": None, "mean_us": None, "p90_us": None, "count": 0}
        v = np.asarray(values, float) * 1e-3
        return {
            "median_us": float(np.median(v)),
            "mean_us": float(v.mean()),
            "p90_us": float(np.percentile(v, 90)),
            "count": int(v.size),
        }

    segments = {label: stats(durations[label]) for label, _, _ in SEGMENTS}
    path = [segments[SEGMENTS[i][0]]["median_us"] for i in ON_PATH]
    per_step = {topic: n / len(steps) for topic, n in sorted(messages.items())} if steps else {}
    return {
        "segments": segments,
        "step": stats(steps),
        "messages_per_step": float(sum(per_step.values())) if steps else None,
        "messages_per_step_by_topic": per_step,
        "path_median_sum_us": float(sum(path)) if all(p is not None for p in path) else None,
    }


def read_traces(prefix: str) -> tuple[list[tuple[str, int]], int]:
    """The trace points of every ``PREFIX.<pid>.json`` the nodes wrote, merged, and the file count."""
    files = glob.glob(prefix + ".*.json")
    events: list[tuple[str, int]] = []
    for name in files:
        events += [(n, int(t)) for n, t in json.loads(Path(name).read_text())]
    return events, len(files)
