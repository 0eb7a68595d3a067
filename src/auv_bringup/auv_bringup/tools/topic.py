"""``auv topic list|info|hz|echo``: the ros2 topic verbs, same arguments and output."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from auv_bringup.tools.msgutil import (
    MessageTypeError,
    get_field,
    get_message_class,
    matching_subscription_qos,
    to_csv,
    to_yaml,
)
from auv_bringup.tools.rosutil import (
    full_name,
    run_stoppable,
    sleep,
    spin_until,
    tool_node,
    topic_types,
    wait_for_publishers,
)

HELP = "Inspect topics: list, info, hz, echo (like 'ros2 topic')."


QUEUE_DEPTH = 100
"""The queue of ``echo`` (its ``--qos-depth`` default) and ``hz``: 1 s at 100 Hz before a
message is lost, so a tool held back by a slow terminal or a loaded machine misses none
(ros2's 10, or sensor_data's 5, drop messages then: docs/tools.md)."""


def _queue_depth(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--qos-depth must be an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"--qos-depth must be >= 1, got {value}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-verbs ``list``, ``info``, ``hz``, ``echo``."""
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = verbs.add_parser("list", help="Output a list of available topics")
    p.add_argument(
        "-t", "--show-types", action="store_true", help="Additionally show the topic type"
    )
    p.add_argument(
        "--spin-time",
        type=float,
        default=5.0,
        help="Seconds to wait at most for discovery (default: %(default)s)",
    )

    p = verbs.add_parser(
        "info",
        help="Print information about a topic: type, publishers, subscriptions and their QoS",
    )
    p.add_argument("topic_name")
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="Accepted for ros2 compatibility; endpoints and QoS are always printed",
    )
    p.add_argument(
        "--timeout",
        "--spin-time",
        dest="timeout",
        type=float,
        default=5.0,
        help="Seconds to wait at most for the topic to be discovered (default: %(default)s)",
    )

    p = verbs.add_parser("hz", help="Print the average publishing rate of a topic")
    p.add_argument("topic_name")
    p.add_argument(
        "-w",
        "--window",
        type=int,
        default=10000,
        help="Window size, in messages, for the statistics (default: %(default)s)",
    )
    p.add_argument(
        "--count",
        type=int,
        default=None,
        help="Stop after this many messages and print the final statistics",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="Stop after this many seconds and print the final statistics",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="Seconds to wait for the topic to appear (default: %(default)s)",
    )

    p = verbs.add_parser("echo", help="Output messages from a topic as YAML (or CSV)")
    p.add_argument("topic_name")
    p.add_argument(
        "message_type",
        nargs="?",
        help="Type of the message, e.g. nav_msgs/msg/Odometry (default: found by discovery)",
    )
    p.add_argument("--once", action="store_true", help="Print the first message received and exit")
    p.add_argument(
        "--count",
        "-n",
        "--times",
        dest="count",
        type=int,
        default=None,
        help="Print this many messages and exit",
    )
    p.add_argument(
        "--field",
        default=None,
        help="Echo a selected field of the message, e.g. pose.pose.position.z",
    )
    p.add_argument(
        "--csv", action="store_true", help="Output all recursive fields separated by commas"
    )
    p.add_argument(
        "--full-length",
        "-f",
        action="store_true",
        help="Do not truncate arrays and strings longer than --truncate-length",
    )
    p.add_argument(
        "--truncate-length",
        "-l",
        type=int,
        default=128,
        help="Length to truncate arrays and strings to (default: %(default)s)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="Seconds to wait for the topic to appear (default: %(default)s)",
    )
    p.add_argument(
        "--qos-depth",
        type=_queue_depth,
        default=QUEUE_DEPTH,
        help="Queue depth of the subscription: messages kept while the terminal or a "
        "loaded machine holds the tool back (default: %(default)s)",
    )


def run(args: argparse.Namespace) -> int:
    """Dispatch to the verb; SIGINT / SIGTERM end every verb with exit 0 (like Ctrl-C for ros2)."""
    return run_stoppable({"list": _list, "info": _info, "hz": _hz, "echo": _echo}[args.verb], args)


def _err(verb: str, text: str) -> int:
    print(f"auv topic {verb}: {text}", file=sys.stderr)
    return 1


def _list(args: argparse.Namespace) -> int:
    with tool_node("topic_list") as node:
        # no daemon: wait for discovery until the graph looks settled (unchanged for
        # 1.5 s with some other node's topic seen) or --spin-time has passed
        deadline = time.monotonic() + max(0.0, args.spin_time)
        topics = topic_types(node)
        stable_since = time.monotonic()
        try:
            while time.monotonic() < deadline:
                sleep(0.1)
                now_topics = topic_types(node)
                if now_topics != topics:
                    topics, stable_since = now_topics, time.monotonic()
                elif (
                    set(topics) - {"/parameter_events", "/rosout"}
                    and time.monotonic() - stable_since > 1.5
                ):
                    break
        except KeyboardInterrupt:
            pass  # stopped during discovery: print what was found so far
    for name in sorted(topics):
        if args.show_types:
            print(f"{name} [{', '.join(topics[name])}]")
        else:
            print(name)
    return 0


def _info(args: argparse.Namespace) -> int:
    topic = full_name(args.topic_name)
    with tool_node("topic_info") as node:
        types, pubs, subs = settled_endpoints(node, topic, args.timeout)
        if not types:
            return _err("info", f"Unknown topic '{topic}'")
    print(f"Type: {'; '.join(types)}\n")
    print(f"Publisher count: {len(pubs)}\n")
    for info in pubs:
        print(f"{info}\n")
    print(f"Subscription count: {len(subs)}\n")
    for info in subs:
        print(f"{info}\n")
    return 0


INFO_SETTLE = 0.5
"""``topic info``: seconds the topic's endpoints (and the graph's nodes) must stay unchanged."""


def settled_endpoints(
    node: Any, topic: str, timeout: float
) -> tuple[list[str], list[Any], list[Any]]:
    """(types, publisher infos, subscription infos) of ``topic`` once discovery has settled.

    A fresh node discovers the graph's participants one by one, and a node that is still
    starting creates its endpoints after its participant: right after a graph started,
    ``topic info`` reported the publisher but ``Subscription count: 0``. Settled: the topic
    has a publisher, every endpoint's node name is known, and the endpoints and the node
    list have not changed for :data:`INFO_SETTLE` s. Gives up after ``timeout`` s with what
    is known then (a topic with subscriptions only is reported after ``timeout``: its
    publisher's participant may be discovered seconds late, Fast DDS re-announces it).
    """

    def snapshot() -> tuple:
        types = topic_types(node).get(topic, [])
        pubs = node.get_publishers_info_by_topic(topic) if types else []
        subs = node.get_subscriptions_info_by_topic(topic) if types else []
        nodes = sorted(node.get_node_names_and_namespaces())
        key = (
            tuple(types),
            nodes,
            sorted((p.node_namespace, p.node_name, tuple(p.endpoint_gid)) for p in pubs),
            sorted((p.node_namespace, p.node_name, tuple(p.endpoint_gid)) for p in subs),
        )
        return key, types, pubs, subs

    start = time.monotonic()
    deadline = start + max(0.0, timeout)
    key, types, pubs, subs = snapshot()
    stable_since = start
    while time.monotonic() < deadline:
        sleep(0.05)
        now_key, types, pubs, subs = snapshot()
        now = time.monotonic()
        if now_key != key:
            key, stable_since = now_key, now
            continue
        # endpoints can be discovered before their node's name: wait for the names too
        names_known = all(p.node_name != "_NODE_NAME_UNKNOWN_" for p in pubs + subs)
        if pubs and names_known and now - stable_since >= INFO_SETTLE:
            break
    return types, pubs, subs


def hz_statistics(stamps_s: list[float]) -> tuple[float, float, float, float, int] | None:
    """(rate Hz, min s, max s, std dev s, window) of receive times, as ``ros2 topic hz`` computes them.

    ``window`` is the number of messages; the statistics are over their intervals.
    """
    if len(stamps_s) < 2:
        return None
    deltas = [b - a for a, b in zip(stamps_s, stamps_s[1:])]
    n = len(deltas)
    mean = sum(deltas) / n
    if mean <= 0:
        return None
    std = math.sqrt(sum((d - mean) ** 2 for d in deltas) / n)
    return 1.0 / mean, min(deltas), max(deltas), std, n + 1


def format_hz(stats: tuple[float, float, float, float, int]) -> str:
    rate, dmin, dmax, std, window = stats
    return (
        f"average rate: {rate:.3f}\n"
        f"\tmin: {dmin:.3f}s max: {dmax:.3f}s std dev: {std:.5f}s window: {window}"
    )


def _hz(args: argparse.Namespace) -> int:
    topic = full_name(args.topic_name)
    with tool_node("topic_hz") as node:
        types, _ = wait_for_publishers(node, topic, args.timeout)
        if not types:
            return _err("hz", f"topic '{topic}' does not appear to be published yet")
        try:
            msg_class = get_message_class(types[0])
        except MessageTypeError as exc:
            return _err("hz", f"cannot subscribe to '{topic}': {exc}")
        stamps: deque[float] = deque(maxlen=max(2, args.window))
        received = [0]

        def on_message(_raw: bytes) -> None:
            stamps.append(time.monotonic())
            received[0] += 1

        # best effort, like ros2 topic hz: it connects to reliable and best-effort publishers
        # sensor_data (best effort: any publisher matches) with a deeper queue
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=QUEUE_DEPTH,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        )
        node.create_subscription(msg_class, topic, on_message, qos, raw=True)
        start = time.monotonic()
        next_report = [start + 1.0]
        last_printed = [-1]

        def report() -> None:
            if received[0] == last_printed[0]:
                return
            stats = hz_statistics(list(stamps))
            if stats is not None:
                print(format_hz(stats), flush=True)
                last_printed[0] = received[0]

        def done() -> bool:
            now = time.monotonic()
            if now >= next_report[0]:
                next_report[0] += 1.0
                report()
            if args.count is not None and received[0] >= args.count:
                return True
            return args.duration is not None and now - start >= args.duration

        stopped = False
        try:
            spin_until(node, done)
        except KeyboardInterrupt:  # Ctrl-C, SIGINT or SIGTERM: the last statistics, exit 0
            stopped = True
        report()
        if received[0] < 2:
            print(f"auv topic hz: fewer than 2 messages received on '{topic}'", file=sys.stderr)
            return 0 if stopped else 1
    return 0


def _echo(args: argparse.Namespace) -> int:
    topic = full_name(args.topic_name)
    limit = 1 if args.once else args.count
    truncate = None if args.full_length else args.truncate_length
    with tool_node("topic_echo") as node:
        types, pubs = wait_for_publishers(node, topic, args.timeout)
        type_string = args.message_type or (types[0] if types else None)
        if type_string is None:
            return _err(
                "echo",
                f"topic '{topic}' does not appear to be published yet "
                f"(waited {args.timeout:g} s); give its type to wait for it",
            )
        if args.message_type is None and len(types) > 1:
            return _err(
                "echo",
                f"cannot echo topic '{topic}', as it contains more than one type: "
                f"[{', '.join(types)}]",
            )
        try:
            msg_class = get_message_class(type_string)
        except MessageTypeError as exc:
            return _err("echo", f"cannot echo topic '{topic}': {exc}")
        # match the publishers' reliability/durability, learnt from discovery
        qos = matching_subscription_qos([p.qos_profile for p in pubs], depth=args.qos_depth)
        printed = [0]
        failure: list[str] = []

        def on_message(msg) -> None:
            if limit is not None and printed[0] >= limit:
                return
            value = msg
            if args.field:
                try:
                    value = get_field(msg, args.field)
                except ValueError as exc:
                    failure.append(str(exc))
                    return
            if args.csv:
                print(to_csv(value, truncate), flush=True)
            else:
                print(to_yaml(value, truncate), end="---\n", flush=True)
            printed[0] += 1

        node.create_subscription(msg_class, topic, on_message, qos)
        try:
            spin_until(node, lambda: bool(failure) or (limit is not None and printed[0] >= limit))
        except KeyboardInterrupt:
            return 0
        if failure:
            return _err("echo", failure[0])
    return 0
