"""Subscriptions that take the serialized message and decode it with ``rosbags`` (rclpy only here).

rclpy converts every received message from C to Python by calling the generated
constructors of the message and of each nested field: for a ``nav_msgs/Odometry`` that is
~50 µs per message (``rclpy.serialization.deserialize_message``; ~38 µs measured inside a
take), the largest single cost of the autopilot's callback.  ``rosbags`` (already the
project's rosbag2 library) decodes the same CDR bytes into plain dataclasses in ~9 µs, with
the same field names (``header.stamp.sec``, ``pose.pose.position.z``, ``child_frame_id``,
the covariances as float64 arrays), so a callback written for the rclpy message reads the
decoded one unchanged.  Nothing changes on the wire: the subscription is the same topic,
type and QoS, only taken ``raw=True``.  Measured on this machine (benchmarks/README.md
"Benchmarks"): Odometry 51.8 → 9.2 µs, Float64 2.7 → 0.8 µs per message.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rosbags.typesys import Stores, get_typestore

_TYPESTORE = None


def typestore():
    """The ``rosbags`` type store of ROS 2 Jazzy (built once per process)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def type_name(msg_type: type) -> str:
    """``package/msg/Name`` of a generated rclpy message class (``nav_msgs/msg/Odometry``)."""
    package = msg_type.__module__.split(".")[0]
    return f"{package}/msg/{msg_type.__name__}"


def decoder(msg_type: type) -> Callable[[bytes], Any]:
    """A function CDR bytes → decoded message (rosbags dataclass) of ``msg_type``.

    Raises
    ------
    ValueError
        If the type store does not know ``msg_type``.
    """
    store = typestore()
    name = type_name(msg_type)
    if name not in store.fielddefs:
        raise ValueError(f"{name}: not in the rosbags type store of ROS 2 Jazzy")
    deserialize = store.deserialize_cdr
    return lambda raw: deserialize(raw, name)


def create_decoded_subscription(
    node: Node,
    msg_type: type,
    topic: str,
    callback: Callable[[Any], None],
    qos: QoSProfile,
    on_error: Callable[[str], None],
) -> Subscription:
    """``node.create_subscription`` of ``msg_type`` on ``topic`` that hands ``callback`` the
    message decoded by :func:`decoder`.

    Bytes that do not decode (never seen from a typed DDS writer) are reported to
    ``on_error`` with the topic and the reason, not raised into the executor.  Once the
    node's context is shut down they are dropped silently: a take racing the shutdown can
    hand over an empty buffer, and reporting it (a diagnostics publication) would fail.
    """
    decode = decoder(msg_type)
    context = node.context

    def on_raw(raw: bytes) -> None:
        try:
            message = decode(raw)
        except Exception as exc:  # noqa: BLE001 - bad bytes must not stop the node
            if context.ok():
                on_error(f"{topic}: undecodable {type_name(msg_type)} ({len(raw)} bytes): {exc}")
            return
        callback(message)

    return node.create_subscription(msg_type, topic, on_raw, qos, raw=True)
