"""Parameter studies at scale: Monte Carlo perturbations and gain grids, serial or on Dask.

``rvm1 sweep FILE [--out DIR] [--workers N | --scheduler tcp://HOST:PORT] [--resume]``
reads a sweep file (:mod:`rvm1.scenarios.sweep_design`), expands it into runs of the
scenario runner (:mod:`rvm1.scenarios.loop`), executes them
(:mod:`rvm1.scenarios.sweep_exec`) and writes ``DIR/results.csv`` (one row per run:
varied inputs, metrics, status, message, wall time), ``DIR/summary.md`` and
``DIR/figures/`` (:mod:`rvm1.scenarios.sweep_report`).

Everything that can be wrong with the file is reported before the first run starts;
what can only be wrong for one run (a perturbation that makes an inertia tensor
physically impossible, a step too long for the gains, a divergence) is that run's
recorded failure, and the sweep goes on.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .sweep_backend import Prepared, RunnerBackend, plant_values, point_inputs
from .sweep_design import Sweep, SweepError, expand, load_sweep
from .sweep_exec import LOST, execute
from .sweep_report import write_summary
from .sweep_table import (INDEX, TABLE_NAME, TAIL_COLUMNS, TableWriter, format_value, read_rows,
                          write_table)

__all__ = ["SweepError", "Prepared", "SweepResult", "RunnerBackend", "plant_values",
           "point_inputs", "run_sweep", "register", "Progress"]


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
        Runs of the table whose status is not ``ok``.
    wall_time_s : float
    """

    table: Path
    summary: Path
    rows: list
    ran: int
    failed: int
    wall_time_s: float


class Progress:
    """A one-line progress bar on stderr: runs done / failed, rate and ETA (no tqdm)."""

    def __init__(self, total: int, already: int = 0, stream=None, enabled: bool = True,
                 label: str = "sweep"):
        self.total, self.already, self.done, self.failed = total, already, 0, 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.label = label
        self.start = time.perf_counter()
        self._draw()

    def update(self, done: int, failed: int) -> None:
        self.done += done
        self.failed += failed
        self._draw()

    def _draw(self, end: str = "") -> None:
        if not self.enabled:
            return
        count = self.already + self.done
        frac = count / self.total if self.total else 1.0
        elapsed = time.perf_counter() - self.start
        left = self.total - count
        if self.done and left:
            eta = elapsed / self.done * left
            eta_text = f"ETA {int(eta // 60)}:{int(eta % 60):02d}"
        else:
            eta_text = "ETA --:--" if left else f"in {elapsed:.1f} s"
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        self.stream.write(f"\r{self.label} [{bar}] {count}/{self.total} runs, "
                          f"{self.failed} failed, {eta_text} " + end)
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _check_resume(table: Path, columns: tuple, prepared: list, resume: bool) -> list:
    """Rows already in ``table`` (validated against this sweep), or [] for a fresh table."""
    if not table.exists() or table.stat().st_size == 0:
        return []
    if not resume:
        raise SweepError(f"{table}: already exists; pass --resume to add only the missing runs, "
                         "or choose another --out")
    found, rows = read_rows(table)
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


def run_sweep(sweep: Sweep | str | Path, out: str | Path, *, workers: int = 2,
              scheduler: str | None = None, resume: bool = False, backend=None,
              progress: bool = True, batch_size: int | None = None, client_hook=None,
              summary: bool = True) -> SweepResult:
    """Run a sweep and write its table and summary into ``out``.

    Parameters
    ----------
    sweep : Sweep or path
        A parsed sweep or a sweep file.
    out : path
        Output folder (created).
    workers : int
        Local Dask workers (processes, one thread each); 0 runs serially in-process.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing Dask scheduler (then ``workers`` is unused).
    resume : bool
        Keep the runs already in ``out``'s table and execute only the missing ones.
    backend : optional
        Simulator backend (default :class:`RunnerBackend`).
    progress : bool
        Draw the progress bar on stderr.
    batch_size : int, optional
        Runs per Dask task (one FMU instantiation per task).
    client_hook : callable, optional
        Called with the Dask client once connected.
    summary : bool
        Write ``summary.md`` and figures.

    Raises
    ------
    SweepError
        For an invalid sweep file or an output folder holding another sweep, before any run.
    """
    t0 = time.perf_counter()
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    backend = backend or RunnerBackend()
    metrics = _metric_columns(sweep, backend)
    prepared = backend.prepare(sweep, expand(sweep))
    columns = (INDEX,) + sweep.input_columns + tuple(metrics) + TAIL_COLUMNS
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / TABLE_NAME
    existing = _check_resume(table, columns, prepared, resume)
    done = {int(r[INDEX]) for r in existing}
    todo = [p for p in prepared if p.point.index not in done]
    recorder = _Recorder(table, columns, metrics, prepared,
                         Progress(len(prepared), len(done), enabled=progress,
                                  label=f"sweep {sweep.name}"))
    try:
        _execute(backend, todo, recorder, workers=workers, scheduler=scheduler,
                 batch_size=batch_size, client_hook=client_hook)
    finally:
        recorder.close()
    rows = sorted(existing + recorder.rows, key=lambda r: int(r[INDEX]))
    write_table(table, columns, rows)
    wall = time.perf_counter() - t0
    summary_path = out / "summary.md"
    if summary:
        write_summary(summary_path, sweep, rows, metrics, wall_time=wall)
    return SweepResult(table=table, summary=summary_path, rows=rows, ran=len(recorder.rows),
                       failed=sum(r["status"] != "ok" for r in rows), wall_time_s=wall)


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
        self.bar.update(len(full), sum(r["status"] != "ok" for r in full))

    def close(self) -> None:
        self.writer.close()
        self.bar.close()


def _execute(backend, todo: list, record, **options) -> None:
    """Record the runs that cannot start as errors, execute the others."""
    invalid = [p for p in todo if p.error is not None]
    if invalid:
        record([dict(run=p.point.index, status="error", message=p.error, metrics={},
                     wall_time_s=0.0, worker="") for p in invalid])
    jobs = [(p.point.index, p.fmu, p.job) for p in todo if p.error is None]
    if jobs:
        execute(backend, jobs, record, **options)


def _cmd_sweep(args) -> int:
    if args.workers is not None and args.workers < 0:
        print(f"rvm1 sweep: --workers must be >= 0, got {args.workers}", file=sys.stderr)
        return 2
    out = args.out or str(Path("sweeps") / Path(args.file).stem)
    try:
        workers = (os.cpu_count() or 1) if args.workers is None else args.workers
        result = run_sweep(args.file, out, workers=workers,
                           scheduler=args.scheduler, resume=args.resume,
                           progress=not args.quiet, batch_size=args.batch_size)
    except SweepError as exc:
        print(f"rvm1 sweep: {exc}", file=sys.stderr)
        return 2
    print(f"{len(result.rows)} runs ({result.ran} run now, {result.failed} failed) in "
          f"{result.wall_time_s:.1f} s")
    print(f"table: {result.table}")
    print(f"summary: {result.summary}")
    return 0


def register(sub) -> None:
    """The ``sweep`` command."""
    p = sub.add_parser("sweep", help="Monte Carlo / gain-grid parameter study (Dask)",
                       description=__doc__.splitlines()[0])
    p.add_argument("file", help="sweep file (TOML), e.g. scenarios/gains.toml")
    p.add_argument("--out", help="output folder (default: sweeps/<file stem>)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local Dask workers (default: one per CPU core); 0 = serial, in this "
                       "process, no Dask")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="send the runs to an existing Dask scheduler")
    p.add_argument("--resume", action="store_true",
                   help="keep the runs already in the output table, run only the missing ones")
    p.add_argument("--batch-size", type=int, default=None,
                   help="runs per Dask task (each task instantiates the FMU once)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
