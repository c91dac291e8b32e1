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

import dataclasses
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rvm1.fmu_interface import robot_from_values, start_values
from rvm1.parameters import ParameterError, load

from .sweep_design import Point, Sweep, SweepError, apply_sample, expand, load_sweep
from .sweep_exec import LOST, execute
from .sweep_report import write_summary
from .sweep_table import (INDEX, TABLE_NAME, TAIL_COLUMNS, TableWriter, format_value, read_rows,
                          write_table)

__all__ = ["SweepError", "Prepared", "SweepResult", "RunnerBackend", "plant_values",
           "point_inputs", "run_sweep", "register", "Progress"]


@dataclass(frozen=True)
class Prepared:
    """One run ready to execute: table inputs, FMU path, backend job, or why it cannot run."""

    point: Point
    inputs: dict
    fmu: str
    job: object
    error: str | None = None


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


def plant_values(base_values: dict, draws: dict) -> tuple:
    """Perturbed FMU parameter values and why they are invalid (or None).

    Returns
    -------
    values : dict
        ``{FMU variable: float}`` with the draws applied.
    error : str or None
        The :class:`rvm1.parameters.ParameterError` message if the perturbed set is not
        physically valid (e.g. an inertia tensor breaking the triangle inequality).
    """
    values = apply_sample(base_values, draws)
    try:
        robot_from_values(values)
    except ParameterError as exc:
        return values, f"invalid perturbed parameters: {exc}"
    return values, None


#: FMU start values that are not plant parameters (the scenario's initial state and
#: the integrator's substep are the runner's business).
_NOT_PLANT = ("tau[", "q0[", "qd0[", "h_max")
def _gains(spec, key: str, axis: str, sweep: Sweep) -> list:
    """The controller's gain vector ``key`` (``Kp``/``Kd``): the run's, or the factory's default."""
    import inspect

    import numpy as np

    from rvm1.controllers import ControllerError, resolve_factory

    if key in spec.controller_params:
        value = spec.controller_params[key]
    else:
        try:
            param = inspect.signature(resolve_factory(spec.controller)).parameters.get(key)
        except (ControllerError, TypeError, ValueError) as exc:
            raise SweepError(f"{sweep.path}: [grid.{axis}]: {exc}") from None
        if param is None or param.default is inspect.Parameter.empty:
            raise SweepError(f"{sweep.path}: [grid.{axis}]: controller {spec.controller!r} of run "
                             f"{spec.name!r} has no {key} gain to scale")
        value = param.default
    try:
        return [float(x) for x in np.atleast_1d(np.asarray(value, dtype=float))]
    except (TypeError, ValueError):
        raise SweepError(f"{sweep.path}: [grid.{axis}]: run {spec.name!r} has {key} = {value!r}, "
                         "expected numbers") from None


def point_inputs(point: Point, values: dict) -> dict:
    """The table's input cells of a run: grid settings, sample, perturbed values."""
    inputs = dict(point.settings)
    if point.sample is not None:
        inputs["sample"] = point.sample
    inputs.update({v: values[v] for v in point.draws})
    return inputs


class RunnerBackend:
    """The scenario runner (:func:`rvm1.scenarios.loop.run`) as a sweep backend.

    A job is ``(spec, values)``: the runner's ``RunSpec`` with this run's gains, step and
    duration, and the plant's FMU parameter values when they differ from a named set
    (perturbed), else None. The controller keeps the base run's model (its nominal set
    when the base says "the plant's"): a perturbation is unknown to the controller, the
    point of a robustness study.
    """

    def __init__(self):
        from .metrics import METRIC_NAMES
        self.metric_names = tuple(METRIC_NAMES)

    # ---------------------------------------------------------------- submitting side
    def prepare(self, sweep: Sweep, points: list) -> list:
        from .config import load_scenario
        from .plants import fmu_path
        from .spec import ScenarioError

        try:
            runs = {s.name: s for s in load_scenario(sweep.scenario).runs}
        except ScenarioError as exc:
            raise SweepError(f"{sweep.path}: [sweep.scenario]: {exc}") from None
        wanted = sweep.grid.get("run") or ((sweep.run,) if sweep.run else None)
        if wanted is None:
            if len(runs) != 1:
                raise SweepError(f"{sweep.path}: [sweep.run]: expected the name of one run of "
                                 f"{sweep.scenario} ({', '.join(runs)})")
            wanted = tuple(runs)
        key = "grid.run" if "run" in sweep.grid else "sweep.run"
        for name in wanted:
            if name not in runs:
                raise SweepError(f"{sweep.path}: [{key}]: expected one of {', '.join(runs)}, "
                                 f"got {name!r}")
        changes = {k: sweep.overrides[k] for k in ("duration", "step") if k in sweep.overrides}
        fmus = {}

        def resolve_fmu(kind):
            if kind not in fmus:
                try:
                    fmus[kind] = str(fmu_path(kind))
                except ScenarioError as exc:
                    raise SweepError(f"{sweep.path}: [sweep.fmu]: {exc}") from None
            return fmus[kind]

        bases = {}
        for name in wanted:
            spec = runs[name].replace(**changes)
            if "fmu" in sweep.overrides:
                spec = spec.replace(fmu=sweep.overrides["fmu"])
            gains = {k: _gains(spec, k, axis, sweep)
                     for axis, k in (("kp_scale", "Kp"), ("kd_scale", "Kd")) if axis in sweep.grid}
            bases[name] = (spec, gains, resolve_fmu(spec.fmu))
        sets = {}

        def set_values(params):
            if params not in sets:
                try:
                    sets[params] = {k: v for k, v in start_values(load(params)).items()
                                    if not k.startswith(_NOT_PLANT)}
                except ParameterError as exc:
                    raise SweepError(f"{sweep.path}: [grid.params]: {exc}") from None
            return sets[params]

        out = []
        for point in points:
            settings = point.settings
            spec, gains, fmu = bases[settings.get("run", wanted[0])]
            nominal = settings.get("params", spec.plant_params)
            values, error = (set_values(nominal), None) if not point.draws else \
                plant_values(set_values(nominal), point.draws)
            params = dict(spec.controller_params)
            for axis, k in (("kp_scale", "Kp"), ("kd_scale", "Kd")):
                if axis in settings:
                    params[k] = [settings[axis] * g for g in gains[k]]
            poses = {}
            for which in ("initial", "final"):
                position = list(getattr(spec, which).position)
                for k, c in enumerate("xyz"):
                    position[k] = settings.get(f"{which}_{c}", position[k])
                poses[which] = dataclasses.replace(getattr(spec, which), position=tuple(position))
            spec = spec.replace(
                plant_params=nominal, controller_params=params, **poses,
                controller_model=spec.controller_model or nominal,
                **{k: settings[k] for k in ("step", "duration") if k in settings})
            job = (spec, values if point.draws else None)
            out.append(Prepared(point, point_inputs(point, values), fmu, job, error))
        return out

    # ------------------------------------------------------------------- worker side
    def open_plant(self, fmu_path: str):
        from .plants import FMUPlant
        return FMUPlant(fmu_path)

    def close_plant(self, plant) -> None:
        plant.close()

    def run(self, job, fmu_path: str, plant):
        from .loop import run
        spec, values = job
        spec = spec.replace(fmu=fmu_path)
        if values is not None:
            spec = spec.replace(plant_params=robot_from_values(values, name="perturbed"))
        result = run(spec, plant=plant)
        return result.status, result.message or "", result.metrics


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
