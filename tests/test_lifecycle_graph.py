"""The managed autopilot through the standard lifecycle services, in lockstep sim time and real time.

Lockstep: the real graph (``auv launch --sim-time --no-autostart``). Real time: the node in this
process beside a stand-in vehicle (no graph start: these tests and the CLI's share it).

The client below is plain rclpy with the lifecycle_msgs service types (it imports nothing of
``src/``): it counts the commands on ``/auv/plane_angle_cmd`` from a subscription started
before the first transition, the plant's steps (its odometry) and the transition events. Expectations come from the vehicle file (the
plane's rate limit) and the plant file (its step), read as data. ``auv lifecycle`` is
checked against ros2lifecycle's output format, filled from the same services.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest
import rclpy
import yaml
from conftest import CONFIG_DIR, VENV_BIN, ProcessGroup, make_ros_env, next_domain_id
from lifecycle_msgs.msg import State, Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from auv_controllers.autopilot_node import DepthAutopilotNode

AUV = str(VENV_BIN / "auv")
NODE = "/depth_autopilot"
TIMEOUT = 60.0
"""s, backstop of every wait (a hung graph, not a slow one)."""
RESEND = 3.0
"""s without an answer before an idempotent request is sent again."""
RATE_LIMIT = float(yaml.safe_load((CONFIG_DIR / "vehicle.yaml").read_text())["plane_rate_limit"])
DT = 1.0 / float(
    yaml.safe_load((CONFIG_DIR / "plant.yaml").read_text())["auv_plant"]["ros__parameters"][
        "rate_hz"
    ]
)
MAX_STEP = RATE_LIMIT * DT + 1e-12
"""rad, the most a command may move from one control step to the next."""
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
ROSOUT = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class LifecycleClient:
    """A test's own node on the graph's domain: lifecycle service calls and message counts."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("lifecycle_test_client", context=self.context)
        # rclpy's C++ events executor: this reader keeps up with a lockstep graph on a loaded
        # machine (the single-threaded one fell over 1000 commands behind, losing some)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands: list[float] = []
        self.ticks = 0  # plant steps seen (odometry messages)
        self.cage_samples = 0
        self.events: list[TransitionEvent] = []
        self.times: dict[str, float] = {}  # transition label -> wall s of its last call
        node = self.node
        node.create_subscription(
            Float64, "/auv/plane_angle_cmd", lambda m: self.commands.append(m.data), RELIABLE
        )
        node.create_subscription(
            TransitionEvent, f"{NODE}/transition_event", self.events.append, 10
        )
        node.create_subscription(Odometry, "/cage/odometry", self._on_cage, RELIABLE)
        self._clients = {
            kind: node.create_client(kind, f"{NODE}/{name}")
            for kind, name in (
                (GetState, "get_state"),
                (ChangeState, "change_state"),
                (GetAvailableTransitions, "get_available_transitions"),
            )
        }

    def count_steps(self) -> None:
        """Count the plant's steps (its odometry, taken raw: a lockstep graph outruns a Python
        reader that converts every message) from now on."""
        self.node.create_subscription(Odometry, "/auv/odometry", self._on_tick, RELIABLE, raw=True)

    def watch_log(self) -> None:
        """Collect the autopilot's log lines from ``/rosout`` from now on."""
        self.log: list[str] = []
        self.node.create_subscription(
            Log,
            "/rosout",
            lambda m: m.name == "depth_autopilot" and self.log.append(m.msg),
            ROSOUT,
        )

    def wait_log(self, pattern: str) -> re.Match:
        regex = re.compile(pattern)
        self.spin_until(lambda: any(map(regex.search, self.log)), f"log {pattern!r}")
        return next(m for m in map(regex.search, self.log) if m)

    def wait_for(self, pattern: str) -> re.Match:
        """The autopilot's log line matching ``pattern`` (as :meth:`events.Watched.wait_for`)."""
        return self.wait_log(pattern)

    def _on_tick(self, _message: object) -> None:
        self.ticks += 1

    def _on_cage(self, _message: object) -> None:
        self.cage_samples += 1

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, condition: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + TIMEOUT
        while not condition():
            assert time.monotonic() < deadline, f"{TIMEOUT} s passed before {what}"
            self.executor.spin_once(timeout_sec=0.01)

    def wait_steps(self, steps: int) -> None:
        target = self.ticks + steps
        self.spin_until(lambda: self.ticks >= target, f"{steps} plant steps")

    def _call(self, kind, request, resend: bool = True):
        """Call and wait for the answer. A request sent just after discovery can lose its answer
        (the reply path not matched yet): an idempotent request is
        sent again every :data:`RESEND` s; a ChangeState is sent once (see :meth:`change`)."""
        client = self._clients[kind]
        self.spin_until(client.service_is_ready, f"{client.srv_name} ready")
        deadline = time.monotonic() + TIMEOUT
        while True:
            future = client.call_async(request)
            end = time.monotonic() + (RESEND if resend else TIMEOUT)
            while not future.done() and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.01)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            assert resend and time.monotonic() < deadline, f"{client.srv_name} never answered"

    def state(self) -> tuple[int, str]:
        current = self._call(GetState, GetState.Request()).current_state
        return current.id, current.label

    def available(self) -> list:
        return list(
            self._call(
                GetAvailableTransitions, GetAvailableTransitions.Request()
            ).available_transitions
        )

    def change(self, transition_id: int, label: str) -> bool:
        """ChangeState, sent once, after a GetAvailableTransitions answered (the node's
        services are matched by then)."""
        self.available()
        start = time.monotonic()
        ok = self._call(
            ChangeState, ChangeState.Request(transition=Transition(id=transition_id)), resend=False
        )
        self.times[label] = time.monotonic() - start
        return ok.success


def configure(c: LifecycleClient) -> bool:
    return c.change(Transition.TRANSITION_CONFIGURE, "configure")


def activate(c: LifecycleClient) -> bool:
    return c.change(Transition.TRANSITION_ACTIVATE, "activate")


def deactivate(c: LifecycleClient) -> bool:
    return c.change(Transition.TRANSITION_DEACTIVATE, "deactivate")


def check_ramp_then_silence(c: LifecycleClient, launch, active_from: int) -> float:
    """Deactivate; the commands of the whole engagement move ≤ rate·dt per step; the ramp is
    ceil(|δ0| / (rate·dt)) commands, steps of exactly rate·dt, the last exactly 0.0; then 200
    plant steps without a command. Returns δ0 (rad), the plane the ramp started from."""
    assert deactivate(c)
    assert c.state() == (State.PRIMARY_STATE_INACTIVE, "inactive")
    logged = float(launch.wait_for(r"deactivated: plane ([-+][\d.]+) rad").group(1))
    c.spin_until(lambda: c.commands and c.commands[-1] == 0.0, "the ramp's 0.0")
    settled = len(c.commands)
    c.wait_steps(200)
    assert len(c.commands) == settled  # silence after the 0.0
    engaged = c.commands[active_from:]
    assert engaged[-1] == 0.0
    assert max(abs(b - a) for a, b in zip(engaged, engaged[1:])) <= MAX_STEP
    # the last active command is the one logged (4 decimals); the ramp follows it
    last = max(i for i, v in enumerate(engaged) if abs(v - logged) <= 5e-5 + 1e-12)
    ramp = engaged[last:]
    assert len(ramp) - 1 == math.ceil(abs(ramp[0]) / (RATE_LIMIT * DT) - 1e-9), ramp
    assert all(abs(abs(a - b) - RATE_LIMIT * DT) < 1e-9 for a, b in zip(ramp[:-2], ramp[1:-1]))
    return ramp[0]


@pytest.fixture
def group() -> Iterator[ProcessGroup]:
    processes = ProcessGroup()
    yield processes
    processes.stop_all()


def test_lockstep_engage_disengage_through_the_standard_services(group):
    """Lockstep sim time: unconfigured → configure → inactive; activate refused without
    odometry (the plant waits for a second odometry reader: this client); silence while
    inactive with the clock running (the hold answers); activate → commands; deactivate →
    ramp to 0.0, silence; re-activation starts from 0 within one rate step."""
    env = make_ros_env()
    launch = group.watch(
        [
            AUV,
            "launch",
            "--sim-time",
            "--no-autostart",
            "-p",
            "auv_plant.min_subscribers:=2",
            "-p",
            "auv_plant.initial_depth:=10.0",
        ],
        env,
    )
    c = LifecycleClient(int(env["ROS_DOMAIN_ID"]))
    try:
        assert c.state() == (State.PRIMARY_STATE_UNCONFIGURED, "unconfigured")
        assert configure(c)
        assert c.state() == (State.PRIMARY_STATE_INACTIVE, "inactive")
        c.spin_until(lambda: c.events, "a transition event")
        assert c.events[-1].goal_state.label == "inactive"
        assert not activate(c)
        launch.wait_for(r"activate failed: no odometry received yet")
        assert c.state() == (State.PRIMARY_STATE_INACTIVE, "inactive")
        c.count_steps()  # the second odometry reader: the lockstep plant starts
        c.wait_steps(300)  # the clock runs while inactive (the hold answers)
        assert c.commands == []
        assert activate(c)
        c.spin_until(lambda: len(c.commands) >= 300, "300 commands")
        c.spin_until(lambda: abs(c.commands[-1]) > 0.1, "a plane 0.1 rad off 0")
        start_plane = check_ramp_then_silence(c, launch, 0)
        again = len(c.commands)
        assert activate(c)
        c.spin_until(lambda: len(c.commands) >= again + 100, "100 commands re-engaged")
        assert abs(c.commands[again]) <= MAX_STEP  # bumpless: from the plane held, 0
        assert max(abs(b - a) for a, b in zip(c.commands[again:], c.commands[again + 1 :])) <= (
            MAX_STEP
        )
        labels = [e.goal_state.label for e in c.events]
        assert labels.count("active") == 2 and "deactivating" in labels
        print(
            f"lockstep: ramp from {start_plane:+.4f} rad in "
            f"{math.ceil(abs(start_plane) / (RATE_LIMIT * DT) - 1e-9)} steps; transition times (wall) "
            + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in c.times.items())
        )
    finally:
        c.close()


class StandInVehicle:
    """Real time, in this process: the autopilot node (unconfigured) beside a stand-in vehicle
    that publishes odometry at the plant's rate, stamped start + k·dt (the plant's stamps), and
    cage samples once ``cage_on`` is set; both spun on a thread."""

    def __init__(self, design_file: str) -> None:
        self.domain_id = next_domain_id()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = DepthAutopilotNode(
            context=self.context,
            parameter_overrides=[
                Parameter("autostart", value=False),
                Parameter("autopilot_file", value=design_file),
            ],
        )
        self.probe = rclpy.create_node("stand_in_vehicle", context=self.context)
        self.odometry = self.probe.create_publisher(Odometry, "/auv/odometry", RELIABLE)
        self.cage = self.probe.create_publisher(Odometry, "/cage/odometry", RELIABLE)
        self.cage_on = False
        self.odometry_on = True
        self.start_ns = self.probe.get_clock().now().nanoseconds
        self.step = 0
        self.probe.create_timer(DT, self._tick)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001 - the context shut down under the spin at teardown
            pass

    def _tick(self) -> None:
        if not self.odometry_on:
            return
        # one step per tick, stamped k·dt (rcl timers do not drift): never a burst that could
        # overflow a subscription's queue and leave a gap in the stamps
        t_ns = self.start_ns + self.step * int(DT * 1e9)
        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        m.header.frame_id, m.child_frame_id = "odom_ned", "base_link_frd"
        m.pose.pose.position.z = 10.0
        m.pose.pose.orientation.w = 1.0
        m.twist.twist.linear.x = 1.5
        self.odometry.publish(m)
        if self.cage_on:
            cage = Odometry()  # stamped on sending: a dense record on time (the predictor's test)
            now_ns = self.probe.get_clock().now().nanoseconds
            cage.header.stamp.sec, cage.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
            cage.header.frame_id, cage.child_frame_id = "odom_ned", "cage_frd"
            phase = 2 * math.pi * now_ns * 1e-9 / 8.0
            cage.pose.pose.position.z = 10.0 + math.sin(phase)
            cage.twist.twist.linear.z = 2 * math.pi / 8.0 * math.cos(phase)
            self.cage.publish(cage)
        self.step += 1

    def close(self) -> None:
        rclpy.try_shutdown(context=self.context)
        self.thread.join(5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.probe.destroy_node()
        self.node.destroy_node()


@pytest.fixture(scope="module")
def realtime(tmp_path_factory) -> Iterator[tuple[StandInVehicle, LifecycleClient, dict, str]]:
    """The real-time autopilot and its stand-in vehicle; the test's lifecycle client; the
    environment of an ``auv lifecycle`` on that domain; the design file (a copy, to break)."""
    design = tmp_path_factory.mktemp("lifecycle") / "autopilot.yaml"
    shutil.copy(CONFIG_DIR / "autopilot.yaml", design)
    graph = StandInVehicle(str(design))
    client = LifecycleClient(graph.domain_id)
    client.watch_log()
    client.count_steps()
    try:
        yield graph, client, make_ros_env(graph.domain_id), str(design)
    finally:
        client.close()
        graph.close()


def test_realtime_bad_file_refused_activation_then_engage_and_disengage(realtime):
    graph, c, _, design = realtime
    assert c.state() == (State.PRIMARY_STATE_UNCONFIGURED, "unconfigured")
    good = open(design).read()
    with open(design, "w") as f:
        f.write(good.replace("rho: 400.0", "rho: -5.0"))
    assert not configure(c)  # the file changed since start: configure reads it again
    failed = c.wait_log(r"configure failed: (.*)").group(1)
    assert design in failed and "lq.rho" in failed, failed
    assert c.state() == (State.PRIMARY_STATE_UNCONFIGURED, "unconfigured")
    with open(design, "w") as f:
        f.write(good)
    assert configure(c)
    c.wait_steps(50)
    assert not activate(c)  # odometry, no cage yet
    c.wait_log(r"activate failed: no cage sample received yet")
    assert c.commands == []  # configured and inactive: silent while odometry comes
    graph.cage_on = True
    c.spin_until(lambda: c.cage_samples >= 20, "20 cage samples")
    assert activate(c)
    assert c.state() == (State.PRIMARY_STATE_ACTIVE, "active")
    c.spin_until(lambda: len(c.commands) >= 100, "100 commands")
    start_plane = check_ramp_then_silence(c, c, 0)
    print(
        f"real time: ramp from {start_plane:+.4f} rad in "
        f"{math.ceil(abs(start_plane) / (RATE_LIMIT * DT) - 1e-9)} steps; transition times "
        + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in c.times.items())
    )


def lifecycle_cli(env, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [AUV, "lifecycle", *args], env=env, capture_output=True, text=True, timeout=60
    )


def lifecycle_many(env, *commands: tuple[str, ...]) -> list[subprocess.CompletedProcess]:
    """Several ``auv lifecycle`` at once (each mostly waits for discovery); results in order."""
    with ThreadPoolExecutor(max_workers=len(commands)) as pool:
        return list(pool.map(lambda args: lifecycle_cli(env, *args), commands))


def test_cli_nodes_lists_only_the_lifecycle_node(realtime):
    _, _, env, _ = realtime
    listed, counted = lifecycle_many(env, ("nodes",), ("nodes", "-c"))
    assert (listed.returncode, listed.stdout) == (0, f"{NODE}\n"), listed.stderr
    assert (counted.returncode, counted.stdout) == (0, "1\n"), counted.stderr


def test_cli_get_prints_label_and_id(realtime):
    _, c, env, _ = realtime
    state_id, label = c.state()
    named, every, unknown = lifecycle_many(
        env, ("get", "depth_autopilot"), ("get",), ("get", "no_such_node", "--timeout", "1")
    )
    assert (named.returncode, named.stdout) == (0, f"{label} [{state_id}]\n"), named.stderr
    assert (every.returncode, every.stdout) == (0, f"{NODE}: {label} [{state_id}]\n")
    assert (unknown.returncode, unknown.stdout, unknown.stderr) == (1, "", "Node not found\n")


def test_cli_list_prints_the_available_transitions(realtime):
    _, c, env, _ = realtime
    expected = "".join(
        f"- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}\n"
        f"\tGoal: {t.goal_state.label}\n"
        for t in c.available()
    )
    result = lifecycle_cli(env, "list", "depth_autopilot")
    assert (result.returncode, result.stdout) == (0, expected), result.stderr


def test_cli_set_changes_state_and_names_unknown_transitions(realtime):
    graph, c, env, _ = realtime
    if c.state()[1] == "active":
        assert deactivate(c)
    if c.state()[1] == "unconfigured":
        assert configure(c)
    assert c.state()[1] == "inactive"
    available = "".join(f"\n- {t.transition.label} [{t.transition.id}]" for t in c.available())
    bogus, unknown = lifecycle_many(
        env,
        ("set", "depth_autopilot", "bogus"),
        ("set", "no_such_node", "activate", "--timeout", "1"),
    )
    assert (bogus.returncode, bogus.stdout) == (1, "")
    assert bogus.stderr == f"Unknown transition requested, available ones are:{available}\n"
    assert (unknown.returncode, unknown.stderr) == (1, "Node not found\n")
    graph.odometry_on = False  # from here to the refused activate: no odometry at all
    cleanup = lifecycle_cli(env, "set", "/depth_autopilot", "cleanup")
    assert (cleanup.returncode, cleanup.stdout) == (0, "Transitioning successful\n")
    assert c.state() == (State.PRIMARY_STATE_UNCONFIGURED, "unconfigured")
    configured = lifecycle_cli(env, "set", "depth_autopilot", str(Transition.TRANSITION_CONFIGURE))
    assert (configured.returncode, configured.stdout) == (0, "Transitioning successful\n")
    assert c.state() == (State.PRIMARY_STATE_INACTIVE, "inactive")
    failed = lifecycle_cli(env, "set", "depth_autopilot", "activate")  # refused: says why
    graph.odometry_on = True
    assert (failed.returncode, failed.stdout) == (1, "")
    assert failed.stderr.splitlines() == [
        "Transitioning failed",
        "[depth_autopilot] activate failed: no odometry received yet",
    ]
    assert c.state() == (State.PRIMARY_STATE_INACTIVE, "inactive")
    for result in (bogus, unknown, cleanup, configured, failed):
        assert "Traceback" not in result.stderr + result.stdout
