"""Build every plant FMU into build/: pythonfmu and native (FMI 2.0 and 3.0), per shipped set.

Usage: python build/build_fmus.py [--out DIR] [--force]   (``make fmu`` runs this; an FMU
built from the installed sources is kept)
"""

import argparse
import sys
from pathlib import Path

from rvm1.artifacts import build_dir, fmu_filename, is_current, mark_current, sources_digest
from rvm1.parameters import SHIPPED_SETS


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, type=Path,
                        help="output folder (default: rvm1.artifacts.build_dir(), the project's build/)")
    parser.add_argument("--force", action="store_true",
                        help="rebuild every FMU (default: only those built from other sources)")
    args = parser.parse_args(argv)
    out = args.out or build_dir()
    from rvm1.fmu_build import build_python_fmu
    from rvm1.native_build import build_native_fmu

    digest = sources_digest()                 # reads every source once, not per FMU
    wanted = [(params, kind, version) for params in SHIPPED_SETS
              for kind, version in (("python", 2), ("native", 2), ("native", 3))]
    for params, kind, version in wanted:
        fmu = out / fmu_filename(kind, version, params)
        if is_current(fmu, digest) and not args.force:
            print(f"{fmu} (current)")
            continue
        if kind == "python":
            fmu = build_python_fmu(params=params, out_dir=out)
        else:
            fmu = build_native_fmu(params=params, out_dir=out, fmi_version=version)
        mark_current(fmu, digest)     # `rvm1 run` rebuilds an FMU whose sources have changed
        print(fmu)
    return 0


if __name__ == "__main__":
    sys.exit(main())
