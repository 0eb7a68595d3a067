"""Where the Monte-Carlo batches run: a Dask ``LocalCluster``, an existing scheduler, or here.

:func:`open_client` gives a :class:`distributed.Client` (or None: run in this process) for the
life of one ``auv montecarlo`` command; :func:`stream_batches` submits one task per batch and
hands the results back as they complete (``as_completed``), in run order at the end.
:func:`process_cluster` starts a scheduler and workers as processes (the tests, the benchmarks).
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import dask
from distributed import Client, LocalCluster, as_completed
from threadpoolctl import threadpool_limits

TASK_RUN_STEPS = 2_000_000
"""Run-steps per task at least (runs × steps of a batch): about 0.1 s of the compiled kernel
(~50 ns per run-step), far more of the numpy batch; a smaller task costs more in scheduling
than it computes."""
TASKS_PER_WORKER = 4
"""Tasks per worker at most when the runs allow it (streamed progress, load balance)."""
BLAS_THREADS = 1
"""OpenBLAS threads per process during a study. With its default (one per CPU) the pools of
two worker processes spin against the workers' own threads (a study took 3-4x the CPU time)."""


@contextmanager
def open_client(
    scheduler: str | None, workers: int, threads: bool = False
) -> Iterator[Client | None]:
    """A client for the study's batches, closed (and its cluster stopped) on exit.

    Parameters
    ----------
    scheduler : str or None
        ``tcp://HOST:PORT`` of a running Dask scheduler; None: a ``LocalCluster`` of
        ``workers`` processes with one thread each (or no cluster at all for one worker).
    workers : int
        Workers of the local cluster: processes, or threads with ``threads`` (ignored with
        ``scheduler``).
    threads : bool
        The local cluster is one worker of ``workers`` threads in this process instead: for
        batches that run in the compiled kernel, which releases the GIL, so that nothing is
        pickled back and no process starts. BLAS keeps one thread while it is open.

    Yields
    ------
    Client or None
        None: run the batches in this process, one after the other.
    """
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except OSError as exc:
            raise ValueError(
                f"--scheduler {scheduler!r}: no Dask scheduler there ({exc})"
            ) from None
        with client:
            yield client
        return
    if workers <= 1:
        yield None
        return
    if threads:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r"Port \d+ is already in use", UserWarning)
            cluster = LocalCluster(
                n_workers=1,
                threads_per_worker=workers,
                processes=False,
                dashboard_address=None,
                silence_logs=40,
            )
        with (
            threadpool_limits(limits=BLAS_THREADS, user_api="blas"),
            cluster,
            Client(cluster) as client,
        ):
            yield client
        return
    # processes (the GIL would serialize numpy's small operations), one thread each: the
    # parallelism is the processes
    method = _start_method()
    with warnings.catch_warnings():
        # no dashboard; the scheduler's HTTP routes (health, metrics) take another port than
        # 8787 when that one is busy, and say so: nothing to act on
        warnings.filterwarnings("ignore", r"Port \d+ is already in use", UserWarning)
        with dask.config.set({"distributed.worker.multiprocessing-method": method}):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=40,
            )
    with cluster, Client(cluster) as client:
        yield client


FORKSERVER_PRELOAD = ("numpy", "distributed", "auv_sim.montecarlo")
"""Modules the fork server imports once, so that every worker it forks starts with them."""


def _start_method() -> str:
    """``forkserver``, its server started with :data:`FORKSERVER_PRELOAD`; ``spawn`` without.

    Not ``fork``: a nanny forks its worker while the threads of the others (queue feeders,
    process watchers) run; a lock one of them holds at that moment stays held in the child,
    which then never registers (seen once in CI: one worker of two, a 300 s hang). The fork
    server is a clean single-threaded process; it starts once per process (~2.4 s: the
    imports) and forks each worker with the batches' modules already imported (~0.1 s each).
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(FORKSERVER_PRELOAD))
    # a process started through it starts the server with this preload; Dask's own preload
    # list, set when its first nanny starts, then comes too late to replace it
    starter = context.Process(target=int, name="auv-forkserver-start")
    starter.start()
    starter.join()
    return "forkserver"


def worker_count(client: Client | None) -> int:
    """Worker processes (threads, strictly) behind ``client``; 1 without one."""
    if client is None:
        return 1
    return max(1, sum(client.nthreads().values()))


def batch_bounds(
    runs: int, steps: int, workers: int, min_run_steps: int = TASK_RUN_STEPS
) -> list[tuple[int, int]]:
    """Contiguous (first, stop) run ranges of at least ``min_run_steps`` run-steps each.

    At most :data:`TASKS_PER_WORKER` × ``workers`` of them (one for one worker), sizes within
    one run of each other.
    """
    if runs < 1:
        return []
    by_cost = max(1, (runs * steps) // max(1, min_run_steps))
    count = max(1, min(runs, by_cost, TASKS_PER_WORKER * workers if workers > 1 else 1))
    edges = [round(i * runs / count) for i in range(count + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def stream_batches(
    client: Client | None,
    function: Callable[..., dict],
    arguments: Sequence[tuple[Any, ...]],
    labels: Sequence[str],
    done: Callable[[int], None] | None = None,
) -> list[dict]:
    """``function(*arguments[i])`` for every i, on the cluster (or here); results in order.

    ``done(i)`` is called as each batch completes (for the progress bar). A batch that raises
    is reported as a RuntimeError naming ``labels[i]``; the others are cancelled.
    """
    results: list[dict | None] = [None] * len(arguments)
    if client is None:
        for i, args in enumerate(arguments):
            try:
                results[i] = function(*args)
            except Exception as exc:
                raise RuntimeError(f"{labels[i]} failed: {type(exc).__name__}: {exc}") from exc
            if done is not None:
                done(i)
        return results  # type: ignore[return-value]
    futures = [client.submit(function, *args, pure=False) for args in arguments]
    index = {future.key: i for i, future in enumerate(futures)}
    try:
        for future in as_completed(futures):
            i = index[future.key]
            try:
                results[i] = future.result()
            except Exception as exc:
                raise RuntimeError(f"{labels[i]} failed: {type(exc).__name__}: {exc}") from exc
            future.release()
            if done is not None:
                done(i)
    finally:
        client.cancel([f for f in futures if not f.done()])
    return results  # type: ignore[return-value]


def steps_of(duration: float, step_ns: int) -> int:
    """Steps of a run of ``duration`` s at ``step_ns`` (as :func:`auv_sim.simulation.run_loop`)."""
    return int(round(duration / (step_ns * 1e-9))) + 1


SCHEDULER_ADDRESS = re.compile(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)")
"""The line of ``dask scheduler``'s log that gives its address."""


@contextmanager
def process_cluster(
    workers: int,
    directory: Path,
    processes: list[subprocess.Popen] | None = None,
    timeout: float = 120.0,
) -> Iterator[str]:
    """``dask scheduler`` and ``workers`` × ``dask worker`` (one thread each) as processes on
    127.0.0.1, free ports: yields the scheduler's address once every worker has registered.

    Parameters
    ----------
    workers : int
        Worker processes.
    directory : Path
        Their local directories and logs (``worker<i>.log``).
    processes : list or None
        The started processes are appended to it (for the caller to check they are gone).
    timeout : float
        s to wait for the scheduler's address and for the workers.

    On exit the scheduler is shut down (its workers close with it); any process still running
    after 30 s gets SIGTERM, then SIGKILL after 10 s; every one is reaped.
    """
    dask = str(Path(sys.executable).parent / "dask")
    started = [] if processes is None else processes
    try:
        scheduler = subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
        started.append(scheduler)
        lines: queue.Queue[str] = queue.Queue()

        def drain() -> None:  # the scheduler logs to stderr: read it all (a full pipe blocks it)
            for line in scheduler.stderr:
                lines.put(line)
            lines.put("")

        threading.Thread(target=drain, daemon=True).start()
        address = None
        while address is None:
            line = lines.get(timeout=timeout)  # the event: the scheduler's address line
            if not line:
                raise RuntimeError("dask scheduler exited before giving its address")
            match = SCHEDULER_ADDRESS.search(line)
            address = match.group(1) if match else None
        for i in range(workers):
            with open(Path(directory) / f"worker{i}.log", "w") as log:
                started.append(
                    subprocess.Popen(
                        [dask, "worker", address, "--nthreads", "1", "--no-nanny"]
                        + ["--no-dashboard", "--host", "127.0.0.1", "--death-timeout", "60"]
                        + ["--local-directory", str(Path(directory) / f"w{i}")]
                        + ["--preload", "auv_sim.montecarlo"],
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        start_new_session=True,
                    )
                )
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=timeout)  # the event: all registered
            yield address
            client.shutdown()  # the scheduler and its workers close themselves
        for process in started:
            process.wait(timeout=30)
    finally:
        for process in started:
            _stop(process)


def _stop(process: subprocess.Popen) -> None:
    """If still running: SIGTERM to its process group, SIGKILL after 10 s; reaped either way."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
