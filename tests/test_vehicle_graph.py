"""Ready for the real vehicle: `auv launch --only depth_autopilot cage_target` against a foreign driver.

tests/foreign_vehicle.py is a vehicle the project did not write (its own nonlinear model and
integrator, no import of the project) that honours only the topic contract. It owns /clock
(lockstep sim time) wherever the claim is about control, the cage's loss included (a foreign
cage node, tests/foreign_cage_node.py, scheduled in clock time); the fault scenario runs on
the wall clock, because the stale-odometry watchdog is a wall-time claim.
"""

from __future__ import annotations

import re
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, VENV_BIN
from events import wait_for_exit
from graphutil import run_foreign_lockstep
from ros_client import GraphClient

from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot_node import WATCHDOG_PERIOD
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant_node import default_vehicle_file

DRIVER = REPO / "tests" / "foreign_vehicle.py"
AUV = str(VENV_BIN / "auv")
PLANE_LIMIT = 0.4
PLANE_RATE_LIMIT = load_vehicle(default_vehicle_file()).plane_rate_limit


def read_log(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding=None)
    return {name: data[name] for name in data.dtype.names}


def run_graph(
    processes,
    ros_env,
    tmp_path,
    duration: float,
    driver_args: list[str],
    launch_args: list[str] = (),
    clock: str = "sim",
):
    """The autopilot + cage and the driver (which starts stepping once the autopilot listens);
    wait for the driver to finish; return its log, its diagnostics file and the runner's output."""
    log = tmp_path / "driver.csv"
    sim = ["--sim-time"] if clock == "sim" else []
    launch = processes.watch(
        [AUV, "launch", *sim, "--only", "depth_autopilot", "cage_target", *launch_args], ros_env
    )
    driver = processes.start(
        [
            sys.executable,
            str(DRIVER),
            "--log",
            str(log),
            "--duration",
            str(duration),
            "--clock",
            clock,
            "--wait-for-cage",
            *driver_args,
        ],
        ros_env,
    )
    code = wait_for_exit(driver, {"launch": launch})
    assert code == 0, driver.stdout.read()
    launch.send_signal(signal.SIGINT)
    code, out = launch.finish()
    assert code == 0, out
    assert "died" not in out, out
    return read_log(log), (tmp_path / "driver.csv.diag").read_text(), out


def cage_depth(stamps_ns: np.ndarray, depth=10.0, amplitude=1.0, period=8.0) -> np.ndarray:
    return np.asarray(SineMotion(depth, amplitude, period).sample(stamps_ns * 1e-9).depth)


def assert_commands_sane(log):
    command = log["command"]
    assert np.all(np.isfinite(command)), "a non-finite command was received"
    assert np.all(np.abs(command) <= PLANE_LIMIT + 1e-12)
    assert log["commands"][-1] > 0.8 * len(command)


@pytest.mark.parametrize("convention", ["ned", "enu"])
def test_driver_swap_both_conventions(processes, ros_env, tmp_path, convention):
    """The foreign nonlinear vehicle with 5 % coefficient errors, 50 Hz, NED/FRD or ENU/FLU: tracks the
    1 m / 8 s cage (lockstep)."""
    log, diag, _ = run_graph(
        processes,
        ros_env,
        tmp_path,
        22.0,
        ["--convention", convention, "--rate", "50", "--perturb", "0.05", "--log-estimate"],
    )
    assert_commands_sane(log)
    t = (log["stamp"] - log["stamp"][0]) * 1e-9
    late = t >= 12.0
    error = log["z"][late] - cage_depth(log["stamp"][late])
    rms = float(np.sqrt(np.mean(error**2)))
    print(f"{convention}: RMS depth error {rms:.3f} m (12-22 s)")
    assert rms < 0.3  # a wrong sign anywhere saturates the plane and loses the cage by metres
    assert np.abs(log["theta"]).max() < 0.5
    estimate = log["estimate_z"][late][1:]
    assert (
        np.nanmax(np.abs(estimate - log["z"][late][:-1])) < 0.05
    )  # ~/state_estimate is NED depth


def test_partial_sensing_disturbance_steady_state(processes, ros_env, tmp_path):
    """w not measured, buoyancy + trim, sensor noise, ENU driver, fixed cage, the default design
    (its disturbance estimate) with only measured_states given: mean depth error ≤ 0.02 m."""
    log, diag, out = run_graph(
        processes,
        ros_env,
        tmp_path,
        44.0,
        [
            "--convention",
            "enu",
            "--rate",
            "50",
            "--heave-force",
            "50",
            "--pitch-moment",
            "20",
            "--noise",
            "0.002",
            "0.002",
            "0.02",
            "0.02",
        ],
        [
            "-p",
            "cage_target.motion:=fixed",
            "-p",
            "depth_autopilot.measured_states:=[q, theta, z]",
        ],
    )
    assert_commands_sane(log)
    t = (log["stamp"] - log["stamp"][0]) * 1e-9
    late = (
        t >= 32.0
    )  # the paper's slow LQ servo settles in ~18 s after the estimator learned the trim
    error = log["z"][late] - 10.0
    print(
        f"steady state: mean {error.mean():+.4f} m, RMS {np.sqrt(np.mean(error**2)):.4f} m (32-44 s)"
    )
    assert abs(error.mean()) <= 0.02
    assert np.sqrt(np.mean(error**2)) <= 0.05


FAULTS = [
    "nan@3",
    "inf@4",
    "depth@5",
    "pitch@6",
    "frame@7",
    "duplicate@8",
    "old@9",
    "stale@11/1.0",
]
"""0.3 s of each bad input (shorter than input_timeout: dropped, tracking goes on), then 1 s of silence."""


@pytest.mark.realtime
def test_bad_input_and_stale_failsafe(processes, ros_env, tmp_path):
    """Each bad input for 0.3 s (dropped, no failsafe), then 1 s without odometry (failsafe surface), then good
    data. Wall clock: the input watchdog is a wall-time claim."""
    log, diag, out = run_graph(
        processes,
        ros_env,
        tmp_path,
        33.0,
        [
            "--convention",
            "ned",
            "--rate",
            "50",
            "--faults",
            ",".join(FAULTS),
            "--fault-duration",
            "0.3",
        ],
        ["-p", "depth_autopilot.failsafe:=surface", "-p", "depth_autopilot.input_timeout:=0.5"],
        clock="wall",
    )
    assert_commands_sane(log)
    for field in (
        "pose.pose.position.z",
        "twist.twist.angular.y",
        "pose.pose.orientation",
        "header.frame_id/child_frame_id",
        "header.stamp",
    ):
        assert f"dropped odometry: {field}" in diag, (field, diag)
    errors = [line for line in diag.splitlines() if "\t2\t" in line]
    assert len(errors) >= 1 and all("no odometry for" in line for line in errors), (
        errors
    )  # only the silence
    assert "odometry back: tracking resumed" in diag
    t = (log["stamp"] - log["stamp"][0]) * 1e-9
    faulty = log["fault"].astype(str) != ""
    bad_windows = faulty & (t < 11.0)
    assert log["commands"][bad_windows].size and np.all(np.isfinite(log["command"][bad_windows]))
    stale = (t >= 11.6) & (t < 12.0)
    assert log["command"][stale][-1] == pytest.approx(
        -0.2, abs=0.06
    )  # moving to the nose-up surface plane
    around = (t >= 10.5) & (t < 14.0)
    jumps = np.abs(np.diff(log["command"][around]))
    # each command moves the plane at most one rate-limit step: 1 rad/s × the 50 ms watchdog
    # period (failsafe), × 20 ms (control); a driver step that comes late receives several
    commands = np.maximum(1, np.diff(log["commands"][around]))
    worst = int(np.argmax(jumps / commands))
    print(
        f"failsafe and recovery: largest command change {jumps[worst]:.4f} rad "
        f"over {commands[worst]} command(s) in one driver step"
    )
    assert np.all(jumps <= PLANE_RATE_LIMIT * WATCHDOG_PERIOD * commands + 1e-9)

    def rms(a, b):
        window = (t >= a) & (t < b)
        return float(np.sqrt(np.mean((log["z"][window] - cage_depth(log["stamp"][window])) ** 2)))

    # The 1 s of nose-up failsafe and the 10 s capture that follows move the vehicle 0.3-2 m off the
    # cage (how far depends on the cage's phase at the silence: its sine runs on the wall clock);
    # the paper's LQ servo settles in ~18 s, so 17-21 s after the silence it is back on the cage.
    per_second = [rms(a, a + 1) for a in range(12, 33)]
    print(
        f"after the failsafe: largest 1 s RMS {max(per_second):.3f} m, RMS {rms(29, 33):.3f} m (29-33 s)"
    )
    assert rms(29, 33) < 0.1 and rms(29, 33) < 0.25 * max(per_second)


def test_a_repeated_message_is_answered_once_without_a_warning(processes, ros_env, tmp_path):
    """Each odometry published twice for 3 s (the lockstep plant's re-send of an unanswered
    step): the copy is ignored, not dropped with a WARN, and never answered a second time (the
    plant would take that command for its next step). Lockstep: exactly one answer per step."""
    log, diag, _ = run_graph(
        processes,
        ros_env,
        tmp_path,
        10.0,
        ["--convention", "ned", "--rate", "50", "--faults", "repeat@4/3"],
    )
    assert_commands_sane(log)
    assert "dropped odometry" not in diag, diag
    steps = len(log["command"])
    assert log["commands"][-1] == steps  # one command per step (150 of them published twice)
    print(f"repeat: {log['commands'][-1]} commands for {steps} steps")


def test_parameter_rejection_through_the_service(processes, ros_env):
    """Bad values are refused through the standard SetParameters service, with the reason."""
    launch = processes.watch([AUV, "launch", "--only", "depth_autopilot"], ros_env)
    with GraphClient(int(ros_env["ROS_DOMAIN_ID"])) as client:
        ok, reason = client.set_parameter("depth_autopilot", "plane_limit", 0.5)
        assert not ok and "above the vehicle file's physical limit" in reason, reason
        ok, reason = client.set_parameter("depth_autopilot", "measured_states", ["q", "theta"])
        assert not ok and "'z' must be measured" in reason, reason
        ok, reason = client.set_parameter(
            "depth_autopilot", "disturbances", ["pitch_moment", "heave_force"]
        )
        assert ok, reason
        ok, reason = client.set_parameter("depth_autopilot", "measured_states", ["z"])
        assert not ok and "observability rank 5 < 6" in reason, reason
        ok, reason = client.set_parameter("depth_autopilot", "failsafe", "explode")
        assert not ok and "failsafe must be one of" in reason, reason
        assert client.get_parameter("depth_autopilot", "plane_limit").double_value == 0.4
    launch.send_signal(signal.SIGINT)
    code, out = launch.finish()
    assert code == 0, out


@pytest.mark.realtime
def test_cage_late_then_lost_holds_the_depth(processes, ros_env, tmp_path):
    """No cage at first (hold the vehicle's depth), then a foreign cage (track it), then the cage
    gone for reference_timeout (hold its last depth, reference_loss: hold). Lockstep sim time:
    the cage's presence is scheduled in clock time (samples stamped in [4, 20) s), so the loss
    comes at the sine's fastest phase (0.79 m/s) in every run; the timeout runs on the node's
    clock, the same code as on the wall clock."""
    log_path, diag_path = tmp_path / "driver.csv", tmp_path / "driver.csv.diag"
    run_foreign_lockstep(
        processes,
        ros_env,
        ["-p", "depth_autopilot.reference_timeout:=1.0"],
        ["--rate", "50", "--start", "4", "--stop", "20"],
        ["--log", str(log_path), "--duration", "52", "--rate", "50", "--initial-depth", "6.0"],
    )
    log = read_log(log_path)
    diag = diag_path.read_text().splitlines()
    assert_commands_sane(log)
    messages = [line.split("\t", 2)[2] for line in diag]
    first = next(
        i for i, m in enumerate(messages) if m.startswith("no cage sample yet: holding 6.00 m")
    )
    back = next(i for i, m in enumerate(messages) if m == "cage reference back")
    lost = next(
        i for i, m in enumerate(messages) if m.startswith("no cage reference for 1.0 s: holding")
    )
    assert first < back < lost, messages
    back_t, lost_t = float(diag[back].split("\t")[0]), float(diag[lost].split("\t")[0])
    assert 4.0 <= back_t <= 4.2, back_t  # the first samples, stamped from 4 s, on time
    assert 20.98 <= lost_t <= 21.1, (
        lost_t
    )  # the last sample (19.98 s) + 1.0 s, seen a step or two later
    held = float(re.search(r"holding (-?[\d.]+) m", messages[lost]).group(1))
    assert 9.0 - 1e-9 <= held <= 11.0 + 1e-9  # a depth of the 10 ± 1 m sine
    t = log["stamp"] * 1e-9
    before = (t >= 0.5) & (t < back_t)
    assert np.abs(log["z"][before] - 6.0).max() < 0.05  # no cage yet: holds its own depth
    tracking = (t >= 16.0) & (t < 20.0)  # 12 s after the cage came: the capture is over
    track_rms = float(
        np.sqrt(np.mean((log["z"][tracking] - cage_depth(log["stamp"][tracking])) ** 2))
    )
    # from 24 s after the loss: the paper's slow LQ servo stopping a vehicle that moved at up to
    # 0.79 m/s; offline, the worst phase of the loss leaves 0.048 m RMS over [24, 30] s
    late = t >= lost_t + 24.0
    hold_rms = float(np.sqrt(np.mean((log["z"][late] - held) ** 2)))
    print(
        f"cage late/lost: back at {back_t:.2f} s, lost at {lost_t:.2f} s, held {held:.2f} m: "
        f"tracking RMS {track_rms:.3f} m, hold RMS {hold_rms:.3f} m (from {lost_t + 24:.1f} s)"
    )
    assert track_rms < 0.05
    assert hold_rms < 0.1
