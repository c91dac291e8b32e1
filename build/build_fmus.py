"""Build every plant FMU into build/: pythonfmu and native (FMI 2.0 and 3.0), per shipped set.

Usage: python build/build_fmus.py [--out DIR]   (``make fmu`` runs this)
"""

import argparse
import sys
from pathlib import Path

from rvm1.artifacts import build_dir, mark_current
from rvm1.parameters import SHIPPED_SETS


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, type=Path,
                        help="output folder (default: rvm1.artifacts.build_dir(), the project's build/)")
    args = parser.parse_args(argv)
    out = args.out or build_dir()
    from rvm1.fmu_build import build_python_fmu
    from rvm1.native_build import build_native_fmu

    for params in SHIPPED_SETS:
        built = [build_python_fmu(params=params, out_dir=out)]
        built += [build_native_fmu(params=params, out_dir=out, fmi_version=version)
                  for version in (2, 3)]
        for fmu in built:
            mark_current(fmu)         # `rvm1 run` rebuilds an FMU whose sources have changed
            print(fmu)
    return 0


if __name__ == "__main__":
    sys.exit(main())
