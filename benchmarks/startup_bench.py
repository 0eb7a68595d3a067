"""Start-up and stop of a graph: `auv launch --sim-time --duration 1`, wall time from the
command to its exit, with the shipped Fast DDS profile (config/fastdds_graph.xml) and with
Fast DDS's defaults, interleaved in the same run (docs/deployment.md, "Start-up and stop")."""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from benchenv import VENV_BIN, _domain, ros_env

from auv_bringup.runner import DDS_PROFILE
from auv_ros.paths import default_config_dir

EMPTY_PROFILE = (
    '<?xml version="1.0" encoding="UTF-8" ?>\n'
    '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n'
)
"""A profile file that sets nothing: Fast DDS's defaults (and `auv launch` keeps a user's file)."""


def launch_wall_s(profile: Path, domain: int) -> float:
    """Seconds of wall time of one `auv launch --sim-time --duration 1` with ``profile``."""
    env = ros_env(domain)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    start = time.perf_counter()
    subprocess.run(
        [str(VENV_BIN / "auv"), "launch", "--sim-time", "--duration", "1"],
        env=env,
        check=True,
        capture_output=True,
        timeout=120,
    )
    return time.perf_counter() - start


def bench_startup(quick: bool) -> dict:
    runs = 1 if quick else 5
    shipped = default_config_dir() / DDS_PROFILE
    with tempfile.TemporaryDirectory() as tmp:
        empty = Path(tmp) / "defaults.xml"
        empty.write_text(EMPTY_PROFILE)
        walls: dict[str, list[float]] = {"profile": [], "defaults": []}
        domain = _domain()
        for _ in range(runs):  # interleaved: a slow minute of the VM hits both
            walls["profile"].append(launch_wall_s(shipped, domain))
            walls["defaults"].append(launch_wall_s(empty, domain))
    median = {k: float(np.median(v)) for k, v in walls.items()}
    return {
        "command": "auv launch --sim-time --duration 1",
        "runs": runs,
        "wall_s": walls,
        "median_wall_s": median,
        "ratio_defaults_vs_profile": median["defaults"] / median["profile"],
    }


def markdown_rows(result: dict) -> list[str]:
    m = result["median_wall_s"]
    return [
        f"| graph start to stop, `{result['command']}` ({result['runs']} runs each, interleaved) "
        f"| {m['profile']:.1f} s with fastdds_graph.xml, {m['defaults']:.1f} s with Fast DDS's "
        f"defaults: **{result['ratio_defaults_vs_profile']:.2f}×** | |"
    ]
