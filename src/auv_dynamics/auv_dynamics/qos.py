"""QoS of every topic of the graph, decided in one place (see README "Topic contract").

All our publishers are RELIABLE, KEEP_LAST, VOLATILE, so both reliable and
best-effort readers connect (a best-effort writer would never reach a reliable
reader).  Depth 10 on the loop topics keeps a short burst while never
accumulating latency; the lockstep sim never has more than one message in flight.
"""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
"""/auv/odometry, /auv/plane_angle_cmd, /cage/odometry, /cage/accel, ~/state_estimate."""

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
"""For subscribing to a vehicle driver that publishes best-effort (sensor-data style)."""

DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
"""/diagnostics, as diagnostic_updater publishes it."""

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""/clock from the plant (rclpy's time source reads it best-effort, depth 1)."""


def subscription_qos(reliability: str) -> QoSProfile:
    """Loop-topic QoS for a subscriber: ``"reliable"`` or ``"best_effort"``."""
    if reliability == "reliable":
        return LOOP_QOS
    if reliability == "best_effort":
        return SENSOR_QOS
    raise ValueError(f"reliability must be 'reliable' or 'best_effort', got {reliability!r}")
