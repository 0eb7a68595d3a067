"""The middleware's floor for the lockstep loop: a two-process rclpy ping-pong with no work.

``ping`` publishes a ``nav_msgs/Odometry`` (as the plant does), ``pong`` answers each one
with a ``std_msgs/Float64`` (as the autopilot does); both with the project's QoS
(:data:`auv_ros.qos.PUBLISH_QOS` / :data:`~auv_ros.qos.LOOP_QOS`) and rclpy's
EventsExecutor, as the nodes.  The round trips per second are what the three-node graph
could step at if the nodes did nothing but take and publish these two messages: the
ceiling of the lockstep real-time factor on the machine (100 Hz: RTF = round trips/s / 100).

With ``--period P`` the ping is paced instead: one Odometry every P s (a wall timer),
each round trip timed on its own (steady clock, publish call → reply callback), so both
processes are idle between messages as the real-time graph is; it prints the median, p99
and max round trip (µs): the middleware's own latency beside the graph's.

Run by :mod:`run` (``lockstep`` and ``realtime`` sections) as two processes on a private
ROS domain::

    python pingpong.py pong &
    python pingpong.py ping --round-trips 5000                # prints one JSON line
    python pingpong.py ping --round-trips 3000 --period 0.01  # paced, 100 Hz
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from std_msgs.msg import Float64

from auv_ros.qos import LOOP_QOS, PUBLISH_QOS

WARM_UP = 200
"""Round trips left out of the timing (discovery, first allocations)."""


def stamp(message: Odometry, n: int) -> None:
    """Stamp ping ``n`` 10 ms after ping n − 1 (wrapping at a second): each ping differs."""
    message.header.stamp.nanosec = (n * 10_000_000) % 1_000_000_000


def wait_for_pong(node, executor, publisher, on_pong, timeout: float) -> float:
    """Subscribe ``on_pong`` to the replies and wait until both directions are matched.

    Returns the deadline (monotonic s) of ``timeout`` from the start, for the caller's loop.
    """
    node.create_subscription(Float64, "bench_pong", on_pong, LOOP_QOS)
    deadline = time.monotonic() + timeout
    while publisher.get_subscription_count() < 1 or node.count_publishers("bench_pong") < 1:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise RuntimeError("pingpong: the pong process never appeared")
    time.sleep(0.2)
    return deadline


def paced(node, executor, publisher, message, args, total: int) -> int:
    """``ping --period``: one ping per period, each round trip timed; prints the JSON line."""
    round_trips_ns: list[int] = []
    sent = {"ns": 0, "n": 0}

    def on_pong(_reply: Float64) -> None:
        if sent["ns"]:
            round_trips_ns.append(time.perf_counter_ns() - sent["ns"])
            sent["ns"] = 0

    def on_timer() -> None:
        if sent["n"] >= total:
            return
        sent["n"] += 1
        stamp(message, sent["n"])
        sent["ns"] = time.perf_counter_ns()
        publisher.publish(message)

    wait_for_pong(node, executor, publisher, on_pong, args.timeout)
    node.create_timer(args.period, on_timer)
    deadline = time.monotonic() + args.timeout + total * args.period
    while sent["n"] < total or sent["ns"]:
        executor.spin_once(timeout_sec=0.1)
        if time.monotonic() > deadline:
            break
    times = np.asarray(round_trips_ns[WARM_UP:], float) * 1e-3
    print(
        json.dumps(
            {
                "period_s": args.period,
                "round_trips": int(times.size),
                "unanswered": int(total - len(round_trips_ns)),
                "round_trip_us": {
                    "median": float(np.median(times)),
                    "p99": float(np.percentile(times, 99)),
                    "max": float(times.max()),
                },
            }
        ),
        flush=True,
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("ping", "pong"))
    parser.add_argument("--round-trips", type=int, default=5000)
    parser.add_argument(
        "--timeout", type=float, default=60.0, help="wall s before giving up (ping)"
    )
    parser.add_argument(
        "--period", type=float, default=0.0, help="s between pings (paced); 0: back to back"
    )
    args = parser.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node(f"bench_{args.role}")
    executor = EventsExecutor()
    executor.add_node(node)
    result: dict = {}
    try:
        if args.role == "pong":
            answer = node.create_publisher(Float64, "bench_pong", PUBLISH_QOS)
            reply = Float64(data=0.0)
            node.create_subscription(
                Odometry, "bench_ping", lambda _m: answer.publish(reply), LOOP_QOS
            )
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
            return 0
        publisher = node.create_publisher(Odometry, "bench_ping", PUBLISH_QOS)
        message = Odometry()
        message.header.frame_id, message.child_frame_id = "odom_ned", "base_link_frd"
        state = {"n": 0, "start": 0.0, "end": 0.0}
        total = WARM_UP + args.round_trips
        if args.period > 0:
            return paced(node, executor, publisher, message, args, total)

        def on_pong(_reply: Float64) -> None:
            state["n"] += 1
            if state["n"] == WARM_UP:
                state["start"] = time.perf_counter()
            if state["n"] == WARM_UP + args.round_trips:
                state["end"] = time.perf_counter()
                return
            stamp(message, state["n"])
            publisher.publish(message)

        deadline = wait_for_pong(node, executor, publisher, on_pong, args.timeout)
        publisher.publish(message)
        while not state["end"]:
            executor.spin_once(timeout_sec=0.1)
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"pingpong: {state['n']} of {WARM_UP + args.round_trips} round trips in time"
                )
        wall = state["end"] - state["start"]
        result = {
            "round_trips": args.round_trips,
            "wall_s": wall,
            "round_trips_per_s": args.round_trips / wall,
            "round_trip_us": 1e6 * wall / args.round_trips,
        }
        print(json.dumps(result), flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
