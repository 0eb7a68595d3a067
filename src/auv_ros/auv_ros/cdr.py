"""Serialized messages both ways: subscriptions decoded by ``rosbags``, templates to publish.

rclpy converts every received message from C to Python by calling the generated
constructors of the message and of each nested field; for a ``nav_msgs/Odometry`` that is
the largest single cost of the autopilot's callback.  ``rosbags`` (already the project's
rosbag2 library) decodes the same CDR bytes into plain dataclasses several times faster, with
the same field names (``header.stamp.sec``, ``pose.pose.position.z``, ``child_frame_id``,
the covariances as float64 arrays), so a callback written for the rclpy message reads the
decoded one unchanged.  Nothing changes on the wire: the subscription is the same topic,
type and QoS, only taken ``raw=True``.  The costs are in docs/interfaces.md ("Time").

The other way, rclpy converts every published message from Python to C field by field.
:class:`CdrTemplate` serializes a node's message once (rclpy's own serialization) and then
only rewrites the few numbers that change from step to step at their byte offsets, and the
publisher sends the bytes (``Publisher.publish(bytes)``, rcl's serialized publish): same
topic, type and CDR on the wire, half the cost for an Odometry.
"""

from __future__ import annotations

import copy
import struct
from collections.abc import Callable, Mapping
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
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


FORMATS = {"d": 8, "i": 4, "I": 4}
"""struct codes a :class:`CdrTemplate` field may have (float64, int32, uint32) and their sizes."""


def field_offset(first: bytes, second: bytes, fills: tuple[int, int], size: int) -> int | None:
    """The one offset where ``first`` holds ``size`` bytes of ``fills[0]`` and ``second`` of
    ``fills[1]``; None if there is none or more than one, or the lengths differ.

    Other bytes may differ too: Fast CDR skips the alignment padding without writing it, so
    the padding of two serializations of one layout is whatever the buffer held before.
    """
    if len(first) != len(second):
        return None
    first_pattern, second_pattern = bytes([fills[0]]) * size, bytes([fills[1]]) * size
    hits = []
    start = first.find(first_pattern)
    while start >= 0:
        if second[start : start + size] == second_pattern:
            hits.append(start)
        start = first.find(first_pattern, start + 1)
    return hits[0] if len(hits) == 1 else None


def _set_path(message: Any, path: str, value: Any) -> None:
    *parents, name = path.split(".")
    for parent in parents:
        message = getattr(message, parent)
    setattr(message, name, value)


class CdrTemplate:
    """A message serialized once, of which only the named numeric fields change per publish.

    Parameters
    ----------
    message : rclpy message
        The fixed part (frame ids and every field not named); copied, not kept.
    fields : mapping of str to str
        Dotted field path (``"pose.pose.position.z"``) → struct code, ``"d"`` (float64),
        ``"i"`` (int32) or ``"I"`` (uint32), in the order :meth:`pack` takes the values.

    Raises
    ------
    ValueError
        If a code is not one of :data:`FORMATS`, or a field's bytes are not found at one
        place of the serialized message (a path that does not name a numeric field).

    Notes
    -----
    Each field's byte offset is found from the serialization itself: the message is
    serialized with the field set to two values whose bytes all differ (0x11… and
    0x22…), and the offset is the one place where the one serialization has the first
    pattern and the other the second (:func:`field_offset`).  The layout is fixed
    once the strings are (CDR aligns each number to its size), which is why the strings
    belong to the fixed part.
    """

    def __init__(self, message: Any, fields: Mapping[str, str]) -> None:
        base = copy.deepcopy(message)
        self._offsets: list[int] = []
        codes = ""
        for path, code in fields.items():
            if code not in FORMATS:
                raise ValueError(
                    f"CdrTemplate field {path!r}: struct code {code!r} not in {sorted(FORMATS)}"
                )
            size = FORMATS[code]
            problem = f"CdrTemplate field {path!r} of {type(message).__name__}: not a {size}-byte "
            probes = []
            for fill in (0x11, 0x22):
                (value,) = struct.unpack("<" + code, bytes([fill]) * size)
                probe = copy.deepcopy(base)
                try:
                    _set_path(probe, path, value)
                    probes.append(serialize_message(probe))
                except (AttributeError, TypeError, ValueError, AssertionError) as exc:
                    raise ValueError(f"{problem}number field ({exc})") from None
            offset = field_offset(probes[0], probes[1], (0x11, 0x22), size)
            if offset is None:
                raise ValueError(f"{problem}number at one offset of the serialized message")
            self._offsets.append(offset)
            codes += code
        self._buffer = bytearray(serialize_message(base))
        # one pack per field (the offsets are not contiguous): a struct per code
        self._packers = [struct.Struct("<" + code).pack_into for code in codes]
        self._fields = tuple(fields)

    @property
    def fields(self) -> tuple[str, ...]:
        """The field paths, in the order :meth:`pack` takes their values."""
        return self._fields

    def pack(self, *values: float | int) -> bytes:
        """The serialized message with the fields set to ``values`` (in :attr:`fields` order)."""
        buffer = self._buffer
        for pack_into, offset, value in zip(self._packers, self._offsets, values):
            pack_into(buffer, offset, value)
        return bytes(buffer)
