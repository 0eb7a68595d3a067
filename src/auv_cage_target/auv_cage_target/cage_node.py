"""The ``cage_target`` node: publishes the heaving cage's depth, heave rate and acceleration.

All the physics is in :mod:`auv_cage_target.motions` and :mod:`auv_cage_target.sea_state`;
this node samples the motion built by :func:`~auv_cage_target.motions.make_motion`
at the clock time and publishes it.

Time: the motion's time argument is the clock time of the sample in seconds from the
origin, ``t = (stamp.sec − origin) + stamp.nanosec·1e-9``, computed from the very stamp that
is published (so a subscriber that evaluates the same motion at the stamp gets the same
float). ``time_origin: clock`` (default): origin 0, the absolute clock; under sim time the
clock starts at 0 and the series is a pure function of it, in real time cages on two hosts
are in phase. ``time_origin: start``: the first whole second of the clock at or after the
node's first tick (its first timer tick in real time, its first /clock in sim time; logged
``motion time 0 at clock N s``), so a replayed record starts from its beginning in real time
too.

* ``use_sim_time`` false: a wall timer at ``publish_rate_hz`` publishes the sample at
  the current time.
* ``use_sim_time`` true: no timer; every message on ``/clock`` (reliable, depth 10) is
  answered by a sample stamped with that message's time — duplicates included — so
  that a lockstep plant and the autopilot can pair samples by stamp.  With
  ``lookahead_steps`` 1 (default) and an evenly stepping clock the sample of the next
  step (t + h) is sent with it, and not again when that /clock comes.

Topics: ``/cage/odometry`` (nav_msgs/Odometry: ``pose.pose.position.z`` depth m
down, ``twist.twist.linear.z`` heave rate m/s, frames ``odom_ned`` / ``cage_frd``)
and ``/cage/accel`` (geometry_msgs/AccelStamped: ``accel.linear.z`` m/s²), both with
:data:`auv_ros.qos.PUBLISH_QOS`, each only while a subscriber is matched
(:mod:`auv_ros.publishing`); ``/diagnostics``.
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.typesys.stores.ros2_jazzy import rosgraph_msgs__msg__Clock as DecodedClock
from rosgraph_msgs.msg import Clock

from auv_cage_target.motions import PARAMETERS, CageMotion, make_motion, validate_parameters
from auv_dynamics.errors import ConfigError
from auv_ros.cdr import CdrTemplate, create_decoded_subscription
from auv_ros.contract import (
    CAGE_ACCEL_TOPIC,
    CAGE_FRAME_FRD,
    CAGE_NODE,
    CAGE_ODOMETRY_TOPIC,
    CLOCK_TOPIC,
    WORLD_FRAME_NED,
)
from auv_ros.publishing import is_heard, send
from auv_ros.qos import CLOCK_QOS, PUBLISH_QOS
from auv_ros.ros_parameters import declaration
from auv_ros.ros_shell import Diagnostics, set_result, spin_node

PARAMETER_SOURCE = f"{CAGE_NODE} parameters"
"""``source`` of the ConfigErrors raised for bad parameter values."""
ODOMETRY_FIELDS = {
    "header.stamp.sec": "i",
    "header.stamp.nanosec": "I",
    "pose.pose.position.z": "d",
    "twist.twist.linear.z": "d",
}
"""The /cage/odometry fields set per sample (:class:`auv_ros.cdr.CdrTemplate`)."""
ACCEL_FIELDS = {"header.stamp.sec": "i", "header.stamp.nanosec": "I", "accel.linear.z": "d"}
"""The /cage/accel fields set per sample."""
DIAGNOSTICS_EVERY = 100
"""Samples between two refreshes of the diagnostic key figures."""


class CageTargetNode(Node):
    """Publishes the cage motion of its parameters on ``/cage/odometry`` and ``/cage/accel``.

    Parameters are those of :data:`auv_cage_target.motions.PARAMETERS`; every candidate
    set (command line, YAML, runtime ``set_parameters``) is validated by building the
    motion from it, and a rejected set returns the reason.  The motion is swapped in
    after a successful set.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ``cli_args``).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(CAGE_NODE, **kwargs)
        self._pending: tuple[CageMotion, dict[str, Any]] | None = None
        self._timer = None
        self._clock_subscription = None
        self._samples = 0
        self._last_clock_ns: int | None = None
        self._last_clock_step_ns: int | None = None
        self._sent_ahead_ns: int | None = None
        self._values: dict[str, Any] = {}
        self._origin_sec: int | None = None
        """Clock second of the motion's time 0 (``time_origin``); None: not fixed yet."""
        odometry = Odometry()
        odometry.header.frame_id, odometry.child_frame_id = WORLD_FRAME_NED, CAGE_FRAME_FRD
        odometry.pose.pose.orientation.w = 1.0
        self._odometry_cdr = CdrTemplate(odometry, ODOMETRY_FIELDS)
        accel = AccelStamped()
        accel.header.frame_id = WORLD_FRAME_NED
        self._accel_cdr = CdrTemplate(accel, ACCEL_FIELDS)
        self._odometry_publisher = self.create_publisher(
            Odometry, CAGE_ODOMETRY_TOPIC, PUBLISH_QOS
        )
        self._accel_publisher = self.create_publisher(AccelStamped, CAGE_ACCEL_TOPIC, PUBLISH_QOS)
        self.diagnostics = Diagnostics(self, "cage")

        self._declaring = True
        self._rejection: ConfigError | None = None
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        try:
            self.declare_parameters("", [declaration(spec) for spec in PARAMETERS])
        except ParameterException as exc:
            if self._rejection is not None:
                raise self._rejection from None
            hint = (
                " (give doubles with a decimal point, e.g. 10.0)"
                if isinstance(exc, InvalidParameterTypeException)
                else ""
            )
            raise ConfigError(PARAMETER_SOURCE, _name_in(str(exc)), f"{exc}{hint}") from None
        self._declaring = False
        values = self._current_values()
        self._pending = (make_motion(values, PARAMETER_SOURCE), values)  # ConfigError: exit 1
        self._apply([])

    # ------------------------------------------------------------------ parameters
    def _current_values(self) -> dict[str, Any]:
        return {
            name: parameter.value for name, parameter in self.get_parameters_by_prefix("").items()
        }

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        """On-set: veto any candidate set from which no valid motion can be built.

        While the parameters are being declared (rclpy declares them one at a time)
        each value is checked alone; the rules between parameters and the motion
        itself are checked once all are declared.  Afterwards the motion is built
        from the current values overlaid by the candidates.
        """
        values = self._current_values()
        values.update({p.name: p.value for p in parameters})
        self._rejection = None
        try:
            if self._declaring:
                validate_parameters(values, PARAMETER_SOURCE, combinations=False)
                return set_result(None)
            self._pending = (make_motion(values, PARAMETER_SOURCE), values)
        except ConfigError as exc:
            self._rejection = exc
            self._pending = None
            return set_result(str(exc))
        return set_result(None)

    def _apply(self, parameters: list[Parameter]) -> None:
        """Post-set: swap in the motion built by :meth:`_validate`."""
        if self._declaring or self._pending is None:
            return
        motion, values = self._pending
        self._pending = None
        if values["time_origin"] == "clock":
            self._origin_sec = 0
        elif self._values.get("time_origin") != "start":
            self._origin_sec = None  # fixed at the next sample
        self._motion = motion
        self._values = values
        self._configure_timing()
        self.diagnostics.update("OK", f"{values['motion']} motion", self._key_figures())

    def _configure_timing(self) -> None:
        sim_time = bool(self.get_parameter("use_sim_time").value)
        if sim_time and self._clock_subscription is None:
            self._clock_subscription = create_decoded_subscription(
                self, Clock, CLOCK_TOPIC, self._on_clock, CLOCK_QOS, self._on_bad_clock
            )
        if not sim_time and self._clock_subscription is not None:
            self.destroy_subscription(self._clock_subscription)
            self._clock_subscription = None
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if not sim_time:
            self._timer = self.create_timer(1.0 / self._values["publish_rate_hz"], self._on_timer)

    def _key_figures(self) -> dict[str, Any]:
        return {
            "motion": self._values["motion"],
            "depth": self._values["depth"],
            "samples": self._samples,
            "time_source": "sim (/clock)" if self._clock_subscription else "wall timer",
            "time_origin_s": "" if self._origin_sec is None else self._origin_sec,
        }

    # ------------------------------------------------------------------ publishing
    def _on_timer(self) -> None:
        stamp = self.get_clock().now().to_msg()
        self._publish(stamp.sec, stamp.nanosec)

    def _on_bad_clock(self, reason: str) -> None:
        self.diagnostics.update("WARN", f"/clock ignored: {reason}", self._key_figures())

    def _on_clock(self, message: DecodedClock) -> None:
        """Answer ``/clock`` t with the sample of t, unless it was sent ahead; then look ahead.

        With ``lookahead_steps`` 1 and the clock stepping evenly (the last two steps equal,
        h), the sample of t + h goes out now: a lockstep autopilot then already holds it
        when the plant's odometry of t + h arrives, and the cage is off the loop's critical
        path.  A resent (duplicate) or irregular
        /clock is answered with its own stamp and nothing ahead.  ``message`` is decoded by
        rosbags (:mod:`auv_ros.cdr`).
        """
        t_ns = message.clock.sec * 1_000_000_000 + message.clock.nanosec
        if t_ns != self._sent_ahead_ns:
            self._publish(message.clock.sec, message.clock.nanosec)
        self._sent_ahead_ns = None
        last, step = self._last_clock_ns, self._last_clock_step_ns
        self._last_clock_step_ns = None if last is None else t_ns - last
        self._last_clock_ns = t_ns
        if (
            self._values["lookahead_steps"]
            and step is not None
            and step > 0
            and t_ns - last == step
        ):
            self._sent_ahead_ns = t_ns + step
            self._publish(*divmod(self._sent_ahead_ns, 1_000_000_000))

    def _publish(self, sec: int, nanosec: int) -> None:
        """Send the sample of clock time sec + nanosec·1e-9 (motion time from the origin, fixed
        at the first call with ``time_origin: start``) on each topic that has a subscriber now."""
        if self._origin_sec is None:
            self._origin_sec = sec + (nanosec > 0)
            self.get_logger().info(f"motion time 0 at clock {self._origin_sec} s")
        sample = self._motion.sample((sec - self._origin_sec) + nanosec * 1e-9)
        if is_heard(self._odometry_publisher):
            send(
                self._odometry_publisher,
                self._odometry_cdr.pack(
                    sec, nanosec, float(sample.depth), float(sample.heave_rate)
                ),
            )
        if is_heard(self._accel_publisher):  # nobody reads /cage/accel in a plain run
            send(
                self._accel_publisher,
                self._accel_cdr.pack(sec, nanosec, float(sample.heave_acceleration)),
            )
        self._samples += 1
        if self._samples % DIAGNOSTICS_EVERY == 0:
            self.diagnostics.set_values(self._key_figures())


def _name_in(message: str) -> str:
    """The first declared parameter name quoted in an rclpy exception message."""
    for spec in sorted(PARAMETERS, key=lambda spec: -len(spec.name)):
        if spec.name in message:
            return spec.name
    return "<parameters>"


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C / SIGTERM; exit 1 with the reason on a bad parameter."""
    return spin_node(CageTargetNode, args=args, executor_kind="events")


if __name__ == "__main__":
    sys.exit(main())
