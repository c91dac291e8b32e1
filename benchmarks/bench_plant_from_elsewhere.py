"""What the fast loop costs on a plant FMU from elsewhere against the shipped one.

The plant from elsewhere is the shipped FMI 2.0 plant with its binary wrapped
(tests/plant_wrapper.py: every call forwarded to the original binary, the torques scaled
by 1 + 1e-4), named by path as a user would. Both run the paper's cad move on the default
loop over 15 s simulated (150 000 steps), interleaved, each pair in the same minute;
CPU time of the loop (``timing["loop_cpu"]``). Target: the wrapped plant's run costs at
most 1.3x the shipped FMU's (the median of the paired ratios).

Usage: python benchmarks/bench_plant_from_elsewhere.py [--duration S] [--pairs N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from rvm1.scenarios import RunSpec, run
from rvm1.scenarios.plants import fmu_path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from machine import describe  # noqa: E402
from plant_wrapper import wrap_plant_fmu  # noqa: E402

TARGET = 1.3


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=15.0, help="simulated time [s] (default 15)")
    parser.add_argument("--pairs", type=int, default=5, help="interleaved pairs (default 5)")
    args = parser.parse_args(argv)
    print(describe())
    shipped = fmu_path("native")
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_") as tmp:
        other = wrap_plant_fmu(shipped, Path(tmp) / "elsewhere.fmu", 1 + 1e-4)
        spec = RunSpec(duration=args.duration)
        steps = int(round(args.duration / spec.step))
        ratios, cost = [], {"shipped": [], "elsewhere": []}
        for _ in range(args.pairs):
            pair = {}
            for key, path in (("shipped", shipped), ("elsewhere", other)):
                result = run(spec.replace(fmu=str(path)))
                if result.status != "ok" or result.loop != "native":
                    raise SystemExit(f"{key}: {result.loop} loop {result.status}: {result.message}")
                pair[key] = result.timing["loop_cpu"]
                cost[key].append(pair[key] * 1e6 / steps)
            ratios.append(pair["elsewhere"] / pair["shipped"])
    for key, values in cost.items():
        print(f"{key:10s} fast loop: median {statistics.median(values):.3f} us/step "
              f"(min {min(values):.3f}, max {max(values):.3f}) over {steps} steps")
    ratio = statistics.median(ratios)
    print(f"elsewhere / shipped: median {ratio:.3f}x over {len(ratios)} pairs "
          f"(min {min(ratios):.3f}, max {max(ratios):.3f})")
    print(f"target: <= {TARGET:g}x: {'met' if ratio <= TARGET else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
