"""``auv bag record|info|play|reindex``: rosbag2 bags (MCAP or sqlite3) written by ``rosbags``.

The recorder subscribes with ``raw=True`` and writes the serialized CDR bytes as
received, with the topic's type, its type-description hash (RIHS01) and the
publishers' offered QoS, so stock ``ros2 bag info`` / ``ros2 bag play`` read the
bag. It checkpoints the bag every ``--flush-period`` s (default 0.5 s): the
storage file is complete and ``metadata.yaml`` current after each checkpoint, so
a SIGKILL loses at most that much (see :mod:`auv_bringup.tools.bagfile`).
"""

from __future__ import annotations

import argparse
import datetime
import re
import signal
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
import yaml
from ament_index_python.packages import get_package_share_directory
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock as ClockMsg

from auv_bringup.tools.bagfile import CheckpointWriter, reindex
from auv_bringup.tools.msgutil import (
    MessageTypeError,
    get_message_class,
    matching_subscription_qos,
    qos_to_rosbags,
)
from auv_bringup.tools.rosutil import full_name, run_stoppable, sleep, tool_node
from auv_ros.ros_shell import flush_publishers

HELP = "Record, inspect and play rosbag2 bags (like 'ros2 bag'), crash-safe recording."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-verbs ``record``, ``info``, ``play``, ``reindex``."""
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = verbs.add_parser("record", help="Record topics into a rosbag2 bag")
    p.add_argument("topics", nargs="*", help="Topics to record (or -a for all)")
    p.add_argument(
        "-a",
        "--all",
        action="store_true",
        help="Record all topics, also those appearing after the start",
    )
    p.add_argument(
        "-o",
        "--output",
        default=None,
        help="Bag directory to create (default: rosbag2_YYYY_MM_DD-HH_MM_SS)",
    )
    p.add_argument(
        "-s",
        "--storage",
        choices=["mcap", "sqlite3"],
        default="mcap",
        help="Storage plugin (default: %(default)s, like Jazzy)",
    )
    p.add_argument(
        "-x",
        "--exclude",
        default=None,
        help="Regular expression of topics not to record (with -a)",
    )
    p.add_argument(
        "--include-hidden-topics",
        action="store_true",
        help="With -a, also record hidden topics (a name part starting with '_')",
    )
    p.add_argument(
        "--use-sim-time",
        action="store_true",
        help="Time-stamp messages with the /clock time instead of the system time",
    )
    p.add_argument(
        "--flush-period",
        type=float,
        default=0.5,
        help="Seconds between checkpoints; a SIGKILL loses at most this much "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--polling-interval",
        type=float,
        default=0.25,
        help="Seconds between topic discovery scans (default: %(default)s)",
    )
    p.add_argument(
        "--hold",
        nargs="+",
        default=[],
        metavar="TOPIC",
        help="Subscribe to these topics only once every --hold-until topic is subscribed "
        "and matched to a publisher (a lockstep plant that waits for the recorder on "
        "TOPIC then cannot start before the recorder holds the whole graph)",
    )
    p.add_argument(
        "--hold-until", nargs="+", default=[], metavar="TOPIC", help="The topics --hold waits for"
    )

    p = verbs.add_parser("info", help="Print information about a bag")
    p.add_argument("bag_path")

    p = verbs.add_parser("play", help="Republish the messages of a bag with their original timing")
    p.add_argument("bag_path")
    p.add_argument(
        "-r", "--rate", type=float, default=1.0, help="Rate factor (default: %(default)s)"
    )
    p.add_argument("--topics", nargs="+", default=None, help="Play only these topics")
    p.add_argument("-l", "--loop", action="store_true", help="Play the bag again and again")
    p.add_argument(
        "-d",
        "--delay",
        type=float,
        default=0.0,
        help="Seconds to wait after creating the publishers, for discovery (default: %(default)s)",
    )
    p.add_argument(
        "--wait-for-subscribers",
        type=float,
        nargs="?",
        const=10.0,
        default=None,
        metavar="S",
        help="Before playing, wait (at most S s, default 10) until every "
        "topic has a subscriber, e.g. a recorder or the autopilot",
    )
    p.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=100.0,
        default=None,
        metavar="HZ",
        help="Publish /clock at HZ (default 100) with the bag's time "
        "(a /clock recorded in the bag is republished anyway)",
    )

    p = verbs.add_parser(
        "reindex",
        help="Repair a bag whose recorder was killed: rewrite the "
        "storage file's index and metadata.yaml",
    )
    p.add_argument("bag_path")


def run(args: argparse.Namespace) -> int:
    """Dispatch to the verb.

    ``play`` ends with exit 0 on SIGINT / SIGTERM whatever their initial disposition
    (:func:`auv_bringup.tools.rosutil.run_stoppable`); ``record`` installs its own handlers.
    """
    if args.verb == "play":
        return run_stoppable(_play, args)
    return {"record": _record, "info": _info, "reindex": _reindex}[args.verb](args)


def _err(verb: str, text: str) -> int:
    print(f"auv bag {verb}: {text}", file=sys.stderr)
    return 1


# ----------------------------------------------------------------- record --
def ensure_type(typestore: Any, msgtype: str) -> None:
    """Register ``msgtype`` (and its dependencies) in a rosbags typestore from the installed .msg files.

    The Jazzy store already has the standard types; a project type is read from
    ``share/<pkg>/msg/<Type>.msg`` through the ament index.
    """
    pending = [msgtype]
    for _ in range(100):
        if not pending:
            return
        name = pending[-1]
        if name in typestore.fielddefs:
            pending.pop()
            continue

        pkg, kind, tname = name.split("/")
        text = (Path(get_package_share_directory(pkg)) / kind / f"{tname}.msg").read_text()
        types = get_types_from_msg(text, name)
        missing = []
        for _, fields in types.values():
            for _, ftype in fields:
                for dep in _nested_names(ftype):
                    if dep not in typestore.fielddefs and dep != name:
                        missing.append(dep)
        if missing:
            pending.extend(missing)
            continue
        typestore.register(types)
        pending.pop()
    raise ValueError(f"cannot resolve the definition of {msgtype}")


def _nested_names(ftype: Any) -> list[str]:
    """Message type names used by a rosbags field type tuple."""
    out: list[str] = []
    if isinstance(ftype, tuple):
        for item in ftype:
            if isinstance(item, str) and "/" in item:
                out.append(item)
            elif isinstance(item, tuple):
                out.extend(_nested_names(item))
    return out


class Recorder:
    """Subscribes (raw) to the wanted topics as they appear and writes them to a checkpointed bag."""

    def __init__(
        self,
        node: Any,
        writer: Any,
        typestore: Any,
        *,
        topics: list[str],
        record_all: bool,
        exclude: str | None,
        include_hidden: bool,
        hold: list[str] | None = None,
        hold_until: list[str] | None = None,
    ) -> None:
        self.node = node
        self.writer = writer
        self.typestore = typestore
        self.topics = set(topics)
        self.record_all = record_all
        self.exclude = re.compile(exclude) if exclude else None
        self.include_hidden = include_hidden
        self.subscriptions: dict[str, Any] = {}
        self.skipped: set[str] = set()
        self.count = 0
        self.hold = set(hold or [])
        self.hold_until = list(hold_until or [])

    def holding(self) -> bool:
        """True while a --hold-until topic is not subscribed or has no matched publisher yet."""
        if not self.hold:
            return False
        if all(
            t in self.subscriptions and self.subscriptions[t].get_publisher_count() >= 1
            for t in self.hold_until
        ):
            if self.hold_until:
                print(
                    f"Matched {', '.join(self.hold_until)}: subscribing to {', '.join(sorted(self.hold))}",
                    file=sys.stderr,
                    flush=True,
                )
            self.hold = set()
            return False
        return True

    def wanted(self, topic: str) -> bool:
        if topic in self.subscriptions or topic in self.skipped:
            return False
        if self.record_all:
            if not self.include_hidden and any(part.startswith("_") for part in topic.split("/")):
                return False
            return not (self.exclude and self.exclude.search(topic))
        return topic in self.topics

    def scan(self) -> None:
        """Subscribe to every wanted topic that has a publisher now."""
        holding = self.holding()
        for topic, types in self.node.get_topic_names_and_types():
            if not self.wanted(topic) or (holding and topic in self.hold):
                continue
            pubs = self.node.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            msgtype = types[0]
            if len(types) > 1:
                print(
                    f"[WARN] topic '{topic}' has several types {types}; recording {msgtype}",
                    file=sys.stderr,
                    flush=True,
                )
            try:
                msg_class = get_message_class(msgtype)
                ensure_type(self.typestore, msgtype)
            except (MessageTypeError, ValueError, OSError, LookupError) as exc:
                print(f"[WARN] not recording '{topic}': {exc}", file=sys.stderr, flush=True)
                self.skipped.add(topic)
                continue
            profiles = [p.qos_profile for p in pubs if p.topic_type == msgtype]
            conn = self.writer.add_connection(
                topic,
                msgtype,
                typestore=self.typestore,
                offered_qos_profiles=[qos_to_rosbags(p) for p in profiles],
            )
            qos = matching_subscription_qos(profiles, depth=2000)
            clock = self.node.get_clock()

            def on_message(raw: bytes, conn: Any = conn) -> None:
                self.writer.write(conn, clock.now().nanoseconds, raw)
                self.count += 1

            self.subscriptions[topic] = self.node.create_subscription(
                msg_class, topic, on_message, qos, raw=True
            )
            print(
                f"Subscribed to topic '{topic}' [{msgtype}] ({qos.reliability.name.lower()})",
                file=sys.stderr,
                flush=True,
            )


def _record(args: argparse.Namespace) -> int:
    if not args.all and not args.topics:
        return _err("record", "give topics to record, or -a for all")
    out = Path(args.output or datetime.datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    if out.exists():
        return _err("record", f"output folder '{out}' already exists")
    if args.flush_period <= 0:
        return _err("record", "--flush-period must be > 0")

    writer = CheckpointWriter(out, args.storage)
    writer.open()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    status = 0
    try:
        stop: list[int] = []

        def on_signal(signum, _frame):
            stop.append(signum)

        # our handlers, not rclpy's: rclpy's would shut the context down at once and lose
        # every message still queued in the subscriptions (a lockstep graph outruns the
        # recorder; its nodes may be gone already when the recorder is stopped)
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        with tool_node(
            "bag_record", use_sim_time=args.use_sim_time, signal_handlers=False
        ) as node:
            recorder = Recorder(
                node,
                writer,
                typestore,
                topics=[full_name(t) for t in args.topics],
                record_all=args.all,
                exclude=args.exclude,
                include_hidden=args.include_hidden_topics,
                hold=[full_name(t) for t in args.hold],
                hold_until=[full_name(t) for t in args.hold_until],
            )
            steady = Clock(clock_type=ClockType.STEADY_TIME)  # fires without /clock too
            timers = [
                node.create_timer(args.polling_interval, recorder.scan, clock=steady),
                node.create_timer(args.flush_period, writer.checkpoint, clock=steady),
            ]
            recorder.scan()
            writer.checkpoint()
            print(
                f"Recording to '{out}' ({args.storage}); stop with Ctrl-C or SIGTERM",
                file=sys.stderr,
                flush=True,
            )
            executor = EventsExecutor(context=node.context)
            executor.add_node(node)
            try:
                # bounded spins, not spin(): the loop re-checks the flag every 0.1 s; each call
                # takes every message of up to 0.1 s inside the executor (C++), not one per
                # Python iteration as spin_once() does (the future never completes)
                never = Future()
                while not stop and rclpy.ok(context=node.context):
                    executor.spin_until_future_complete(never, timeout_sec=0.1)
                for timer in timers:  # only the subscriptions run while draining
                    timer.cancel()
                drained = drain(executor, recorder, stop)
                if drained:
                    print(f"Drained {drained} queued messages", file=sys.stderr, flush=True)
            finally:
                signal.signal(signal.SIGINT, signal.SIG_IGN)  # finalize without interruption
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
                try:
                    executor.shutdown(timeout_sec=0)
                except Exception:  # noqa: BLE001 - the context may be shut down already
                    pass
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT / SIGTERM: the normal way to stop
    except Exception as exc:  # noqa: BLE001 - finalize what we have, then report
        print(f"auv bag record: error: {exc}", file=sys.stderr)
        status = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        writer.close()
    print(
        f"Recording stopped: {sum(writer.counts.values())} messages on "
        f"{len(writer.connections)} topics in '{out}'",
        file=sys.stderr,
        flush=True,
    )
    return status


DRAIN_IDLE = 0.005
"""A wait of this many seconds without a message ends the drain: the queues are empty."""
DRAIN_MAX = 2.0
"""Longest drain, s (a second signal ends it at once)."""


def drain(executor: Any, recorder: Recorder, stop: list[int]) -> int:
    """After the first stop signal: take what the subscriptions still hold; the number taken.

    A queue with messages makes ``spin_once`` return at once; the first wait of
    :data:`DRAIN_IDLE` s that brings none ends the drain (a live graph at 100 Hz leaves such
    gaps between its steps, so the recorder stops within milliseconds there). Also ends after
    :data:`DRAIN_MAX` s or at a second signal. Without it, a recorder that has fallen behind
    (a burst, a fast lockstep run) loses what its subscriptions hold when it is stopped
    (tests/test_tools_bag.py).
    """
    first = len(stop)
    start = time.monotonic()
    initial = recorder.count
    while len(stop) == first and time.monotonic() - start < DRAIN_MAX:
        before = recorder.count
        executor.spin_once(timeout_sec=DRAIN_IDLE)
        if recorder.count == before:  # nothing came in a full wait: the queues are empty
            break
    return recorder.count - initial


# ------------------------------------------------------------------- info --
def _format_time(ns: int) -> str:
    dt = datetime.datetime.fromtimestamp(ns // 1_000_000_000)
    return (
        f"{dt.strftime('%b %e %Y %H:%M:%S')}.{ns % 1_000_000_000:09d} "
        f"({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})"
    )


def _size(nbytes: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if nbytes < 1024 or unit == "GiB":
            return f"{nbytes:.1f} {unit}" if unit != "B" else f"{nbytes} B"
        nbytes /= 1024
    return ""


def bag_info_text(bag: Path) -> str:
    """The text of ``auv bag info`` (the layout of ``ros2 bag info``)."""
    with Reader(bag) as reader:
        files = [bag / Path(name).name for name in _bag_info(bag)["relative_file_paths"]]
        size = sum(p.stat().st_size for p in files if p.exists())
        count = reader.message_count
        start = reader.start_time if count else 0
        # rosbags reports end = last stamp + 1 ns; ros2 bag info shows the last stamp
        end = reader.end_time - 1 if count else 0
        duration = end - start if count else 0
        lines = [
            "",
            f"Files:             {', '.join(p.name for p in files)}",
            f"Bag size:          {_size(size)}",
            f"Storage id:        {_storage_id(bag)}",
            f"ROS Distro:        {reader.ros_distro or ''}",
            f"Duration:          {duration // 1_000_000_000}.{duration % 1_000_000_000:09d}s",
            f"Start:             {_format_time(start)}",
            f"End:               {_format_time(end)}",
            f"Messages:          {count}",
        ]
        topics = [
            f"Topic: {c.topic} | Type: {c.msgtype} | Count: {c.msgcount} | "
            f"Serialization Format: {c.ext.serialization_format}"
            for c in reader.connections
        ]
    for i, t in enumerate(topics):
        lines.append(("Topic information: " if i == 0 else " " * 19) + t)
    if not topics:
        lines.append("Topic information: ")
    lines.append("Service:           0")
    lines.append("Service information: ")
    return "\n".join(lines)


def _bag_info(bag: Path) -> dict[str, Any]:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _storage_id(bag: Path) -> str:
    return str(_bag_info(bag)["storage_identifier"])


def _info(args: argparse.Namespace) -> int:
    bag = Path(args.bag_path)
    if not (bag / "metadata.yaml").exists():
        return _err(
            "info",
            f"'{bag}' has no metadata.yaml; if its recorder was killed, "
            f"run 'auv bag reindex {bag}'",
        )

    try:
        print(bag_info_text(bag))
    except ReaderError as exc:
        return _err("info", f"cannot read '{bag}': {exc}; try 'auv bag reindex {bag}'")
    return 0


def _reindex(args: argparse.Namespace) -> int:
    try:
        counts = reindex(args.bag_path)
    except (ValueError, OSError) as exc:
        return _err("reindex", str(exc))
    for topic, n in sorted(counts.items()):
        print(f"{topic}: {n} messages")
    print(f"Reindexed '{args.bag_path}': {sum(counts.values())} messages")
    return 0


# ------------------------------------------------------------------- play --
PLAY_HISTORY_DEPTH = 1000
"""Samples each player publisher keeps for retransmission.

``--wait-for-subscribers`` sees the subscriber matched on the publisher's side; the
subscriber may match the publisher a little later and drop what arrives before.  A
reliable publisher resends those samples while it still holds them, where the recorded
depth (often 10) lets the first ones go (docs/tools.md).  1000 covers 2.5 s of odometry
played at 4× (400 msg/s); KEEP_LAST never blocks the player, and the depth does not enter
QoS matching.
"""


def _qos_from_offered(offered: list[Any]) -> Any:
    """A publisher QoS reproducing the recorded publishers' reliability and durability."""
    reliable = all(q.reliability.name != "BEST_EFFORT" for q in offered)
    transient = bool(offered) and all(q.durability.name == "TRANSIENT_LOCAL" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=PLAY_HISTORY_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


PLAY_FLUSH_TIMEOUT = 5.0
"""Longest wait, s, at the end of ``play`` for the reliable subscribers to acknowledge."""


def _play(args: argparse.Namespace) -> int:
    """Republish the bag; at the end, wait for the reliable subscribers' acknowledgements.

    Destroying a publisher right after its last ``publish`` drops that sample for a
    reliable subscriber that has not acknowledged it yet, so the node's publishers are
    flushed first (at most
    :data:`PLAY_FLUSH_TIMEOUT` s). A stop signal ends the playing at once, without it.
    """
    bag = Path(args.bag_path)
    if not (bag / "metadata.yaml").exists():
        return _err("play", f"'{bag}' has no metadata.yaml; run 'auv bag reindex {bag}' first")
    if args.rate <= 0:
        return _err("play", "--rate must be > 0")

    wanted = None if args.topics is None else {full_name(t) for t in args.topics}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return _err("play", "no topics to play")
        messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages(connections=conns)]
    if not messages:
        return _err("play", "no messages to play")
    with tool_node("bag_play") as node:
        publishers: dict[str, Any] = {}
        for c in conns:
            if c.topic in publishers:
                continue
            try:
                cls = get_message_class(c.msgtype)
            except MessageTypeError as exc:
                print(f"[WARN] not playing '{c.topic}': {exc}", file=sys.stderr)
                continue
            publishers[c.topic] = node.create_publisher(
                cls, c.topic, _qos_from_offered(c.ext.offered_qos_profiles)
            )
        clock_pub = None
        if args.clock is not None and "/clock" not in publishers:
            clock_pub = node.create_publisher(ClockMsg, "/clock", QoSProfile(depth=10))
        if args.wait_for_subscribers is not None:
            print(
                f"Waiting up to {args.wait_for_subscribers:g} s for a subscriber on each of "
                f"{sorted(publishers)}",
                file=sys.stderr,
                flush=True,
            )
            deadline = time.monotonic() + args.wait_for_subscribers
            while time.monotonic() < deadline and not all(
                p.get_subscription_count() > 0 for p in publishers.values()
            ):
                sleep(0.05)
            missing = [t for t, p in publishers.items() if p.get_subscription_count() == 0]
            if missing:
                print(
                    f"[WARN] no subscriber on {missing} after {args.wait_for_subscribers:g} s; "
                    f"playing anyway",
                    file=sys.stderr,
                )
        sleep(max(0.0, args.delay))
        t0 = messages[0][1]
        published = 0
        stopped = False
        passes = 0
        try:
            while True:
                passes += 1
                print(
                    f"Playing {len(messages)} messages from '{bag}' (pass {passes})",
                    file=sys.stderr,
                    flush=True,
                )
                wall0 = time.monotonic()
                next_clock = wall0
                for topic, stamp, raw in messages:
                    target = wall0 + (stamp - t0) * 1e-9 / args.rate
                    while True:
                        if not rclpy.ok():
                            raise ExternalShutdownException()
                        now = time.monotonic()
                        if clock_pub is not None and now >= next_clock:
                            bag_ns = t0 + int((now - wall0) * args.rate * 1e9)
                            msg = ClockMsg()
                            msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
                            clock_pub.publish(msg)
                            next_clock += 1.0 / args.clock
                        wait = target - now
                        if clock_pub is not None:
                            wait = min(wait, next_clock - now)
                        if wait <= 0 and now >= target:
                            break
                        sleep(min(max(wait, 0.0), 0.05))
                    pub = publishers.get(topic)
                    if pub is not None:
                        pub.publish(raw)
                        published += 1
                if not args.loop:
                    break
        except (KeyboardInterrupt, ExternalShutdownException):
            stopped = True
        if not stopped:
            flushed = flush_publishers([node], PLAY_FLUSH_TIMEOUT)
            if not flushed:
                print(
                    f"[WARN] a reliable subscriber had not acknowledged every message "
                    f"{PLAY_FLUSH_TIMEOUT:g} s after the last one",
                    file=sys.stderr,
                )
    print(f"Played {published} messages from '{bag}'", file=sys.stderr)
    return 0
