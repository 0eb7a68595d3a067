"""A foreign cage node: what a ship relays, as a ROS process the project did not write.

It imports nothing of ``src/``. Its heave and its delivery come from ``foreign_cage.py``
(its own sine, :class:`ForeignSampler`'s rate, latency, jitter, noise, drop-outs,
duplicates and depth-only samples). It publishes only ``/cage/odometry``
(nav_msgs/Odometry, RELIABLE, ``odom_ned``): each sample stamped with its measurement
time, sent when its arrival time has come, in arrival order.

Clocks:

* ``--clock sim``: follows ``/clock`` (owned by the vehicle); on each clock message it
  sends every sample whose arrival is due by then, then echoes the clock on
  ``/foreign_cage/tick``: a clock owner that waits for the echo before its next step keeps
  this cage in its lockstep (else a loaded machine lets the cage fall seconds of clock
  behind). The heave is a function of clock time.
* ``--clock wall``: a 1 kHz wall timer sends what is due; the heave runs on the time since
  an origin (the next whole epoch second, printed at start), stamps are epoch times.

``--start``/``--stop`` (s of heave time) schedule when the cage is there: no sample is
stamped before ``--start`` or from ``--stop`` on (a cage not yet up, then lost).
It prints ``foreign cage: matched N subscriber(s)`` once its publisher has matched one: a
test starts the clock's owner after that line, so no sample is lost to discovery. With
``--log-odometry`` it then also subscribes ``/auv/odometry`` and logs the vehicle's depth, so
a lockstep plant waiting for that many subscribers starts only once the cage is heard.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

sys.path.insert(0, str(Path(__file__).resolve().parent))
from foreign_cage import ForeignSampler, ReplayHeave, SineHeave  # noqa: E402
from stop_flag import spin_until_stopped, stop_on_signals  # noqa: E402

RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
TICK_TOPIC = "/foreign_cage/tick"
"""sim clock: each /clock t is echoed here once the samples due by t are sent."""
SIM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


class ForeignCageNode(Node):
    """Sends the sampler's record on ``/cage/odometry`` as its arrival times come."""

    def __init__(self, args: argparse.Namespace) -> None:
        # no parameter services: six fewer entities in each lockstep wait
        super().__init__("foreign_cage", start_parameter_services=False)
        self.args = args
        # the heave runs on time since the origin: 0 on the sim clock, a whole epoch second on the wall
        self.origin_s = 0 if args.clock == "sim" else int(time.time()) + 1
        heave = (
            ReplayHeave(args.replay)
            if args.replay
            else SineHeave(args.amplitude, args.period, 0.0, args.depth)
        )
        sampler = ForeignSampler(
            args.rate,
            args.latency,
            args.latency_jitter,
            args.stamp_jitter,
            args.noise,
            args.dropout,
            args.duplicate,
            args.depth_only,
            (0.0, args.start),
            args.seed,
        )
        self.record = sampler.samples(heave, args.stop)
        self.offset_ns = self.origin_s * 1_000_000_000
        self.next = 0
        self.sent = 0
        self.publisher = self.create_publisher(Odometry, "/cage/odometry", RELIABLE)
        if args.clock == "sim":
            self.create_subscription(Clock, "/clock", self._on_clock, SIM_QOS)
            self.tick_publisher = self.create_publisher(Clock, TICK_TOPIC, RELIABLE)
        else:
            self.create_timer(0.001, self._on_timer)
        self._match_timer = self.create_timer(0.02, self._report_match)

    def _report_match(self) -> None:
        """Say once on stdout when a subscriber matched: samples sent before are lost (volatile)."""
        count = self.publisher.get_subscription_count()
        if count:
            print(f"foreign cage: matched {count} subscriber(s)", flush=True)
            self._match_timer.cancel()
            if self.args.log_odometry:
                self._log = open(self.args.log_odometry, "w", buffering=1)
                self._log.write("stamp,z\n")
                self.create_subscription(Odometry, "/auv/odometry", self._on_vehicle, RELIABLE)

    def _on_vehicle(self, message: Odometry) -> None:
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        self._log.write(f"{stamp},{message.pose.pose.position.z!r}\n")

    @property
    def done(self) -> bool:
        return self.next >= len(self.record)

    def _on_clock(self, message: Clock) -> None:
        self._send_due(message.clock.sec * 1_000_000_000 + message.clock.nanosec)
        self.tick_publisher.publish(
            message
        )  # "sent what was due by t": a clock owner may wait for it

    def _on_timer(self) -> None:
        self._send_due(time.time_ns())

    def _send_due(self, now_ns: int) -> None:
        while (
            self.next < len(self.record) and self.record[self.next][0] + self.offset_ns <= now_ns
        ):
            _, stamp, depth, rate = self.record[self.next]
            m = Odometry()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(
                stamp + self.offset_ns, 1_000_000_000
            )
            m.header.frame_id, m.child_frame_id = "odom_ned", "cage"
            m.pose.pose.position.z = depth
            m.pose.pose.orientation.w = 1.0
            m.twist.twist.linear.z = rate
            self.publisher.publish(m)
            self.next += 1
            self.sent += 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clock", choices=["wall", "sim"], default="sim")
    parser.add_argument("--rate", type=float, default=50.0, help="samples per second")
    parser.add_argument("--latency", type=float, default=0.0, help="s, delivery delay")
    parser.add_argument("--latency-jitter", type=float, default=0.0, help="s, uniform extra delay")
    parser.add_argument("--stamp-jitter", type=float, default=0.0, help="share of the period")
    parser.add_argument("--noise", type=float, default=0.0, help="m, depth noise std")
    parser.add_argument("--dropout", type=float, default=0.0)
    parser.add_argument("--duplicate", type=float, default=0.0)
    parser.add_argument("--depth-only", action="store_true", help="rate NaN")
    parser.add_argument("--depth", type=float, default=10.0, help="m, mean depth (NED)")
    parser.add_argument("--amplitude", type=float, default=1.0, help="m")
    parser.add_argument("--period", type=float, default=8.0, help="s")
    parser.add_argument(
        "--replay", default="", help="CSV of time s, depth m (header row) instead of the sine"
    )
    parser.add_argument(
        "--start", type=float, default=0.0, help="s, first sample stamped at or after"
    )
    parser.add_argument(
        "--stop", type=float, default=600.0, help="s, no sample stamped from here on"
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--log-odometry",
        default="",
        help="once matched, subscribe /auv/odometry and log stamp,z (NED) to this CSV; a "
        "lockstep plant told to wait for this subscriber then starts only after the match",
    )
    args = parser.parse_args()
    rclpy.init()
    node = ForeignCageNode(args)
    print(
        f"foreign cage: {len(node.record)} samples, {args.clock} clock, time origin {node.origin_s} s",
        flush=True,
    )
    stop = stop_on_signals()
    try:
        spin_until_stopped(node, stop)
    finally:
        print(f"foreign cage: sent {node.sent}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
