"""The Foxglove bridge (``auv foxglove``): the graph's topics over Foxglove's WebSocket protocol.

The bridge is a hidden tool node and a ``foxglove-sdk`` WebSocket server. Every graph
topic with a publisher becomes a channel, advertised with the topic's type as a
``ros2msg`` schema (the type's .msg text and its dependencies, the text rosbag2 writes
into an MCAP bag) and message encoding ``cdr``. The node subscribes to a topic only while
a client is subscribed to its channel, with ``raw=True``, and forwards the serialized CDR
bytes unchanged: nothing is deserialized in Python, and the Foxglove app decodes the live
stream as it decodes a bag of ``auv bag record``, so one layout serves both.

Each message's log time is the node's clock at receipt (the ``/clock`` time under
``use_sim_time``, like ``auv bag record --use-sim-time``); under sim time the server also
announces that time to its clients (the protocol's ``time`` capability).

The server binds 127.0.0.1 unless asked otherwise (``auv foxglove --expose``): the graph's
topics reach no other machine by accident (docs/foxglove.md).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterable

import foxglove
from foxglove import Channel, Schema
from foxglove.websocket import Capability, ChannelView, Client
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.task import Future
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from auv_bringup.tools.bag import ensure_type
from auv_bringup.tools.msgutil import (
    MessageTypeError,
    get_message_class,
    matching_subscription_qos,
)
from auv_bringup.tools.rosutil import check_stop, tool_node

TIME_BROADCAST_HZ = 30.0
"""Hz (steady clock) at which the sim time is announced to the clients (the app draws ≤ 60)."""
SUBSCRIPTION_DEPTH = 1000
"""Queue of each ROS subscription: a lockstep graph outruns the bridge in bursts."""
RECONCILE_PERIOD = 0.05
"""s (steady clock) between checks for a client's (un)subscription (the EventsExecutor has no
guard conditions to be woken by)."""


# ------------------------------------------------------------------ functional core --
def served(topic: str, selected: set[str] | None, include_hidden: bool) -> bool:
    """Whether ``topic`` becomes a channel: one of ``selected`` (None: all); hidden on request."""
    if selected is not None:
        return topic in selected
    return include_hidden or not any(part.startswith("_") for part in topic.split("/"))


def ros2msg_schema(typestore: Typestore, msgtype: str) -> bytes:
    """The ``ros2msg`` schema of ``msgtype`` (e.g. ``nav_msgs/msg/Odometry``).

    Its .msg text, then each type it uses after a line of 80 ``=`` and ``MSG: pkg/Type``:
    the text rosbag2 stores in an MCAP bag. A project type is read from the installed .msg
    files; ValueError / LookupError name a type that cannot be resolved.
    """
    ensure_type(typestore, msgtype)
    text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class SubscriberCount:
    """Which channels have a client: written from the server's thread, read by the node's.

    The WebSocket server calls :meth:`add` and :meth:`remove` from its own thread (a client
    subscribing, unsubscribing or disconnecting); the ROS executor reads :meth:`changed` and
    :meth:`wanted`.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._clients: dict[int, set[int]] = {}
        self._changed = False

    def add(self, channel_id: int, client_id: int) -> None:
        with self._lock:
            self._clients.setdefault(channel_id, set()).add(client_id)
            self._changed = True

    def remove(self, channel_id: int, client_id: int) -> None:
        with self._lock:
            clients = self._clients.get(channel_id, set())
            clients.discard(client_id)
            if not clients:
                self._clients.pop(channel_id, None)
            self._changed = True

    def changed(self) -> bool:
        """True once after each :meth:`add` / :meth:`remove` (the flag is cleared)."""
        with self._lock:
            changed, self._changed = self._changed, False
            return changed

    def wanted(self) -> set[int]:
        """Ids of the channels with at least one subscribed client."""
        with self._lock:
            return set(self._clients)


# ------------------------------------------------------------------------ ROS shell --
class Listener:
    """The server's listener (``foxglove.websocket.ServerListener``): notes (un)subscriptions only;
    the node acts on them from its executor's thread (rclpy is called from that thread alone)."""

    def __init__(self, counts: SubscriberCount) -> None:
        self._counts = counts

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._counts.add(channel.id, client.id)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._counts.remove(channel.id, client.id)


class Bridge:
    """A channel per served topic; a raw ROS subscription per channel a client watches.

    Parameters
    ----------
    node : rclpy.node.Node
        The tool node; its clock (ROS time: ``/clock`` under ``use_sim_time``) stamps the log time.
    typestore : Typestore
        Where the ``ros2msg`` schemas come from.
    counts : SubscriberCount
        The clients' subscriptions, kept by :class:`Listener`.
    topics : iterable of str or None
        Topics to serve (absolute names); None: every topic with a publisher.
    include_hidden : bool
        With ``topics`` None, also hidden topics.
    """

    def __init__(
        self,
        node: Node,
        typestore: Typestore,
        counts: SubscriberCount,
        *,
        topics: Iterable[str] | None,
        include_hidden: bool,
    ) -> None:
        self.node = node
        self.typestore = typestore
        self.counts = counts
        self.selected = None if topics is None else set(topics)
        self.include_hidden = include_hidden
        self.channels: dict[str, Channel] = {}
        self.types: dict[str, str] = {}
        self.subscriptions: dict[str, Subscription] = {}
        self.skipped: set[str] = set()
        self.forwarded = 0

    def scan(self) -> None:
        """Advertise a channel for each served topic with a publisher; close those left without."""
        names = dict(self.node.get_topic_names_and_types())
        for topic, types in names.items():
            if (
                topic in self.channels
                or topic in self.skipped
                or not served(topic, self.selected, self.include_hidden)
            ):
                continue
            if not self.node.get_publishers_info_by_topic(topic):
                continue
            msgtype = types[0]
            try:
                schema = Schema(
                    name=msgtype, encoding="ros2msg", data=ros2msg_schema(self.typestore, msgtype)
                )
            except (MessageTypeError, ValueError, OSError, LookupError) as exc:
                print(
                    f"[WARN] not serving '{topic}' [{msgtype}]: {exc}", file=sys.stderr, flush=True
                )
                self.skipped.add(topic)
                continue
            self.channels[topic] = Channel(topic, message_encoding="cdr", schema=schema)
            self.types[topic] = msgtype
            print(f"Serving '{topic}' [{msgtype}]", file=sys.stderr, flush=True)
        gone = [t for t in self.channels if t not in names or not self.node.count_publishers(t)]
        for topic in gone:
            self._unsubscribe(topic)
            self.channels.pop(topic).close()
            print(f"Closed '{topic}' (no publisher left)", file=sys.stderr, flush=True)
        self.reconcile()

    def on_tick(self) -> None:
        """Reconcile when a client (un)subscribed since the last tick."""
        if self.counts.changed():
            self.reconcile()

    def reconcile(self) -> None:
        """Subscribe to each topic a client watches, unsubscribe from the others."""
        wanted = self.counts.wanted()
        for topic, channel in self.channels.items():
            if channel.id() in wanted and topic not in self.subscriptions:
                self._subscribe(topic, channel)
            elif channel.id() not in wanted and topic in self.subscriptions:
                self._unsubscribe(topic)

    def _subscribe(self, topic: str, channel: Channel) -> None:
        # the publishers' reliability and durability (a reliable reader never matches a
        # best-effort writer)
        profiles = [p.qos_profile for p in self.node.get_publishers_info_by_topic(topic)]
        qos = matching_subscription_qos(profiles, depth=SUBSCRIPTION_DEPTH)
        clock = self.node.get_clock()

        def forward(raw: bytes, channel: Channel = channel) -> None:
            channel.log(raw, log_time=clock.now().nanoseconds)
            self.forwarded += 1

        self.subscriptions[topic] = self.node.create_subscription(
            get_message_class(self.types[topic]), topic, forward, qos, raw=True
        )
        print(
            f"Subscribed to '{topic}' ({qos.reliability.name.lower()})",
            file=sys.stderr,
            flush=True,
        )

    def _unsubscribe(self, topic: str) -> None:
        subscription = self.subscriptions.pop(topic, None)
        if subscription is not None:
            self.node.destroy_subscription(subscription)
            print(f"Unsubscribed from '{topic}'", file=sys.stderr, flush=True)


def serve(
    *,
    host: str,
    port: int,
    topics: list[str] | None,
    use_sim_time: bool,
    include_hidden: bool,
    polling_interval: float,
) -> int:
    """Run the bridge until a stop signal (``KeyboardInterrupt`` from :func:`check_stop`).

    Prints ``Foxglove bridge listening on ws://HOST:PORT`` on stdout once the server is up
    (with ``port`` 0, the port the system chose). Returns 1 if the server cannot start.
    """
    with tool_node("foxglove", use_sim_time=use_sim_time) as node:
        counts = SubscriberCount()
        bridge = Bridge(
            node,
            get_typestore(Stores.ROS2_JAZZY),
            counts,
            topics=topics,
            include_hidden=include_hidden,
        )
        try:
            server = foxglove.start_server(
                name="auv",
                host=host,
                port=port,
                capabilities=[Capability.Time] if use_sim_time else [],
                supported_encodings=["cdr"],
                server_listener=Listener(counts),
            )
        except RuntimeError as exc:
            print(f"auv foxglove: error: cannot serve on {host}:{port}: {exc}", file=sys.stderr)
            return 1
        try:
            steady = Clock(clock_type=ClockType.STEADY_TIME)  # fires without /clock too
            node.create_timer(polling_interval, bridge.scan, clock=steady)
            node.create_timer(RECONCILE_PERIOD, bridge.on_tick, clock=steady)
            if use_sim_time:
                clock = node.get_clock()
                node.create_timer(
                    1.0 / TIME_BROADCAST_HZ,
                    lambda: server.broadcast_time(clock.now().nanoseconds),
                    clock=steady,
                )
            bridge.scan()
            mode = " (sim time)" if use_sim_time else ""
            print(f"Foxglove bridge listening on ws://{host}:{server.port}{mode}", flush=True)
            executor = EventsExecutor(context=node.context)
            executor.add_node(node)
            never = Future()
            try:
                while True:  # bounded spins: a stop signal is seen within 0.1 s
                    check_stop()
                    executor.spin_until_future_complete(never, timeout_sec=0.1)
            finally:
                executor.shutdown(timeout_sec=0)
        finally:
            server.stop()
            print(
                f"auv foxglove: forwarded {bridge.forwarded} messages on "
                f"{len(bridge.channels)} channels",
                file=sys.stderr,
                flush=True,
            )
    return 0
