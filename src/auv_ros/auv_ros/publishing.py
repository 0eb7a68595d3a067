"""Publishing helpers shared by the nodes: send a topic only while someone subscribes to it.

All the graph's publishers are VOLATILE (:mod:`auv_ros.qos`): a sample written while no
subscription matches reaches nobody, not even a subscriber that joins a moment later.
Skipping such a publish therefore changes nothing any reader sees, and saves building and
writing the message (``~/state_estimate``, ``/cage/accel`` and ``/diagnostics``: nobody
reads them in a plain run, a bag recorder or the Foxglove bridge does).  The count is taken
at every publish (``Publisher.get_subscription_count``: the readers matched now), so a
reader that joins mid-run gets every message from then on.

With tracing on (:mod:`auv_ros.trace`), each message sent marks ``publish:<topic>``: the
benchmark counts messages per step from these points (``benchmarks/critical_path.py``).
"""

from __future__ import annotations

from typing import Any

from rclpy.publisher import Publisher

from auv_ros import trace

PUBLISH_POINT = "publish:"
"""Prefix of the trace point each message sent through :func:`send` marks (then the topic)."""


def is_heard(publisher: Publisher) -> bool:
    """True if at least one subscription matches ``publisher`` now (worth building a message)."""
    return publisher.get_subscription_count() > 0


def send(publisher: Publisher, message: Any) -> None:
    """``publisher.publish(message)``, marked ``publish:<topic>`` when tracing."""
    publisher.publish(message)
    if trace.ENABLED:
        trace.mark(PUBLISH_POINT + publisher.topic_name)


def send_if_heard(publisher: Publisher, message: Any) -> bool:
    """Publish ``message`` only if a subscription matches now; True if it was sent."""
    if publisher.get_subscription_count() == 0:
        return False
    send(publisher, message)
    return True
