"""The benchmark harness runs (tiny sizes, seconds): results.json has sane keys and numbers.

Not a timing test: the targets are for `make bench` on a quiet machine, not for CI.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_bench_harness_runs_with_tiny_sizes(tmp_path, ros_env):
    out = tmp_path / "results.json"
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "run.py"), "--quick", "--out", str(out),
                           "--only", "mc", "scaling"], env=ros_env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["quick"] is True and results["machine"]["nproc"] >= 1
    mc = results["mc"]
    for key in ("ours", "forced_response", "solve_ivp"):
        assert mc[key]["runs_per_s"] > 0 and math.isfinite(mc[key]["runs_per_s"])
    assert mc["ours"]["runs"] == 20 and 0 < mc["ours"]["wall_s"] < 60
    assert mc["ratio_vs_solve_ivp"] > 1  # a batch beats a Python loop of solve_ivp even at N = 20
    assert [row["runs"] for row in results["scaling"]["vs_runs"]] == [10, 50]
    assert all(row["wall_s"] > 0 for row in results["scaling"]["vs_horizon"])
    assert "| Monte Carlo, 20 runs" in proc.stdout
