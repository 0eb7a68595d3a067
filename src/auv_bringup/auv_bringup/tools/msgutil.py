"""Message helpers shared by the tools: type import, YAML / CSV conversion, field access, QoS.

``rosidl_runtime_py`` is not installed with the PyPI wheels, so the conversion that
``ros2 topic echo`` does with ``message_to_yaml`` / ``message_to_csv`` is re-done
here, walking a message with ``get_fields_and_field_types()`` and ``SLOT_TYPES``.
Two deliberate differences from rosidl_runtime_py: ``byte`` / ``bytes`` values are
printed as integers (ros2 prints them as characters), and tuples are lists.

No rclpy import at module level: message packages are imported on demand.
"""

from __future__ import annotations

import array
import importlib
import sys
from typing import Any

import yaml
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

DEFAULT_TRUNCATE_LENGTH = 128


class MessageTypeError(ValueError):
    """A message type string is malformed or its Python module cannot be imported."""


def split_type(type_string: str) -> tuple[str, str, str]:
    """``'nav_msgs/msg/Odometry'`` (or ``'nav_msgs/Odometry'``) → ``('nav_msgs', 'msg', 'Odometry')``."""
    parts = type_string.strip().split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise MessageTypeError(f"message type {type_string!r} is not of the form 'pkg/msg/Type'")
    return parts[0], parts[1], parts[2]


def get_message_class(type_string: str) -> type:
    """The Python class of a ROS message (or service) type, found by import.

    Raises
    ------
    MessageTypeError
        If the string is malformed, or the package / type cannot be imported.
    """
    package, kind, name = split_type(type_string)
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError as exc:
        raise MessageTypeError(
            f"message type '{package}/{kind}/{name}' cannot be imported: "
            f"no Python module '{package}.{kind}' ({exc})"
        ) from exc
    try:
        return getattr(module, name)
    except AttributeError:
        raise MessageTypeError(
            f"message type '{package}/{kind}/{name}' cannot be imported: "
            f"module '{package}.{kind}' has no type {name!r}"
        ) from None


def type_string_of(msg_class: type) -> str:
    """``nav_msgs.msg.Odometry`` class → ``'nav_msgs/msg/Odometry'``."""
    module = msg_class.__module__.split(".")
    return f"{module[0]}/{module[1]}/{msg_class.__name__}"


def is_message(value: Any) -> bool:
    """True for a ROS message instance (it has the generated field table)."""
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "SLOT_TYPES")


def _truncated(seq: list, truncate_length: int | None) -> tuple[list, bool]:
    if truncate_length is not None and len(seq) > truncate_length:
        return seq[:truncate_length], True
    return seq, False


def to_plain(value: Any, truncate_length: int | None = None) -> Any:
    """A message or field value as plain Python: dicts (field order kept), lists, scalars.

    Bytes become integers (``b'\\x05'`` → 5, longer ``bytes`` → a list of ints);
    ``array.array`` and numpy arrays become lists of Python numbers.
    """
    if is_message(value):
        return {
            name: to_plain(getattr(value, name), truncate_length)
            for name in value.get_fields_and_field_types()
        }
    if isinstance(value, (bytes, bytearray)):
        if len(value) == 1:
            return value[0]
        items, cut = _truncated(list(value), truncate_length)
        return items + (["..."] if cut else [])
    if isinstance(value, str):
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, bool):
        return value
    if isinstance(value, (list, tuple, array.array)) or _is_ndarray(value):
        items = value.tolist() if hasattr(value, "tolist") else list(value)
        items, cut = _truncated(items, truncate_length)
        return [to_plain(v, truncate_length) for v in items] + (["..."] if cut else [])
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return value.item()
    return value


def _is_ndarray(value: Any) -> bool:
    module = type(value).__module__
    return module.startswith("numpy") and hasattr(value, "tolist") and hasattr(value, "shape")


def to_yaml(value: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH) -> str:
    """YAML text of a message (or field) the way ``ros2 topic echo`` prints it (without ``---``)."""
    plain = to_plain(value, truncate_length)
    if not isinstance(plain, (dict, list)):
        return _scalar_text(plain) + "\n"
    return yaml.dump(
        plain, allow_unicode=True, width=sys.maxsize, default_flow_style=False, sort_keys=False
    )


def _scalar_text(value: Any) -> str:
    """A primitive field on its own line, as ros2 prints ``--field`` values (``repr`` of floats)."""
    if isinstance(value, str):
        return value
    return str(value)


def to_csv(value: Any, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH) -> str:
    """Comma-separated flattened values of a message, like ``ros2 topic echo --csv``."""
    return ",".join(_csv_items(to_plain(value, truncate_length)))


def _csv_items(plain: Any) -> list[str]:
    if isinstance(plain, dict):
        out: list[str] = []
        for v in plain.values():
            out.extend(_csv_items(v))
        return out
    if isinstance(plain, list):
        out = []
        for v in plain:
            out.extend(_csv_items(v))
        return out
    return [str(plain)]


def get_field(msg: Any, path: str) -> Any:
    """``get_field(odom, 'pose.pose.position.z')``; list indices allowed (``'status.0.level'``).

    Raises
    ------
    ValueError
        If a path element does not exist, naming the message type's fields.
    """
    value = msg
    for part in [p for p in path.split(".") if p]:
        if is_message(value):
            if part not in value.get_fields_and_field_types():
                fields = ", ".join(value.get_fields_and_field_types())
                raise ValueError(
                    f"invalid field '{path}': {type(value).__name__} has no field "
                    f"{part!r} (fields: {fields})"
                )
            value = getattr(value, part)
        elif part.lstrip("-").isdigit() and hasattr(value, "__getitem__"):
            try:
                value = value[int(part)]
            except IndexError:
                raise ValueError(f"invalid field '{path}': index {part} out of range") from None
        else:
            raise ValueError(
                f"invalid field '{path}': {part!r} is not a field of a primitive value"
            )
    return value


def walk_fields(msg_class: type, prefix: str = "") -> list[tuple[str, str]]:
    """All (dotted name, type) leaves of a message type, e.g. ``('pose.pose.position.z', 'double')``."""
    out: list[tuple[str, str]] = []
    for name, typ in msg_class.get_fields_and_field_types().items():
        full = f"{prefix}{name}"
        if "/" in typ and "[" not in typ and "sequence" not in typ:
            pkg, _, tname = typ.partition("/")
            out.extend(walk_fields(get_message_class(f"{pkg}/msg/{tname}"), full + "."))
        else:
            out.append((full, typ))
    return out


# ---------------------------------------------------------------- QoS -----
def qos_to_rosbags(profile: Any) -> Any:
    """An rclpy ``QoSProfile`` (e.g. a publisher's from discovery) as a ``rosbags.interfaces.Qos``."""

    def duration(d: Any) -> Any:
        ns = int(d.nanoseconds)
        if ns >= 2**63 - 1 or ns < 0:  # rmw "infinite"
            return QosTime(0x7FFFFFFF, 0xFFFFFFFF)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    def enum(cls: Any, policy: Any) -> Any:
        name = policy.name.upper()
        return cls[name] if name in cls.__members__ else cls.UNKNOWN

    return Qos(
        history=enum(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability),
        durability=enum(QosDurability, profile.durability),
        deadline=duration(profile.deadline),
        lifespan=duration(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness),
        liveliness_lease_duration=duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def matching_subscription_qos(publisher_profiles: list[Any], depth: int = 10) -> Any:
    """A subscription QoS that connects to every given publisher (rclpy ``QoSProfile``).

    Reliable only if every publisher is reliable (a reliable reader never matches a
    best-effort writer); transient-local only if every publisher is.
    """
    reliable = bool(publisher_profiles) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in publisher_profiles
    )
    transient = bool(publisher_profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )
