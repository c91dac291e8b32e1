"""Execution of sweep runs: serially in-process, or in batches on a Dask cluster.

A *batch* is a list of ``(run index, job)`` pairs that share one FMU. Its runs share one
instance of it (reset between runs), as an FMI master does. The FMU travels to the workers as bytes (scattered once to every worker);
each worker process writes it to a private temporary file keyed by its SHA-256, so no
run needs a file that exists only on the submitting machine. Everything else a run
needs travels inside the task.

A run that diverges or raises is returned as a row with its status and message; only a
dead worker fails a task, and Dask reschedules the task elsewhere.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Callable, Iterable, Protocol

from .workers import SCHEDULER_TIMEOUT, SchedulerError, check_scheduler, local_cluster, retain_freed_memory

__all__ = ["Backend", "LOST", "REFUSED", "run_batch", "make_batches", "execute", "MAX_BATCH",
           "guided_batch_sizes", "AUTO_SERIAL_S"]

#: Message prefix of runs whose task was lost with its workers (``--resume`` re-runs them).
LOST = "task lost"
#: Status of a run refused before it ran, by design (its plant is not physical, its step
#: too long for its gains): recorded, and not a failure of the sweep.
REFUSED = "refused"


class Backend(Protocol):
    """What the sweep needs from a simulator (the scenario runner, or a test stand-in).

    Backends must be picklable (they travel to Dask workers) and importable there: a
    worker of an external cluster needs rvm1 installed (``pip install rvm1[sweep]``).
    """

    metric_names: tuple

    def prepare(self, sweep, points: list) -> list:
        """Turn sweep points into ``Prepared`` runs (inputs, FMU path, job, or an error);
        raise ``SweepError`` for anything wrong with the sweep as a whole."""

    def open_plant(self, fmu_path: str):
        """The plant a batch's runs share (the FMU at ``fmu_path``, instantiated now or
        when a run first needs it)."""

    def close_plant(self, plant) -> None:
        """Free what :meth:`open_plant` made."""

    def run(self, job, fmu_path: str, plant) -> tuple:
        """Run ``job`` on ``plant``; return ``(status, message, metrics dict)``."""


_FMU_CACHE: dict[str, str] = {}


def _local_fmu(fmu) -> str:
    """Path of the FMU on this machine: ``fmu`` is a path (serial) or the FMU's bytes."""
    if isinstance(fmu, (str, os.PathLike)):
        return str(fmu)
    digest = hashlib.sha256(fmu).hexdigest()
    path = _FMU_CACHE.get(digest)
    if path is None or not os.path.isfile(path):
        folder = Path(tempfile.gettempdir()) / f"rvm1-sweep-{os.getpid()}"
        folder.mkdir(exist_ok=True)
        path = str(folder / f"{digest[:16]}.fmu")
        # Written under a temporary name first so that a worker killed mid-write
        # never leaves a truncated FMU behind for its successor to load.
        partial = f"{path}.{os.getpid()}.part"
        with open(partial, "wb") as fh:
            fh.write(fmu)
        os.replace(partial, path)
        _FMU_CACHE[digest] = path
    return path


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".strip()


def run_batch(backend: Backend, fmu, batch: list, on_row: Callable[[dict], None] | None = None,
              stop: Callable[[], bool] | None = None) -> list:
    """Run one batch on one FMU instance; never raises for a run's own failure.

    Parameters
    ----------
    backend : Backend
    fmu : str or bytes
        FMU path (in-process) or its bytes (on a worker).
    batch : list of (int, job)
        Run indices and the backend's job descriptions.
    on_row : callable, optional
        Called with each run's row as soon as the run ends (the serial path journals it).
    stop : callable, optional
        Asked before each run after the first; true ends the batch there (the rows say
        which runs it ran).

    Returns
    -------
    list of dict
        Per run: ``run``, ``status``, ``message``, ``metrics``, ``wall_time_s``, ``worker``.
    """
    retain_freed_memory()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    plant = None
    path = None
    try:
        path = _local_fmu(fmu)
    except OSError as exc:
        return [dict(run=i, status="error", message=f"cannot store the FMU here: {_error(exc)}",
                     metrics={}, wall_time_s=0.0, worker=worker) for i, _ in batch]
    for index, job in batch:
        if rows and stop is not None and stop():
            break
        start = time.perf_counter()
        try:
            if plant is None:
                plant = backend.open_plant(path)
            status, message, metrics = backend.run(job, path, plant)
        except Exception as exc:  # a run's failure is data, the sweep goes on
            status, message, metrics = "error", _error(exc), {}
            logging.getLogger(__name__).debug("run %s failed:\n%s", index, traceback.format_exc())
            # The instance may be left in any state: start the next run on a fresh one.
            if plant is not None:
                try:
                    backend.close_plant(plant)
                except Exception:
                    pass
                plant = None
        rows.append(dict(run=index, status=status, message=message, metrics=dict(metrics),
                         wall_time_s=time.perf_counter() - start, worker=worker))
        if on_row is not None:
            on_row(rows[-1])
    if plant is not None:
        try:
            backend.close_plant(plant)
        except Exception:
            pass
    return rows


#: Most runs in one batch (one task; on the Python loop, one FMU instantiation).
MAX_BATCH = 25


def guided_batch_sizes(n_runs: int, workers: int) -> list:
    """Batch sizes for ``n_runs`` runs on ``workers``: large first, single runs last.

    Each batch takes ``1 / (4 workers)`` of the runs left (at most :data:`MAX_BATCH`, at
    least 1): few tasks (their scheduling costs a few ms each), and the last ones are
    single runs, so when the sweep ends a worker waits for at most about one run of
    another rather than a whole batch (fixed batches of five Monte Carlo runs left
    ~2 % of the sweep to that wait on two workers). 200 runs on 2 workers: 33 batches,
    25, 22, 20, ..., 1.
    """
    sizes, left, share = [], n_runs, 4 * max(1, workers)
    while left > 0:
        size = max(1, min(MAX_BATCH, math.ceil(left / share)))
        sizes.append(size)
        left -= size
    return sizes


def make_batches(jobs: Iterable, batch_size: int | None, workers: int = 1) -> list:
    """Group ``(index, fmu_path, job)`` into ``(fmu_path, [(index, job), ...])`` batches.

    ``batch_size`` runs each, or None: :func:`guided_batch_sizes` for ``workers``.
    """
    if batch_size is not None and batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    by_fmu: dict[str, list] = {}
    for index, fmu, job in jobs:
        by_fmu.setdefault(fmu, []).append((index, job))
    batches = []
    for fmu, items in by_fmu.items():
        sizes = ([batch_size] * math.ceil(len(items) / batch_size) if batch_size else
                 guided_batch_sizes(len(items), workers))
        k = 0
        for size in sizes:
            batches.append((fmu, items[k:k + size]))
            k += size
    return batches


#: A sweep whose runs would take less than this in one process [s] runs serially when the
#: number of workers is left to rvm1: starting a local cluster (worker processes importing
#: python-control and scipy, the FMU sent to each) took 10-40 s on a loaded 2-core machine,
#: and two workers save at most half of the serial time (issue 22: 20 Monte Carlo runs,
#: 7.6 s serial, 28 s on 2 workers).
AUTO_SERIAL_S = 60.0
#: Serial runs [s of wall time] the projection of :data:`AUTO_SERIAL_S` rests on (the
#: first run, which also loads the runner, is left out of the rate).
PROBE_S = 2.0


def _serial_probe(backend, jobs: list, on_rows, note) -> list:
    """Run ``jobs`` serially while they project under :data:`AUTO_SERIAL_S`; the rest.

    Returns the jobs not run (empty: all ran here), after calling ``note`` with the choice.
    """
    t0 = time.perf_counter()
    done = []                       # (index, end time)

    def projected():
        left = len(jobs) - len(done)
        if len(done) < 2:
            return (done[0][1] - t0) * left if done else math.inf
        return (done[-1][1] - done[0][1]) / (len(done) - 1) * left

    stopped = []

    def stop():
        if time.perf_counter() - t0 >= PROBE_S and projected() > AUTO_SERIAL_S:
            stopped.append(True)
        return bool(stopped)

    def row(r):
        done.append((r["run"], time.perf_counter()))
        on_rows([r])

    for fmu, batch in make_batches(jobs, max(1, len(jobs))):
        run_batch(backend, fmu, batch, on_row=row, stop=stop)
        if stopped:
            break
    ran = {i for i, _ in done}
    rest = [job for job in jobs if job[0] not in ran]
    if rest:
        note(f"{len(rest)} runs left, about {projected():.0f} s in this process: "
             "handing them to a local Dask cluster")
    elif len(jobs) > 1:
        note(f"ran serially in this process ({time.perf_counter() - t0:.1f} s; a local Dask "
             f"cluster pays off from about {AUTO_SERIAL_S:.0f} s of runs; --workers N asks "
             "for one)")
    return rest


def execute(backend: Backend, jobs: list, on_rows: Callable[[list], None], *,
            workers: int | None = 2, scheduler: str | None = None,
            batch_size: int | None = None, timeout: float = 60.0,
            client_hook: Callable | None = None, on_start: Callable[[], None] | None = None,
            note: Callable[[str], None] | None = None) -> None:
    """Run every job and hand each finished batch's rows to ``on_rows``.

    Parameters
    ----------
    backend : Backend
    jobs : list of (int, str, job)
        Run index, FMU path on this machine, and the backend's job.
    on_rows : callable
        Called in this thread with each finished batch's rows (see :func:`run_batch`).
    workers : int or None
        Size of the local cluster; 0 runs serially in this process without Dask. None:
        serially while the runs project under :data:`AUTO_SERIAL_S` (always with one
        CPU core), else on one worker per core.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); overrides ``workers``.
    batch_size : int, optional
        Runs per task (default :func:`default_batch_size`).
    timeout : float
        Seconds to wait for the cluster to start or the scheduler to answer.
    client_hook : callable, optional
        Called with the Dask client once it is connected (tests use it to find workers).
    on_start : callable, optional
        Called when runs start (again after a serial start, once the cluster is up): the
        time before is no run's, and a remaining-time estimate leaves it out.
    note : callable, optional
        Called with a line saying how the runs are executed when rvm1 chose it.
    """
    note = note or (lambda text: None)
    on_start = on_start or (lambda: None)
    if workers is not None and workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if scheduler is None and workers is None:
        on_start()
        if (os.cpu_count() or 1) < 2:
            workers = 0             # one core: a cluster only adds its start-up
        else:
            jobs = _serial_probe(backend, jobs, on_rows, note)
            if not jobs:
                return
            workers = os.cpu_count() or 1
    if scheduler is None and workers == 0:
        on_start()
        # one FMU instance for all runs on it (instantiating costs ~25 ms a run), and each
        # finished run reaches the journal at once
        for fmu, batch in make_batches(jobs, batch_size or max(1, len(jobs))):
            run_batch(backend, fmu, batch, on_row=lambda row: on_rows([row]))
        return

    from distributed import Client, as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers, timeout)
        client = Client(cluster, timeout=timeout)
    else:
        check_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=min(timeout, SCHEDULER_TIMEOUT))
        except Exception as exc:  # noqa: BLE001 - whatever listens there is no scheduler:
            # distributed raises OSError, TimeoutError, or MemoryError reading another
            # protocol's bytes as a message length
            raise SchedulerError(f"--scheduler {scheduler}: no Dask scheduler answered "
                                 f"({_error(exc)[:200]})") from None
    try:
        if client_hook is not None:
            client_hook(client)
        n_workers = max(1, len(client.scheduler_info(n_workers=-1)["workers"])
                        if scheduler else workers)
        # submitted in order, so Dask starts the large batches first, the single runs last
        batches = make_batches(jobs, batch_size, n_workers)
        blobs = {}
        for fmu in {fmu for fmu, _ in batches}:
            data = Path(fmu).read_bytes()
            blobs[fmu] = client.scatter(data, broadcast=True, hash=True)
        on_start()
        futures = {client.submit(run_batch, backend, blobs[fmu], batch, pure=False): batch
                   for fmu, batch in batches}
        for future in as_completed(futures):
            batch = futures.pop(future)
            try:
                rows = future.result()
            except (KilledWorker, FutureCancelledError, OSError) as exc:
                # Dask has already retried the task on other workers; give up on it
                # but keep the sweep going: its runs are recorded as errors.
                rows = [dict(run=i, status="error", message=f"{LOST}: {_error(exc)}",
                             metrics={}, wall_time_s=0.0, worker="") for i, _ in batch]
            on_rows(rows)
    except KeyboardInterrupt:
        # the sweep says it was interrupted; the scheduler's CRITICAL complaints (with
        # tracebacks) about the tasks cancelled as the client leaves are no news
        logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)
        raise
    finally:
        client.close(timeout=timeout)
        if cluster is not None:
            cluster.close(timeout=timeout)
