"""Parameter studies at scale: Monte Carlo perturbations and gain grids, serial or on Dask.

``rvm1 sweep FILE [--out DIR] [--workers N | --scheduler tcp://HOST:PORT] [--resume]``
reads a sweep file (:mod:`rvm1.scenarios.sweeps.design`), expands it into runs of the
scenario runner (:mod:`rvm1.scenarios.loop`), executes them
(:mod:`rvm1.scenarios.sweeps.execute`) and writes ``DIR/results.csv`` (one row per run:
varied inputs, metrics, status, message, wall time), ``DIR/summary.md`` and
``DIR/figures/`` (:mod:`rvm1.scenarios.sweeps.summary`).

Everything that can be wrong with the file is reported before the first run starts;
what can only be wrong for one run is recorded in its row and the sweep goes on: status
``refused`` for a run refused by design before it starts (a perturbation that makes an
inertia tensor physically impossible, a step too long for the gains), ``error`` or
``diverged`` for a run that failed. :data:`EXIT_RULE` says how they set the exit status.
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from rvm1.verbs import EXIT_FAILED, EXIT_OK

from .backend import Prepared, RunnerBackend, plant_values, point_inputs
from .design import Sweep, SweepError, expand, load_sweep, with_samples
from ..durable import lock_folder, remove_leftovers, unlock_folder
from .execute import LOST, REFUSED, execute
from .workers import SchedulerError, check_scheduler
from .inputs import (RECORD, FileDigests, changed_runs, describe_changes, read_record,
                           run_digests, write_record)
from .summary import write_summary
from .table import (INDEX, TABLE_NAME, TAIL_COLUMNS, TableWriter, format_value, read_rows,
                          write_table)

__all__ = ["SweepError", "Prepared", "SweepResult", "RunnerBackend", "plant_values",
           "point_inputs", "run_sweep", "Progress"]


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    table : Path
        The CSV table (a Parquet copy sits next to it when pyarrow is installed).
    summary : Path
    rows : list of dict
        Every row of the table (text cells), in run order.
    ran : int
        Runs executed by this call (the others were already in the table).
    failed : int
        Runs of the table that failed: status ``error`` or ``diverged`` (not ``ok``,
        not ``refused``).
    wall_time_s : float
    refused : int
        Runs of the table refused before they ran, by design: a perturbed plant that is
        not physical, a step too long for the run's gains (:data:`REFUSED`).
    """

    table: Path
    summary: Path
    rows: list
    ran: int
    failed: int
    wall_time_s: float
    refused: int = 0

    @property
    def exit_status(self) -> int:
        """``rvm1 sweep``'s exit status: 1 if a run failed or none is ``ok``, else 0."""
        ok = len(self.rows) - self.failed - self.refused
        return EXIT_FAILED if self.failed or not ok else EXIT_OK


class Progress:
    """Sweep progress on stderr: a tqdm bar (runs done, failed, rate, ETA) on a terminal
    only, and one estimate line once the first runs are done (terminal or log file).

    The estimate's rate counts from :meth:`started` (the runs' start, after a cluster's
    start-up): the start-up is paid once, and counting it made "about 2 min more" of a
    sweep with 5 s left (issue 22).

    Parameters
    ----------
    total : int
        Runs of the sweep; ``already`` of them are in the table from an earlier call.
    enabled : bool
        False: nothing at all (``--quiet``).
    estimate_after : int
        Runs after which the estimate of the remaining time is printed.
    """

    def __init__(self, total: int, already: int = 0, stream=None, enabled: bool = True,
                 label: str = "sweep", estimate_after: int = 4):
        from tqdm import tqdm
        self.total, self.already, self.done, self.failed = total, already, 0, 0
        self.stream = stream or sys.stderr
        self.enabled, self.estimate_after, self.estimated = enabled, estimate_after, False
        self.label = label
        self.start, self.base = time.perf_counter(), 0
        # disable=None: tqdm draws only when the stream is a terminal (no \r frames in logs)
        self.bar = tqdm(total=total, initial=already, desc=label, unit="run", file=self.stream,
                        disable=None if enabled else True, dynamic_ncols=True)

    def started(self) -> None:
        """Runs start now: the estimate's rate counts from here."""
        self.start, self.base, self.estimated = time.perf_counter(), self.done, False

    def note(self, text: str) -> None:
        """One line about the sweep (how its runs are executed)."""
        if self.enabled:
            self.bar.write(f"{self.label}: {text}", file=self.stream)

    def update(self, done: int, failed: int) -> None:
        self.done += done
        self.failed += failed
        self.bar.set_postfix(failed=self.failed, refresh=False)
        self.bar.update(done)
        left = self.total - self.already - self.done
        if (self.enabled and not self.estimated and left
                and self.done - self.base >= self.estimate_after):
            self.estimated = True
            self.bar.write(self.estimate(), file=self.stream)

    def estimate(self) -> str:
        """The remaining time at the rate of the runs done since :meth:`started`, as one line."""
        elapsed = time.perf_counter() - self.start
        ran = max(self.done - self.base, 1)
        left = self.total - self.already - self.done
        return (f"{self.label}: {ran} runs in {elapsed:.1f} s; about "
                f"{_duration(elapsed / ran * left)} more for the {left} left")

    def close(self) -> None:
        self.bar.close()


def _duration(seconds: float) -> str:
    """``seconds`` for a person: ``42 s``, ``7 min``, ``2.5 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _check_resume(table: Path, columns: tuple, prepared: list, resume: bool) -> list:
    """Rows already in ``table`` (validated against this sweep), or [] for a fresh table."""
    if not table.exists():
        return []
    found, rows = read_rows(table)
    if not rows:
        table.unlink()          # a header at most (a sweep stopped before its first run)
        return []
    if not resume:
        raise SweepError(f"{table}: already exists; pass --resume to add only the missing runs, "
                         "or choose another --out")
    if found != columns:
        raise SweepError(f"{table}: its columns differ from this sweep's ({len(found)} vs "
                         f"{len(columns)}): it belongs to another sweep; choose another --out")
    by_index = {p.point.index: p for p in prepared}
    kept = {}
    for row in rows:
        index = int(row[INDEX])
        if index not in by_index:
            raise SweepError(f"{table}: run {index} is not a run of this sweep "
                             f"({len(prepared)} runs); choose another --out")
        for name, value in by_index[index].inputs.items():
            if row[name] != format_value(value):
                raise SweepError(f"{table}: run {index} has {name} = {row[name]} but this sweep "
                                 f"gives {format_value(value)}: the sweep file or seed changed; "
                                 "choose another --out")
        kept[index] = row
    # A run lost with its worker (not a property of the run) is run again.
    return [row for row in kept.values() if not row["message"].startswith(LOST)]


def _check_inputs(table: Path, kept: list, runs: dict, files: dict, labels: dict) -> None:
    """Refuse to resume a table whose runs were computed from other inputs than now."""
    if not kept:
        return
    record = read_record(table.parent)
    if record is None:
        raise SweepError(f"{table}: --resume: there is no record ({RECORD}) of the inputs its "
                         "runs were computed from, so runs computed now could not be told from "
                         "them; run the sweep into another --out")
    changed = changed_runs(record, runs, [int(r[INDEX]) for r in kept])
    if changed:
        raise SweepError(
            f"{table}: --resume: {len(changed)} of the {len(kept)} runs in it were computed from "
            f"other inputs than this sweep gives now ({describe_changes(record, files, labels)}); "
            "keeping them would mix old and new results. Run the sweep into another --out, or "
            f"delete {table.parent} to start it again")


def run_sweep(sweep: Sweep | str | Path, out: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, backend=None,
              progress: bool = True, batch_size: int | None = None, client_hook=None,
              summary: bool = True, samples: int | None = None) -> SweepResult:
    """Run a sweep and write its table and summary into ``out``.

    Parameters
    ----------
    sweep : Sweep or path
        A parsed sweep or a sweep file.
    out : path
        Output folder (created).
    workers : int or None
        Local Dask workers (processes, one thread each); 0 runs serially in-process;
        None (default) serially while that is quicker than starting a local cluster
        (:data:`~rvm1.scenarios.sweeps.execute.AUTO_SERIAL_S`), else one worker per core.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing Dask scheduler (then ``workers`` is unused).
    resume : bool
        Keep the runs already in ``out``'s table and execute only the missing ones.
    backend : optional
        Simulator backend (default :class:`RunnerBackend`).
    progress : bool
        Draw the progress bar on stderr.
    batch_size : int, optional
        Runs per Dask task (default: :func:`~rvm1.scenarios.sweeps.execute.guided_batch_sizes`).
    client_hook : callable, optional
        Called with the Dask client once connected.
    summary : bool
        Write ``summary.md`` and figures.
    samples : int, optional
        Random draws per grid point, replacing the file's ``sweep.samples``.

    Raises
    ------
    SweepError
        For an invalid sweep file or an output folder holding another sweep, before any run.
    """
    t0 = time.perf_counter()
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if scheduler is not None:
        try:
            check_scheduler(scheduler)      # in seconds, before anything is written
        except SchedulerError as exc:
            raise SweepError(str(exc)) from None
    if samples is not None:
        sweep = with_samples(sweep, samples)
    backend = backend or RunnerBackend()
    metrics = _metric_columns(sweep, backend)
    prepared = backend.prepare(sweep, expand(sweep))
    columns = (INDEX,) + sweep.input_columns + tuple(metrics) + TAIL_COLUMNS
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass                            # writable, checked before any run
        took = lock_folder(out)             # one writer: a second sweep is refused here
    except OSError as exc:
        raise SweepError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    try:
        return _run_locked(sweep, out, prepared, columns, metrics, backend, t0, resume=resume,
                           summary=summary, progress=progress,
                           options=dict(workers=workers, scheduler=scheduler,
                                        batch_size=batch_size, client_hook=client_hook))
    finally:
        if took:
            unlock_folder(out)


def _run_locked(sweep, out, prepared, columns, metrics, backend, t0, *, resume, summary,
                progress, options) -> SweepResult:
    """:func:`run_sweep` once it holds ``out``."""
    if (out / RECORD).is_file():            # a sweep's folder: a killed sweep's temporary files
        remove_leftovers(out)
    table = out / TABLE_NAME
    runs, files = run_digests(prepared, getattr(backend, "depends_on", None))
    # recorded for the message only: what they change in a run is in its job
    labels = {str(Path(sweep.path).resolve()): "sweep file",
              str(Path(sweep.scenario).resolve()): "scenario file"}
    digest = FileDigests()
    files.update({path: digest(path) for path in labels if Path(path).is_file()})
    existing = _check_resume(table, columns, prepared, resume)
    _check_inputs(table, existing, runs, files, labels)
    write_record(out, runs, files)
    done = {int(r[INDEX]) for r in existing}
    todo = [p for p in prepared if p.point.index not in done]
    recorder = _Recorder(table, columns, metrics, prepared,
                         Progress(len(prepared), len(done), enabled=progress,
                                  label=f"sweep {sweep.name}"))
    try:
        _execute(backend, todo, recorder, on_start=recorder.bar.started,
                 note=recorder.bar.note, **options)
    except SchedulerError as exc:           # it went away after the check
        raise SweepError(str(exc)) from None
    finally:
        recorder.close()
    rows = sorted(existing + recorder.rows, key=lambda r: int(r[INDEX]))
    write_table(table, columns, rows)
    wall = time.perf_counter() - t0
    summary_path = out / "summary.md"
    if summary:
        write_summary(summary_path, sweep, rows, metrics, wall_time=wall)
    refused = sum(r["status"] == REFUSED for r in rows)
    return SweepResult(table=table, summary=summary_path, rows=rows, ran=len(recorder.rows),
                       failed=sum(r["status"] != "ok" for r in rows) - refused,
                       wall_time_s=wall, refused=refused)


def _metric_columns(sweep: Sweep, backend) -> tuple:
    """The sweep's metrics (default: all of the backend's); unknown ones are refused."""
    metrics = sweep.metrics or tuple(backend.metric_names)
    unknown = [m for m in metrics if m not in backend.metric_names]
    if unknown:
        raise SweepError(f"{sweep.path}: [sweep.metrics]: unknown metric(s) {', '.join(unknown)}; "
                         f"expected some of {', '.join(backend.metric_names)}")
    return tuple(metrics)


class _Recorder:
    """Writes finished runs to the table as they arrive and keeps their text rows."""

    def __init__(self, table: Path, columns: tuple, metrics: tuple, prepared: list, bar):
        self.columns, self.metrics, self.bar = columns, metrics, bar
        self.by_index = {p.point.index: p for p in prepared}
        self.writer = TableWriter(table, columns)
        self.rows = []

    def __call__(self, results) -> None:
        full = []
        for r in results:
            p = self.by_index[r["run"]]
            full.append({INDEX: r["run"], **p.inputs,
                         **{m: r["metrics"].get(m) for m in self.metrics},
                         "status": r["status"], "message": r["message"],
                         "wall_time_s": r["wall_time_s"], "worker": r["worker"]})
        self.writer.write(full)
        self.rows.extend({c: format_value(row.get(c)) for c in self.columns} for row in full)
        self.bar.update(len(full), sum(r["status"] not in ("ok", REFUSED) for r in full))

    def close(self) -> None:
        self.writer.close()
        self.bar.close()


def _execute(backend, todo: list, record, **options) -> None:
    """Record the runs that cannot start as refused, execute the others."""
    invalid = [p for p in todo if p.error is not None]
    if invalid:
        record([dict(run=p.point.index, status=REFUSED, message=p.error, metrics={},
                     wall_time_s=0.0, worker="") for p in invalid])
    jobs = [(p.point.index, p.fmu, p.job) for p in todo if p.error is None]
    if jobs:
        execute(backend, jobs, record, **options)
