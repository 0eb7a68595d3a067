"""The benchmark harness runs (tiny sizes, seconds): results.json has sane keys and numbers.

Not a timing test: the targets are for `make bench` on a quiet machine, not for CI.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))  # the benchmark scripts, importable as modules

from critical_path import SEGMENTS, analyze  # noqa: E402
from profile_graph import summarize  # noqa: E402
from run import merged, middleware_floor, previous_results, trace_critical_path  # noqa: E402


def test_bench_harness_runs_with_tiny_sizes(tmp_path, ros_env):
    out = tmp_path / "results.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "run.py"),
            "--quick",
            "--out",
            str(out),
            "--only",
            "mc",
            "scaling",
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["quick"] is True and results["machine"]["nproc"] >= 1
    assert all(0 < results["machine"]["yardstick"][k] < 1e4 for k in ("python_us", "numpy_us"))
    mc = results["mc"]
    for key in ("ours", "forced_response", "solve_ivp"):
        assert mc[key]["runs_per_s"] > 0 and math.isfinite(mc[key]["runs_per_s"])
    assert mc["ours"]["runs"] == 20 and 0 < mc["ours"]["wall_s"] < 60
    assert mc["ratio_vs_solve_ivp"] > 1  # a batch beats a Python loop of solve_ivp even at N = 20
    assert [row["runs"] for row in results["scaling"]["vs_runs"]] == [10, 50]
    assert all(row["wall_s"] > 0 for row in results["scaling"]["vs_horizon"])
    assert "| MC step kernel, 20 runs" in proc.stdout
    for key in ("ratio_kernel_vs_forced_response", "ratio_command_vs_forced_response"):
        assert mc[key] > 0 and math.isfinite(mc[key]), key
    assert mc["whole_command"]["runs"] == 40 and mc["kernel_one_process"]["engine"] == "kernel"
    assert [row["runs"] for row in results["scaling"]["cluster_vs_runs"]] == [10, 50]


def test_merge_replaces_only_the_sections_run_and_names_a_bad_file(tmp_path):
    """``--merge``: the earlier run's other sections stay, the re-run one is replaced and
    carries its own machine record; a results file that is not JSON is named."""
    previous = {
        "machine": {"nproc": 2},
        "sections": ["mc", "mpc"],
        "mc": {"x": 1},
        "mpc": {"x": 2},
    }
    results = {"machine": {"nproc": 4}, "quick": False, "sections": ["mpc"], "mpc": {"x": 3}}
    out = merged(previous, results)
    assert out["mc"] == {"x": 1} and out["mpc"] == {"x": 3} and out["machine"] == {"nproc": 2}
    assert out["machine_mpc_run"]["nproc"] == 4 and "machine_mc_run" not in out
    assert out["sections"] == ["mc", "mpc"] and previous["mpc"] == {"x": 2}
    bad = tmp_path / "results.json"
    bad.write_text("{not json")
    with pytest.raises(SystemExit, match="results.json is not JSON"):
        previous_results(bad)
    assert previous_results(tmp_path / "absent.json") == {}


def test_profile_summary_attributes_samples_to_nodes_and_categories():
    """Synthetic py-spy collapsed stacks with known counts → known per-node shares."""

    node = 'process 7:"/v/bin/python /v/lib/auv_controllers/depth_autopilot --ros-args"'
    plant = 'process 8:"/v/bin/python /v/lib/auv_dynamics/plant --ros-args"'
    spin = "spin_node (auv_ros/ros_shell.py:133)"
    raw = "\n".join(
        [
            f'process 1:"auv launch";{node};main (auv_controllers/autopilot_node.py:461);{spin} 50',
            f'process 1:"auv launch";{node};main (x);{spin};DepthAutopilotNode._step (auv_controllers/autopilot_node.py:366);'
            f"Publisher.publish (rclpy/publisher.py:70) 30",
            f'process 1:"auv launch";{node};main (x);{spin};DepthAutopilotNode._step (auv_controllers/autopilot_node.py:353);'
            f"DepthAutopilot.compute (auv_controllers/autopilot.py:211);einsum (numpy/_core/einsumfunc.py:1610) 15",
            f'process 1:"auv launch";{node};main (x);DepthAutopilotNode.__init__ (auv_controllers/autopilot_node.py:72) 99',
            f'process 1:"auv launch";{node};<module> (x);_find_and_load (<frozen importlib._bootstrap>:1176) 500',
            f'process 1:"auv launch";{node};main (x);{spin};DepthAutopilotNode._on_odometry (auv_controllers/autopilot_node.py:300) 5',
            f'process 1:"auv launch";{plant};main (x);{spin};PlantNode._on_command (auv_dynamics/plant_node.py:148);'
            f"Plant.step (auv_dynamics/plant.py:149) 10",
            "not a stack line",
        ]
    )
    out = summarize(raw)
    autopilot = out["depth_autopilot"]
    assert autopilot["busy_samples"] == 100  # start-up (imports, __init__) left out
    assert autopilot["share"]["executor + DDS receive"] == 0.5
    assert autopilot["share"]["publish"] == 0.3
    assert autopilot["share"]["step code"] == 0.15
    assert autopilot["share"]["node wiring"] == 0.05
    assert out["plant"] == {
        "busy_samples": 10,
        "share": {**{k: 0.0 for k in autopilot["share"]}, "step code": 1.0},
        "top_self_frames": [["Plant.step (auv_dynamics/plant.py:149)", 1.0]],
    }


def test_middleware_floor_pingpong_runs_and_reports_round_trips(ros_env):
    """benchmarks/pingpong.py in two processes (300 round trips): a finite rate and the RTF ceiling from it."""

    floor = middleware_floor(ros_env, 300)
    assert floor["round_trips"] == 300 and floor["wall_s"] > 0
    assert math.isclose(floor["round_trips_per_s"], 300 / floor["wall_s"])
    assert math.isclose(floor["rtf_ceiling_at_100_hz"], floor["round_trips_per_s"] / 100)
    assert math.isclose(floor["round_trip_us"], 1e6 / floor["round_trips_per_s"])


def test_paced_pingpong_times_each_round_trip(ros_env):
    """``pingpong.py --period``: one ping per period after the warm-up, each answered and timed."""

    paced = middleware_floor(ros_env, 40, period=0.01)
    assert paced["period_s"] == 0.01
    assert paced["round_trips"] + paced["unanswered"] == 40  # after WARM_UP untimed ones
    rtt = paced["round_trip_us"]
    assert 0 < rtt["median"] <= rtt["p99"] <= rtt["max"]
    assert "rtf_ceiling_at_100_hz" not in paced


def test_critical_path_analysis_recovers_known_segment_durations():
    """Synthetic trace points of 50 steps with known gaps (µs) → those medians, step = their sum."""

    gaps = [
        ("plant.command_in", 0),
        ("plant.odometry_out", 80),
        ("plant.odometry_sent", 70),
        ("autopilot.odometry_in", 110),
        ("autopilot.law_in", 30),
        ("autopilot.law_out", 90),
        ("autopilot.command_sent", 60),
    ]
    events, t = [], 0
    for k in range(50):
        for name, gap in gaps:
            t += gap * 1000
            events.append((name, t))
        events.append(("publish:/clock", t))
        if k % 2:
            events.append(("publish:/cage/accel", t))  # a subscriber on every other step
        t += 70 * 1000  # command delivery back to the plant
    result = analyze(events, trim=0.0)
    # 49 steps between the 50 command_in points; 50 of each message, 25 accel
    assert result["messages_per_step_by_topic"] == {
        "/auv/odometry": 50 / 49,
        "/auv/plane_angle_cmd": 50 / 49,
        "/cage/accel": 25 / 49,
        "/clock": 50 / 49,
    }
    assert math.isclose(result["messages_per_step"], 175 / 49)
    seg = result["segments"]
    assert seg["plant: command in → odometry publish call"]["median_us"] == 80
    assert seg["plant: odometry publish call"]["median_us"] == 70
    assert (
        seg["odometry: publish call → autopilot callback"]["median_us"] == 180
    )  # publish 70 + delivery 110
    assert seg["autopilot: law (DepthAutopilot.compute)"]["median_us"] == 90
    assert seg["command: publish call returned → plant callback"]["median_us"] == 70
    step = sum(g for _, g in gaps) + 70
    assert result["step"]["median_us"] == step == 510
    assert result["path_median_sum_us"] == step


@pytest.mark.parametrize("extra, files", [((), 3), (("--composed",), 1)])
def test_traced_lockstep_graph_reports_every_segment(ros_env, extra, files):
    """A 5 s traced lockstep run: every segment seen on most steps, positive, and the path ≈ the step;
    one trace file per node process (or the one composed process); with nobody subscribed to
    ~/state_estimate and /cage/accel, the four loop messages per step and nothing else."""

    result = trace_critical_path(ros_env, 5.0, extra=extra)
    assert result["trace_files"] == files
    for label, _, _ in SEGMENTS:
        row = result["segments"][label]
        assert row["count"] >= 100 and row["median_us"] > 0, label
    # medians do not add exactly, but the path is the step: within a factor 2 either way
    assert 0.5 < result["path_median_sum_us"] / result["step"]["median_us"] < 2.0
    by_topic = result["messages_per_step_by_topic"]
    assert sorted(by_topic) == [
        "/auv/odometry",
        "/auv/plane_angle_cmd",
        "/cage/odometry",
        "/clock",
    ]
    assert all(abs(n - 1.0) < 0.01 for n in by_topic.values()), by_topic
