"""Stand-in nodes for the tools' tests: known values on the graph's topics, known parameters.

Run as a script::

    python tests/standin_nodes.py publisher [--rate 100] [--late-after 1.0]
    python tests/standin_nodes.py params

``publisher`` (node ``standin_publisher``) publishes, every 1/rate s, message k = 0, 1, 2, ...:

* /auv/odometry (Odometry, RELIABLE): stamp = node clock, frame odom_ned / base_link_frd,
  position.x = k, z = depth(t) = 10 + 0.5 sin(0.5 t) with t = k / rate, pitch θ = 0.1 sin(t)
  as qy = sin(θ/2), qw = cos(θ/2), linear.x = 1.5, linear.z = w = dz/dt, angular.y = q = dθ/dt;
* /cage/odometry (Odometry, RELIABLE): position.x = k, z = 10.0, linear.z = 0.0;
* /auv/plane_angle_cmd (Float64, RELIABLE): data = plane(t) = 0.5 sin(2 t) clipped to ±0.4;
* /standin/best_effort (Float64, BEST_EFFORT): data = k;
* /diagnostics (DiagnosticArray, RELIABLE) at rate / 10: one status, level = k % 3 (a byte);
* with ``--late-after S``: /standin/late (std_msgs/String, RELIABLE) from S s on, data = "late k".

``params`` (node ``param_standin``) declares kp (double 0.4, range [0, 1]), count (int 3),
mode (string "pd"), enabled (bool true), and rejects mode values other than pd / lqr / smc
with the reason ``mode must be one of pd, lqr, smc``.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from events import Watched
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String
from stop_flag import spin_until_stopped, stop_on_signals

RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
BEST_EFFORT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
PLANE_LIMIT = 0.4
PROGRESS_EVERY = 10
"""The publisher prints ``standin published k`` every this many messages."""
MODES = ("pd", "lqr", "smc")


def depth(t: float) -> float:
    """Vehicle depth of the stand-in, m."""
    return 10.0 + 0.5 * math.sin(0.5 * t)


def heave(t: float) -> float:
    """dz/dt, m/s."""
    return 0.25 * math.cos(0.5 * t)


def pitch(t: float) -> float:
    """θ, rad."""
    return 0.1 * math.sin(t)


def pitch_rate(t: float) -> float:
    """q = dθ/dt, rad/s."""
    return 0.1 * math.cos(t)


def plane(t: float) -> float:
    """Commanded plane angle, rad (saturates at ±0.4)."""
    return max(-PLANE_LIMIT, min(PLANE_LIMIT, 0.5 * math.sin(2.0 * t)))


class StandinPublisher(Node):
    """Publishes the known sequences listed in the module docstring."""

    def __init__(self, rate: float, late_after: float | None) -> None:
        super().__init__("standin_publisher")

        self._odom_pub = self.create_publisher(Odometry, "/auv/odometry", RELIABLE)
        self._cage_pub = self.create_publisher(Odometry, "/cage/odometry", RELIABLE)
        self._plane_pub = self.create_publisher(Float64, "/auv/plane_angle_cmd", RELIABLE)
        self._be_pub = self.create_publisher(Float64, "/standin/best_effort", BEST_EFFORT)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self._late_pub = None
        self._string = String
        self._late_after = late_after
        self._rate = rate
        self._k = 0
        self._start_ns = self.get_clock().now().nanoseconds
        # a thread on absolute deadlines rather than an rclpy timer: a timer that runs late
        # skips ticks (the rate drops on a loaded machine); this catches up instead
        self._running = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        period = 1.0 / self._rate
        deadline = time.monotonic()
        while self._running and rclpy.ok():
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                self._tick()
            except Exception:  # noqa: BLE001 - context shut down under our feet at exit
                if not rclpy.ok():
                    return
                raise

    def destroy_node(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        super().destroy_node()

    def _tick(self) -> None:
        k = self._k
        t = k / self._rate
        now = self.get_clock().now()
        stamp = now.to_msg()

        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = "odom_ned"
        odom.child_frame_id = "base_link_frd"
        odom.pose.pose.position.x = float(k)
        odom.pose.pose.position.z = depth(t)
        theta = pitch(t)
        odom.pose.pose.orientation.y = math.sin(theta / 2.0)
        odom.pose.pose.orientation.w = math.cos(theta / 2.0)
        odom.twist.twist.linear.x = 1.5
        odom.twist.twist.linear.z = heave(t)
        odom.twist.twist.angular.y = pitch_rate(t)
        self._odom_pub.publish(odom)

        cage = Odometry()
        cage.header.stamp = stamp
        cage.header.frame_id = "odom_ned"
        cage.child_frame_id = "cage_frd"
        cage.pose.pose.position.x = float(k)
        cage.pose.pose.position.z = 10.0
        cage.pose.pose.orientation.w = 1.0
        self._cage_pub.publish(cage)

        self._plane_pub.publish(Float64(data=plane(t)))
        self._be_pub.publish(Float64(data=float(k)))

        if k % 10 == 0:
            diag = DiagnosticArray()
            diag.header.stamp = stamp
            diag.status = [
                DiagnosticStatus(
                    level=bytes([k // 10 % 3]),
                    name="standin: loop",
                    message="ok",
                    hardware_id="standin",
                    values=[KeyValue(key="k", value=str(k))],
                )
            ]
            self._diag_pub.publish(diag)

        if (
            self._late_after is not None
            and (now.nanoseconds - self._start_ns) * 1e-9 >= self._late_after
        ):
            if self._late_pub is None:
                self._late_pub = self.create_publisher(self._string, "/standin/late", RELIABLE)
            self._late_pub.publish(self._string(data=f"late {k}"))
        if k % PROGRESS_EVERY == 0:
            print(f"standin published {k}", flush=True)  # the tests' clock: messages, not seconds
        self._k += 1


class ParamStandin(Node):
    """Parameters of the four types, a floating_point_range and an on-set veto."""

    def __init__(self) -> None:
        super().__init__("param_standin")

        self.add_on_set_parameters_callback(self._validate)
        self.declare_parameter(
            "kp",
            0.4,
            ParameterDescriptor(
                description="gain",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0)],
            ),
        )
        self.declare_parameter("count", 3)
        self.declare_parameter("mode", "pd")
        self.declare_parameter("enabled", True)

    def _validate(self, params):
        for param in params:
            if param.name == "mode" and param.value not in MODES:
                return SetParametersResult(
                    successful=False, reason=f"mode must be one of {', '.join(MODES)}"
                )
        return SetParametersResult(successful=True)


# ------------------------------------------------------- test helpers -----
STANDIN = Path(__file__).resolve()


class LineReader(Watched):
    """:class:`events.Watched` with the stand-ins' vocabulary: lines without their newline, a
    final ``"<EOF>"``, waits for a line containing a text or for a published message number."""

    @property
    def lines(self) -> list[str]:
        with self._changed:
            body = [line.rstrip("\n") for line in self._lines if line]
            return body + ["<EOF>"] if self._ended() else body

    def wait_for(self, text: str, timeout: float = 15.0) -> str:
        """The first line containing ``text`` (``"<EOF>"``: the end of the output)."""
        if text == "<EOF>":
            self.wait_until(lambda lines: bool(lines) and lines[-1] == "", "the end", timeout)
            return text
        return self.wait_until(
            lambda lines: next((line.rstrip("\n") for line in lines if text in line), None),
            f"a line with {text!r}",
            timeout,
        )

    def wait_published(self, count: int, timeout: float = 60.0) -> int:
        """Block until the stand-in publisher printed that it published message ``count``."""

        def found(lines: list[str]) -> list[int] | None:
            number = _last_published(lines)
            return [number] if number >= count else None

        return self.wait_until(found, f"the stand-in's message {count}", timeout)[0]

    def published(self) -> int:
        """The last message number the stand-in printed (-1 before any)."""
        with self._changed:
            return _last_published(self._lines)

    def text(self) -> str:
        return "\n".join(self.lines)


def _last_published(lines: list[str]) -> int:
    for line in reversed(lines):
        if line.startswith("standin published "):
            return int(line.split()[-1])
    return -1


def tools_ros_env() -> dict[str, str]:
    """conftest's ``make_ros_env``: a locked domain of its own, released after the test."""
    from conftest import make_ros_env  # noqa: PLC0415 (this file also runs as a script)

    return make_ros_env()


def start(processes, env: dict[str, str], *cmd: str) -> tuple[subprocess.Popen, LineReader]:
    """Start a child through the conftest ProcessGroup; its output is read by a LineReader."""
    proc = processes.start(list(cmd), env)
    return proc, LineReader(proc)


def start_standin(processes, env: dict[str, str], kind: str = "publisher", *extra: str):
    """Start a stand-in node and wait until it runs."""
    proc, reader = start(processes, env, sys.executable, str(STANDIN), kind, *extra)
    reader.wait_for("standin ready")
    return proc, reader


def auv_cmd(*args: str) -> list[str]:
    """The command line of ``auv ARGS`` run with this interpreter."""
    return [sys.executable, "-m", "auv_bringup.cli", *args]


def auv(env: dict[str, str], *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    """Run ``auv ARGS`` to completion; stdout and stderr captured separately.

    The result also carries ``elapsed``: its wall time in s, start-up included.
    """
    started = time.monotonic()
    result = subprocess.run(
        auv_cmd(*args), env=env, capture_output=True, text=True, timeout=timeout
    )
    result.elapsed = time.monotonic() - started
    return result


def auv_many(
    env: dict[str, str], *commands: tuple[str, ...], timeout: float = 30.0
) -> list[subprocess.CompletedProcess]:
    """Run several ``auv`` commands at once (they mostly wait for discovery); results in order."""
    with ThreadPoolExecutor(max_workers=len(commands)) as pool:
        return list(pool.map(lambda c: auv(env, *c, timeout=timeout), commands))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("kind", choices=["publisher", "params"])
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--late-after", type=float, default=None)
    args = parser.parse_args(argv)
    rclpy.init()
    node = (
        StandinPublisher(args.rate, args.late_after)
        if args.kind == "publisher"
        else ParamStandin()
    )
    stop = stop_on_signals()
    print("standin ready", flush=True)
    try:
        spin_until_stopped(node, stop)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
