"""``auv launch``: start the graph of config/graph.yaml, one process per node (or all in one).

* logs of every node are prefixed with its name;
* Ctrl-C / SIGTERM / ``--duration`` stop every node (SIGINT, SIGTERM, SIGKILL; all within 4.5 s), exit 0;
* a node that dies stops the rest; the runner exits 1 naming it (within ~0.1 s of the death);
  so does a node that ends with an error of its own (exit code > 0) while the runner stops them;
* after an abnormal end, Fast DDS shared-memory files no process holds are removed
  (``fastdds shm clean``);
* under ``--sim-time`` the plant runs lockstep and owns /clock; with ``--duration`` it stops
  itself at that simulated time and the runner then stops the rest (exit 0);
* ``--composed`` starts the same nodes, with the same arguments, in one process and one
  executor (:mod:`auv_bringup.composition`, ``auv compose``); the recorder stays apart;
* ``--foxglove [PORT]`` starts the Foxglove bridge beside the graph (``auv foxglove``);
* the autopilot is a lifecycle node: configured and activated at start (``autostart``, as
  Nav2's lifecycle manager does), or left unconfigured with ``--no-autostart`` for an operator
  to engage (``auv lifecycle set depth_autopilot configure`` / ``activate``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from auv_bringup.graph_config import check_node_config, load_graph, parse_override
from auv_bringup.procfs import check_cpu, remove_unheld
from auv_bringup.runner import DEFAULT_DOMAIN_ID, find_executable, set_dds_profile
from auv_ros.contract import (
    AUTOPILOT_NODE,
    CAGE_ACCEL_TOPIC,
    CAGE_NODE,
    CAGE_ODOMETRY_TOPIC,
    CLOCK_TOPIC,
    ODOMETRY_TOPIC,
    PLANE_COMMAND_TOPIC,
    PLANT_NODE,
    STATE_ESTIMATE_SUFFIX,
)
from auv_ros.paths import default_config_dir, ensure_ament_prefix

HELP = "start the node graph (config/graph.yaml): plant, autopilot, cage"
NODE_STOP = (2.0, 4.0)
"""s after SIGINT: SIGTERM, then SIGKILL, for a node still running (a Python node stops in
0.3-1.3 s; one still importing or inside DDS set-up may miss the first signal)."""
RECORDER_STOP = (2.5, 3.5)
"""The same for the recorder, stopped after the nodes: its drain may take up to
``tools.bag.DRAIN_MAX`` (2 s) and a second signal ends the drain, so SIGTERM comes later."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=["lq_servo", "smc", "mpc"], help="autopilot law")
    parser.add_argument(
        "--duration", type=float, help="stop after S seconds (simulated under --sim-time)"
    )
    parser.add_argument(
        "--sim-time", action="store_true", help="lockstep simulated time owned by the plant"
    )
    parser.add_argument(
        "--record", metavar="DIR", help="record every graph topic into a rosbag2 bag"
    )
    parser.add_argument(
        "--no-autostart",
        dest="autostart",
        action="store_false",
        help="leave depth_autopilot unconfigured (a lifecycle node): engage it with "
        "'auv lifecycle set depth_autopilot configure' then 'activate'",
    )
    parser.add_argument(
        "--only",
        nargs="+",
        metavar="NODE|HOST",
        help="start only these nodes, or the nodes of these hosts (graph.yaml `host:`, e.g. "
        "vehicle, ship; docs/deployment.md)",
    )
    parser.add_argument(
        "-p", dest="overrides", action="append", default=[], metavar="NODE.PARAM:=VALUE"
    )
    parser.add_argument("--config-dir", help="directory of graph.yaml and the parameter files")
    parser.add_argument(
        "--composed",
        action="store_true",
        help="all nodes in one process and one executor (composition; faster lockstep)",
    )
    parser.add_argument(
        "--cpu", type=int, metavar="N", help="with --composed: pin that process to CPU N"
    )
    parser.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=8765,
        metavar="PORT",
        help="also serve the topics to Foxglove on ws://127.0.0.1:PORT (default 8765; "
        "auv foxglove, docs/foxglove.md)",
    )


def format_value(value: Any) -> str:
    """A parameter value as ``--ros-args -p`` expects it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def node_command(spec, executable: Path) -> list[str]:
    """The command line of one node: the params files, then ``-p`` overrides."""
    command = [str(executable), "--ros-args"]
    for path in spec.param_files:
        command += ["--params-file", str(path)]
    for name, value in spec.overrides.items():
        command += ["-p", f"{name}:={format_value(value)}"]
    return command


def graph_environment() -> dict[str, str]:
    """The children's environment: LOCALHOST discovery, a fixed domain and the Fast DDS timing of
    config/fastdds_graph.xml unless the user chose (:func:`~auv_bringup.runner.set_dds_profile`)."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    set_dds_profile(env)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def static_peers_note(env: dict[str, str]) -> str:
    """``, static peers A;B`` when ROS_STATIC_PEERS is set (other hosts found by unicast), else ``""``."""
    peers = env.get("ROS_STATIC_PEERS", "").strip()
    return f", static peers {peers}" if peers else ""


COMPOSED = "composed"
"""Name (log prefix) of the one process of ``--composed``."""


def composed_command(specs, executables: dict[str, Path], cpu: int | None = None) -> list[str]:
    """``auv compose [--cpu N] --node PKG EXE --ros-args ...`` holding every node of ``specs``."""
    command = [str(Path(sys.prefix) / "bin" / "auv"), "compose"]
    if cpu is not None:
        command += ["--cpu", str(cpu)]
    for spec in specs:
        command += [
            "--node",
            spec.package,
            spec.executable,
            *node_command(spec, executables[spec.name])[1:],
        ]
    return command


class Child:
    """One child process whose output is copied line by line with a ``[name]`` prefix.

    ``nodes`` are the graph nodes it holds (one, or all of them under ``--composed``).
    """

    def __init__(
        self, name: str, command: list[str], env: dict[str, str], nodes: tuple[str, ...] = ()
    ) -> None:
        self.name = name
        self.nodes = nodes or (name,)
        self.process = subprocess.Popen(
            command,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._copy, daemon=True)
        self._reader.start()

    def _copy(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            sys.stdout.write(f"[{self.name}] {line}")
            sys.stdout.flush()

    def signal(self, signum: int) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signum)
            except ProcessLookupError:
                pass

    def finish_output(self) -> None:
        self._reader.join(timeout=1.0)


def describe_exit(code: int) -> str:
    """``exit code N`` or ``killed by SIGKILL``."""
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


def build_specs(args: argparse.Namespace, config_dir: Path):
    """The node specs to start, with the runner's parameter overrides applied."""
    specs = load_graph(config_dir)
    names = [s.name for s in specs]
    if args.only:
        hosts = sorted({s.host for s in specs if s.host})
        unknown = [n for n in args.only if n not in names and n not in hosts]
        if unknown:
            raise ValueError(
                f"--only: unknown node(s) or host(s) {unknown}; the graph has nodes {names} "
                f"and hosts {hosts}"
            )
        specs = [s for s in specs if s.name in args.only or s.host in args.only]
    by_name = {s.name: s for s in specs}
    started = set(by_name)
    if args.mode and "depth_autopilot" in by_name:
        by_name["depth_autopilot"].overrides["mode"] = args.mode
    if not args.autostart and "depth_autopilot" in by_name:
        by_name["depth_autopilot"].overrides["autostart"] = False
    if args.sim_time:
        for spec in specs:
            if spec.name == "auv_plant":
                spec.overrides["lockstep"] = True
                spec.overrides["min_subscribers"] = int("depth_autopilot" in started) + int(
                    bool(args.record)
                )
                # the recorder must also hold the command topic before step 0, or it loses its start
                spec.overrides["min_command_subscribers"] = int(bool(args.record))
                if args.duration:
                    spec.overrides["end_time"] = float(args.duration)
            else:
                spec.overrides["use_sim_time"] = True
        if "depth_autopilot" in by_name and "cage_target" in started:
            by_name["depth_autopilot"].overrides["reference_sync"] = True
    for text in args.overrides:
        node, param, value = parse_override(text)
        if node not in by_name:
            raise ValueError(
                f"-p {text!r}: node '{node}' is not started (nodes: {sorted(by_name)})"
            )
        declared = by_name[node].parameters().get(param)
        if isinstance(declared, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # rclpy rejects an integer for a double parameter
        by_name[node].overrides[param] = value
    return specs


GRAPH_TOPICS = {
    PLANT_NODE: (ODOMETRY_TOPIC, CLOCK_TOPIC),
    AUTOPILOT_NODE: (PLANE_COMMAND_TOPIC, f"/{AUTOPILOT_NODE}/{STATE_ESTIMATE_SUFFIX}"),
    CAGE_NODE: (CAGE_ODOMETRY_TOPIC, CAGE_ACCEL_TOPIC),
}
"""The contract topics each node publishes under lockstep sim time (docs/interfaces.md, "Topic contract")."""


def recorder_hold(specs) -> list[str]:
    """Recorder arguments for a lockstep run: subscribe to the command topic last.

    The lockstep plant starts once the recorder subscribes to the command topic
    (``min_command_subscribers``); holding that subscription until the recorder has
    matched a publisher on every other topic the started nodes publish makes the bag
    complete from step 0 (otherwise a fast run can end before the recorder has found the
    cage's topics).
    """
    topics = [
        t for spec in specs for t in GRAPH_TOPICS.get(spec.name, ()) if t != PLANE_COMMAND_TOPIC
    ]
    if not topics or AUTOPILOT_NODE not in {spec.name for spec in specs}:
        return []
    return ["--hold", PLANE_COMMAND_TOPIC, "--hold-until", *topics]


def foxglove_command(port: int, sim_time: bool) -> list[str]:
    """``auv foxglove --port PORT [--use-sim-time]``: the bridge of ``--foxglove`` (a viewer: the
    lockstep plant does not wait for it)."""
    command = [str(Path(sys.prefix) / "bin" / "auv"), "foxglove", "--port", str(port)]
    return command + ["--use-sim-time"] if sim_time else command


def clean_shared_memory(env: dict[str, str]) -> None:
    """Remove Fast DDS shared-memory files that no live process holds (after a crash)."""
    fastdds = Path(sys.prefix) / "bin" / "fastdds"
    if fastdds.exists():
        subprocess.run(
            [str(fastdds), "shm", "clean"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=20,
            check=False,
        )
        remove_clean_tool_files()


SHM_DIR = Path("/dev/shm")
CLEAN_TOOL_PORT = 7000
"""Shared-memory port ``fastdds shm clean`` opens (it leaves fastrtps_port7000 behind)."""
PORT_BASE, DOMAIN_GAIN = 7400, 250
"""RTPS port mapping (PB, DG): the ports of domain d are PB + DG·d … PB + DG·d + DG − 1."""


def remove_clean_tool_files(shm_dir: Path = SHM_DIR, ignore: Iterable[int] = ()) -> int:
    """``fastdds shm clean`` opens port 7000 (the next free one, 7001 …, when another clean
    runs at the same time: two runners on two domains) and leaves its files; the number removed.

    Every port below :data:`PORT_BASE` is outside every domain's range, so an unheld file
    there (held by none but ``ignore``) is such a leftover.
    """
    files = []
    for path in list(shm_dir.glob("fastrtps_port*")) + list(
        shm_dir.glob("sem.fastrtps_port*_mutex")
    ):
        digits = (
            path.name.removeprefix("sem.").removeprefix("fastrtps_port").removesuffix("_mutex")
        )
        if digits.isdigit() and CLEAN_TOOL_PORT <= int(digits) < PORT_BASE:
            files.append(path)
    return remove_unheld(sorted(files), ignore)


def domain_port_files(domain_id: int, shm_dir: Path = SHM_DIR) -> list[Path]:
    """Fast DDS per-port shared-memory files of ``domain_id`` (``fastrtps_port<P>`` and its mutex)."""
    low = PORT_BASE + DOMAIN_GAIN * domain_id
    files = []
    for path in list(shm_dir.glob("fastrtps_port*")) + list(
        shm_dir.glob("sem.fastrtps_port*_mutex")
    ):
        digits = (
            path.name.removeprefix("sem.").removeprefix("fastrtps_port").removesuffix("_mutex")
        )
        if digits.isdigit() and low <= int(digits) < low + DOMAIN_GAIN:
            files.append(path)
    return sorted(files)


def remove_unheld_port_files(
    domain_id: int, shm_dir: Path = SHM_DIR, ignore: Iterable[int] = ()
) -> int:
    """Remove the domain's per-port files no live process (but those of ``ignore``) holds; the
    number removed.

    Fast DDS leaves them after every run, clean or not (and ``fastdds shm clean`` keeps
    them). A participant using a port keeps its file mapped, so an unheld file belongs
    to no one: the next participant on that port creates it again. ``ignore``: processes
    about to exit (a test session's own in-process participants at its end).
    """
    return remove_unheld(domain_port_files(domain_id, shm_dir), ignore)


def run(args: argparse.Namespace) -> int:
    ensure_ament_prefix()
    config_dir = Path(args.config_dir) if args.config_dir else default_config_dir()
    if args.cpu is not None:
        if not args.composed:
            raise ValueError(
                "--cpu: only with --composed (one process per node is faster unpinned)"
            )

        check_cpu(args.cpu)
    specs = build_specs(args, config_dir)
    for spec in specs:  # bad configuration: fail before any node starts
        check_node_config(spec, config_dir)
    executables = {spec.name: find_executable(spec.package, spec.executable) for spec in specs}
    env = graph_environment()
    env.setdefault("AUV_CONFIG_DIR", str(config_dir))

    stop = threading.Event()
    received: list[int] = []

    def on_signal(signum, _frame):
        received.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    children: list[Child] = []
    failure: str | None = None
    try:
        if args.record:
            record = [
                str(Path(sys.prefix) / "bin" / "auv"),
                "bag",
                "record",
                "-o",
                args.record,
                "-a",
            ]
            if args.sim_time:
                record += ["--use-sim-time", *recorder_hold(specs)]
            children.append(Child("recorder", record, env))
        if args.foxglove is not None:
            children.append(Child("foxglove", foxglove_command(args.foxglove, args.sim_time), env))
        if args.composed:
            children.append(
                Child(
                    COMPOSED,
                    composed_command(specs, executables, args.cpu),
                    env,
                    tuple(spec.name for spec in specs),
                )
            )
        else:
            for spec in specs:
                children.append(Child(spec.name, node_command(spec, executables[spec.name]), env))
        print(
            f"[auv launch] started {', '.join(c.name for c in children)} "
            f"(ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
            f"{static_peers_note(env)})",
            flush=True,
        )
        deadline = (
            time.monotonic() + args.duration if (args.duration and not args.sim_time) else None
        )
        while not stop.is_set():
            for child in children:
                code = child.process.poll()
                if code is None:
                    continue
                if code == 0 and args.sim_time and args.duration and "auv_plant" in child.nodes:
                    print(
                        f"[auv launch] simulated time reached {args.duration} s: stopping",
                        flush=True,
                    )
                    time.sleep(0.3)  # let the last messages reach the other nodes and the recorder
                else:
                    failure = (
                        f"node '{child.name}' died ({describe_exit(code)})"
                        if child.nodes == (child.name,)
                        else f"{child.name} process of {', '.join(child.nodes)} died ({describe_exit(code)})"
                    )
                    print(
                        f"[auv launch] {failure}: stopping the others", file=sys.stderr, flush=True
                    )
                stop.set()
                break
            if deadline is not None and time.monotonic() >= deadline:
                print(f"[auv launch] duration {args.duration} s reached: stopping", flush=True)
                break
            stop.wait(0.05)
    finally:
        stopped_cleanly = shutdown(children)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if failure is None:
            failure = failed_while_stopping(children)
            if failure:
                print(f"[auv launch] {failure}", file=sys.stderr, flush=True)
        if failure or not stopped_cleanly:
            clean_shared_memory(env)
        if env["ROS_DOMAIN_ID"].isdigit():
            remove_unheld_port_files(int(env["ROS_DOMAIN_ID"]))
    if failure:
        return 1
    return 0


def failed_while_stopping(children: list[Child]) -> str | None:
    """The first child that ended with an error of its own while the runner stopped the graph.

    A node answers the stop signals with exit code 0 (SIGINT, SIGTERM) or dies by them
    (a negative code); a positive code is its own failure, e.g. a bad parameter found after
    ``--duration`` ran out on a slow start; the runner then exits non-zero.
    """
    for child in children:
        code = child.process.returncode
        if code is not None and code > 0:
            who = (
                f"node '{child.name}'" if child.nodes == (child.name,) else f"{child.name} process"
            )
            return f"{who} failed while stopping ({describe_exit(code)})"
    return None


def shutdown(children: list[Child]) -> bool:
    """Stop the nodes first and the recorder last (within 7.5 s in all).

    Each group gets SIGINT, then SIGTERM and SIGKILL if still alive at the times of
    :data:`NODE_STOP` / :data:`RECORDER_STOP`.
    """
    nodes = [c for c in children if c.name != "recorder"]
    recorders = [c for c in children if c.name == "recorder"]
    clean = True
    for group, (escalate_after, budget) in ((nodes, NODE_STOP), (recorders, RECORDER_STOP)):
        start = time.monotonic()
        for child in group:
            child.signal(signal.SIGINT)
        escalated = False
        while any(c.process.poll() is None for c in group):
            elapsed = time.monotonic() - start
            if elapsed >= budget:
                for child in group:
                    if child.process.poll() is None:
                        print(
                            f"[auv launch] {child.name} did not stop in {budget:.1f} s: SIGKILL",
                            file=sys.stderr,
                        )
                        child.signal(signal.SIGKILL)
                        child.process.wait(2.0)
                        clean = False
                break
            if not escalated and elapsed >= escalate_after:
                for child in group:
                    child.signal(signal.SIGTERM)
                escalated = True
            time.sleep(0.02)
    for child in children:
        child.finish_output()
    return clean
