"""The Foxglove layout of the depth autopilot (config/foxglove_layout.json), built from the config.

No rclpy: plain data. The layout is in the format the Foxglove app imports and exports
("Import from file…" in its layout menu): ``configById`` (one config per panel, keyed
``Type!id``), ``userNodes`` (user scripts), and ``layout``, the tree of splits. Panel
configs are written through the ``foxglove.layouts`` config classes of foxglove-sdk, so
their keys are the app's.

Panels, top to bottom (left column) and right column:

* depth: vehicle ``/auv/odometry`` and cage ``/cage/odometry`` ``pose.pose.position.z``
  (m, down +) against their header stamps;
* depth error: vehicle depth − (cage depth + ``depth_offset``), m, of the same stamp,
  from the user script ``depth_error`` (a lockstep run stamps both exactly alike);
* plane angle: ``/auv/plane_angle_cmd`` ``data`` (rad) and its limits ±``plane_limit``
  (user script ``plane_limits``), y axis fixed a little beyond them; a gauge of the same;
* capture go/no-go: indicator on ``/depth_autopilot/capture_ready`` ``data``
  (``std_msgs/msg/Bool`` assumed: the autopilot does not publish it yet, the panel then
  says "no data");
* diagnostics: summary of ``/diagnostics`` and the autopilot's status in detail.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove.layouts as fl
import yaml

from auv_dynamics.model import load_vehicle
from auv_ros.contract import (
    AUTOPILOT_NODE,
    CAGE_ODOMETRY_TOPIC,
    DIAGNOSTICS_TOPIC,
    ODOMETRY_TOPIC,
    PLANE_COMMAND_TOPIC,
)

CAPTURE_READY_TOPIC = f"/{AUTOPILOT_NODE}/capture_ready"
"""Capture go/no-go (std_msgs/msg/Bool assumed); not published yet."""
SCRIPT_PREFIX = "/foxglove_script"
"""Where the app publishes a user script's output (inside the app only)."""
DEPTH_ERROR_TOPIC = f"{SCRIPT_PREFIX}/depth_error"
PLANE_LIMITS_TOPIC = f"{SCRIPT_PREFIX}/plane_limits"
AXIS_MARGIN = 1.15
"""The plane plot's y axis spans ±(this × plane_limit): the limit lines stay inside the frame."""
GO, NO_GO, NO_DATA = "#2e7d32", "#c62828", "#757575"
"""Indicator colours: green, red, grey."""


@dataclass(frozen=True)
class LayoutSettings:
    """What the layout takes from the configuration.

    Attributes
    ----------
    plane_limit : float
        rad, the autopilot's command limit: the smaller of the vehicle file's and
        ``depth_autopilot.plane_limit``.
    depth_offset : float
        m, the autopilot tracks cage depth + this (``depth_autopilot.depth_offset``).
    """

    plane_limit: float
    depth_offset: float


def settings_from_config(config_dir: Path) -> LayoutSettings:
    """:class:`LayoutSettings` of ``config_dir`` (vehicle.yaml and depth_autopilot.yaml).

    ``depth_autopilot.vehicle_file`` empty means the directory's vehicle.yaml, as for the node.
    """
    params_file = config_dir / "depth_autopilot.yaml"
    params = yaml.safe_load(params_file.read_text())[AUTOPILOT_NODE]["ros__parameters"]
    vehicle_file = Path(params.get("vehicle_file") or config_dir / "vehicle.yaml")
    vehicle = load_vehicle(vehicle_file)
    plane_limit = min(float(params.get("plane_limit", vehicle.plane_limit)), vehicle.plane_limit)
    return LayoutSettings(
        plane_limit=plane_limit, depth_offset=float(params.get("depth_offset", 0.0))
    )


def depth_error_script(depth_offset: float) -> str:
    """TypeScript of the user script: vehicle depth − (cage depth + offset) per header stamp."""
    return f"""// Depth error (m): vehicle depth - (cage depth + depth_offset), at one stamp.
import {{ Input }} from "./types.ts";

export const inputs = ["{ODOMETRY_TOPIC}", "{CAGE_ODOMETRY_TOPIC}"];
export const output = "{DEPTH_ERROR_TOPIC}";

const DEPTH_OFFSET = {depth_offset!r}; // m, depth_autopilot.depth_offset
const KEEP = 1000; // unpaired samples kept per topic
const vehicle = new Map<string, number>();
const cage = new Map<string, number>();

type Output = {{
  header: {{ stamp: {{ sec: number; nanosec: number }}; frame_id: string }};
  error_m: number;
  vehicle_depth_m: number;
  reference_depth_m: number;
}};

export default function script(
  event: Input<"{ODOMETRY_TOPIC}"> | Input<"{CAGE_ODOMETRY_TOPIC}">,
): Output | undefined {{
  const stamp = event.message.header.stamp;
  const key = `${{stamp.sec}}.${{stamp.nanosec}}`;
  const mine = event.topic === "{ODOMETRY_TOPIC}" ? vehicle : cage;
  mine.set(key, event.message.pose.pose.position.z);
  if (mine.size > KEEP) mine.delete(mine.keys().next().value as string);
  const z = vehicle.get(key);
  const c = cage.get(key);
  if (z === undefined || c === undefined) return undefined;
  vehicle.delete(key);
  cage.delete(key);
  const reference = c + DEPTH_OFFSET;
  return {{
    header: {{ stamp, frame_id: event.message.header.frame_id }},
    error_m: z - reference,
    vehicle_depth_m: z,
    reference_depth_m: reference,
  }};
}}
"""


def plane_limits_script(plane_limit: float) -> str:
    """TypeScript of the user script: the plane command with its limits ±plane_limit (rad)."""
    return f"""// Plane angle command (rad) and its limits +-depth_autopilot.plane_limit.
import {{ Input }} from "./types.ts";

export const inputs = ["{PLANE_COMMAND_TOPIC}"];
export const output = "{PLANE_LIMITS_TOPIC}";

const PLANE_LIMIT = {plane_limit!r}; // rad

type Output = {{ delta_rad: number; upper_rad: number; lower_rad: number; saturated: boolean }};

export default function script(event: Input<"{PLANE_COMMAND_TOPIC}">): Output {{
  const delta = event.message.data;
  return {{
    delta_rad: delta,
    upper_rad: PLANE_LIMIT,
    lower_rad: -PLANE_LIMIT,
    saturated: Math.abs(delta) >= PLANE_LIMIT - 1e-9,
  }};
}}
"""


def _config(model: Any, title: str) -> dict[str, Any]:
    """A panel config as the app stores it: the SDK config's JSON and the panel's title."""
    return {**json.loads(model.to_json()), "title": title}


def _split(direction: str, first: Any, second: Any, percentage: float) -> dict[str, Any]:
    return {
        "direction": direction,
        "first": first,
        "second": second,
        "splitPercentage": percentage,
    }


def _column(items: list[tuple[str, float]]) -> Any:
    """Panels stacked top to bottom with the given weights (a tree of column splits)."""
    if len(items) == 1:
        return items[0][0]
    (first, weight), rest = items[0], items[1:]
    total = weight + sum(w for _, w in rest)
    return _split("column", first, _column(rest), round(100.0 * weight / total, 3))


def _series(value: str, label: str, color: str, timestamp: str = "headerStamp") -> fl.PlotSeries:
    return fl.PlotSeries(
        value=value, label=label, enabled=True, timestamp_method=timestamp, color=color
    )


def build_layout(settings: LayoutSettings) -> dict[str, Any]:
    """The layout (a JSON-ready dict) for ``settings``; the module docstring lists its panels."""
    limit = settings.plane_limit
    plot = {
        "show_legend": True,
        "legend_display": "floating",
        "show_plot_values_in_legend": True,
        "is_synced": True,
        "x_axis_val": "timestamp",
    }
    depth = "pose.pose.position.z"
    # Float64 has no header: the plane series use the receive time
    plane = [
        _series(
            f"{PLANE_LIMITS_TOPIC}.delta_rad", "plane command δ (rad)", "#2e7d32", "receiveTime"
        ),
        _series(
            f"{PLANE_LIMITS_TOPIC}.upper_rad", f"+limit {limit:g} rad", "#c62828", "receiveTime"
        ),
        _series(
            f"{PLANE_LIMITS_TOPIC}.lower_rad", f"−limit {limit:g} rad", "#c62828", "receiveTime"
        ),
    ]
    capture = [
        fl.IndicatorRule(operator="=", raw_value="true", color=GO, label="capture: GO"),
        fl.IndicatorRule(operator="=", raw_value="false", color=NO_GO, label="capture: NO-GO"),
    ]
    panels = {
        "Plot!depth": _config(
            fl.PlotConfig(
                paths=[
                    _series(f"{ODOMETRY_TOPIC}.{depth}", "vehicle depth (m, down +)", "#1565c0"),
                    _series(f"{CAGE_ODOMETRY_TOPIC}.{depth}", "cage depth (m, down +)", "#ef6c00"),
                ],
                y_axis_label="depth (m, down +)",
                **plot,
            ),
            "Depth: vehicle and cage",
        ),
        "Plot!deptherror": _config(
            fl.PlotConfig(
                paths=[
                    _series(
                        f"{DEPTH_ERROR_TOPIC}.error_m", "vehicle − (cage + offset) (m)", "#6a1b9a"
                    )
                ],
                y_axis_label="depth error (m)",
                **plot,
            ),
            "Depth error",
        ),
        "Plot!plane": _config(
            fl.PlotConfig(
                paths=plane,
                min_y_value=-AXIS_MARGIN * limit,
                max_y_value=AXIS_MARGIN * limit,
                y_axis_label="plane angle (rad)",
                **plot,
            ),
            "Plane angle and its limits",
        ),
        "Indicator!capture": _config(
            fl.IndicatorConfig(
                path=f"{CAPTURE_READY_TOPIC}.data",
                style="background",
                rules=capture,
                fallback_color=NO_DATA,
                fallback_label=f"capture: no data ({CAPTURE_READY_TOPIC} not published)",
            ),
            "Capture go/no-go",
        ),
        "Gauge!plane": _config(
            fl.GaugeConfig(
                path=f"{PLANE_COMMAND_TOPIC}.data",
                min_value=-limit,
                max_value=limit,
                color_map="red-yellow-green",
                color_mode="colormap",
                reverse=False,
            ),
            "Plane angle (rad)",
        ),
        "DiagnosticSummary!all": _config(
            fl.DiagnosticsSummaryConfig(
                topic_to_render=DIAGNOSTICS_TOPIC, sort_by_level=True, min_level=0
            ),
            "Diagnostics",
        ),
        "DiagnosticStatusPanel!autopilot": _config(
            fl.DiagnosticsDetailConfig(
                topic_to_render=DIAGNOSTICS_TOPIC,
                selected_hardware_id="auv",
                selected_name=AUTOPILOT_NODE,
                numeric_precision=4,
            ),
            f"{AUTOPILOT_NODE} status",
        ),
    }
    left = _column([("Plot!depth", 2.0), ("Plot!deptherror", 1.0), ("Plot!plane", 1.5)])
    right = _column(
        [
            ("Indicator!capture", 0.6),
            ("Gauge!plane", 1.2),
            ("DiagnosticSummary!all", 1.5),
            ("DiagnosticStatusPanel!autopilot", 1.5),
        ]
    )
    scripts = {
        "depth_error": depth_error_script(settings.depth_offset),
        "plane_limits": plane_limits_script(limit),
    }
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {name: {"name": name, "sourceCode": code} for name, code in scripts.items()},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0},
        "layout": _split("row", left, right, 62.0),
    }


def layout_json(settings: LayoutSettings) -> str:
    """The layout file's text (sorted keys, 2-space indent, final newline)."""
    return json.dumps(build_layout(settings), indent=2, sort_keys=True, ensure_ascii=False) + "\n"
