"""`auv launch` as the vehicle runs it: SIGKILL of a node, SIGINT/SIGTERM, bad config, shared memory."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import CONFIG_DIR, VENV_BIN
from events import Watched, wait_until

from auv_bringup.graph_config import check_node_config, load_graph
from auv_bringup.launcher import (
    NODE_STOP,
    RECORDER_STOP,
    Child,
    domain_port_files,
    failed_while_stopping,
    remove_clean_tool_files,
    remove_unheld_port_files,
    shutdown,
)
from auv_bringup.procfs import child_processes, held_shm_names
from auv_bringup.tools.bag import DRAIN_MAX
from auv_dynamics.errors import ConfigError

AUV = str(VENV_BIN / "auv")
SHM = Path("/dev/shm")


def children_of(pid: int) -> dict[int, str]:
    """PID → command line of the direct children of ``pid`` (from /proc)."""
    return {child: " ".join(argv) for child, argv in child_processes(pid).items()}


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def shm_files() -> set[str]:
    """Fast DDS shared-memory files: per-participant segments and per-port files."""
    return {p.name for p in SHM.glob("*fastrtps*")} | {p.name for p in SHM.glob("*fastdds*")}


def stale_port_files(ros_env) -> list[str]:
    """The run's domain's per-port files that no live process holds (the runner removes them)."""
    held = held_shm_files()
    return [p.name for p in domain_port_files(int(ros_env["ROS_DOMAIN_ID"])) if p.name not in held]


def held_shm_files() -> set[str]:
    """Shared-memory files some live process has mapped or open (the runner's own scan)."""
    return held_shm_names()


def start_launch(processes, ros_env, *args):
    """``auv launch`` of the autopilot and the cage, returned once both nodes report."""
    proc = processes.watch(
        [AUV, "launch", "--only", "depth_autopilot", "cage_target", *args], ros_env
    )
    for node in ("depth_autopilot", "cage_target"):
        proc.wait_for(rf"\[{node}\]: diagnostic (OK|WARN)")
    return proc, children_of(proc.pid)


def test_sigkill_of_a_node_is_reported_and_the_rest_stopped(processes, ros_env):
    proc, nodes = start_launch(processes, ros_env)
    assert len(nodes) == 2, nodes
    ours = held_shm_names(nodes)  # only this run's files: other runs may share /dev/shm
    victim = next(pid for pid, cmd in nodes.items() if "depth_autopilot" in cmd)
    killed = time.monotonic()
    os.kill(victim, signal.SIGKILL)
    code, out = proc.finish()
    # the runner noticed within 2 s (it prints the death before stopping the others)
    assert "node 'depth_autopilot' died (killed by SIGKILL)" in out, out
    assert code != 0
    detect = [line for line in out.splitlines() if "died" in line]
    assert detect
    elapsed = time.monotonic() - killed
    print(
        f"SIGKILL: runner exited {proc.returncode} after {elapsed:.2f} s (incl. stopping the cage and shm clean)"
    )
    assert all(not alive(pid) for pid in nodes), "orphan node process"
    leftover = (ours & shm_files()) - held_shm_files()
    assert ours and not leftover, f"Fast DDS shared memory left by the run: {sorted(leftover)}"
    assert not stale_port_files(ros_env)


def test_sigkill_detected_within_two_seconds(processes, ros_env):
    proc, nodes = start_launch(processes, ros_env)
    victim = next(pid for pid, cmd in nodes.items() if "cage" in cmd)
    os.kill(victim, signal.SIGKILL)
    killed = time.monotonic()
    proc.wait_for("died")
    detection = time.monotonic() - killed
    print(f"SIGKILL detection: {detection:.3f} s")
    assert detection < 2.0
    code, _ = proc.finish()
    assert code != 0
    assert all(not alive(pid) for pid in nodes)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_everything_with_exit_0(processes, ros_env, signum):
    proc, nodes = start_launch(processes, ros_env)
    ours = held_shm_names(nodes)
    start = time.monotonic()
    proc.send_signal(signum)
    code, out = proc.finish()
    elapsed = time.monotonic() - start
    print(f"{signal.Signals(signum).name}: exit {code} in {elapsed:.2f} s")
    assert code == 0, out
    assert elapsed < NODE_STOP[1] + 1.0  # the runner's SIGKILL bound, and its shm clean
    assert all(not alive(pid) for pid in nodes)
    leftover = (ours & shm_files()) - held_shm_files()
    assert ours and not leftover, sorted(leftover)
    assert not stale_port_files(ros_env)


@pytest.mark.parametrize(
    "file, key, text, problem",
    [
        (
            "autopilot.yaml",
            "estimator.noise_std",
            "estimator:\n  noise_std: [0.1, 0.1]\n",
            "shape (4,)",
        ),
        (
            "autopilot.yaml",
            "measured_states",
            "estimator:\n  measured_states: [z]\n  disturbances: [pitch_moment, heave_force]\n",
            "observability",
        ),
        (
            "depth_autopilot.yaml",
            "failsafe",
            "depth_autopilot:\n  ros__parameters:\n    failsafe: explode\n",
            "must be one of",
        ),
        (
            "depth_autopilot.yaml",
            "plane_limit",
            "depth_autopilot:\n  ros__parameters:\n    plane_limit: 0.6\n",
            "physical limit",
        ),
        (
            "depth_autopilot.yaml",
            "measured_states",
            "depth_autopilot:\n  ros__parameters:\n    measured_states: [q, theta]\n",
            "'z' must be measured",
        ),
    ],
)
def test_bad_config_fails_before_any_node_starts(
    processes, ros_env, tmp_path, file, key, text, problem
):
    config = tmp_path / "config"
    shutil.copytree(CONFIG_DIR, config)
    if file == "autopilot.yaml":
        (config / file).write_text((CONFIG_DIR / file).read_text().split("estimator:")[0] + text)
    else:
        (config / file).write_text(text)
    result = subprocess.run(
        [AUV, "launch", "--config-dir", str(config), "--only", "depth_autopilot"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    message = result.stdout + result.stderr
    assert result.returncode != 0
    assert "started" not in result.stdout, message
    assert str(config / file) in message and key in message and problem in message, message


def test_a_misspelt_parameter_stops_the_node_naming_it(ros_env, tmp_path):
    """Stock ROS 2 ignores a value for a parameter the node does not declare; ours exit 1 naming it."""
    result = subprocess.run(
        [AUV, "run", "auv_dynamics", "plant", "--ros-args", "-p", "rate_hzz:=50.0"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert (
        "error: node 'auv_plant' has no parameter 'rate_hzz'" in result.stderr
        and "'rate_hz'" in result.stderr
    )
    assert "Traceback" not in result.stderr
    params = tmp_path / "cage.yaml"
    params.write_text("cage_target:\n  ros__parameters:\n    amplitud: 2.0\n")
    result = subprocess.run(
        [AUV, "run", "auv_cage_target", "cage", "--ros-args", "--params-file", str(params)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (
        result.returncode == 1
        and "node 'cage_target' has no parameter 'amplitud'" in result.stderr
    ), result.stderr
    # auv launch checks every key against the node's schema before any node starts
    result = subprocess.run(
        [AUV, "launch", "--duration", "60", "-p", "depth_autopilot.plane_limt:=0.3"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert result.returncode == 2 and "started" not in result.stdout + result.stderr
    assert (
        "-p depth_autopilot.plane_limt:=0.3 (depth_autopilot): key 'plane_limt': "
        "the node has no such parameter; its parameters: ['autopilot_file', " in result.stderr
    ), result.stderr


def test_a_bad_value_is_blamed_on_where_it_was_set(tmp_path):
    """`-p` override or the parameter file that set it (not the last file of the node)."""
    specs = {s.name: s for s in load_graph(CONFIG_DIR)}
    cage, autopilot = specs["cage_target"], specs["depth_autopilot"]
    cage.overrides["motion"] = "wobble"
    with pytest.raises(
        ConfigError,
        match=r"^-p cage_target.motion:='wobble' \(cage_target\): key 'motion': must be one of",
    ):
        check_node_config(cage, CONFIG_DIR)
    autopilot.overrides["plane_limit"] = 0.5
    with pytest.raises(
        ConfigError,
        match=r"^-p depth_autopilot.plane_limit:=0.5 \(depth_autopilot\): key 'plane_limit': 0.5 rad is above",
    ):
        check_node_config(autopilot, CONFIG_DIR)
    plant = specs["auv_plant"]
    plant.overrides["rate_hz"] = 5000.0  # the plant's schema: [1, 1000] Hz
    with pytest.raises(
        ConfigError,
        match=r"^-p auv_plant.rate_hz:=5000.0 \(auv_plant\): key 'rate_hz': must be in \[1, 1000\] Hz",
    ):
        check_node_config(plant, CONFIG_DIR)
    extra = tmp_path / "extra.yaml"
    extra.write_text("depth_autopilot:\n  ros__parameters:\n    measured_states: [q]\n")
    autopilot.overrides.clear()
    autopilot.param_files.insert(
        0, extra
    )  # an earlier file: the node's own file does not set measured_states
    with pytest.raises(
        ConfigError, match=f"^{extra} \\(depth_autopilot\\): key 'measured_states': depth 'z' must"
    ):
        check_node_config(autopilot, CONFIG_DIR)


def test_an_error_exit_while_stopping_is_a_failure(tmp_path):
    """A stop answered with exit code 0 or death by the signal is clean; exit code 1 is the node's own error."""
    script = (
        "import pathlib, signal, sys\n"
        "signal.signal(signal.SIGINT, lambda *_: sys.exit({code}))\n"
        "pathlib.Path(sys.argv[1]).touch()\n"
        "signal.pause()\n"
    )  # until the stop's signal
    ready = {code: tmp_path / f"ready{code}" for code in (0, 1, "dies")}
    children = [
        Child(
            f"exits_{code}",
            [sys.executable, "-c", script.format(code=code), str(ready[code])],
            dict(os.environ),
        )
        for code in (0, 1)
    ]
    dies = "import pathlib, signal, sys\npathlib.Path(sys.argv[1]).touch()\nsignal.pause()\n"  # KeyboardInterrupt
    children.append(
        Child("dies", [sys.executable, "-c", dies, str(ready["dies"])], dict(os.environ))
    )
    try:
        wait_until(
            lambda: all(path.exists() for path in ready.values()), "the three children started"
        )
        assert failed_while_stopping(children) is None  # all running
        assert shutdown(children)
        assert [c.process.returncode for c in children] == [0, 1, -signal.SIGINT]
        assert (
            failed_while_stopping(children) == "node 'exits_1' failed while stopping (exit code 1)"
        )
        assert failed_while_stopping([children[0], children[2]]) is None
    finally:
        for child in children:
            child.signal(signal.SIGKILL)


def test_the_recorder_is_not_signalled_again_during_its_drain():
    """A second signal ends the recorder's drain: the runner's SIGTERM must come after the longest drain."""
    assert RECORDER_STOP[0] > DRAIN_MAX and RECORDER_STOP[1] > RECORDER_STOP[0]
    # a Python node takes up to ~1.3 s to stop after SIGINT (docs/vehicle.md, "Runner behaviour")
    assert NODE_STOP[1] > NODE_STOP[0] > 1.3


def maps_library(pid: int, name: str) -> bool:
    """True once process ``pid`` has mapped a shared library whose path contains ``name``."""
    try:
        return name in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.parametrize(
    "library, signum",
    [
        ("_multiarray_umath", signal.SIGINT),
        ("_flapack", signal.SIGINT),
        ("_flapack", signal.SIGTERM),
    ],
)
def test_ctrl_c_while_a_node_starts_is_a_stop_not_a_traceback(ros_env, library, signum):
    """SIGINT / SIGTERM while the node module still imports: the moment numpy's core, then
    scipy's LAPACK, is mapped (the node then still imports scipy, control and matplotlib for
    seconds). A KeyboardInterrupt raised inside numpy's C initialisation can come out as an
    ImportError, so the entry raises nothing there (:mod:`auv_ros.entry`)."""
    executable = VENV_BIN.parent / "lib" / "auv_controllers" / "depth_autopilot"
    proc = subprocess.Popen(
        [str(executable)],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        wait_until(lambda: maps_library(proc.pid, library), f"{library} mapped", poll=0.002)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out + err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert (
        "auv_controllers.autopilot_node: stopped while starting" in err
    )  # the signal did land in the import


def test_a_signal_under_a_running_callback_stops_the_node_cleanly(ros_env):
    """A 1 kHz plant stopped by SIGINT / SIGTERM: exit 0, no FATAL, no traceback. With rclpy's
    own handlers the context is shut down under a running timer callback, whose publish
    then raises out of the executor."""
    executable = VENV_BIN.parent / "lib" / "auv_dynamics" / "plant"
    for signum in [signal.SIGINT, signal.SIGTERM] * 3:
        proc = Watched(
            subprocess.Popen(
                [str(executable), "--ros-args", "-p", "rate_hz:=1000.0"],
                env=ros_env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
        )
        try:
            proc.wait_for("diagnostic OK: running")  # started and stepping at 1 kHz
            sent = time.monotonic()
            proc.send_signal(signum)
            code, out = proc.finish(timeout=20)
            stop = time.monotonic() - sent
        finally:
            if proc.poll() is None:
                proc.proc.kill()
                proc.proc.wait()
        assert code == 0 and "FATAL" not in out and "Traceback" not in out, out
        assert stop < 2.0, stop  # the spin loop sees the stop request within 0.1 s


def test_clean_tool_leftovers_below_every_domain_are_removed(tmp_path):
    """`fastdds shm clean` takes port 7000, or 7001 … while another runner's clean holds 7000."""
    # (high ports of the range: a file name some live process holds in /dev/shm is kept, and a
    # concurrent clean may hold fastrtps_port7000 right now)
    names = [
        "fastrtps_port6999",
        "fastrtps_port7390",
        "sem.fastrtps_port7390_mutex",
        "sem.fastrtps_port7393_mutex",
        "fastrtps_port7399",
        "fastrtps_port7400",
        "sem.fastrtps_port7400_mutex",
        "fastrtps_7391",
    ]
    for name in names:
        (tmp_path / name).write_bytes(b"x")
    assert remove_clean_tool_files(tmp_path) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fastrtps_7391",
        "fastrtps_port6999",
        "fastrtps_port7400",
        "sem.fastrtps_port7400_mutex",
    ]


def test_port_file_cleanup_is_limited_to_the_domain_and_to_unheld_files(tmp_path):
    """domain_port_files on a fake directory; remove_unheld_port_files on real /dev/shm files."""
    names = [
        "fastrtps_port7661",
        "sem.fastrtps_port7661_mutex",
        "fastrtps_port7911",  # domain 1: 7650..7899
        "fastrtps_port7649",
        "fastrtps_port7900",
        "fastrtps_0a1b2c",
        "other_file",
    ]
    for name in names:
        (tmp_path / name).write_bytes(b"x")
    assert [p.name for p in domain_port_files(1, tmp_path)] == [
        "fastrtps_port7661",
        "sem.fastrtps_port7661_mutex",
    ]
    # domain 231 (ports 65150..65399) is used by no test: one file held open here, one not
    held, free = SHM / "fastrtps_port65151", SHM / "fastrtps_port65153"
    other_domain = SHM / "fastrtps_port65149"
    for path in (held, free, other_domain):
        path.write_bytes(b"x")
    try:
        with open(held, "rb"):
            # >= 1, not == 1: another run may have left an unheld domain-231 file of its own
            assert remove_unheld_port_files(231) >= 1
            assert held.exists() and not free.exists() and other_domain.exists()
            # at a test session's end its own in-process participants are done: ignored
            assert remove_unheld_port_files(231, ignore=(os.getpid(),)) == 1
            assert not held.exists() and other_domain.exists()
    finally:
        for path in (held, free, other_domain):
            path.unlink(missing_ok=True)
