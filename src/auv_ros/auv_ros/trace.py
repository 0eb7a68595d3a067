"""Optional steady-clock trace points of the control loop (for ``benchmarks/critical_path.py``).

Off unless the environment variable ``AUV_TRACE_FILE`` is set when the node starts; the
nodes then guard each point with ``if trace.ENABLED`` (one attribute test per point when
off).  On, :func:`mark` appends ``(name, time.perf_counter_ns())`` in memory (CLOCK_MONOTONIC,
comparable across processes on one machine) and the list is written at exit to
``$AUV_TRACE_FILE.<pid>.json`` as ``[[name, ns], ...]``.

Points (what the benchmark pairs up):

* ``plant.command_in``: the plant's command callback starts;
* ``plant.odometry_out``: just before the plant's odometry publish call;
* ``plant.odometry_sent``: just after it;
* ``autopilot.odometry_in``: the autopilot's odometry callback starts;
* ``autopilot.law_in`` / ``autopilot.law_out``: around :meth:`DepthAutopilot.compute`;
* ``autopilot.command_sent``: just after the command's publish call.
"""

from __future__ import annotations

import atexit
import json
import os
import time

TRACE_ENV = "AUV_TRACE_FILE"
ENABLED: bool = bool(os.environ.get(TRACE_ENV))
"""True when ``AUV_TRACE_FILE`` was set at import."""
_events: list[tuple[str, int]] = []


def mark(name: str) -> None:
    """Record the trace point ``name`` now (steady clock, ns)."""
    _events.append((name, time.perf_counter_ns()))


def _dump() -> None:
    if _events:
        with open(f"{os.environ[TRACE_ENV]}.{os.getpid()}.json", "w", encoding="utf-8") as out:
            json.dump(_events, out)


if ENABLED:
    atexit.register(_dump)
