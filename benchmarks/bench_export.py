"""The paper comparison (scenarios/paper.toml, runs cad and solid) through the closed-loop FMUs.

Builds each run's closed-loop FMU (FMI 2.0; the same one `rvm1 export` writes), then times,
both runs together, the stepping in three importers' ways:

* per sample: one doStep of h = 0.1 ms and a read of q, qd per communication point, through
  the FMU's C functions (ctypes, preallocated arrays; the way a co-simulation master calls);
* one call: a single doStep over the whole 1.5 s (the FMU takes the 15 000 samples inside);
* fmpy.simulate_fmu with output_interval = h, recording q at every point (total time);

with, as a baseline of the call overhead, the plant FMU alone driven per step the same way;

and, in the same run, `rvm1 run`'s loop time for the same two runs. The largest
difference of q from `rvm1 run` over every communication point is printed too.

Usage: python benchmarks/bench_export.py [--build DIR]   (target: per-sample stepping of
both runs < 0.2 s on this machine)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from rvm1.component_build import build_component_fmu
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.exports.export import run_stem
from rvm1.scenarios.exports.components import closed_loop_component, controller_law
from rvm1.scenarios.host import FMUHost
from rvm1.scenarios.loop import _prepare, run
from rvm1.scenarios.plants import fmu_path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402

Q = [f"q[{i}]" for i in range(1, 6)]
QD = [f"qd[{i}]" for i in range(1, 6)]


def _build(spec, out):
    plant_robot, _, _, sampled, _, ref, q0 = _prepare(spec)
    c = closed_loop_component(f"RVM1Loop_{run_stem(spec.name)}_fmi2", controller_law(sampled), ref,
                              plant_robot, q0, spec.h_max, spec.step, spec.duration)
    return build_component_fmu(c, out, 2)


def _per_sample(fmu, spec):
    n = int(round(spec.duration / spec.step))
    with FMUHost(fmu, "bench") as host:
        host.initialize({}, 0.0)
        io = host.real_io(host.refs(Q + QD), [])
        rows = np.empty((n + 1, 10))
        t0 = time.perf_counter()
        io.read(rows[0])
        for k in range(n):
            io.step(k * spec.step, spec.step, ())
            io.read(rows[k + 1])
        return time.perf_counter() - t0, rows[:, :5]


def _plant_alone(spec):
    """Baseline of the same calls: the plant FMU with a constant torque, per step."""
    n = int(round(spec.duration / spec.step))
    with FMUHost(fmu_path("native"), "plant") as host:
        host.initialize({}, 0.0)
        io = host.real_io(host.refs(Q + QD), host.refs([f"tau[{i}]" for i in range(1, 6)]))
        row, tau = np.empty(10), np.zeros(5)
        t0 = time.perf_counter()
        io.read(row)
        for k in range(n):
            io.step(k * spec.step, spec.step, tau)
            io.read(row)
        return time.perf_counter() - t0


def _one_call(fmu, spec):
    with FMUHost(fmu, "bench") as host:
        host.initialize({}, 0.0)
        t0 = time.perf_counter()
        host.do_step(0.0, spec.duration)
        elapsed = time.perf_counter() - t0
        return elapsed, host.get_real(Q)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", type=Path, help="folder for the FMUs (default: a temporary one)")
    args = parser.parse_args(argv)
    specs = load_scenario(ROOT / "scenarios" / "paper.toml").runs
    print(describe())
    with tempfile.TemporaryDirectory() as tmp:
        out = args.build or Path(tmp)
        fmus = {s.name: _build(s, out) for s in specs}
        totals = {"per_sample": 0.0, "one_call": 0.0, "fmpy": 0.0, "rvm1_run": 0.0, "plant": 0.0}
        worst = 0.0
        for spec in specs:
            result = run(spec)
            expected = np.stack([result.signals[n] for n in Q], 1)
            totals["rvm1_run"] += result.timing["total"]
            dt, q = _per_sample(fmus[spec.name], spec)
            totals["per_sample"] += dt
            totals["plant"] += _plant_alone(spec)
            worst = max(worst, float(np.abs(q - expected).max()))
            dt, q_end = _one_call(fmus[spec.name], spec)
            totals["one_call"] += dt
            worst = max(worst, float(np.abs(q_end - expected[-1]).max()))
            t0 = time.perf_counter()
            res = simulate_fmu(str(fmus[spec.name]), step_size=spec.step, stop_time=spec.duration,
                               output_interval=spec.step, output=Q)
            totals["fmpy"] += time.perf_counter() - t0
            worst = max(worst, float(np.abs(np.stack([res[n] for n in Q], 1) - expected).max()))
    n = sum(int(round(s.duration / s.step)) for s in specs)
    print(f"paper comparison (runs {', '.join(s.name for s in specs)}, {n} samples in all) "
          "through the closed-loop FMUs (FMI 2.0):")
    print(f"  per-sample doStep + read q, qd (ctypes): {totals['per_sample']:.3f} s "
          f"({totals['per_sample'] / n * 1e6:.2f} us/sample; target < 0.2 s)")
    print(f"  the plant FMU alone, same calls (+ set tau): {totals['plant']:.3f} s")
    print(f"  one doStep over each run:                {totals['one_call']:.3f} s")
    print(f"  fmpy.simulate_fmu, q at every point:     {totals['fmpy']:.3f} s")
    print(f"  rvm1 run (total of both runs):           {totals['rvm1_run']:.3f} s")
    print(f"  max |q_FMU - q_rvm1 run| over every communication point: {worst:.3g} rad")
    print(f"  load average during the run: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
