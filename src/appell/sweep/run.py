"""Running sweeps on Dask: chunks of runs as tasks, one Parquet file per chunk, resumable.

:func:`run_sweep` writes the manifest, submits one task per chunk without a valid file
(:func:`appell.sweep.rows.run_chunk`, with the batched compiled solver or batched
eigenvalues), and writes each finished chunk into the output folder
(:mod:`appell.sweep.store`: a file is either complete or absent). Running again into the
same folder computes only the chunks without a file; a folder whose manifest belongs to
another spec is refused, and one that another client is using is locked.
:func:`local_cluster` and :func:`sweep_client` give the Dask client.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import uuid
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from appell._atomic import remove_stale_temps
from appell.sweep.rows import run_chunk
from appell.sweep.spec import (
    SweepError,
    SweepSpec,
    load_sweep,
)
from appell.sweep.store import (
    LOCK_NAME,
    QUARANTINE_DIR,
    RUNS_DIR,
    _prepare,
    _write_chunk,
    check_chunks,
    load,
    quarantine,
)

__all__ = ["SCHEDULER_TIMEOUT", "SweepResult", "local_cluster", "run_sweep", "sweep_client"]

#: How long a client waits for ``--scheduler`` to answer.
SCHEDULER_TIMEOUT = "10s"

#: Seconds that closing the client, and then the local cluster, may take.
CLOSE_TIMEOUT = 10.0

#: Seconds an interrupted local worker may take to stop before its process is killed.
WORKER_STOP_TIMEOUT = 0.5


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
        The output folder.
    spec : SweepSpec
    computed : list of int
        Chunks computed by this call.
    skipped : list of int
        Chunks already on disk (resumed).
    status_counts : dict
        Outcomes of the runs computed by this call (``finished``/``fell``/``non-finite``).
    wall_time : float
        Seconds spent (cluster start included).
    notes : list of str
        One-line notes: chunk files quarantined and recomputed, a manifest written by
        another appell version.
    """

    out: Path
    spec: SweepSpec
    computed: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    status_counts: dict[str, int] = field(default_factory=dict)
    wall_time: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def n_runs(self) -> int:
        """Total runs of the sweep."""
        return self.spec.n_runs

    def load(self) -> Any:
        """The results as a DataFrame (see :func:`load`)."""
        return load(self.out)


def local_cluster(n_workers: int | None = None, **kwargs: Any) -> Any:
    """A :class:`distributed.LocalCluster` of worker processes with one thread each.

    Dask's statistical profiler is off in its workers (``distributed.worker.profile.enabled``):
    it costs CPU time beside kernels that use every core. Workers of a cluster of your own
    (``dask worker``) take it from their own configuration; see ``docs/sweeps.md``.

    Parameters
    ----------
    n_workers : int, optional
        Number of worker processes (default: the cores available to this process).
    **kwargs
        Passed on to ``LocalCluster``.
    """
    from distributed import LocalCluster

    if n_workers is None:
        n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    options: dict[str, Any] = {
        "n_workers": n_workers,
        "threads_per_worker": 1,
        "processes": True,
        "dashboard_address": None,
        # no dashboard; the scheduler's small HTTP server (metrics) on a free port, so that a
        # second cluster on this machine does not warn that port 8787 is taken
        "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"},
        "silence_logs": logging.ERROR,
    }
    options.update(kwargs)
    import dask

    # Dask's statistical profiler samples every worker thread each 10 ms; beside kernels that
    # keep every core busy it took ~10 % of a sweep on 2 cores (benchmarks/results/sweep.json).
    # The workers take the configuration they are started with.
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        return LocalCluster(**options)


@contextmanager
def sweep_client(scheduler: str | None = None, n_workers: int | None = None, client: Any = None) -> Iterator[Any]:
    """A Dask client for sweeps: ``client`` itself, one connected to ``scheduler``, or a local cluster's.

    The client (and the local cluster) are closed on exit unless ``client`` was given, each
    within :data:`CLOSE_TIMEOUT` seconds. The local cluster starts with SIGINT held back
    (:func:`_sigint_held`): its threads and worker processes never take a Ctrl-C, which
    interrupts this (the main) thread alone; an interruption while it starts takes effect once
    it is up (seconds), and one while the client and cluster close is dropped.

    Parameters
    ----------
    scheduler : str, optional
        Address of a Dask scheduler to connect to.
    n_workers : int, optional
        Workers of the local cluster (``None``: Dask's default).
    client : distributed.Client, optional
        A client to use as it is (not closed on exit).
    """
    if client is not None:
        yield client
        return
    from distributed import Client

    stack = ExitStack()
    cluster = None
    try:
        if scheduler:
            try:
                c = Client(scheduler, set_as_default=False, timeout=SCHEDULER_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as exc:
                first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise SweepError(
                    f"--scheduler {scheduler}: cannot connect within {SCHEDULER_TIMEOUT} ({first[:160]}); "
                    "start the scheduler or check the address"
                ) from None
        else:
            with _sigint_held():
                cluster = local_cluster(n_workers)
                stack.callback(cluster.close, timeout=CLOSE_TIMEOUT)
                c = Client(cluster, set_as_default=False)
        stack.callback(c.close, timeout=CLOSE_TIMEOUT)
        yield c
    except BaseException:
        # interrupted or failed: closing must neither be interrupted again nor replace the
        # exception the caller reports (a cluster that cannot close in time is left to exit)
        with _sigint_held(drop=True):
            try:
                if cluster is not None:
                    _stop_workers(cluster)
                stack.close()
            except Exception:
                logging.getLogger(__name__).debug("closing the Dask client failed", exc_info=True)
        raise
    with _sigint_held():
        stack.close()


def _stop_workers(cluster: Any) -> None:
    """Stop the local cluster's workers at once, their running chunks abandoned.

    A nanny closing a worker waits seconds for the chunk it computes (the kernels cannot be
    interrupted) before killing the process; an interrupted sweep does not want that chunk.
    """
    import asyncio

    async def close_all() -> None:
        workers = list(cluster.workers.values())
        await asyncio.gather(*(w.close(timeout=WORKER_STOP_TIMEOUT) for w in workers), return_exceptions=True)

    cluster.sync(close_all, callback_timeout=CLOSE_TIMEOUT)


def _can_hold_sigint() -> bool:
    return hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()


@contextmanager
def _sigint_held(drop: bool = False) -> Iterator[None]:
    """Block SIGINT in this thread inside the block: what it starts there never takes a Ctrl-C.

    Threads and processes inherit the signal mask of the thread that starts them, so Dask's
    event-loop thread, the nannies' threads and the worker processes they spawn (also the
    ones restarted later) keep SIGINT blocked: a Ctrl-C of the terminal (sent to the whole
    process group) no longer kills the workers with tracebacks of their own while their nanny
    restarts them and the sweep runs on, and a ``kill -INT`` lands on the main thread alone,
    as a :class:`KeyboardInterrupt` out of its wait. A SIGINT that arrives inside the block
    is delivered on leaving it, or dropped with ``drop`` (an interruption is being handled).
    Outside the main thread, or without ``pthread_sigmask``, nothing is blocked.
    """
    if not _can_hold_sigint():
        yield
        return
    # multiprocessing starts its resource tracker with SIGINT blocked and then *unblocks* it
    # (CPython 3.11), in whichever thread first needs the tracker: started here first, it
    # cannot undo the block below
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if drop and signal.SIGINT in signal.sigpending():
            signal.sigwait({signal.SIGINT})  # consumes the pending one
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _cancel_outstanding(client: Any, futures: list[Any]) -> None:
    """Cancel the futures not yet done in one call (a remote cluster stops their tasks).

    Called while an interruption or a failure propagates: a second Ctrl-C is dropped, and a
    client that cannot answer any more does not hide the original exception.
    """
    pending = [f for f in futures if not f.done()]
    if not pending:
        return
    with _sigint_held(drop=True):
        try:
            client.cancel(pending)
        except Exception:
            logging.getLogger(__name__).debug("cancelling the sweep's tasks failed", exc_info=True)


def _progress(progress: Any, spec: SweepSpec) -> Any:
    """A rich bar on a terminal, plain periodic lines when the output is piped, or nothing."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from appell.progress import make_progress

    if progress is False:
        return make_progress(None)
    console = progress if isinstance(progress, Console) else Console(stderr=True)
    label = "fell/non-finite" if spec.kind == "simulate" else "unstable"
    return make_progress(
        console,
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs"),
        TextColumn("[red]{task.fields[failures]}[/red] " + label),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )


def _failures(spec: SweepSpec, df: Any) -> int:
    if spec.kind == "simulate":
        return int((df["status"] != "finished").sum())
    if "tilt_stable" in df:
        return int((~df["tilt_stable"].astype(bool)).sum())
    return 0


def run_sweep(
    spec: SweepSpec | str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Any = None,
    progress: Any = True,
    max_in_flight: int | None = None,
) -> SweepResult:
    """Run (or resume) a sweep on Dask and write its results to ``out``.

    Parameters
    ----------
    spec : SweepSpec, str or Path
        The sweep, or a sweep file / shipped name for :func:`~appell.sweep.load_sweep`.
    out : str or Path
        Output folder; chunks already there (for the same spec) are not recomputed.
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:PORT``); by default a
        :func:`local_cluster` on this machine's cores is started and closed again.
    n_workers : int, optional
        Workers of the local cluster.
    client : distributed.Client, optional
        Use this client (and its cluster) instead.
    progress : bool or rich.console.Console
        Show a progress bar (runs done, failures, ETA); ``False`` for none.
    max_in_flight : int, optional
        Chunks submitted at a time (default: four per worker thread, at least 8).

    Returns
    -------
    SweepResult

    Raises
    ------
    SweepError
        ``out`` holds another sweep, or a chunk task failed (completed chunks are kept).

    Notes
    -----
    The local cluster starts its worker processes with ``spawn``: a script that calls
    ``run_sweep`` without ``scheduler`` or ``client`` needs the ``if __name__ == "__main__":``
    guard. An interruption (``KeyboardInterrupt``, a killed client) keeps every chunk
    written so far; calling again with the same ``out`` resumes.
    """
    started = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    out = Path(out)
    with _sweep_lock(out):
        return _run_locked(spec, out, started, scheduler, n_workers, client, progress, max_in_flight)


def _run_locked(
    spec: SweepSpec,
    out: Path,
    started: float,
    scheduler: str | None,
    n_workers: int | None,
    client: Any,
    progress: Any,
    max_in_flight: int | None,
) -> SweepResult:
    notes = _prepare(out, spec)
    # this client holds the lock: temporary files left in the folder are from dead clients
    for folder in (out, out / RUNS_DIR):
        remove_stale_temps(folder)
    done, rejected = check_chunks(out, spec)
    if rejected:
        moved = quarantine(out, sorted(rejected))
        k = min(rejected)
        notes.append(
            f"{len(rejected)} chunk file(s) did not belong to this sweep (chunk {k}: {rejected[k]}); "
            f"moved to {out / QUARANTINE_DIR} and recomputed"
            + (f" ({len(moved)} moved)" if len(moved) != len(rejected) else "")
        )
    todo = [k for k in range(spec.n_chunks) if k not in done]
    result = SweepResult(out, spec, skipped=sorted(done), notes=notes)
    if progress is not False and notes:
        from rich.console import Console

        console = progress if isinstance(progress, Console) else Console(stderr=True)
        for line in notes:
            console.print(f"note: {line}", markup=False, highlight=False)
    counts: Counter[str] = Counter()
    if todo:
        spec_json = spec.model_dump_json()
        token = uuid.uuid4().hex[:8]
        with sweep_client(scheduler, n_workers, client) as c, _progress(progress, spec) as bar:
            task = bar.add_task(
                spec.name, total=spec.n_runs, completed=sum(len(spec.chunk_range(k)) for k in done), failures=0
            )
            counts = _drive(c, spec, spec_json, token, todo, out, bar, task, max_in_flight, result)
    result.status_counts = dict(counts)
    result.wall_time = time.perf_counter() - started
    return result


@contextmanager
def _sweep_lock(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out/.lock`` while a client runs the sweep.

    The lock file is created exclusively and never through a link (a symbolic link planted
    at ``out/.lock`` is replaced, its target untouched), locked with ``fcntl.flock`` (a
    client that dies releases it) and removed on release: :func:`appell._atomic.exclusive_lock`.

    Raises
    ------
    SweepError
        If another client holds it (naming its pid), or the folder or its lock file cannot
        be created.
    """
    from appell._atomic import LockBusyError, exclusive_lock

    if out.exists() and not out.is_dir():
        raise SweepError(f"{out} is a file; --out must be a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"{out}: cannot create the sweep folder ({exc.strerror or exc})") from None
    with ExitStack() as stack:
        try:
            stack.enter_context(exclusive_lock(out / LOCK_NAME))
        except LockBusyError as exc:
            raise SweepError(
                f"{out} is in use by another sweep client (pid {exc.holder}); wait for it to finish or stop it, "
                "then run again to resume"
            ) from None
        except OSError as exc:
            raise SweepError(
                f"{out / LOCK_NAME}: cannot create the lock file ({exc.strerror or exc}); remove it and run again"
            ) from None
        yield


def _drive(
    client: Any,
    spec: SweepSpec,
    spec_json: str,
    token: str,
    todo: list[int],
    out: Path,
    bar: Any,
    task: Any,
    max_in_flight: int | None,
    result: SweepResult,
) -> Counter[str]:
    from distributed import as_completed

    threads = sum(client.nthreads().values()) or 1
    window = max_in_flight or max(8, 4 * threads)
    queue = list(todo)
    spec_hash = spec.spec_hash()
    counts: Counter[str] = Counter()
    failures = 0
    key_of: dict[str, int] = {}
    outstanding: dict[str, Any] = {}

    from appell.models.registry import runtime_registered

    model = runtime_registered(spec.base.model.name)

    def submit(k: int) -> Any:
        fut = client.submit(run_chunk, spec_json, k, spec_hash, model, key=f"appell-sweep-{token}-{k:06d}", pure=False)
        key_of[fut.key] = k
        outstanding[fut.key] = fut
        return fut

    initial = [submit(queue.pop(0)) for _ in range(min(window, len(queue)))]
    stream = as_completed(initial, loop=client.loop)
    try:
        for fut in stream:
            k = key_of.pop(fut.key)
            outstanding.pop(fut.key, None)
            try:
                df = fut.result()
            except Exception as exc:
                first = str(exc).splitlines()[0] if str(exc) else ""
                raise SweepError(
                    f"chunk {k} failed on the cluster: {type(exc).__name__}: {first} "
                    f"({len(result.computed)} chunks saved in {out}; run again to resume)"
                ) from exc
            finally:
                fut.release()
            _write_chunk(out, k, df, spec_hash)
            result.computed.append(k)
            if spec.kind == "simulate":
                counts.update(df["status"].astype(str).tolist())
            failures += _failures(spec, df)
            bar.update(task, advance=len(df), failures=failures)
            if queue:
                stream.add(submit(queue.pop(0)))
    except BaseException:
        _cancel_outstanding(client, list(outstanding.values()))
        raise
    return counts
