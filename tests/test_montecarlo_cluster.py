"""``auv montecarlo --scheduler``: a real Dask scheduler and two workers, started here as processes
on 127.0.0.1, give the summary of the local run bit for bit (issue 21); nothing is left running."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_bringup.cli import main as auv_main
from auv_sim import montecarlo as mc
from auv_sim.cluster import process_cluster

VOLATILE = ("wall_time_s", "workers", "batches")
"""Summary entries that say how the study ran, not what it found."""


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """tcp://127.0.0.1:PORT of a scheduler with two one-thread workers (free ports: port 0)."""
    processes: list[subprocess.Popen] = []
    with process_cluster(2, tmp_path_factory.mktemp("dask"), processes) as address:
        yield address
    assert len(processes) == 3 and all(p.poll() is not None for p in processes)


def _study(tmp_path, name: str, options: list[str]) -> tuple[dict, dict]:
    out = tmp_path / name
    common = ["--runs", "8", "--duration", "8", "--settle", "2", "--mode", "lq_servo"]
    code = auv_main(
        ["montecarlo", *common, "--no-figures", "--progress", "off", *options, "--out", str(out)]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    arrays = dict(np.load(out / "runs.npz"))
    return summary, arrays


def _comparable(summary: dict) -> dict:
    summary["config"].pop("scheduler", None)
    for table in summary["modes"].values():
        for key in VOLATILE:
            table.pop(key)
    return summary


def test_two_worker_cluster_gives_the_local_summary_bit_for_bit(cluster, tmp_path, monkeypatch):
    """The compiled kernel's study (the paper's design); the numpy engine's batches are compared
    on an in-process cluster in test_montecarlo.py."""
    profile, engine = "autopilot_paper.yaml", "kernel"
    # several batches per study even at this size (batch_bounds runs on the client side)
    monkeypatch.setattr(mc, "TASK_RUN_STEPS", 1000)
    monkeypatch.setattr(mc, "NUMPY_TASK_RUN_STEPS", 1000)
    options = ["--autopilot", str(CONFIG_DIR / profile), "--engine", engine]
    local, local_runs = _study(tmp_path, "local", [*options, "--workers", "1"])
    remote, remote_runs = _study(tmp_path, "remote", [*options, "--scheduler", cluster])
    for table in remote["modes"].values():
        assert table["workers"] == 2 and table["batches"] > 2 and table["engine"] == engine
    assert remote["config"]["scheduler"] == cluster
    assert _comparable(remote) == _comparable(local)
    assert remote_runs.keys() == local_runs.keys()
    for key, values in local_runs.items():
        np.testing.assert_array_equal(remote_runs[key], values, err_msg=key)
