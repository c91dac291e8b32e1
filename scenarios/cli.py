"""``rvm1 run SCENARIO [--out DIR] [--fmu KIND]``: run a scenario file, write its results."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["register", "main_run"]


def main_run(args) -> int:
    """Run every run of the scenario on one reused FMU; exit 0 only if all are ``ok``."""
    from .config import load_scenario
    from .report import write_results
    from .loop import run
    from .plants import FMUPlant, fmu_path
    from .spec import ScenarioError

    try:
        scenario = load_scenario(args.scenario)
        runs = [r.replace(fmu=args.fmu) if args.fmu else r for r in scenario.runs]
        plants = {}
        results = []
        try:
            for spec in runs:
                if spec.fmu not in plants:
                    plants[spec.fmu] = FMUPlant(fmu_path(spec.fmu))
                result = run(spec, plants[spec.fmu], progress=not args.quiet)
                results.append(result)
                line = f"{spec.name}: {result.status}"
                if result.status == "ok":
                    line += (f"  RMS joint error {result.metrics['rms_joint_error'] * 1e3:.4g} mrad,"
                             f" max tool error {result.metrics['max_tool_error'] * 1e3:.4g} mm,"
                             f" {result.timing['total']:.2f} s")
                else:
                    line += f"  {result.message}"
                print(line)
        finally:
            for plant in plants.values():
                plant.close()
    except ScenarioError as exc:
        print(f"rvm1 run: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("results") / Path(args.scenario).stem
    record_every = args.record_every or scenario.record_every
    files = write_results(results, out, title=scenario.title, source=str(args.scenario),
                          record_every=record_every)
    print(f"wrote {out}: {len(files['csv'])} CSV, {len(files['npz'])} full-rate .npz, "
          f"{len(files['figures'])} figures, "
          f"{files['summary_md'].name}, {files['summary_json'].name}")
    from .html_report import write_views
    views = write_views(out)
    for key in ("animation", "page"):
        if views[key]:
            print(f"wrote {views[key]}")
    for note in views["notes"]:
        print(f"rvm1 run: {note}", file=sys.stderr)
    return 0 if all(r.status == "ok" for r in results) else 1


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
    p = sub.add_parser("run", help="co-simulate a scenario file (controllers + plant FMU)")
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--out", help="results folder (default results/<scenario name>)")
    p.add_argument("--fmu", help="plant FMU for every run: python, native or a path "
                                 "(overrides the file's fmu key)")
    p.add_argument("--record-every", type=_whole_number, metavar="N",
                   help="keep every N-th sample in the CSVs (default: the file's record_every, "
                        "else samples 1 ms apart); the .npz files keep every sample")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main_run)
