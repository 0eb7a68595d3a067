"""``auv montecarlo --scheduler``: a real Dask scheduler and two workers, started here as processes
on 127.0.0.1, give the summary of the local run bit for bit (issue 21); nothing is left running."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import threading

import numpy as np
import pytest
from conftest import CONFIG_DIR, VENV_BIN
from distributed import Client

from auv_bringup.cli import main as auv_main
from auv_sim import montecarlo as mc

DASK = str(VENV_BIN / "dask")
ADDRESS = re.compile(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)")
VOLATILE = ("wall_time_s", "workers", "batches")
"""Summary entries that say how the study ran, not what it found."""


def _stop(process: subprocess.Popen) -> None:
    """If still running: SIGTERM to the process group, SIGKILL after 10 s; reaped either way."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """tcp://127.0.0.1:PORT of a scheduler with two one-thread workers (free ports: port 0)."""
    tmp_path = tmp_path_factory.mktemp("dask")
    processes: list[subprocess.Popen] = []
    try:
        scheduler = subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
        processes.append(scheduler)
        lines: queue.Queue[str] = queue.Queue()

        def drain() -> None:  # the scheduler logs to stderr: read it all (a full pipe blocks it)
            for line in scheduler.stderr:
                lines.put(line)
            lines.put("")

        threading.Thread(target=drain, daemon=True).start()
        address = None
        while address is None:
            line = lines.get(timeout=60)  # the event: the scheduler's address line
            assert line, "dask scheduler exited before giving its address"
            match = ADDRESS.search(line)
            address = match.group(1) if match else None
        for i in range(2):
            log = open(tmp_path / f"worker{i}.log", "w")  # noqa: SIM115 (closed with the process)
            processes.append(
                subprocess.Popen(
                    [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
                    + ["--host", "127.0.0.1", "--local-directory", str(tmp_path / f"w{i}")]
                    + ["--preload", "auv_sim.montecarlo", "--death-timeout", "60"],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            )
            log.close()
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)  # the event: both workers registered
            yield address
            client.shutdown()  # the scheduler and its workers close themselves
        for process in processes:
            process.wait(timeout=30)
    finally:
        for process in processes:
            _stop(process)
    assert all(p.poll() is not None for p in processes)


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
