"""What the Foxglove bridge costs the lockstep graph (``make bench`` section ``foxglove``).

Interleaved 100 Hz lockstep runs of ``auv launch --sim-time`` in three set-ups:

* ``none``: the graph alone;
* ``idle``: with ``--foxglove`` and no client (the bridge advertises, subscribes to nothing);
* ``client``: with ``--foxglove`` and Foxglove's reference client (tests/foxglove_client/client.js)
  subscribed to every channel, each message decoded; the plant waits for the bridge's
  subscription (``min_subscribers`` 2), so the client sees the run from step 0.

Per run: the real-time factor from the plant's own stepping time (first step to end_time),
the bridge's CPU % over that stepping (utime + stime from /proc, sampled when the plant
reports "running" and when it reaches end_time), and, with the client, each channel's
message count and rate per simulated second.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

from benchenv import VENV_BIN, _domain, ros_env

from auv_bringup.procfs import child_processes

REPO = Path(__file__).resolve().parents[1]
CLIENT = REPO / "tests" / "foxglove_client" / "client.js"
SETUPS = ("none", "idle", "client")
RUNNING = "diagnostic OK: running (lockstep sim time)"
FINISHED = re.compile(r"lockstep (\d+) steps in ([0-9.]+) s wall")
BRIDGE_URL = re.compile(r"\[foxglove\] Foxglove bridge listening on (ws://\S+)")


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _bridge_pid(launcher_pid: int) -> int | None:
    for pid, argv in child_processes(launcher_pid).items():
        if "foxglove" in argv:
            return pid
    return None


def lockstep_run(auv: str, env: dict, setup: str, duration: float) -> dict:
    """One 100 Hz lockstep run of ``duration`` s in ``setup`` (one of :data:`SETUPS`)."""
    command = [auv, "launch", "--sim-time", "--duration", repr(duration)]
    if setup != "none":
        command += ["--foxglove", "0"]
    if setup == "client":
        command += ["-p", "auv_plant.min_subscribers:=2"]  # the autopilot and the bridge
    proc = subprocess.Popen(
        command,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    marks: dict[str, float] = {}
    client: subprocess.Popen | None = None

    def read() -> None:
        nonlocal client
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            url = BRIDGE_URL.search(line)
            if url and setup == "client":
                client = subprocess.Popen(
                    [shutil.which("node") or "node", str(CLIENT), url.group(1), "*"],
                    cwd=CLIENT.parent.parent,
                    stdout=subprocess.PIPE,
                    text=True,
                )
            pid = _bridge_pid(proc.pid) if setup != "none" else None
            if pid is not None and (RUNNING in line or FINISHED.search(line)):
                try:
                    marks["start" if RUNNING in line else "end"] = _cpu_seconds(pid)
                except OSError:
                    pass

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        proc.wait(timeout=max(120.0, 20.0 + 5.0 * duration))
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.wait()
        raise RuntimeError(f"lockstep run ({setup}) did not finish:\n{''.join(lines)[-2000:]}")
    reader.join(10)
    output = "".join(lines)
    match = FINISHED.search(output)
    if proc.returncode != 0 or match is None:
        raise RuntimeError(f"lockstep run ({setup}) failed ({proc.returncode}):\n{output[-2000:]}")
    steps, wall = int(match.group(1)), float(match.group(2))
    row: dict = {
        "setup": setup,
        "sim_s": duration,
        "steps": steps,
        "wall_s": wall,
        "rtf": duration / wall,
    }
    if "start" in marks and "end" in marks:
        row["bridge_cpu_percent"] = 100.0 * (marks["end"] - marks["start"]) / wall
    if client is not None:
        out, _ = client.communicate(timeout=30)
        summary = json.loads(out.strip().splitlines()[-1])
        row["channels"] = {
            topic: {"messages": c["count"], "per_sim_s": c["count"] / duration}
            for topic, c in sorted(summary["counts"].items())
        }
    return row


def bench_foxglove(auv: str, env: dict, quick: bool) -> dict:
    """Interleaved runs of :data:`SETUPS`; the medians per set-up and every run."""
    if (
        shutil.which("node") is None
        or not (REPO / "tests" / "node_modules" / ".installed").exists()
    ):
        return {
            "error": "node or tests/node_modules missing (make setup installs the reference client)"
        }
    duration = 2.0 if quick else 30.0
    rows = [
        lockstep_run(auv, env, setup, duration)
        for _ in range(1 if quick else 3)
        for setup in SETUPS
    ]
    medians = {}
    for setup in SETUPS:
        mine = [r for r in rows if r["setup"] == setup]
        rtf = sorted(r["rtf"] for r in mine)
        cpu = sorted(r["bridge_cpu_percent"] for r in mine if "bridge_cpu_percent" in r)
        medians[setup] = {
            "rtf": rtf[len(rtf) // 2],
            "rtf_range": [rtf[0], rtf[-1]],
            **(
                {"bridge_cpu_percent": cpu[len(cpu) // 2], "bridge_cpu_range": [cpu[0], cpu[-1]]}
                if cpu
                else {}
            ),
        }
    return {
        "runs": rows,
        "median": medians,
        "rate_hz": 100.0,
        "sim_s": duration,
        "note": "interleaved lockstep runs at 100 Hz: none = graph alone; idle = auv launch --foxglove, no "
        "client; client = Foxglove's reference client (@foxglove/ws-protocol) subscribed to every "
        "channel and decoding each message; bridge CPU % = its utime+stime over the plant's stepping "
        "time (100 % = one core)",
    }


def main() -> int:
    """``python benchmarks/foxglove_cost.py [--quick]``: print the result (``make bench`` stores it)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one 2 s run per set-up")
    args = parser.parse_args()
    json.dump(
        bench_foxglove(str(VENV_BIN / "auv"), ros_env(_domain()), args.quick), sys.stdout, indent=2
    )
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
