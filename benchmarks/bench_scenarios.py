"""Wall time of the paper comparison (both sets, 1.5 s at 1e-4 s) per plant FMU kind.

Prints, for each FMU kind that is available (python, native; built if missing), the time
of the two runs of scenarios/paper.toml on one reused FMU and its split into the FMU
(set/step/get), the controller (output/update) and the runner (the rest of the loop,
setup and metrics). A cross run (controller model != plant set) shows the cost of
computing G(q) with ``rvm1.dynamics.gravity`` instead of reading the FMU's G output.

Usage: python benchmarks/bench_scenarios.py [--kinds python native] [--repeat N]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from rvm1 import dynamics, load
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios import FMUPlant, ScenarioError, fmu_path, run

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def _bench(plant, specs, repeat):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        results = [run(spec, plant) for spec in specs]
        wall = time.perf_counter() - t0
        if any(r.status != "ok" for r in results):
            raise SystemExit("; ".join(f"{r.name}: {r.message}" for r in results))
        if best is None or wall < best[0]:
            best = (wall, results)
    return best


def _line(label, wall, results, steps):
    parts = {k: sum(r.timing.get(k, 0.0) for r in results)
             for k in ("fmu", "controller", "runner", "setup", "metrics")}
    other = wall - sum(parts.values())
    share = "  ".join(f"{k} {v:6.3f} s ({100 * v / wall:4.1f} %)" for k, v in parts.items())
    print(f"{label:26s} {wall:7.3f} s  {steps / wall:9.0f} steps/s  {share}  "
          f"outside run() {other:.3f} s")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", nargs="+", default=["python", "native"])
    parser.add_argument("--repeat", type=int, default=3, help="best of N (native only)")
    args = parser.parse_args(argv)
    specs = load_scenario(SCENARIO).runs
    steps = sum(round(s.duration / s.step) for s in specs)
    print(f"paper comparison: {len(specs)} runs, {steps} communication steps in all")
    for kind in args.kinds:
        try:
            path = fmu_path(kind)
        except ScenarioError as exc:
            print(f"{kind}: not available ({exc})")
            continue
        with FMUPlant(path) as plant:
            repeat = args.repeat if kind == "native" else 1
            wall, results = _bench(plant, [s.replace(fmu=kind) for s in specs], repeat)
            _line(f"{kind} (G from FMU)", wall, results, steps)
            cross = [specs[0].replace(name="cad plant, solid model", controller_model="solid")]
            wall_c, results_c = _bench(plant, cross, repeat)
            _line(f"{kind} cross, 1 run", wall_c, results_c, steps // len(specs))
    robot = load("cad")
    q = np.array([0.2, 1.0, -1.2, 0.3, 0.1])
    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        dynamics.gravity(robot, q)
    print(f"rvm1.dynamics.gravity: {(time.perf_counter() - t0) / n * 1e6:.1f} us per call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
