"""Running the real graph (``auv launch``) from tests and reading what it did."""
from __future__ import annotations

import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from conftest import VENV_BIN

AUV = str(VENV_BIN / "auv")


@dataclass
class GraphRun:
    """Outcome of one ``auv launch`` run."""

    returncode: int
    output: str
    wall_time: float
    truth: np.ndarray  # columns t, q, theta, w, z, delta (the plant's truth log)


def launch(env: dict[str, str], tmp_path: Path, *args: str, timeout: float = 240.0,
           name: str = "truth") -> GraphRun:
    """``auv launch ARGS -p auv_plant.truth_log:=FILE``; waits for it to end."""
    truth_file = tmp_path / f"{name}.csv"
    command = [AUV, "launch", *args, "-p", f"auv_plant.truth_log:={truth_file}"]
    start = time.monotonic()
    proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout,
                          start_new_session=True)
    wall = time.monotonic() - start
    truth = np.loadtxt(truth_file, delimiter=",", skiprows=1, ndmin=2) if truth_file.exists() else np.zeros((0, 6))
    return GraphRun(proc.returncode, proc.stdout + proc.stderr, wall, truth)


def rms_window(time_s: np.ndarray, error: np.ndarray, start: float, end: float) -> float:
    """RMS of ``error`` over start ≤ t ≤ end."""
    selected = (time_s >= start - 1e-9) & (time_s <= end + 1e-9)
    return float(np.sqrt(np.mean(error[selected] ** 2)))
