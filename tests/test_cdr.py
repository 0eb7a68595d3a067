"""Raw subscriptions decoded by rosbags (auv_ros.cdr): the same fields as rclpy's own
deserialization, and bytes that do not decode reported, not raised."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64

from auv_ros.cdr import (
    CdrTemplate,
    create_decoded_subscription,
    decoder,
    field_offset,
    type_name,
)
from auv_ros.qos import LOOP_QOS


def random_odometry(rng: np.random.Generator) -> Odometry:
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = 1234, 567_890_123
    m.header.frame_id, m.child_frame_id = "odom", "base_link_flu"
    p, t = m.pose.pose, m.twist.twist
    p.position.x, p.position.y, p.position.z = rng.normal(size=3)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = rng.normal(size=4)
    t.linear.x, t.linear.y, t.linear.z = rng.normal(size=3)
    t.angular.x, t.angular.y, t.angular.z = rng.normal(size=3)
    m.pose.covariance = rng.normal(size=36).tolist()
    m.twist.covariance = rng.normal(size=36).tolist()
    return m


def test_type_names():
    assert type_name(Odometry) == "nav_msgs/msg/Odometry"
    assert type_name(Float64) == "std_msgs/msg/Float64"


def test_decoded_odometry_equals_rclpy_deserialization():
    rng = np.random.default_rng(5)
    decode = decoder(Odometry)
    for _ in range(20):
        raw = serialize_message(random_odometry(rng))
        ours, theirs = decode(raw), deserialize_message(raw, Odometry)
        assert (ours.header.stamp.sec, ours.header.stamp.nanosec) == (
            theirs.header.stamp.sec,
            theirs.header.stamp.nanosec,
        )
        assert (ours.header.frame_id, ours.child_frame_id) == (
            theirs.header.frame_id,
            theirs.child_frame_id,
        )
        for a, b in (
            (ours.pose.pose.position, theirs.pose.pose.position),
            (ours.twist.twist.linear, theirs.twist.twist.linear),
            (ours.twist.twist.angular, theirs.twist.twist.angular),
        ):
            assert (a.x, a.y, a.z) == (b.x, b.y, b.z)
        o, q = ours.pose.pose.orientation, theirs.pose.pose.orientation
        assert (o.x, o.y, o.z, o.w) == (q.x, q.y, q.z, q.w)
        np.testing.assert_array_equal(ours.pose.covariance, np.asarray(theirs.pose.covariance))
        np.testing.assert_array_equal(ours.twist.covariance, np.asarray(theirs.twist.covariance))
    assert math.isnan(decoder(Float64)(serialize_message(Float64(data=math.nan))).data)


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("cdr_test", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_subscription_delivers_decoded_messages_and_reports_bad_bytes(node, ros_env):
    node, executor = node
    received, errors = [], []
    topic = "/cdr_test/command"
    create_decoded_subscription(node, Float64, topic, received.append, LOOP_QOS, errors.append)
    publisher = node.create_publisher(Float64, topic, LOOP_QOS)
    deadline = time.monotonic() + 10
    while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    publisher.publish(Float64(data=0.125))
    publisher.publish(b"\x00\x01\x00\x00\x01")  # a CDR header and one byte: not a float64
    publisher.publish(Float64(data=-0.25))
    deadline = time.monotonic() + 10
    while len(received) + len(errors) < 3 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert [m.data for m in received] == [0.125, -0.25]
    assert len(errors) == 1 and errors[0].startswith(
        f"{topic}: undecodable std_msgs/msg/Float64 (5 bytes)"
    ), errors


def test_undecodable_bytes_after_shutdown_are_dropped_silently(ros_env):
    """A take racing the shutdown hands over an empty buffer: reporting it would publish on a
    dead context (a FATAL from the autopilot's callback at SIGINT), so it is dropped."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("cdr_shutdown_test", context=context)
    errors = []
    subscription = create_decoded_subscription(
        node, Float64, "/cdr_test/late", errors.append, LOOP_QOS, errors.append
    )
    subscription.callback(b"")
    assert len(errors) == 1 and "undecodable" in errors[0]  # while running: reported
    rclpy.try_shutdown(context=context)
    subscription.callback(b"")
    subscription.callback(b"\x00\x01\x00\x00\x01")
    assert len(errors) == 1  # after the shutdown: dropped, nothing raised
    node.destroy_node()


def test_template_bytes_equal_the_message_set_field_by_field():
    fields = {
        "header.stamp.sec": "i",
        "header.stamp.nanosec": "I",
        "pose.pose.position.z": "d",
        "pose.pose.orientation.y": "d",
        "pose.pose.orientation.w": "d",
        "twist.twist.linear.x": "d",
        "twist.twist.angular.y": "d",
    }
    fixed = Odometry()
    fixed.header.frame_id, fixed.child_frame_id = "odom_ned", "base_link_frd"
    fixed.pose.covariance[0] = 7.0  # a fixed non-zero field stays as it was
    template = CdrTemplate(fixed, fields)
    rng = np.random.default_rng(11)
    for _ in range(20):
        values = [int(rng.integers(-(2**31), 2**31)), int(rng.integers(0, 10**9))]
        values += rng.normal(size=len(fields) - 2).tolist()
        expected = deserialize_message(serialize_message(fixed), Odometry)
        for path, value in zip(fields, values):
            *parents, name = path.split(".")
            target = expected
            for parent in parents:
                target = getattr(target, parent)
            setattr(target, name, value)
        assert deserialize_message(template.pack(*values), Odometry) == expected
    assert fixed.header.stamp.sec == 0  # the template copied the message


def test_the_field_is_found_whatever_the_alignment_padding_holds():
    # Fast CDR leaves the padding unwritten: two serializations of one layout can differ there
    # (seen once in CI). Here the padding after child_frame_id (its length at byte 24,
    # "odom_ned\0" at 28-36, then 37-43 up to the first float64 at 44: 8-aligned after the
    # 4-byte encapsulation header) is made to differ; position.z is the third float64.
    probes = []
    for fill in (0x11, 0x22):
        message = Odometry()
        message.header.frame_id, message.child_frame_id = "odom", "odom_ned"
        message.pose.pose.position.z = struct.unpack("<d", bytes([fill]) * 8)[0]
        probes.append(bytearray(serialize_message(message)))
    clean = field_offset(bytes(probes[0]), bytes(probes[1]), (0x11, 0x22), 8)
    assert clean == 60  # the layout above, by hand
    probes[1][37:44] = bytes(b ^ 0xFF for b in probes[1][37:44])
    padded = field_offset(bytes(probes[0]), bytes(probes[1]), (0x11, 0x22), 8)
    assert padded == clean
    assert deserialize_message(bytes(probes[1]), Odometry).child_frame_id == "odom_ned"
    # the offset is the field's: the value packed there is what rclpy reads back
    struct.pack_into("<d", probes[0], padded, -3.25)
    assert deserialize_message(bytes(probes[0]), Odometry).pose.pose.position.z == -3.25
    assert field_offset(bytes(probes[0]), bytes(probes[1][:-1]), (0x11, 0x22), 8) is None
    assert field_offset(bytes(probes[0]), bytes(probes[0]), (0x11, 0x22), 8) is None


def test_template_refuses_a_field_that_is_not_one_number():
    with pytest.raises(ValueError, match="header.frame_id"):
        CdrTemplate(Odometry(), {"header.frame_id": "d"})
    with pytest.raises(ValueError, match="struct code 'f'"):
        CdrTemplate(Odometry(), {"pose.pose.position.z": "f"})
