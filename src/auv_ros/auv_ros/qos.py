"""QoS of every topic of the graph, decided in one place (see docs/interfaces.md, "Topic contract").

All our publishers are RELIABLE, KEEP_LAST, VOLATILE, so both reliable and
best-effort readers connect (a best-effort writer would never reach a reliable
reader).  Publishers keep the last 1000 samples (:data:`PUBLISH_QOS`): a reliable
reader that stalls (a bag recorder flushing to disk while the lockstep graph runs at
~1000 steps/s) still gets every message, where a depth of 10 would drop part of the
recording.  The autopilot's own subscriptions keep 10 (:data:`LOOP_QOS`):
it never works through a backlog of stale states.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Subscriptions of the loop topics (/auv/odometry, /auv/plane_angle_cmd, /cage/odometry)."""

PUBLISH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Publishers of /auv/odometry, /auv/plane_angle_cmd, /cage/odometry, /cage/accel, ~/state_estimate."""

SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""For subscribing to a vehicle driver that publishes best-effort (sensor-data style)."""

DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/diagnostics, as diagnostic_updater publishes it."""

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""/clock from the plant (rclpy's time source reads it best-effort, depth 1)."""


LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""A latched state (``~/capture_ready``): a late subscriber gets the last value at once."""


def subscription_qos(reliability: str) -> QoSProfile:
    """Loop-topic QoS for a subscriber: ``"reliable"`` or ``"best_effort"``."""
    if reliability == "reliable":
        return LOOP_QOS
    if reliability == "best_effort":
        return SENSOR_QOS
    raise ValueError(f"reliability must be 'reliable' or 'best_effort', got {reliability!r}")
