"""Small /proc scans shared by the runner, the benchmarks and the tests (Linux only)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

PROC = Path("/proc")


def child_processes(pid: int) -> dict[int, list[str]]:
    """PID → argv of the direct children of ``pid``."""
    found: dict[int, list[str]] = {}
    for entry in PROC.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                raw = (entry / "cmdline").read_bytes().rstrip(b"\0")
                found[int(entry.name)] = [part.decode() for part in raw.split(b"\0")]
        except (OSError, IndexError, ValueError):  # the process ended meanwhile
            continue
    return found


def held_shm_names(pids: Iterable[int] | None = None, ignore: Iterable[int] = ()) -> set[str]:
    """Names of the /dev/shm files some live process (of ``pids``, default any; not of
    ``ignore``) has mapped or open."""
    held: set[str] = set()
    skipped = {str(pid) for pid in ignore}
    entries = PROC.iterdir() if pids is None else (PROC / str(pid) for pid in pids)
    for entry in entries:
        if not entry.name.isdigit() or entry.name in skipped:
            continue
        try:
            for line in (entry / "maps").read_text().splitlines():
                if "/dev/shm/" in line:
                    held.add(line.rsplit("/", 1)[1].split()[0])
            for fd in (entry / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    held.add(target.rsplit("/", 1)[1])
        except OSError:  # the process ended meanwhile, or is not ours to read
            continue
    return held


def remove_unheld(paths: list[Path], ignore: Iterable[int] = ()) -> int:
    """Unlink the files of ``paths`` no live process (but those of ``ignore``) holds; the number
    removed."""
    if not paths:
        return 0
    held = held_shm_names(ignore=ignore)
    removed = 0
    for path in paths:
        if path.name in held:
            continue
        try:
            path.unlink()
            removed += 1
        except OSError:  # already gone, or not ours
            pass
    return removed


def check_cpu(cpu: int) -> None:
    """ValueError naming ``--cpu`` if ``cpu`` is not one this process may run on."""
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise ValueError(f"--cpu {cpu}: not a CPU this process may run on ({allowed})")


def pin_to_cpu(cpu: int) -> None:
    """Run this process, its threads and every thread it starts later (rclpy, Fast DDS) on ``cpu`` only.

    One executor thread does all the work of a composed graph; on one core it never waits
    for a wake-up on the other, so a lockstep run is faster (figures in
    benchmarks/README.md).

    Raises
    ------
    ValueError
        If ``cpu`` is not one this process may run on (the message lists them).
    """
    check_cpu(cpu)
    # every thread that exists already (numpy's OpenBLAS pool is started at import), then
    # this one: threads started later (rclpy, Fast DDS) inherit its mask
    for task in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(task), {cpu})
        except (ProcessLookupError, PermissionError):  # a thread that just ended
            pass
    os.sched_setaffinity(0, {cpu})
