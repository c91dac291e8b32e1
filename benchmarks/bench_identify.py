"""Seconds of `rvm1 identify` on the README's recording, beside the target (issue 23: <= 10 s).

The recording is made first and not timed: `rvm1 run scenarios/excite.toml` (the README's
excitation: `rvm1 excite` with the README's limits, which are its defaults) on the cad
plant, 10.5 s at 1 kHz in run1.csv. Then the verb runs as a user runs it, a new process
each time (imports, reading the CSV, filters, fit, consistent set, report, writing):
`rvm1 identify run1.csv --out sim_arm.toml --torque-held 1e-4`, best and median of
--repeat runs. The load average is printed: on a shared machine the figure is an upper
bound.

Usage: python benchmarks/bench_identify.py [--repeat N] [--recording CSV]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RVM1 = [sys.executable, "-m", "rvm1.cli"]
TARGET_S = 10.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--recording", type=Path,
                        help="an existing run1.csv of scenarios/excite.toml (else made here)")
    args = parser.parse_args(argv)
    print(describe())
    with tempfile.TemporaryDirectory() as tmp:
        csv = args.recording
        if csv is None:
            subprocess.run(RVM1 + ["run", str(ROOT / "scenarios" / "excite.toml"), "--out",
                                   str(Path(tmp) / "excite")], check=True,
                           stdout=subprocess.DEVNULL)
            csv = Path(tmp) / "excite" / "run1.csv"
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            subprocess.run(RVM1 + ["identify", str(csv), "--out", str(Path(tmp) / "sim_arm.toml"),
                                   "--torque-held", "1e-4"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    best, median = min(times), statistics.median(times)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} cores)")
    print(f"rvm1 identify on the README's recording: best {best:.2f} s, median {median:.2f} s "
          f"of {args.repeat}; target <= {TARGET_S:g} s: {'met' if best <= TARGET_S else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
