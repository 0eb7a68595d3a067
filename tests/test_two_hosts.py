"""The vehicle and the ship on two hosts: two network namespaces joined by a veth pair.

The vehicle's computer (namespace ``…v``: ``auv launch --only vehicle``, the plant and the
autopilot, beside a watcher, ``host_monitor.py``) and the ship's (``…s``: ``auv launch --only
ship``, the cage) share one ROS domain across a /30 link and nothing else. Discovery is
unicast to the peer's address (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` with
``ROS_STATIC_PEERS``, docs/deployment.md) and Fast DDS carries UDPv4 only
(``config/fastdds_udp.xml``): nothing addresses anything but the namespaces' own addresses,
and no shared memory joins the namespaces past the link (no Fast DDS port file of the
domain is created).

Beside them, in a third namespace with only its loopback, the same graph runs on one host at
the same time, on the same cage (the cage node samples its sine at epoch time, so both cages
are in phase): the reference of the tracking figures, under the same load.

Real time, the 1 m / 9 s cage: discovery across the link; then the link cut for :data:`CUT` s
(``ip link set … down`` at the ship's end): the cage's samples stop on the vehicle, the
autopilot holds the last cage depth (``reference_loss: hold``), ``capture_ready`` goes false;
the link back, it recaptures, and over the last :data:`FINAL` s of the run (from :data:`SETTLE`
s after the recapture) the vehicle tracks within :data:`RATIO` × the uncut one-host run over
the same time.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG_DIR, VENV_BIN
from events import BACKSTOP, Watched, wait_until

from auv_bringup.graph_config import node_parameters
from auv_bringup.launcher import add_arguments, build_specs, domain_port_files
from auv_cage_target.motions import SineMotion
from auv_controllers.settings import load_settings

AUV = str(VENV_BIN / "auv")
MONITOR = Path(__file__).resolve().parent / "host_monitor.py"
PROFILE = CONFIG_DIR / "fastdds_udp.xml"
VEHICLE_ADDRESS, SHIP_ADDRESS, PREFIX = "10.213.0.1", "10.213.0.2", 30
CUT = 10.0
"""s the link is down (wall time by design: the cut is the scenario)."""
CAPTURE_HOLD = 5.0
"""s, the autopilot's ``capture_hold``: half the default 10 s, to keep the run short."""
SETTLE = 5.0
"""s after the recapture before the compared window: the cage moved on while its depth was held,
so the recapture starts up to ~1.8 m off; ``capture_ready`` is true again 12-14 s after the
link is back, when the vehicle is already at the uncut run's millimetres (5 s RMS from the
link back, two hosts / one host: 0.57 / 0.005, 0.35 / 0.003, 0.009 / 0.003, 0.004 / 0.005 m)."""
FINAL = 20.0
"""s, the last of the run, SETTLE s after the recapture: its RMS against the uncut run's."""
RATIO = 1.5
"""Largest RMS of the two-host run over the one-host run's, in the same window."""
UNCUT_LIMIT = 0.02
"""m, largest RMS of the one-host run: above it, a reference disturbed by CPU stalls."""
CAGE = SineMotion(10.0, 1.0, 9.0)
"""The cage's heave, m (the cage node samples it at epoch time in real time)."""
CAGE_ARGS = [
    "-p",
    "cage_target.motion:=sine",
    "-p",
    f"cage_target.depth:={CAGE.depth!r}",
    "-p",
    f"cage_target.heave_amplitude:={CAGE.amplitude!r}",
    "-p",
    f"cage_target.heave_period:={CAGE.period!r}",
]
SENSOR_NOISE = dict(
    zip(("q", "theta", "w", "z"), load_settings(CONFIG_DIR / "autopilot.yaml").noise_std)
)
"""The sensor noise the default design is made for (rad/s, rad, m/s, m), on both graphs' plants
with one seed: a vehicle's tracking error is millimetres, where the two graphs' ratio measures
the link; noise-free it is a fifth of a millimetre, where it measures this VM's scheduling."""
VEHICLE_ARGS = [
    "-p",
    f"auv_plant.initial_depth:={CAGE.depth!r}",
    "-p",
    f"depth_autopilot.capture_hold:={CAPTURE_HOLD!r}",
    "-p",
    "depth_autopilot.cage_reliability:=best_effort",  # no stale backlog after the cut
    *[a for k, v in SENSOR_NOISE.items() for a in ("-p", f"auv_plant.noise_std_{k}:={v!r}")],
    "-p",
    "auv_plant.noise_seed:=7",
]
AUTOPILOT = node_parameters(CONFIG_DIR / "depth_autopilot.yaml", "depth_autopilot")
STAMP = r"\[(\d+\.\d+)\]"
"""The epoch stamp of a ROS log line."""


def ip(*args: str) -> None:
    """``ip ARGS``; RuntimeError with its message when it fails."""
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if result.returncode:
        raise RuntimeError(f"ip {' '.join(args)}: {result.stderr.strip()}")


@dataclass(frozen=True)
class Hosts:
    """The network namespaces of one test and the ship's end of the link."""

    vehicle: str
    ship: str
    one_host: str
    ship_link: str

    @staticmethod
    def command(namespace: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", namespace, *argv]


def remove_namespace(name: str) -> None:
    """Kill what still runs in ``name`` and delete it (its end of the veth pair goes with it)."""
    pids = subprocess.run(
        ["ip", "netns", "pids", name], capture_output=True, text=True, timeout=30
    ).stdout.split()
    for pid in pids:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)


def disable_ipv6(namespace: str) -> None:
    """No IPv6 in ``namespace``: the kernel's own neighbour discovery stays off the link."""
    script = "[ ! -e /proc/sys/net/ipv6 ] || echo 1 > /proc/sys/net/ipv6/conf/all/disable_ipv6"
    ip("netns", "exec", namespace, "sh", "-c", script)


@pytest.fixture
def hosts(request) -> Hosts:
    """Namespaces ``vehicle`` and ``ship`` joined by a veth pair (10.213.0.1/30 and .2/30) and
    ``one_host`` with its loopback only, each loopback up; removed at teardown with what runs in
    them, whatever happened."""
    if shutil.which("ip") is None:
        pytest.skip("two hosts: no `ip` command (iproute2) on this machine")
    tag = f"auv{os.getpid()}"
    names = Hosts(f"{tag}v", f"{tag}s", f"{tag}o", f"{tag}s0")
    probe = subprocess.run(
        ["ip", "netns", "add", names.vehicle], capture_output=True, text=True, timeout=30
    )
    if probe.returncode:
        pytest.skip(f"two hosts: `ip netns add` is not permitted here ({probe.stderr.strip()})")
    request.addfinalizer(lambda: remove_namespace(names.vehicle))
    for namespace in (names.ship, names.one_host):
        ip("netns", "add", namespace)
        request.addfinalizer(lambda n=namespace: remove_namespace(n))
    vehicle_link = f"{tag}v0"
    ip("link", "add", vehicle_link, "type", "veth", "peer", "name", names.ship_link)
    # still here if a move below failed; otherwise gone with its namespace
    request.addfinalizer(
        lambda: subprocess.run(["ip", "link", "del", vehicle_link], capture_output=True)
    )
    ip("link", "set", vehicle_link, "netns", names.vehicle)
    ip("link", "set", names.ship_link, "netns", names.ship)
    disable_ipv6(names.one_host)
    ip("-n", names.one_host, "link", "set", "lo", "up")
    for namespace, link, address in (
        (names.vehicle, vehicle_link, VEHICLE_ADDRESS),
        (names.ship, names.ship_link, SHIP_ADDRESS),
    ):
        disable_ipv6(namespace)
        ip("-n", namespace, "link", "set", "lo", "up")
        ip("-n", namespace, "addr", "add", f"{address}/{PREFIX}", "dev", link)
        ip("-n", namespace, "link", "set", link, "up")
    return names


def host_env(ros_env: dict[str, str], peer: str | None) -> dict[str, str]:
    """One host's environment: the test's domain, unicast discovery of ``peer``, UDPv4 only."""
    env = dict(ros_env)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    if peer:
        env["ROS_STATIC_PEERS"] = peer
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(PROFILE)
    return env


def event_after(watched: Watched, pattern: str, after: float) -> re.Match:
    """The first line matching ``pattern`` whose first group (an epoch time) is ≥ ``after``."""
    count = 1
    while True:
        match = watched.wait_for(pattern, BACKSTOP, count)
        if float(match.group(1)) >= after:
            return match
        count += 1


def read_csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


def last_stamp(path: Path) -> float:
    """The stamp of the last complete odometry line of a monitor's log (0 before any)."""
    lines = path.read_text().splitlines()[1:-1] if path.exists() else []
    return float(lines[-1].split(",")[0]) if lines else 0.0


def rms(time_s: np.ndarray, error: np.ndarray, start: float, end: float) -> float:
    """RMS of ``error`` m over the times in [start, end] (at least 50 per second)."""
    window = (time_s >= start) & (time_s <= end)
    assert window.sum() > 50 * (end - start), (start, end, window.sum())
    return float(np.sqrt(np.mean(error[window] ** 2)))


@pytest.mark.realtime
def test_vehicle_and_ship_on_two_hosts(hosts, processes, ros_env, tmp_path):
    # a file of the domain from before (an earlier holder's in-process participant, which rclpy
    # keeps mapped until its process exits) is not this test's
    domain = int(ros_env["ROS_DOMAIN_ID"])
    files_before = set(domain_port_files(domain))
    vehicle_env = host_env(ros_env, SHIP_ADDRESS)
    ship_env = host_env(ros_env, VEHICLE_ADDRESS)
    one_env = host_env(ros_env, None)

    def start(namespace: str, argv: list[str], env: dict[str, str]) -> Watched:
        return processes.watch(hosts.command(namespace, argv), env)

    def monitor_in(namespace: str, name: str, env: dict[str, str]) -> Watched:
        return start(namespace, [sys.executable, str(MONITOR), "--out", str(tmp_path / name)], env)

    monitor = monitor_in(hosts.vehicle, "vehicle", vehicle_env)
    one_monitor = monitor_in(hosts.one_host, "one", one_env)

    def truth_log(name: str) -> list[str]:
        (tmp_path / name).mkdir(exist_ok=True)  # the plant opens its log before the monitor
        return ["-p", f"auv_plant.truth_log:={tmp_path / name / 'truth.csv'}"]

    vehicle = start(
        hosts.vehicle,
        [AUV, "launch", "--only", "vehicle", *VEHICLE_ARGS, *truth_log("vehicle")],
        vehicle_env,
    )
    ship = start(hosts.ship, [AUV, "launch", "--only", "ship", *CAGE_ARGS], ship_env)
    one_host = start(
        hosts.one_host, [AUV, "launch", *VEHICLE_ARGS, *CAGE_ARGS, *truth_log("one")], one_env
    )

    # discovery across the link: from both ends up to the cage's first sample on the vehicle
    cage_up = float(ship.wait_for(rf"\[cage_target\] \[INFO\] {STAMP}").group(1))
    monitor_up = float(monitor.wait_for(r"monitor: up (\S+)").group(1))
    first_sample = float(monitor.wait_for(r"monitor: cage (\S+)").group(1))
    captured = float(monitor.wait_for(r"monitor: capture_ready true (\S+)").group(1))
    one_captured = float(one_monitor.wait_for(r"monitor: capture_ready true (\S+)").group(1))

    ip("-n", hosts.ship, "link", "set", hosts.ship_link, "down")
    down = time.time()  # once `ip` is back: until then samples still cross (32 ms once)
    lost = event_after(
        vehicle,
        rf"{STAMP} \[depth_autopilot\]: diagnostic WARN: no cage reference for \S+ s: "
        r"holding (\S+) m",
        down,
    )
    dropped = float(event_after(monitor, r"monitor: capture_ready false (\S+)", down).group(1))
    time.sleep(max(0.0, down + CUT - time.time()))  # the cut itself: wall time by design
    up = time.time()
    ip("-n", hosts.ship, "link", "set", hosts.ship_link, "up")
    back = float(
        event_after(
            vehicle, rf"{STAMP} \[depth_autopilot\]: diagnostic OK: cage reference back", up
        ).group(1)
    )
    recaptured = float(event_after(monitor, r"monitor: capture_ready true (\S+)", up).group(1))
    end = recaptured + SETTLE + FINAL
    wait_until(
        lambda: min(last_stamp(tmp_path / n / "odometry.csv") for n in ("vehicle", "one")) >= end,
        f"odometry stamped {end:.1f} s on both graphs",
    )
    named = {"vehicle": vehicle, "ship": ship, "one host": one_host}
    named |= {"monitor": monitor, "one-host monitor": one_monitor}
    for process in named.values():
        process.send_signal(signal.SIGINT)
    for name, process in named.items():
        code, text = process.finish()
        (tmp_path / f"{name}.log").write_text(text)
        assert code == 0 and "died" not in text, f"{name}:\n{text[-3000:]}"
    # UDP only: no participant opened a shared-memory port (no new file of the domain)
    assert set(domain_port_files(domain)) - files_before == set()

    # the true depth at each step's odometry stamp (the odometry carries the sensor noise)
    two = read_csv(tmp_path / "vehicle" / "truth.csv")
    one = read_csv(tmp_path / "one" / "truth.csv")
    cage = read_csv(tmp_path / "vehicle" / "cage.csv")
    two_error = two["z"] - CAGE.sample(two["stamp"]).depth
    one_error = one["z"] - CAGE.sample(one["stamp"]).depth
    lost_at, held = float(lost.group(1)), float(lost.group(2))
    before = (max(captured, one_captured) - CAPTURE_HOLD / 2, down)
    final = (end - FINAL, end)
    figures = {
        "discovery": first_sample - max(cage_up, monitor_up),
        "rms_before_cut_two_hosts": rms(two["stamp"], two_error, *before),
        "rms_before_cut_one_host": rms(one["stamp"], one_error, *before),
        "rms_after_cut": rms(two["stamp"], two_error, *final),
        "rms_uncut_one_host": rms(one["stamp"], one_error, *final),
        "capture_false_after_cut": dropped - down,
        "capture_true_after_link_back": recaptured - up,
        # the link's delivery delay of the cage samples (a loaded machine makes them late)
        "cage_delay_p99": float(np.percentile(cage["arrival"] - cage["stamp"], 99)),
        "cage_delay_max": float(np.max(cage["arrival"] - cage["stamp"])),
    }
    holding = (two["stamp"] >= lost_at + 1.0) & (two["stamp"] < up)
    moved = np.ptp(two["z"][holding])
    cage_moved = np.ptp(CAGE.sample(two["stamp"][holding]).depth)
    reasons = re.findall(r"monitor: capture_reason (.*) \S+\n", monitor.output)
    models = re.findall(
        r"monitor: (cage_model|internal_model_dropped) (.*) (\S+)\n", monitor.output
    )
    print("two hosts: cage model", [(k, v, f"{float(t) - up:+.1f} s") for k, v, t in models])
    print(
        "two hosts: "
        + ", ".join(f"{k} {v:.5f}" for k, v in figures.items())
        + f"; reference lost {lost_at - down:.2f} s after the cut, back {back - up:.2f} s "
        f"after the link; held {held:.2f} m: the vehicle moved {moved:.3f} m, the cage "
        f"{cage_moved:.3f} m; capture reasons {reasons}"
    )
    assert figures["discovery"] < 10.0  # participants announce every 3 s: a few rounds at most
    # a reference that did not track (stalls of a machine too loaded for real time) proves nothing
    assert figures["rms_uncut_one_host"] < UNCUT_LIMIT, (
        f"the one-host run did not track ({figures['rms_uncut_one_host']:.4f} m RMS): "
        "the machine was too loaded for a real-time run"
    )

    # the cut cuts: 100 samples/s up to it, none while the link is down
    assert np.sum((cage["arrival"] > down - 2.0) & (cage["arrival"] <= down)) > 150
    assert not np.any((cage["arrival"] > down + 0.05) & (cage["arrival"] < up))
    # reference_loss hold: after reference_timeout the last cage depth is held, not tracked
    timeout = float(AUTOPILOT["reference_timeout"])
    assert AUTOPILOT["reference_loss"] == "hold"
    last_arrival = cage["arrival"][cage["arrival"] <= down][-1]
    assert timeout <= lost_at - last_arrival and lost_at - down <= timeout + 0.5
    last_depth = cage["depth"][cage["arrival"] <= down][-1]
    assert abs(held - last_depth) < 0.05, (held, last_depth)
    assert moved < 0.5 * cage_moved, (moved, cage_moved)
    # capture_ready false by the time the reference is lost, and false until the link is back
    assert dropped <= lost_at + 0.1
    changes = re.findall(r"monitor: capture_ready (true|false) (\S+)", monitor.output)
    assert [v for v, t in changes if down < float(t) < up] == ["false"], changes
    # recaptured: the last FINAL s track as the uncut one-host run over the same time
    assert figures["rms_after_cut"] <= RATIO * figures["rms_uncut_one_host"]


def launch_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize(
    "only, started",
    [
        (["vehicle"], ["auv_plant", "depth_autopilot"]),
        (["ship"], ["cage_target"]),
        (["vehicle", "cage_target"], ["auv_plant", "depth_autopilot", "cage_target"]),
    ],
)
def test_only_takes_the_hosts_of_graph_yaml(only, started):
    """``--only vehicle`` / ``--only ship`` start the nodes graph.yaml places on that host."""
    specs = build_specs(launch_args("--only", *only), CONFIG_DIR)
    assert [spec.name for spec in specs] == started


def test_only_names_what_exists_when_it_finds_nothing():
    with pytest.raises(ValueError, match=r"hosts \['ship', 'vehicle'\]"):
        build_specs(launch_args("--only", "boat"), CONFIG_DIR)
