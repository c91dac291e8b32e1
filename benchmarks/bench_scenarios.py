"""Wall time of the paper comparison (both sets, 1.5 s at 1e-4 s) per plant FMU kind.

Prints, for each FMU kind that is available (python, native; built if missing), the time
of the two runs of scenarios/paper.toml on one reused FMU and its split into the FMU
(set/step/get), the controller (output/update) and the runner (the rest of the loop,
setup and metrics). A cross run (controller model != plant set) shows the cost of
computing G(q) with ``rvm1.dynamics.gravity`` instead of reading the FMU's G output.

The ``files`` part runs ``rvm1 run`` on a one-run scenario of ``--long`` seconds (the
paper's run "cad", 15 s by default) in a fresh process and prints what it writes (bytes
per file) and its peak memory (maximum resident set of the process and of its forked
drawing worker, as ``/usr/bin/time -v`` gives it) beside the process
``python -c "import control, fmpy"`` (the imports alone), with issue 27's targets: at
most 30 MB written and 150 MiB peak.

Usage: python benchmarks/bench_scenarios.py [--parts timing,files] [--kinds python native]
                                            [--repeat N] [--long S]
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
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


def _peak_rss(cmd, cwd) -> float:
    """Run ``cmd``; its peak resident set [MiB] (the largest of it and its children)."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"bench_scenarios: {' '.join(map(str, cmd))} failed:\n{err}")
    return usage.ru_maxrss / 1024          # Linux: kilobytes


def files_part(seconds: float) -> None:
    """Bytes written and peak memory of ``rvm1 run`` on one run of ``seconds``."""
    text = SCENARIO.read_text().replace("duration = 1.5", f"duration = {seconds!r}")
    text = text[:text.index('[[run]]\nname = "solid"')]       # the run "cad" only
    exe = Path(sys.executable).with_name("rvm1")
    rvm1 = str(exe) if exe.is_file() else shutil.which("rvm1")
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_") as tmp:
        tmp = Path(tmp)
        (tmp / "long.toml").write_text(text)
        floor = _peak_rss([sys.executable, "-c", "import control, fmpy"], tmp)
        peak = _peak_rss([rvm1, "run", "long.toml", "--quiet", "--out", "out"], tmp)
        sizes = {p.name: p.stat().st_size for p in sorted((tmp / "out").iterdir())}
    total = sum(sizes.values())
    step = load_scenario(SCENARIO).runs[0].step
    print(f"\n[files] rvm1 run, one run of {seconds:g} s at {1e3 * step:g} ms (the paper's "
          f"'cad'); load average {os.getloadavg()[0]:.2f}")
    for name, size in sizes.items():
        print(f"  {name:28s} {size / 1e6:8.2f} MB")
    print(f"target: written <= 30 MB: {total / 1e6:.1f} MB: "
          f"{'met' if total <= 30e6 else 'NOT met'}")
    print(f"target: peak memory <= 150 MiB: {peak:.0f} MiB (the imports alone: "
          f"{floor:.0f} MiB): {'met' if peak <= 150 else 'NOT met'}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", nargs="+", default=["python", "native"])
    parser.add_argument("--repeat", type=int, default=3, help="best of N (native only)")
    parser.add_argument("--parts", default="timing,files")
    parser.add_argument("--long", type=float, default=15.0,
                        help="simulated time of the files part's run [s] (default 15)")
    args = parser.parse_args(argv)
    parts = args.parts.split(",")
    unknown = set(parts) - {"timing", "files"}
    if unknown:
        parser.error(f"--parts: unknown {', '.join(sorted(unknown))} (timing, files)")
    if "timing" in parts:
        timing_part(args)
    if "files" in parts:
        files_part(args.long)
    return 0


def timing_part(args):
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


if __name__ == "__main__":
    sys.exit(main())
