"""The topic contract between the plant (or a vehicle driver), the autopilot and the cage.

Plain data, no rclpy import: topic names, message type strings and frame ids that
docs/interfaces.md documents as the interface a vehicle team codes against.
"""

from __future__ import annotations

ODOMETRY_TOPIC = "/auv/odometry"
"""nav_msgs/msg/Odometry, plant/driver → autopilot: the vehicle's state."""
PLANE_COMMAND_TOPIC = "/auv/plane_angle_cmd"
"""std_msgs/msg/Float64, autopilot → plant/driver: commanded plane angle δ, rad."""
PLANE_HOLD_TOPIC = "/auv/plane_angle_hold"
"""builtin_interfaces/msg/Time, autopilot → lockstep plant (sim time only): the step of this stamp
is answered without a command (the autopilot is not active); the plant steps on with the plane held."""
CAGE_ODOMETRY_TOPIC = "/cage/odometry"
"""nav_msgs/msg/Odometry, cage → autopilot: cage depth (m, down) and heave rate (m/s)."""
CAGE_ACCEL_TOPIC = "/cage/accel"
"""geometry_msgs/msg/AccelStamped, cage → anyone: the cage's heave acceleration (optional)."""
DIAGNOSTICS_TOPIC = "/diagnostics"
"""diagnostic_msgs/msg/DiagnosticArray, every node."""
CLOCK_TOPIC = "/clock"
"""rosgraph_msgs/msg/Clock, plant in sim-time mode."""
STATE_ESTIMATE_SUFFIX = "state_estimate"
"""``~/state_estimate`` of the autopilot: nav_msgs/msg/Odometry of the estimated state."""
CAPTURE_READY_SUFFIX = "capture_ready"
"""``~/capture_ready`` of the autopilot: std_msgs/msg/Bool, the capture go/no-go (latched)."""
CAPTURE_READY_TOPIC = f"/depth_autopilot/{CAPTURE_READY_SUFFIX}"
CAPTURE_REPEAT_PERIOD = 1.0
"""s: ``~/capture_ready`` is published on change and repeated at this period (node clock)."""

TOPIC_TYPES: dict[str, str] = {
    ODOMETRY_TOPIC: "nav_msgs/msg/Odometry",
    PLANE_COMMAND_TOPIC: "std_msgs/msg/Float64",
    CAGE_ODOMETRY_TOPIC: "nav_msgs/msg/Odometry",
    CAGE_ACCEL_TOPIC: "geometry_msgs/msg/AccelStamped",
    DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
}

WORLD_FRAME_NED = "odom_ned"
"""Earth-fixed frame, x north, y east, z down."""
BODY_FRAME_FRD = "base_link_frd"
"""Body frame, x forward, y right, z down."""
CAGE_FRAME_FRD = "cage_frd"
"""The cage's body frame (child frame of /cage/odometry)."""

PLANT_NODE = "auv_plant"
AUTOPILOT_NODE = "depth_autopilot"
CAGE_NODE = "cage_target"
