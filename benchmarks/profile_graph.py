"""Where the lockstep graph's time goes: py-spy samples of all three node processes.

``py-spy record --subprocesses --format raw`` runs ``auv launch --sim-time --duration D``
and writes collapsed stacks (one line per distinct stack: ``frame;frame;... count``).
Each sample is attributed to its node (the process frame naming ``lib/<pkg>/<exe>``) and
to one category, by the innermost frame that matches (checked in this order):

* ``publish``: inside ``Publisher.publish`` (message conversion to C, CDR serialization,
  the Fast DDS write and the wake-up of the readers);
* ``messages``: building or reading message objects in Python (``*_msgs/msg/_*.py``,
  rclpy's ``Time``/``Clock`` conversions);
* ``step code``: the functional core (``auv_dynamics``/``auv_controllers``/``auv_cage_target``
  modules other than ``node.py``/``guards.py``/``ros_shell.py``): model, laws, reference, wave model;
* ``node wiring``: the nodes' own callbacks (``node.py``, the autopilot's input guards ``guards.py``,
  ``ros_shell.py`` apart from the spin call);
* ``executor + DDS receive``: the ``spin_once`` call itself, i.e. rclpy's EventsExecutor
  in C++: waiting-free work of taking messages, deserializing, dispatching;
* ``start-up``: imports and node construction (left out of the shares).

py-spy only sees a process when it is on a CPU (idle waits are not sampled), so the
shares are of busy time.  Sampling costs the graph about a third of its speed; the
shares, not the absolute times, are the result.
"""

from __future__ import annotations

import collections
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

CATEGORIES = ("publish", "messages", "step code", "node wiring", "executor + DDS receive", "other")
CORE_PACKAGES = ("auv_dynamics/", "auv_controllers/", "auv_cage_target/")
SHELL_MODULES = ("node.py", "guards.py", "ros_shell.py")


def find_py_spy(venv_bin: Path) -> str | None:
    """The py-spy executable (the venv's, else on PATH), or None."""
    local = venv_bin / "py-spy"
    return str(local) if local.exists() else shutil.which("py-spy")


def _node_of(frame: str) -> str | None:
    match = re.search(r"lib/(\w+)/(\w+)", frame)
    return match.group(2) if match and frame.startswith("process ") else None


def classify(frames: list[str]) -> str:
    """The category of one sample (``frames`` outermost first, process frames removed)."""
    if any("importlib" in f or "__init__ (" in f and "Node" in f for f in frames):
        return "start-up"
    if any(re.search(r"(Node|Target)\.__init__ \(", f) for f in frames):
        return "start-up"
    for frame in reversed(frames):
        if "Publisher.publish" in frame:
            return "publish"
    inner = frames[-1] if frames else ""
    if re.search(r"_msgs/msg/_\w+\.py|rclpy/time\.py|rclpy/clock\.py|builtin_interfaces", inner):
        return "messages"
    for frame in reversed(frames):
        if any(p in frame for p in CORE_PACKAGES) and not any(m in frame for m in SHELL_MODULES):
            return "step code"
        if re.search(r"_msgs/msg/_\w+\.py", frame):
            return "messages"
        if re.search(r"spin_nodes? \(", frame):
            return "executor + DDS receive" if frame is inner else "node wiring"
        if any(m in frame for m in SHELL_MODULES):
            return "node wiring"
    return "other"


def summarize(raw_text: str) -> dict:
    """Per node: samples, share of busy time per category, top self frames."""
    by_node: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    self_frames: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for line in raw_text.splitlines():
        stack, _, count = line.rstrip().rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = stack.split(";")
        node = None
        rest = []
        for frame in frames:
            name = _node_of(frame)
            if name is not None:
                node, rest = name, []
            elif not frame.startswith("process "):
                rest.append(frame)
        if node is None:
            continue
        category = classify(rest)
        by_node[node][category] += int(count)
        if category != "start-up" and rest:
            self_frames[node][rest[-1]] += int(count)
    out = {}
    for node, counts in sorted(by_node.items()):
        busy = sum(v for k, v in counts.items() if k != "start-up")
        out[node] = {
            "busy_samples": busy,
            "share": {c: round(counts[c] / busy, 3) if busy else 0.0 for c in CATEGORIES},
            "top_self_frames": [
                [frame, round(n / busy, 3)] for frame, n in self_frames[node].most_common(6)
            ]
            if busy
            else [],
        }
    return out


def profile_lockstep(
    auv: str,
    py_spy: str,
    env: dict,
    duration: float = 20.0,
    rate_hz: float = 100.0,
    sample_rate: int = 250,
) -> dict:
    """Run the lockstep graph under py-spy; the per-node summary (or an ``error``)."""
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "stacks.txt"
        command = [
            py_spy,
            "record",
            "--subprocesses",
            "--nonblocking",
            "--rate",
            str(sample_rate),
            "--format",
            "raw",
            "-o",
            str(raw),
            "--",
            auv,
            "launch",
            "--sim-time",
            "--duration",
            repr(duration),
            "-p",
            f"auv_plant.rate_hz:={float(rate_hz)!r}",
        ]
        proc = subprocess.run(
            command, env=env, capture_output=True, text=True, timeout=120 + 10 * duration
        )
        if not raw.exists():
            return {
                "error": f"py-spy wrote nothing (exit {proc.returncode}): {proc.stderr[-500:]}"
            }
        match = re.search(r"lockstep (\d+) steps in ([0-9.]+) s wall", proc.stdout + proc.stderr)
        result = {
            "tool": "py-spy record --subprocesses --nonblocking",
            "sample_rate_hz": sample_rate,
            "sim_s": duration,
            "rate_hz": rate_hz,
            "nodes": summarize(raw.read_text()),
        }
        if match:
            result["steps_per_wall_s_while_sampled"] = int(match.group(1)) / float(match.group(2))
        return result
