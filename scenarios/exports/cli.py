"""``rvm1 export SCENARIO --out DIR``: each run as a closed-loop FMU and an SSP (docs/export.md)."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["register", "main_export"]


def main_export(args) -> int:
    """Export every run; exit 0 if all were exported, 1 if some were refused or writing failed,
    2 on a bad file or --out."""
    from rvm1.verbs import EXIT_FAILED, UsageError
    from rvm1.native_build import NativeBuildError

    from .export import export_scenario
    from ..spec import ScenarioError

    out = Path(args.out) if args.out else Path("build") / Path(args.scenario).stem

    def report(name, result):
        if "error" in result:
            print(f"{name}: not exported: {result['error']}")
        else:
            files = [p.name for p in result["closed_loop"].values()] + [result["ssp"].name]
            files += [result["ssp_loop"].name] if "ssp_loop" in result else []
            print(f"{name}: {', '.join(files)}")

    try:
        done = export_scenario(args.scenario, out, progress=report)
    except (ScenarioError, NativeBuildError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:           # a full disk: no input error; each run is whole or absent
        print(f"rvm1 export: writing {exc.filename or out} failed: {exc.strerror or exc}; "
              "runs exported before are kept", file=sys.stderr)
        return EXIT_FAILED
    print(f"wrote {out} ({out / 'manifest.json'})")
    return 0 if all("error" not in r for r in done.values()) else 1


def register(sub):
    """The ``export`` subcommand."""
    from rvm1.verbs import add_verb

    from ..durable import releasing
    p = add_verb(sub, "export")
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--out", help="output folder (default build/<scenario name>)")
    p.set_defaults(func=releasing(main_export))
