"""The processes that run a sweep's runs: a run process's set-up, the local Dask cluster,
and the check of an external scheduler.

:func:`retain_freed_memory` readies any process that runs many runs (the sweep's own when
serial, each worker otherwise). :func:`local_cluster` starts workers with
:data:`CLUSTER_CONFIG`, under which each runs :func:`dask_setup` as it starts.
:func:`check_scheduler` refuses an address where no scheduler listens.
"""

from __future__ import annotations

import logging
import signal
import socket
import warnings

__all__ = ["CLUSTER_CONFIG", "PROBE_TIMEOUT", "SCHEDULER_TIMEOUT", "SchedulerError", "check_scheduler",
           "dashboard_available", "dask_setup", "local_cluster", "retain_freed_memory"]


#: glibc mallopt parameters (malloc.h) and the values set by :func:`retain_freed_memory`:
#: freed heap memory kept up to 256 MiB, blocks up to 32 MiB (glibc's largest
#: threshold; a run's arrays are well below) from the heap rather than their own mmap.
_MALLOPT = ((-1, 256 << 20), (-3, 32 << 20))  # M_TRIM_THRESHOLD, M_MMAP_THRESHOLD
_RETAINED: list = []


def retain_freed_memory() -> bool:
    """Keep the memory freed by one run in this process for the next (glibc only).

    Every run of a sweep allocates and frees the same arrays (a few MB: recorded signals,
    reference, metrics). glibc hands freed memory above 128 KiB back to the kernel, and
    the next run faults it in again page by page: about 2000 page faults a run of the
    Monte Carlo, 4-5 ms of its ~50 ms on a virtual machine. Set once per process (the
    sweep's own process when serial, each worker otherwise); elsewhere a no-op.

    Returns
    -------
    bool
        Whether the settings are in effect (False: not glibc, or refused).
    """
    if not _RETAINED:
        ok = False
        try:
            import ctypes
            mallopt = ctypes.CDLL(None).mallopt
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            ok = all(mallopt(param, value) == 1 for param, value in _MALLOPT)
        except (OSError, AttributeError):  # not glibc (macOS, Windows, musl)
            pass
        _RETAINED.append(ok)
    return _RETAINED[0]


def dashboard_available() -> bool:
    """Whether Dask can serve its dashboard here (it needs bokeh: ``pip install rvm1[dashboard]``)."""
    import importlib.util
    return importlib.util.find_spec("bokeh") is not None


def dask_setup(worker=None) -> None:
    """Ready a Dask worker for runs as it starts (the local cluster's preload).

    Imports the runner (python-control, scipy: about 1.5 s of CPU) and what its first run
    would load (fmpy's model description reader, the native library), and sets
    :func:`retain_freed_memory`, beside the other workers rather than inside the first
    task (a first run cost twice the others). A local worker ignores SIGINT: Ctrl-C in a
    terminal reaches the whole process group, and the sweep process, which keeps the
    finished runs and closes the cluster, is the one to handle it (each worker printed a
    ``KeyboardInterrupt`` traceback).
    """
    import threading

    import fmpy.model_description  # noqa: F401 - import only

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    import rvm1.scenarios.loop  # noqa: F401 - import only
    from rvm1.native import library

    library()
    retain_freed_memory()


#: Dask settings of the local cluster (set while it starts; the nannies hand them to their
#: workers). Every run is CPU-bound C and numpy: the statistical profiler (a stack sample
#: every 10 ms in each worker) cost 13-18 % of a run, and the event-loop tick, system and
#: memory monitors wake every process many times a second on cores the runs need. Workers
#: run :func:`dask_setup` (this module's, Dask calls it on preload) as they start.
CLUSTER_CONFIG = {
    "distributed.worker.preload": ["rvm1.scenarios.sweeps.workers"],
    "distributed.worker.profile.enabled": False,
    "distributed.worker.profile.interval": "1s",
    "distributed.worker.profile.cycle": "10s",
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
}


def local_cluster(workers: int, timeout: float = 60.0):
    """A local Dask cluster for sweeps: ``workers`` processes of one thread each.

    One thread per process: each run holds the GIL in its Python loop, so threads of one
    process would take turns. Settings :data:`CLUSTER_CONFIG`; the dashboard where bokeh
    is installed (:func:`dashboard_available`).
    """
    import dask
    from distributed import LocalCluster

    # SIGINT is blocked while the worker processes are spawned: they inherit the mask, so a
    # Ctrl-C to the process group before their preload ignores it (dask_setup) waits in
    # them instead of printing a traceback each; in this process it waits until the
    # cluster is up, then closes it and interrupts the sweep.
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        with warnings.catch_warnings(), dask.config.set(CLUSTER_CONFIG):
            # The scheduler's HTTP endpoint moves to a free port if 8787 is taken (another
            # cluster on this machine): harmless, `rvm1 sweep` prints the address it got.
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            # CRITICAL: a worker's heartbeat racing the scheduler's shutdown logs an ERROR
            # with a traceback after every run is in; a run's own failure is its row, a
            # lost worker its task's (KilledWorker)
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":8787" if dashboard_available() else None,
                                   silence_logs=logging.CRITICAL, timeout=timeout)
    except BaseException:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        raise
    try:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)   # a Ctrl-C held back arrives here
    except KeyboardInterrupt:
        cluster.close()
        raise
    return cluster


class SchedulerError(RuntimeError):
    """No Dask scheduler answers at the address given (``--scheduler``)."""


#: Seconds to wait for a scheduler's port to accept a connection (a refused port answers
#: at once; a dropped packet would otherwise keep distributed waiting its full timeout).
PROBE_TIMEOUT = 5.0


#: Seconds a scheduler has to complete distributed's handshake (something that accepts
#: connections and says nothing would otherwise hold the sweep for the full timeout).
SCHEDULER_TIMEOUT = 15.0


def check_scheduler(address: str, timeout: float = PROBE_TIMEOUT) -> None:
    """Refuse an address where no scheduler listens, before anything is written.

    ``tcp://HOST:PORT`` and ``tls://HOST:PORT`` are probed with one TCP connection; other
    protocols of distributed (``inproc://``, ``ucx://``) are left to it.

    Raises
    ------
    SchedulerError
        The address is malformed or nothing accepts connections there.
    """
    from urllib.parse import urlsplit

    scheme, sep, rest = address.partition("://")
    if not sep:
        raise SchedulerError(f"--scheduler {address}: expected tcp://HOST:PORT")
    if scheme not in ("tcp", "tls"):
        return
    try:
        parts = urlsplit(f"//{rest}")
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
    if not host or port is None:
        raise SchedulerError(f"--scheduler {address}: expected {scheme}://HOST:PORT")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        why = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise SchedulerError(f"--scheduler {address}: no Dask scheduler there ({why}); start one "
                             "with `dask scheduler` or leave --scheduler out to use a local "
                             "cluster") from None
