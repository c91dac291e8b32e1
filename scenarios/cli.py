"""``rvm1 run SCENARIO [--out DIR] [--fmu KIND]``: run a scenario file, write its results."""

from __future__ import annotations

import sys
from pathlib import Path

from rvm1.verbs import EXIT_FAILED, EXIT_OK, UsageError, add_verb, heavy_imports

from .durable import releasing

__all__ = ["register", "main_run", "is_paper_scenario", "PAPER_SCENARIO"]


#: The shipped scenario that reproduces the paper's figures (its figures cite them).
PAPER_SCENARIO = Path(__file__).resolve().parent / "paper.toml"


def is_paper_scenario(path) -> bool:
    """Whether ``path`` is the shipped ``paper.toml`` (not a user's copy or own scenario)."""
    return Path(path).resolve() == PAPER_SCENARIO


def main_run(args) -> int:
    """Run every run of the scenario on one reused FMU; exit 0 only if all are ``ok``.

    The results folder is checked before anything runs; each run's files and the summaries
    are written (atomically) as the run finishes, so Ctrl-C or a crash keeps finished runs.
    They are written by a second thread while the next run steps in C (which releases the
    GIL); after the last run the forked half of the drawing starts before its files are
    written (:class:`~rvm1.scenarios.reports.drawing.Drawing`). Once a run has finished, Ctrl-C
    waits until its files and the summaries are written
    (:func:`~rvm1.scenarios.interrupts.deferred_interrupt`), and the page is written only
    once the summaries it shows are.
    """
    with heavy_imports():
        # python-control first: imported after the modules below, the same set loads
        # ~0.1-0.15 s slower (measured in whole `rvm1 run` processes; the time goes to the
        # bodies of numpy.f2py and scipy modules; the cause is not pinned down)
        import control  # noqa: F401

        from .config import load_scenario
        from .durable import prepare_results_dir
        from .loop import run
        from .interrupts import deferred_interrupt
        from .reports.drawing import Drawing
        from .reports.results import csv_name, summary_document, write_run_files, write_summaries
        from .spec import ScenarioError

    results, runs, out, drawing = [], [], None, None
    saved = []                   # runs whose files are written
    try:
        scenario = load_scenario(args.scenario)
        runs = [r.replace(fmu=args.fmu) if args.fmu else r for r in scenario.runs]
        _check_file_names([r.name for r in runs], csv_name)
        out = Path(args.out) if args.out else Path("results") / Path(args.scenario).stem
        try:
            prepare_results_dir(out, overwrite=args.overwrite)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
        source = str(args.scenario)
        every = args.record_every or scenario.record_every

        def save(result, done):
            if result.time.size:
                write_run_files(result, out, every)
            write_summaries(done, out, scenario.title, source)
            saved.append(result.name)

        plants = {}          # FMUs opened by runs on the Python loop, reused by later ones
        writer = _Background()
        try:
            for k, spec in enumerate(runs):
                result = run(spec, progress=not args.quiet, fmus=plants)
                # from here the run is finished: Ctrl-C waits until its files are written
                with deferred_interrupt():
                    writer.wait()
                    results.append(result)
                    print(_line(result), flush=True)
                    if k < len(runs) - 1:
                        writer.start(save, result, list(results))
                        continue
                    drawing = Drawing(results, out, paper=is_paper_scenario(args.scenario),
                                      animation=not args.no_animation,
                                      summary=summary_document(results, scenario.title, source))
                    save(result, results)
                    drawing.release()
        except BaseException:
            writer.join()
            if drawing is not None:
                if len(saved) == len(runs):
                    drawing.close()         # the worker's page lists what the summaries do
                else:
                    drawing.cancel()        # it would list a run the summaries do not
            raise
        finally:
            writer.join()
            for plant in plants.values():
                plant.close()
        views = drawing.finish()
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        if runs and len(saved) == len(runs):
            print(f"rvm1 run: interrupted while drawing the figures; every run finished and "
                  f"its files and the summaries are in {out} (`rvm1 animate {out} --html` "
                  "draws the views)", file=sys.stderr)
        else:
            print(f"rvm1 run: interrupted; {len(results)} of {len(runs)} runs finished"
                  f"{_kept(saved, out)}", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"rvm1 run: writing the results in {out} failed: {exc}{_kept(saved, out)}",
              file=sys.stderr)
        return EXIT_FAILED
    n_csv = sum(1 for r in results if r.time.size)
    print(f"wrote {out}: {n_csv} CSV, {n_csv} full-rate .npz, {len(views['figures'])} figures, "
          "summary.md, summary.json")
    for key in ("animation", "page"):
        if views[key]:
            print(f"wrote {views[key]}")
    for note in views["notes"]:
        print(f"rvm1 run: {note}", file=sys.stderr)
    return EXIT_OK if all(r.status == "ok" for r in results) else EXIT_FAILED


class _Background:
    """At most one call at a time in a second thread; its exception is raised by :meth:`wait`.

    Only between runs: :meth:`wait` ends the thread, so that the drawing's fork sees this
    process with one thread.
    """

    def __init__(self):
        self._thread, self._error = None, None

    def start(self, fn, *args):
        import threading

        def call():
            try:
                fn(*args)
            except BaseException as exc:        # noqa: BLE001 - raised again by wait()
                self._error = exc

        self._thread = threading.Thread(target=call, name="rvm1-run-files")
        self._thread.start()

    def join(self):
        """Wait for the call (an interrupt never cuts a file off half written)."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def wait(self):
        """:meth:`join`, then raise the call's exception if it raised one."""
        self.join()
        error, self._error = self._error, None
        if error is not None:
            raise error


def _kept(saved, out) -> str:
    return f"; the files of {len(saved)} are kept in {out}" if saved else ""


def _line(result) -> str:
    line = f"{result.name}: {result.status}"
    if result.status == "ok":
        return line + (f"  RMS joint error {result.metrics['rms_joint_error'] * 1e3:.4g} mrad,"
                       f" max tool error {result.metrics['max_tool_error'] * 1e3:.4g} mm,"
                       f" {result.timing['total']:.2f} s")
    return line + f"  {result.message}"


#: Longest results file name [bytes]: file systems allow 255, and the temporary name an
#: atomic write uses (``.NAME.XXXXXXXX.tmp``) is 14 longer.
MAX_FILE_NAME = 200


def _check_file_names(names, file_name) -> None:
    """Refuse run names that would share a results file (``a b`` and ``a_b``), make a
    hidden file (only characters that are replaced: ``.csv``) or one too long to write,
    before any run."""
    from .spec import ScenarioError

    seen = {}
    for name in names:
        if file_name(name).startswith("."):
            raise ScenarioError(f"run {name!r}: its results file would be the hidden file "
                                f"{file_name(name)!r} (only letters A-Z, a-z, digits, '_', '.', "
                                "'-' are kept); add some to the name")
        if len(file_name(name).encode()) > MAX_FILE_NAME:
            raise ScenarioError(f"run {name[:40]!r}...: its results file name would be "
                                f"{len(file_name(name).encode())} bytes long; shorten the name "
                                f"(at most {MAX_FILE_NAME} bytes)")
        other = seen.setdefault(file_name(name), name)
        if other != name:
            raise ScenarioError(f"runs {other!r} and {name!r} would both write "
                                f"{file_name(name)}; rename one")


def _whole_number(text: str) -> int:
    import argparse
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def register(sub):
    """The ``run`` subcommand."""
    p = add_verb(sub, "run")
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--out", help="results folder (default results/<scenario name>)")
    p.add_argument("--fmu", help="plant FMU for every run: python, native or a path "
                                 "(overrides the file's fmu key)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (there is none anyway when stderr is not a terminal)")
    p.add_argument("--no-animation", action="store_true",
                   help="skip the 3D replay GIF; `rvm1 animate RESULTS` draws it later")
    p.add_argument("--overwrite", action="store_true",
                   help="replace earlier results in --out (otherwise a folder holding "
                        "results is refused)")
    p.add_argument("--record-every", type=_whole_number, metavar="N",
                   help="keep every N-th sample in the CSVs (default: the file's record_every, "
                        "else samples 1 ms apart); the .npz files keep every sample")
    # the results folder main_run locks (prepare_results_dir) is free again when it returns
    p.set_defaults(func=releasing(main_run))
