"""The figures and views of a finished scenario, drawn on two cores where there are two.

After its runs, ``rvm1 run`` draws four matplotlib figures, the replay GIF and the browser
page: about 0.8 s of CPU for the paper scenario, four times its two runs and their files.
On Linux with more than one core, half of that work goes to one forked process: the parent
has matplotlib and the results in memory already, so the fork costs milliseconds where a
fresh process would import them again (about a second). The files are the same either way
(:func:`write_figures_and_views` with ``parallel=False`` draws everything in this process,
and a test compares the two).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

from .page import write_views
from .replay import tracks_from_results
from .results import FIGURE_NAMES, write_figures

__all__ = ["Drawing", "write_figures_and_views", "can_fork"]

# Split so that both halves take about as long (paper scenario): the first figure of a
# layout costs more than the next (its axes are made); the GIF and the page together
# about one figure.
_HERE = FIGURE_NAMES[:2]
_THERE = FIGURE_NAMES[2:]


def can_fork() -> bool:
    """Whether a forked worker is safe and useful here: Linux, two cores or more, and no
    other thread in this process (a fork copies only the calling thread, so another
    thread's locks would stay held in the child)."""
    return (sys.platform.startswith("linux") and (os.cpu_count() or 1) > 1
            and threading.active_count() == 1)


def _worker_part(results, out, paper: bool, animation: bool, fps: float,
                 summary: dict | None, gate=None) -> dict:
    """The forked worker's half: the last figures, the replay GIF and the page.

    ``gate``, in the worker, is the parent's word that the summaries the page shows are
    written (:meth:`_Fork.release`); without it the page is left out, so that the page
    never lists a run the summaries do not.
    """
    figures = write_figures(results, out, paper, names=_THERE)
    views = write_views(out, fps=fps, animation=animation, tracks=tracks_from_results(results),
                        summary=summary, before_page=None if gate is None else gate.wait)
    return {**views, "figures": figures}


class _Gate:
    """One word from the parent to the forked worker: go (``True``) or not (closed)."""

    def __init__(self, ctx):
        self._receive, self._send = ctx.Pipe(duplex=False)

    def wait(self) -> bool:
        """In the worker: block until the parent's word; ``False`` if it will never come."""
        self._send.close()
        try:
            return bool(self._receive.recv())
        except (EOFError, OSError):
            return False

    def open(self, go: bool) -> None:
        """In the parent: send the word (once; later calls do nothing)."""
        self._receive.close()
        if not self._send.closed:
            try:
                if go:
                    self._send.send(True)
            except OSError:                 # the worker is gone: nobody to tell
                pass
            self._send.close()


class _Fork:
    """``fn(*args, gate)`` in a forked child; :meth:`result` is its return value.

    The child inherits ``args`` (no pickling of the results, which would cost more than the
    fork and hold this process's lock while it draws) and sends back only the small return
    value or its exception. A child that dies without a word is redone here. The child dies
    with this process (:func:`_die_with_parent`) and ignores Ctrl-C: this process decides
    whether it finishes (:meth:`close`) or stops (:meth:`cancel`).
    """

    def __init__(self, fn, args):
        import multiprocessing
        ctx = multiprocessing.get_context("fork")
        self._fn, self._args = fn, args
        # the child flushes the streams it inherits when it ends: empty them first, or
        # text still buffered here would be printed twice
        sys.stdout.flush()
        sys.stderr.flush()
        self._gate = _Gate(ctx)
        self._receive, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(send, fn, (*args, self._gate), os.getpid()),
                                 daemon=True)
        # Ctrl-C (to the whole process group) held back across the fork: the child starts
        # with it blocked and unblocks it once it ignores it (_die_with_parent)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            self._proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        send.close()

    def release(self) -> None:
        """Tell the child that the summaries are written: it may write the page."""
        self._gate.open(True)

    def result(self):
        self.release()
        try:
            status, value = self._receive.recv()
        except EOFError:                    # killed, out of memory: no result came
            return self._fn(*self._args)
        if status == "error":
            raise value
        return value

    def close(self):
        """Wait for the child (it finishes its files: an atomic write is never cut off)."""
        self._gate.open(False)
        self._proc.join()
        self._receive.close()

    def cancel(self):
        """Stop the child without its page (its atomic writes drop their temporary files)."""
        self._gate.open(False)
        if self._proc.is_alive():
            self._proc.terminate()
        self.close()


class _Terminated(SystemExit):
    """The forked worker was told to stop (SIGTERM: its parent ended or cancelled it)."""


def _on_sigterm(signum, frame):
    raise _Terminated(128 + signum)


def _die_with_parent(parent: int) -> None:
    """Have the kernel send this (forked) process SIGTERM when its parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG)``), so that a SIGKILL of ``rvm1 run`` leaves no worker that
    writes files after it; SIGTERM becomes an exception, so that an atomic write in progress
    removes its temporary file. A parent already gone is seen by ``getppid``."""
    import ctypes
    signal.signal(signal.SIGTERM, _on_sigterm)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):       # not Linux's libc: the getppid check remains
        pass
    if os.getppid() != parent:
        raise _Terminated(128 + signal.SIGTERM)


_PR_SET_PDEATHSIG = 1   # <linux/prctl.h>


def _child(send, fn, args, parent):
    try:
        _die_with_parent(parent)
        send.send(("ok", fn(*args)))
    except _Terminated:
        raise                               # nobody waits for a word
    except BaseException as exc:            # noqa: BLE001 - the parent re-raises it
        with contextlib.suppress(OSError):
            send.send(("error", exc))
    finally:
        send.close()


class Drawing:
    """The figures and views of finished runs, the forked half started at once.

    ``rvm1 run`` starts it as soon as the last run is done and writes that run's files
    while the worker draws; :meth:`finish` then draws this process's half. Parameters as
    :func:`write_figures_and_views`, plus ``summary``: the summary the page shows
    (:func:`~rvm1.scenarios.reports.results.summary_document`), needed when ``summary.json`` is
    not written yet. The forked worker writes the page only once :meth:`release` (or
    :meth:`finish`) says that summary is written.
    """

    def __init__(self, results, out, paper: bool = False, animation: bool = True,
                 fps: float = 25.0, parallel: bool | None = None, summary: dict | None = None):
        parallel = can_fork() if parallel is None else parallel
        self._args = (list(results), out, paper, animation, fps, summary)
        self._worker = _Fork(_worker_part, self._args) if parallel else None

    def release(self) -> None:
        """The summaries are written: the worker may write the page."""
        if self._worker is not None:
            self._worker.release()

    def finish(self) -> dict:
        """Draw this process's half, collect the worker's; the dict of
        :func:`write_figures_and_views`."""
        results, out, paper = self._args[:3]
        try:
            self.release()
            figures = write_figures(results, out, paper, names=_HERE)
            there = _worker_part(*self._args) if self._worker is None else self._worker.result()
        finally:
            self.close()
        by_name = {p.name: p for p in figures + there["figures"]}
        return {"figures": [by_name[n] for n in FIGURE_NAMES if n in by_name],
                "animation": there["animation"], "page": there["page"],
                "notes": there["notes"]}

    def close(self) -> None:
        """Wait for the worker, if one was started (see :meth:`_Fork.close`); without
        :meth:`release` before, it writes no page."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def cancel(self) -> None:
        """Stop the worker, if one was started, without its page (see :meth:`_Fork.cancel`)."""
        if self._worker is not None:
            self._worker.cancel()
            self._worker = None


def write_figures_and_views(results, out, paper: bool = False, animation: bool = True,
                            fps: float = 25.0, parallel: bool | None = None) -> dict:
    """Figures (:func:`~rvm1.scenarios.reports.results.write_figures`), replay GIF and browser page
    of ``results`` in folder ``out``.

    Parameters
    ----------
    results : list of RunResult
    out : str or Path
        The results folder (its run files and summaries already written).
    paper : bool
        The shipped ``paper.toml``: figures cite the paper's.
    animation : bool
        Also the replay GIF.
    fps : float
        Replay frames per simulated second.
    parallel : bool, optional
        Half the drawing in a forked process; default :func:`can_fork`.

    Returns
    -------
    dict
        ``{"figures": [Path], "animation": Path or None, "page": Path or None,
        "notes": [str]}``; a note says why a view was not written.
    """
    return Drawing(results, out, paper, animation, fps, parallel).finish()
