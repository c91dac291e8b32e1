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

import os
import sys
import threading

from .html_report import write_views
from .replay import tracks_from_results
from .report import FIGURE_NAMES, write_figures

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
                 summary: dict | None) -> dict:
    """The forked worker's half: the last figures, the replay GIF and the page."""
    views = write_views(out, fps=fps, animation=animation, tracks=tracks_from_results(results),
                        summary=summary)
    return {**views, "figures": write_figures(results, out, paper, names=_THERE)}


class _Fork:
    """``fn(*args)`` in a forked child; :meth:`result` is its return value.

    The child inherits ``args`` (no pickling of the results, which would cost more than the
    fork and hold this process's lock while it draws) and sends back only the small return
    value or its exception. A child that dies without a word is redone here.
    """

    def __init__(self, fn, args):
        import multiprocessing
        ctx = multiprocessing.get_context("fork")
        self._fn, self._args = fn, args
        # the child flushes the streams it inherits when it ends: empty them first, or
        # text still buffered here would be printed twice
        sys.stdout.flush()
        sys.stderr.flush()
        self._receive, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(send, fn, args), daemon=True)
        self._proc.start()
        send.close()

    def result(self):
        try:
            status, value = self._receive.recv()
        except EOFError:                    # killed, out of memory: no result came
            return self._fn(*self._args)
        if status == "error":
            raise value
        return value

    def close(self):
        """Wait for the child (it finishes its files: an atomic write is never cut off)."""
        self._proc.join()
        self._receive.close()


def _child(send, fn, args):
    try:
        send.send(("ok", fn(*args)))
    except BaseException as exc:            # noqa: BLE001 - the parent re-raises it
        send.send(("error", exc))
    finally:
        send.close()


class Drawing:
    """The figures and views of finished runs, the forked half started at once.

    ``rvm1 run`` starts it as soon as the last run is done and writes that run's files
    while the worker draws; :meth:`finish` then draws this process's half. Parameters as
    :func:`write_figures_and_views`, plus ``summary``: the summary the page shows
    (:func:`~rvm1.scenarios.report.summary_document`), needed when ``summary.json`` is
    not written yet.
    """

    def __init__(self, results, out, paper: bool = False, animation: bool = True,
                 fps: float = 25.0, parallel: bool | None = None, summary: dict | None = None):
        parallel = can_fork() if parallel is None else parallel
        self._args = (list(results), out, paper, animation, fps, summary)
        self._worker = _Fork(_worker_part, self._args) if parallel else None

    def finish(self) -> dict:
        """Draw this process's half, collect the worker's; the dict of
        :func:`write_figures_and_views`."""
        results, out, paper = self._args[:3]
        try:
            figures = write_figures(results, out, paper, names=_HERE)
            there = _worker_part(*self._args) if self._worker is None else self._worker.result()
        finally:
            self.close()
        by_name = {p.name: p for p in figures + there["figures"]}
        return {"figures": [by_name[n] for n in FIGURE_NAMES if n in by_name],
                "animation": there["animation"], "page": there["page"],
                "notes": there["notes"]}

    def close(self) -> None:
        """Wait for the worker, if one was started (see :meth:`_Fork.close`)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None


def write_figures_and_views(results, out, paper: bool = False, animation: bool = True,
                            fps: float = 25.0, parallel: bool | None = None) -> dict:
    """Figures (:func:`~rvm1.scenarios.report.write_figures`), replay GIF and browser page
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
