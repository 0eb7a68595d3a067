"""Running the real graph (``auv launch``) from tests and reading what it did."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from events import wait_for_exit
from rosbags.highlevel import AnyReader

AUV = str(Path(sys.executable).parent / "auv")
TESTS = Path(__file__).resolve().parent
FOREIGN_CAGE = TESTS / "foreign_cage_node.py"
FOREIGN_VEHICLE = TESTS / "foreign_vehicle.py"


@dataclass
class GraphRun:
    """Outcome of one ``auv launch`` run."""

    returncode: int
    output: str
    wall_time: float
    truth: np.ndarray  # columns t, q, theta, w, z, delta, stamp (the plant's truth log)


def launch(
    env: dict[str, str], tmp_path: Path, *args: str, timeout: float = 240.0, name: str = "truth"
) -> GraphRun:
    """``auv launch ARGS -p auv_plant.truth_log:=FILE``; waits for it to end."""
    truth_file = tmp_path / f"{name}.csv"
    command = [AUV, "launch", *args, "-p", f"auv_plant.truth_log:={truth_file}"]
    start = time.monotonic()
    proc = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=timeout, start_new_session=True
    )
    wall = time.monotonic() - start
    truth = (
        np.loadtxt(truth_file, delimiter=",", skiprows=1, ndmin=2)
        if truth_file.exists()
        else np.zeros((0, 6))
    )
    return GraphRun(proc.returncode, proc.stdout + proc.stderr, wall, truth)


def rms_window(time_s: np.ndarray, error: np.ndarray, start: float, end: float) -> float:
    """RMS of ``error`` over start ≤ t ≤ end."""
    selected = (time_s >= start - 1e-9) & (time_s <= end + 1e-9)
    return float(np.sqrt(np.mean(error[selected] ** 2)))


SINE_1M_8S = [
    "-p",
    "cage_target.motion:=sine",
    "-p",
    "cage_target.depth:=10.0",
    "-p",
    "cage_target.heave_amplitude:=1.0",
    "-p",
    "cage_target.heave_period:=8.0",
    "-p",
    "auv_plant.initial_depth:=10.0",
]
"""The cage node's default sine (1 m, 8 s about 10 m) with the vehicle starting at 10 m."""
NOISE = (0.0005, 0.0, 0.0, 0.01)
"""Sensor noise std of q, θ, w, z of the noisy runs (seeded: the same in the graph and offline)."""
NOISE_SEED = 7


def noise_args(seed: int = NOISE_SEED) -> list[str]:
    """``-p`` overrides giving the plant node :data:`NOISE` with ``seed``."""
    names = ("q", "theta", "w", "z")
    return [
        "-p",
        f"auv_plant.noise_seed:={seed}",
        *[
            a
            for name, std in zip(names, NOISE)
            for a in ("-p", f"auv_plant.noise_std_{name}:={std}")
        ],
    ]


@dataclass
class Recorded:
    """A recorded lockstep run: the bag, the run, and the bag's messages by topic."""

    bag: Path
    run: GraphRun
    messages: dict[str, list]


def read_bag(path: Path) -> dict[str, list]:
    """Topic → [(bag time ns, message)]; ``"_types"`` → topic → type name."""
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, stamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (stamp, reader.deserialize(raw, connection.msgtype))
            )
    out["_types"] = types  # type: ignore[assignment]
    return out


def record(env: dict[str, str], tmp_path: Path, *args: str) -> Recorded:
    """``auv launch --sim-time --record`` with ``args``; the bag read back."""
    bag = tmp_path / "bag"
    run = launch(env, tmp_path, "--sim-time", "--record", str(bag), *args)
    assert run.returncode == 0, run.output[-3000:]
    return Recorded(bag, run, read_bag(bag))


def run_foreign_lockstep(
    processes,
    env: dict[str, str],
    launch_args: list[str],
    cage_args: list[str],
    driver_args: list[str],
    timeout: float = 240.0,
) -> None:
    """The autopilot (``auv launch --sim-time --only depth_autopilot LAUNCH_ARGS``) between the
    foreign cage node and the foreign vehicle in lockstep: the vehicle starts once the cage's
    publisher has matched and steps on the cage's ticks; all three end cleanly (exit 0)."""
    launch = processes.watch(
        [AUV, "launch", "--sim-time", "--only", "depth_autopilot", *launch_args], env
    )
    cage = processes.watch([sys.executable, str(FOREIGN_CAGE), "--clock", "sim", *cage_args], env)
    cage.wait_for(r"foreign cage: matched")  # the autopilot hears it before the clock starts
    driver = processes.start(
        [
            sys.executable,
            str(FOREIGN_VEHICLE),
            "--clock",
            "sim",
            "--wait-for-cage",
            "--wait-for-cage-ticks",
            *driver_args,
        ],
        env,
    )
    code = wait_for_exit(driver, {"launch": launch, "foreign cage": cage}, timeout)
    assert code == 0, driver.stdout.read()
    for process in (cage, launch):
        process.send_signal(signal.SIGINT)
        code, out = process.finish()
        assert code == 0 and "died" not in out, out
