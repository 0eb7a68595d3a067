"""A stand-in vehicle driver for the vehicle tests: a different (nonlinear, perturbed) plant in real time.

It honours only the README's topic contract, nothing of the plant node:

* publishes ``/auv/odometry`` (nav_msgs/Odometry, RELIABLE) every step, stamped with the
  time of the state it carries, in NED/FRD (``odom_ned`` / ``base_link_frd``) or REP-103
  ENU/FLU (``odom`` / ``base_link``: z up, FLU pitch nose-down positive, FLU rates);
* consumes ``/auv/plane_angle_cmd`` (std_msgs/Float64, rad) and holds the last command;
* logs one CSV line per step: wall time, stamp, true [q, θ, w, z], applied plane, last
  command received, number of commands received, and whether the message was faulty;
* logs every ``/diagnostics`` status of ``depth_autopilot`` to ``<log>.diag`` (level<TAB>message)
  and the last ``/depth_autopilot/state_estimate`` z to the CSV.

Faults (``--faults``, a comma list of ``kind@start`` or ``kind@start/length`` with start
in s after the first step, lasting ``length`` or ``--fault-duration`` s): ``nan`` (position.z NaN), ``inf`` (angular.y
inf), ``depth`` (z = 5000 m), ``pitch`` (θ = 70°), ``frame`` (frame ids ``map_ned`` /
``base_link``: mixed convention), ``duplicate`` (the previous stamp again, with the new
state), ``repeat`` (every message published twice, as the lockstep plant re-sends an
unanswered step), ``old`` (stamp 0.2 s in the past), ``stale`` (nothing published).

Run: ``python tests/standin_driver.py --log out.csv --convention enu --rate 50 --duration 30``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "auv_dynamics"))
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle  # noqa: E402
from auv_dynamics.plant import Plant, PlantSettings  # noqa: E402

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
CONFIG = Path(__file__).resolve().parents[1] / "config"


def quaternion_about_y(angle: float) -> tuple[float, float, float, float]:
    return (0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2))


class StandinDriver(Node):
    """The nonlinear plant at a fixed step, published on the contract's topics."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("standin_driver")
        model = load_vehicle(CONFIG / "vehicle.yaml")
        factors = np.full(len(HYDRODYNAMIC_ENTRIES), 1.0)
        factors[::2] = 1.0 + args.perturb
        factors[1::2] = 1.0 - args.perturb
        truth = model.scaled(factors, 1.0 - args.perturb)
        self.step_ns = int(round(1e9 / args.rate))
        self.plant = Plant(truth, PlantSettings(model_kind="nonlinear", step_ns=self.step_ns,
                                                noise_std=tuple(args.noise), noise_seed=3,
                                                heave_force=args.heave_force, pitch_moment=args.pitch_moment,
                                                initial_state=(0.0, 0.0, 0.0, args.initial_depth)))
        self.enu = args.convention == "enu"
        self.speed = model.forward_speed
        self.duration = args.duration
        self.faults = []
        for item in filter(None, args.faults.split(",")):
            kind, _, when = item.partition("@")
            start, _, length = when.partition("/")
            self.faults.append((kind, float(start), float(start) + float(length or args.fault_duration)))
        self.command = 0.0
        self.commands = 0
        self.estimate_z = math.nan
        self.pub = self.create_publisher(Odometry, "/auv/odometry", RELIABLE)
        self.create_subscription(Float64, "/auv/plane_angle_cmd", self._on_command, RELIABLE)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, RELIABLE)
        self.create_subscription(Odometry, "/depth_autopilot/state_estimate", self._on_estimate, RELIABLE)
        self.log = open(args.log, "w", buffering=1)
        self.log.write("wall,stamp,q,theta,w,z,plane,command,commands,fault,estimate_z\n")
        self.diag = open(str(args.log) + ".diag", "w", buffering=1)
        self.start_ns = self.get_clock().now().nanoseconds
        self.last_stamp = 0
        self.finished = False
        self.create_timer(self.step_ns * 1e-9, self._tick)

    def _on_command(self, message: Float64) -> None:
        self.command = message.data
        self.commands += 1

    def _on_estimate(self, message: Odometry) -> None:
        self.estimate_z = message.pose.pose.position.z

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name == "depth_autopilot":
                level = int.from_bytes(status.level, "little") if isinstance(status.level, bytes) else int(status.level)
                self.diag.write(f"{time.time():.3f}\t{level}\t{status.message}\n")

    def _tick(self) -> None:
        # the plant keeps its own fixed step: catch up with the wall clock, never use wall deltas
        now = self.get_clock().now().nanoseconds
        while self.plant.time_ns <= now - self.start_ns:
            self._one_step()
            if self.finished:
                return

    def _one_step(self) -> None:
        t = self.plant.time_ns * 1e-9
        if t >= self.duration:
            self.finished = True
            return
        fault = next((kind for kind, start, end in self.faults if start <= t < end), "")
        stamp = self.start_ns + self.plant.time_ns
        measured = self.plant.measure()
        if fault != "stale":
            if fault == "duplicate":
                stamp = self.last_stamp
            elif fault == "old":
                stamp = self.last_stamp - 200_000_000
            else:
                self.last_stamp = stamp
            message = self._odometry(stamp, measured, fault)
            self.pub.publish(message)
            if fault == "repeat":
                self.pub.publish(message)
        self.log.write(f"{time.time():.4f},{stamp},{','.join(f'{v:.6f}' for v in self.plant.state)},"
                       f"{self.plant.plane:.6f},{self.command!r},{self.commands},{fault},{self.estimate_z:.6f}\n")
        self.plant.step(self.command if math.isfinite(self.command) else 0.0)

    def _odometry(self, stamp: int, x: np.ndarray, fault: str) -> Odometry:
        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
        q, theta, w, z = (float(v) for v in x)
        if fault == "depth":
            z = 5000.0
        if fault == "pitch":
            theta = math.radians(70.0)
        sign = -1.0 if self.enu else 1.0
        m.header.frame_id, m.child_frame_id = ("odom", "base_link") if self.enu else ("odom_ned", "base_link_frd")
        if fault == "frame":
            m.header.frame_id, m.child_frame_id = "map_ned", "base_link"
        m.pose.pose.position.z = math.nan if fault == "nan" else sign * z
        qx, qy, qz, qw = quaternion_about_y(sign * theta)
        m.pose.pose.orientation.x, m.pose.pose.orientation.y = qx, qy
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = qz, qw
        m.twist.twist.linear.x = float(self.speed)
        m.twist.twist.linear.z = sign * w
        m.twist.twist.angular.y = math.inf if fault == "inf" else sign * q
        return m


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--log", required=True)
    parser.add_argument("--convention", choices=["ned", "enu"], default="ned")
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--perturb", type=float, default=0.0, help="coefficient error: +p on even, -p on odd entries")
    parser.add_argument("--noise", type=float, nargs=4, default=[0.0, 0.0, 0.0, 0.0])
    parser.add_argument("--heave-force", type=float, default=0.0)
    parser.add_argument("--pitch-moment", type=float, default=0.0)
    parser.add_argument("--initial-depth", type=float, default=10.0)
    parser.add_argument("--faults", default="")
    parser.add_argument("--fault-duration", type=float, default=1.0)
    args = parser.parse_args()
    rclpy.init()
    node = StandinDriver(args)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.log.close()
        node.diag.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
