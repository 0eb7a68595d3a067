"""A foreign vehicle driver: a vehicle the project did not write, on the topic contract only.

It shares no code with the project (it imports nothing of ``src/``): its own nonlinear
diving model, built from the numbers of ``config/vehicle.yaml`` read as data, with
sin/cos kinematics, a sin θ restoring moment, quadratic heave and pitch damping, trim
(a constant heave force and pitch moment), an optional first-order plane servo, its own
plane angle and rate limits and its own RK4 integrator (4 sub-steps per step).

Clocks:

* ``--clock wall`` (real time): a wall timer steps the model at ``--rate``; stamps are
  start + k/rate (the model keeps its own fixed step, catching up after a stall).
* ``--clock sim`` (lockstep): the driver owns ``/clock``. Step k: publish the odometry
  stamped t_k, then ``/clock`` = t_k, wait for the command that answers it, integrate
  over [t_k, t_k+1] with that command. An unanswered step is re-sent every
  ``RESEND`` wall seconds (a subscriber that matched late); the re-send is the same
  message, which the autopilot ignores. With ``--wait-for-cage-ticks`` a step is answered
  only once the foreign cage node (tests/foreign_cage_node.py) has also echoed t_k.

Topics: publishes ``/auv/odometry`` (nav_msgs/Odometry, RELIABLE) in NED/FRD (``odom_ned`` /
``base_link_frd``) or REP-103 ENU/FLU (``odom`` / ``base_link``); takes
``/auv/plane_angle_cmd`` (std_msgs/Float64, rad). Logs one CSV row per step (``--log``):
stamp, true [q, θ, w, z], applied plane, last command, commands received, fault, and the
last ``/depth_autopilot/state_estimate`` depth (with ``--log-estimate``; else NaN); every
``depth_autopilot`` status of ``/diagnostics`` goes to ``<log>.diag`` (clock time, level,
message).

Faults (wall clock only: a dropped message gets no answer, so lockstep would wait):
``--faults`` is a comma list of ``kind@start`` or ``kind@start/length`` (s after step 0):
``nan`` (position.z NaN), ``inf`` (angular.y inf), ``depth`` (z = 5000 m), ``pitch``
(θ = 70°), ``frame`` (``map_ned`` / ``base_link``), ``duplicate`` (the previous stamp with
the new state), ``old`` (stamp 0.2 s back), ``stale`` (nothing published). ``repeat``
(every odometry published twice) works with both clocks.
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

VEHICLE_FILE = (
    Path(__file__).resolve().parents[1] / "src" / "auv_bringup" / "config" / "vehicle.yaml"
)
RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
RESEND = 0.5
"""s of wall time before an unanswered lockstep step is sent again."""
SUBSTEPS = 4
HEAVE_DRAG = 50.0
"""Quadratic heave damping, force units per (m/s)²: ~6 % of the linear term at 0.5 m/s."""
PITCH_DRAG = 100.0
"""Quadratic pitch damping, moment units per (rad/s)²."""


class ForeignVehicle:
    """The nonlinear diving model, state [q, θ, w, z] (NED, FRD), with its own RK4."""

    def __init__(
        self, perturb: float, heave_force: float, pitch_moment: float, servo_tau: float
    ) -> None:
        data = yaml.safe_load(VEHICLE_FILE.read_text())
        mass = np.array(data["mass_matrix"], dtype=float)
        system = np.array(data["system_matrix"], dtype=float)
        control = np.array(data["input_matrix"], dtype=float)
        # coefficient errors: hydrodynamic entries of the force rows alternately +p / -p, planes -p
        for n, (row, col) in enumerate([(0, 0), (0, 1), (0, 2), (2, 0), (2, 2)]):
            system[row, col] *= 1.0 + (perturb if n % 2 == 0 else -perturb)
        self.inverse_mass = np.linalg.inv(mass)
        self.system = system
        self.control = control * (1.0 - perturb)
        self.speed = float(data["forward_speed"])
        self.plane_limit = float(data["plane_limit"])
        self.rate_limit = float(data["plane_rate_limit"])
        self.trim = np.array([pitch_moment, 0.0, heave_force, 0.0])
        self.servo_tau = servo_tau
        self.state = np.zeros(4)
        self.plane = 0.0

    def derivative(self, x: np.ndarray, plane: float) -> np.ndarray:
        q, theta, w, _ = x
        forces = self.system @ x + self.control * plane + self.trim
        forces[0] += self.system[0, 1] * (math.sin(theta) - theta) - PITCH_DRAG * abs(q) * q
        forces[2] += -HEAVE_DRAG * abs(w) * w
        rates = self.inverse_mass @ forces
        rates[1] = q
        rates[3] = w * math.cos(theta) - self.speed * math.sin(theta)
        return rates

    def step(self, command: float, dt: float) -> None:
        """Advance ``dt`` s holding ``command`` (rad), through the servo and the limits."""
        h = dt / SUBSTEPS
        for _ in range(SUBSTEPS):
            target = min(self.plane_limit, max(-self.plane_limit, command))
            wanted = (
                (target - self.plane)
                if self.servo_tau <= 0
                else (target - self.plane) * h / self.servo_tau
            )
            self.plane += min(self.rate_limit * h, max(-self.rate_limit * h, wanted))
            x, u = self.state, self.plane
            k1 = self.derivative(x, u)
            k2 = self.derivative(x + 0.5 * h * k1, u)
            k3 = self.derivative(x + 0.5 * h * k2, u)
            k4 = self.derivative(x + h * k3, u)
            self.state = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


class Driver(Node):
    """Publishes the foreign vehicle on the contract's topics, in real or lockstep time."""

    def __init__(self, args: argparse.Namespace) -> None:
        # no parameter services: six fewer entities in the wait set rclpy builds for each spin
        super().__init__("foreign_vehicle", start_parameter_services=False)
        self.args = args
        self.vehicle = ForeignVehicle(
            args.perturb, args.heave_force, args.pitch_moment, args.servo_tau
        )
        self.vehicle.state[3] = args.initial_depth
        self.step_ns = int(round(1e9 / args.rate))
        self.k = 0
        self.noise = np.random.default_rng(args.seed)
        self.noise_std = np.array(args.noise)
        self.enu = args.convention == "enu"
        self.faults = []
        for item in filter(None, args.faults.split(",")):
            kind, _, when = item.partition("@")
            start, _, length = when.partition("/")
            self.faults.append(
                (kind, float(start), float(start) + float(length or args.fault_duration))
            )
        self.command, self.commands, self.estimate_z = 0.0, 0, math.nan
        self.odometry_pub = self.create_publisher(Odometry, "/auv/odometry", RELIABLE)
        self.create_subscription(Float64, "/auv/plane_angle_cmd", self._on_command, RELIABLE)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, RELIABLE)
        if args.log_estimate:  # else the autopilot need not publish it each step
            self.create_subscription(
                Odometry, "/depth_autopilot/state_estimate", self._on_estimate, RELIABLE
            )
        self.message, self.clock = Odometry(), Clock()  # filled in again for each step
        self.log = open(args.log, "w", buffering=1)
        self.log.write("stamp,q,theta,w,z,plane,command,commands,fault,estimate_z\n")
        self.diag = open(f"{args.log}.diag", "w", buffering=1)
        self.finished = False
        self.last_stamp = 0
        if args.clock == "sim":
            self.clock_pub = self.create_publisher(Clock, "/clock", RELIABLE)
            self.start_ns = 0
            self.cage_tick_ns = -1
            if args.wait_for_cage_ticks:
                self.create_subscription(Clock, "/foreign_cage/tick", self._on_cage_tick, RELIABLE)
        else:
            self.start_ns = None  # step 0 once the autopilot listens (see ready)
            self.create_timer(self.step_ns * 1e-9, self._on_timer)

    def ready(self) -> bool:
        """The autopilot subscribes to the odometry and publishes commands (and the cage is up)."""
        cage = not self.args.wait_for_cage or self.count_publishers("/cage/odometry") > 0
        return (
            self.odometry_pub.get_subscription_count() > 0
            and self.count_publishers("/auv/plane_angle_cmd") > 0
            and cage
        )

    @property
    def time_s(self) -> float:
        return self.k * self.step_ns * 1e-9

    def _on_cage_tick(self, message: Clock) -> None:
        self.cage_tick_ns = max(
            self.cage_tick_ns, message.clock.sec * 1_000_000_000 + message.clock.nanosec
        )

    def answered(self, commands_before: int) -> bool:
        """Step k is answered: a new command, and (with --wait-for-cage-ticks) the cage's tick of t_k."""
        return self.commands != commands_before and (
            not self.args.wait_for_cage_ticks
            or self.cage_tick_ns >= self.start_ns + self.k * self.step_ns
        )

    def _on_command(self, message: Float64) -> None:
        self.command = message.data
        self.commands += 1

    def _on_estimate(self, message: Odometry) -> None:
        self.estimate_z = message.pose.pose.position.z

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name == "depth_autopilot":
                level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                self.diag.write(f"{self.time_s:.3f}\t{level}\t{status.message}\n")

    def _fault(self) -> str:
        return next((kind for kind, start, end in self.faults if start <= self.time_s < end), "")

    def publish_step(self) -> bool:
        """Publish step k's odometry (unless a fault suppresses it); True if published."""
        fault = self._fault()
        stamp = self.start_ns + self.k * self.step_ns
        if fault == "duplicate":
            stamp = self.last_stamp
        elif fault == "old":
            stamp = self.last_stamp - 200_000_000
        else:
            self.last_stamp = stamp
        self.current_fault = fault
        if fault == "stale":
            return False
        self.message = self._odometry(
            stamp, self.vehicle.state + self.noise_std * self.noise.standard_normal(4), fault
        )
        self.odometry_pub.publish(self.message)
        if fault == "repeat":
            self.odometry_pub.publish(self.message)
        return True

    def publish_clock(self) -> None:
        clock = self.clock
        clock.clock.sec, clock.clock.nanosec = divmod(self.k * self.step_ns, 1_000_000_000)
        self.clock_pub.publish(clock)

    def advance(self) -> None:
        """Log step k and integrate to k + 1 with the last command."""
        x = self.vehicle.state
        self.log.write(
            f"{self.start_ns + self.k * self.step_ns},{','.join(f'{v:.9f}' for v in x)},"
            f"{self.vehicle.plane:.9f},{self.command!r},{self.commands},{self.current_fault},"
            f"{self.estimate_z:.9f}\n"
        )
        self.vehicle.step(
            self.command if math.isfinite(self.command) else 0.0, self.step_ns * 1e-9
        )
        self.k += 1
        self.finished = self.time_s >= self.args.duration - 1e-12

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.start_ns is None:
            if not self.ready():
                return
            self.start_ns = now
        while not self.finished and self.start_ns + self.k * self.step_ns <= now:
            self.publish_step()
            self.advance()

    def _odometry(self, stamp: int, x: np.ndarray, fault: str) -> Odometry:
        m = self.message
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
        q, theta, w, z = (float(v) for v in x)
        z = 5000.0 if fault == "depth" else z
        theta = math.radians(70.0) if fault == "pitch" else theta
        sign = -1.0 if self.enu else 1.0  # ENU/FLU: z up, pitch and pitch rate of opposite sign
        m.header.frame_id, m.child_frame_id = (
            ("odom", "base_link") if self.enu else ("odom_ned", "base_link_frd")
        )
        if fault == "frame":
            m.header.frame_id, m.child_frame_id = "map_ned", "base_link"
        m.pose.pose.position.z = math.nan if fault == "nan" else sign * z
        m.pose.pose.orientation.y = math.sin(sign * theta / 2)
        m.pose.pose.orientation.w = math.cos(sign * theta / 2)
        m.twist.twist.linear.x = self.vehicle.speed
        m.twist.twist.linear.z = sign * w
        m.twist.twist.angular.y = math.inf if fault == "inf" else sign * q
        return m


STOP = threading.Event()
"""Set by SIGINT / SIGTERM: a KeyboardInterrupt raised while rclpy converts a message comes out
of its C++ as a RuntimeError (seen at the end of a two-host run)."""


def running() -> bool:
    return rclpy.ok() and not STOP.is_set()


def run_lockstep(node: Driver, executor: SingleThreadedExecutor) -> None:
    """Lockstep: wait for the autopilot, then step only when each odometry is answered."""
    while running() and not node.ready():
        executor.spin_once(timeout_sec=0.05)
    while running() and not node.finished:
        answered = node.commands
        node.publish_step()
        node.publish_clock()
        sent = time.monotonic()
        while running() and not node.answered(answered):
            executor.spin_once(timeout_sec=0.05)
            if not node.answered(answered) and time.monotonic() - sent > RESEND:
                node.odometry_pub.publish(node.message)
                node.publish_clock()
                sent = time.monotonic()
        node.advance()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", required=True)
    parser.add_argument("--clock", choices=["wall", "sim"], default="wall")
    parser.add_argument("--convention", choices=["ned", "enu"], default="ned")
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--perturb", type=float, default=0.0)
    parser.add_argument(
        "--noise", type=float, nargs=4, default=[0.0, 0.0, 0.0, 0.0], help="std of q θ w z"
    )
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--heave-force", type=float, default=0.0)
    parser.add_argument("--pitch-moment", type=float, default=0.0)
    parser.add_argument("--servo-tau", type=float, default=0.0)
    parser.add_argument("--initial-depth", type=float, default=10.0)
    parser.add_argument(
        "--wait-for-cage", action="store_true", help="step 0 once /cage/odometry has a publisher"
    )
    parser.add_argument(
        "--wait-for-cage-ticks",
        action="store_true",
        help="sim clock: step k+1 only once /foreign_cage/tick has echoed t_k (a foreign cage "
        "node kept in the lockstep)",
    )
    parser.add_argument(
        "--log-estimate",
        action="store_true",
        help="subscribe to /depth_autopilot/state_estimate and log its depth (else NaN)",
    )
    parser.add_argument("--faults", default="")
    parser.add_argument("--fault-duration", type=float, default=1.0)
    args = parser.parse_args()
    if args.clock == "sim" and any(
        f.partition("@")[0] != "repeat" for f in filter(None, args.faults.split(","))
    ):
        parser.error(
            "--faults other than repeat need --clock wall (a dropped message is never answered)"
        )
    rclpy.init()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: STOP.set())
    node = Driver(args)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if args.clock == "sim":
            run_lockstep(node, executor)
        else:
            while running() and not node.finished:
                executor.spin_once(timeout_sec=0.05)
    except ExternalShutdownException:
        pass
    finally:
        node.log.close()
        node.diag.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
