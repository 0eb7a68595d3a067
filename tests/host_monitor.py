"""A watcher on one host of the graph: what the vehicle's computer sees, logged as it comes.

Plain rclpy, nothing of ``src/``. It subscribes ``/auv/odometry`` (reliable),
``/cage/odometry`` (best-effort, as the autopilot of the two-host deployment takes it),
``/depth_autopilot/capture_ready`` (reliable, transient local) and ``/diagnostics``, and writes, line-buffered, ``odometry.csv`` (stamp s, z m, arrival s) and
``cage.csv`` (arrival s, stamp s, depth m) in ``--out``; arrival times are epoch seconds of
this machine's clock. It prints one line per event, with the epoch time, for a test to wait
on:

* ``monitor: up T`` once subscribed;
* ``monitor: odometry T`` / ``monitor: cage T`` at the first message of each;
* ``monitor: capture_ready true|false T`` at every change (the latched value first);
* ``monitor: KEY VALUE T`` when one of the autopilot's ``/diagnostics`` values
  :data:`WATCHED` changes (``capture_reason``: why the go/no-go is false, empty when true).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from stop_flag import spin_until_stopped, stop_on_signals

RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
WATCHED = ("capture_reason", "cage_model", "internal_model_dropped")
"""The autopilot's diagnostic values reported at each change."""
BEST_EFFORT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def stamp_s(message: Odometry) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


class HostMonitor(Node):
    """Logs the vehicle's and the cage's odometry and the capture go/no-go of one host."""

    def __init__(self, out: Path) -> None:
        super().__init__("host_monitor")
        out.mkdir(parents=True, exist_ok=True)
        self._odometry = open(out / "odometry.csv", "w", buffering=1)
        self._odometry.write("stamp,z,arrival\n")
        self._cage = open(out / "cage.csv", "w", buffering=1)
        self._cage.write("arrival,stamp,depth\n")
        self._capture: bool | None = None
        self._values: dict[str, str] = {}
        self.create_subscription(Odometry, "/auv/odometry", self._on_odometry, RELIABLE)
        # as the autopilot takes a cage across a link: no backlog resent after an outage
        self.create_subscription(Odometry, "/cage/odometry", self._on_cage, BEST_EFFORT)
        self.create_subscription(Bool, "/depth_autopilot/capture_ready", self._on_capture, LATCHED)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, RELIABLE)
        print(f"monitor: up {time.time():.6f}", flush=True)

    def _on_odometry(self, message: Odometry) -> None:
        now = time.time()
        if self._odometry.tell() == len("stamp,z,arrival\n"):
            print(f"monitor: odometry {now:.6f}", flush=True)
        self._odometry.write(
            f"{stamp_s(message):.6f},{message.pose.pose.position.z!r},{now:.6f}\n"
        )

    def _on_cage(self, message: Odometry) -> None:
        now = time.time()
        if self._cage.tell() == len("arrival,stamp,depth\n"):
            print(f"monitor: cage {now:.6f}", flush=True)
        self._cage.write(f"{now:.6f},{stamp_s(message):.6f},{message.pose.pose.position.z!r}\n")

    def _on_capture(self, message: Bool) -> None:
        if message.data != self._capture:
            self._capture = bool(message.data)
            print(
                f"monitor: capture_ready {str(self._capture).lower()} {time.time():.6f}",
                flush=True,
            )

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name != "depth_autopilot":
                continue
            for pair in status.values:
                if pair.key in WATCHED and self._values.get(pair.key) != pair.value:
                    self._values[pair.key] = pair.value
                    print(f"monitor: {pair.key} {pair.value} {time.time():.6f}", flush=True)

    def close(self) -> None:
        self._odometry.close()
        self._cage.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="directory of the CSV logs")
    args = parser.parse_args()
    rclpy.init()
    node = HostMonitor(Path(args.out))
    stop = stop_on_signals()
    try:
        spin_until_stopped(node, stop)
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
