"""Vehicle state ⇄ nav_msgs/Odometry fields, in NED/FRD or REP-103 ENU/FLU (no rclpy).

The plant publishes NED/FRD (``odom_ned`` / ``base_link_frd``).  A vehicle driver may
publish either convention; :func:`state_from_odometry` decides per message from the
frame ids and converts to the autopilot's [q, θ, w, z] (FRD rates, θ nose-up, z down):

=====================  ===========================  ==================================
convention             frame ids                    conversion
=====================  ===========================  ==================================
NED / FRD              ``*_ned`` and ``*_frd``      z = position.z, θ = pitch(quat),
                                                    w = linear.z, q = angular.y
ENU / FLU (REP-103)    any other pair, e.g. ``odom``  z = −position.z, θ = −pitch(quat)
                       / ``base_link``               (FLU pitch is nose-down positive),
                                                    w = −linear.z, q = −angular.y
unknown                empty ids, or a NED/FRD      rejected (ValueError)
                       suffix mixed with another
=====================  ===========================  ==================================

pitch(quat) is the ZYX-Euler pitch ``asin(2(w·y − z·x))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from auv_dynamics.states import N_STATES, State

NED = "ned_frd"
ENU = "enu_flu"
_NED_SUFFIXES = ("_ned", "_frd")
_ENU_SUFFIXES = ("_enu", "_flu")


@dataclass(frozen=True)
class OdometryFields:
    """The Odometry fields the contract uses (all SI, in the message's own convention)."""

    frame_id: str
    child_frame_id: str
    position_z: float
    orientation: tuple[float, float, float, float]  # x, y, z, w
    linear_x: float
    linear_z: float
    angular_y: float


def pitch_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a pure pitch θ (rad) about the body y axis."""
    half = 0.5 * theta
    return (0.0, math.sin(half), 0.0, math.cos(half))


def quaternion_pitch(x: float, y: float, z: float, w: float) -> float:
    """ZYX-Euler pitch (rad) of a unit quaternion; raises ValueError if it is not near unit."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise ValueError(f"orientation: not a unit quaternion (norm {norm:.6g})")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))


def convention_of(frame_id: str, child_frame_id: str) -> str:
    """:data:`NED` or :data:`ENU` from the frame ids; ValueError for an unknown convention."""
    if not frame_id or not child_frame_id:
        raise ValueError(
            f"header.frame_id/child_frame_id: empty frame id ({frame_id!r}, {child_frame_id!r})"
        )
    world_ned = frame_id.endswith("_ned")
    body_frd = child_frame_id.endswith("_frd")
    if world_ned and body_frd:
        return NED
    if world_ned or body_frd or frame_id.endswith("_frd") or child_frame_id.endswith("_ned"):
        raise ValueError(
            f"header.frame_id/child_frame_id: mixed conventions ({frame_id!r}, {child_frame_id!r})"
        )
    return ENU


def fields_from_state(
    state, forward_speed: float, frame_id: str = "odom_ned", child_frame_id: str = "base_link_frd"
) -> OdometryFields:
    """NED/FRD odometry fields of the state [q, θ, w, z] (what the plant publishes)."""
    return OdometryFields(
        frame_id,
        child_frame_id,
        float(state[State.Z]),
        pitch_quaternion(float(state[State.THETA])),
        float(forward_speed),
        float(state[State.W]),
        float(state[State.Q]),
    )


def state_from_fields(fields: OdometryFields) -> tuple[list[float], str]:
    """[q, θ, w, z] (FRD, nose-up, down) and the convention of one odometry message.

    Raises
    ------
    ValueError
        Naming the field: unknown convention, non-unit orientation, non-finite values.
    """
    convention = convention_of(fields.frame_id, fields.child_frame_id)
    for name, value in (
        ("pose.pose.position.z", fields.position_z),
        ("twist.twist.linear.z", fields.linear_z),
        ("twist.twist.angular.y", fields.angular_y),
    ):
        if not math.isfinite(value):
            raise ValueError(f"{name}: not finite ({value})")
    pitch = quaternion_pitch(*fields.orientation)
    sign = 1.0 if convention == NED else -1.0
    state = [0.0] * N_STATES
    state[State.Q] = sign * fields.angular_y
    state[State.THETA] = sign * pitch
    state[State.W] = sign * fields.linear_z
    state[State.Z] = sign * fields.position_z
    return state, convention
