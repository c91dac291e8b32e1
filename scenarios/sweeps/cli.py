"""``rvm1 sweep FILE``: the command line of :func:`rvm1.scenarios.sweeps.study.run_sweep` (its
messages, exit rule and options), apart from the sweep's modules so that ``-h`` loads none
of them."""

from __future__ import annotations

import sys
from pathlib import Path

from rvm1.verbs import EXIT_FAILED, UsageError, add_verb

__all__ = ["EXIT_RULE", "register"]


def _print_dashboard(client) -> None:
    """Say where Dask's dashboard (task stream, worker load, progress) is, or why there is none."""
    from .workers import dashboard_available
    if dashboard_available() and client.dashboard_link:
        print(f"Dask dashboard: {client.dashboard_link}", file=sys.stderr)
    else:
        print("Dask dashboard: not available (it needs bokeh: pip install 'rvm1[dashboard]')",
              file=sys.stderr)


def _kept(out) -> str:
    """What a stopped sweep kept: its journaled runs, and how to go on."""
    from .table import TABLE_NAME, read_rows
    try:
        _, rows = read_rows(Path(out) / TABLE_NAME)
    except OSError:
        rows = []
    if not rows:
        return ""
    return (f"; the {len(rows)} finished runs are kept in {Path(out) / TABLE_NAME} "
            "(--resume runs the rest)")


def _cmd_sweep(args) -> int:
    from .study import run_sweep
    from .design import SweepError
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be >= 0, got {args.workers}")
    if args.batch_size is not None and args.batch_size < 1:
        # 0 or fewer runs per task would run nothing and still report success
        raise UsageError(f"--batch-size must be >= 1, got {args.batch_size}")
    out = args.out or str(Path("sweeps") / Path(args.file).stem)
    try:
        result = run_sweep(args.file, out, workers=args.workers,
                           scheduler=args.scheduler, resume=args.resume,
                           progress=not args.quiet, batch_size=args.batch_size,
                           client_hook=_print_dashboard, samples=args.samples)
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"rvm1 sweep: interrupted{_kept(out)}", file=sys.stderr)
        return 130
    except OSError as exc:                  # disk full, a folder made read-only meanwhile
        print(f"rvm1 sweep: stopped: {exc}{_kept(out)}", file=sys.stderr)
        return EXIT_FAILED
    refused = f", {result.refused} refused" if result.refused else ""
    print(f"{len(result.rows)} runs ({result.ran} run now{refused}, {result.failed} failed) in "
          f"{result.wall_time_s:.1f} s")
    print(f"table: {result.table}")
    print(f"summary: {result.summary}")
    return result.exit_status


#: ``rvm1 sweep``'s exit status (its ``--help`` and the README say it).
EXIT_RULE = ("Exit status: 0 when every run is ok or refused by design (status 'refused': a "
             "perturbed plant that is not physical, a step too long for the run's gains) and "
             "at least one is ok; 1 when a run failed (status 'error' or 'diverged') or none "
             "is ok; 2 for an input error found before any run (the sweep file, --out, "
             "--scheduler, a --resume that would mix results).")


def register(sub) -> None:
    """The ``sweep`` command."""
    p = add_verb(sub, "sweep", epilog=EXIT_RULE)
    p.add_argument("file", help="sweep file (TOML), e.g. scenarios/gains.toml")
    p.add_argument("--out", help="output folder (default: sweeps/<file stem>)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local Dask workers; 0 = serial, in this process, no Dask (default: "
                       "serial while the runs take under a minute in this process, where a "
                       "local cluster's start-up costs more than it saves; else one worker per "
                       "CPU core)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="send the runs to an existing Dask scheduler")
    p.add_argument("--samples", type=int, default=None, metavar="N",
                   help="random draws per grid point, replacing the file's sweep.samples "
                   "(e.g. --samples 8 for a quick look at a 200-sample study)")
    p.add_argument("--resume", action="store_true",
                   help="keep the runs already in the output table, run only the missing ones")
    p.add_argument("--batch-size", type=int, default=None,
                   help="runs per Dask task (a task's runs on the Python loop share one FMU "
                   "instance; default: batches of at most 25 runs, shrinking to single runs "
                   "at the end)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (there is none anyway when stderr is not a terminal)")
    p.set_defaults(func=_cmd_sweep)
