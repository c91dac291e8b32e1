"""Sweep throughput: runs per second serially and on 1 and 2 local Dask workers.

Runs a Monte Carlo sweep of ``--runs`` short runs (paper.toml run "cad", +-10 % on every
link mass, ``--duration`` seconds each) and prints, per execution mode:

* runs/s and the speed-up over one worker (ideal: the number of workers, at most the
  number of cores);
* the mean wall time of one run as the worker measured it (the run itself);
* the per-run overhead beyond the run itself: ``(workers x wall - sum of run times) / runs``
  (task scheduling, FMU shipping, one FMU instance per batch on the Python loop, none on
  the native loop, result transfer, table writing), with the cluster already running; the
  cluster's start-up is printed apart.

Usage::

    python benchmarks/bench_sweep.py [--runs 200] [--duration 0.02] [--fmu native|python|PATH]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from rvm1.scenarios.sweeps import study as sw
from rvm1.scenarios import fmu_path

PAPER = Path(sw.__file__).resolve().parent / "paper.toml"


def sweep_file(folder: Path, runs: int, duration: float, fmu: Path) -> Path:
    path = folder / "bench.toml"
    path.write_text(f"""[sweep]
name = "bench"
scenario = "{PAPER}"
run = "cad"
fmu = "{fmu}"
seed = 1
samples = {runs}
duration = {duration}
metrics = ["rms_joint_error", "max_tool_error"]
[[perturb]]
target = "mass"
relative = 0.1
""")
    return path


def measure(path, out: Path, workers: int, batch_size: int | None):
    """Wall time [s], per-run times [s] and cluster start-up [s] of one sweep."""
    from rvm1.scenarios.sweeps.workers import local_cluster

    cluster, startup = None, 0.0
    if workers:
        t0 = time.perf_counter()
        cluster = local_cluster(workers)
        startup = time.perf_counter() - t0
    try:
        result = sw.run_sweep(path, out, workers=0,
                              scheduler=cluster.scheduler_address if cluster else None,
                              progress=False, summary=False, batch_size=batch_size)
    finally:
        if cluster is not None:
            cluster.close()
    run_times = [float(r["wall_time_s"]) for r in result.rows]
    bad = [r for r in result.rows if r["status"] != "ok"]
    if bad:
        raise SystemExit(f"bench: {len(bad)} runs failed, e.g. {bad[0]['message']}")
    return result.wall_time_s, run_times, startup


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--duration", type=float, default=0.02, help="simulated time per run [s]")
    parser.add_argument("--fmu", default=None,
                        help="native, python or an FMU path (default: native if built, else python)")
    parser.add_argument("--workers", default="0,1,2", help="modes to time; 0 = serial, no Dask")
    parser.add_argument("--batch-size", type=int, default=None)
    args = parser.parse_args(argv)
    kind = args.fmu or ("native" if fmu_path("native", build=False).is_file() else "python")
    fmu = fmu_path(kind)
    modes = [int(w) for w in args.workers.split(",")]
    print(f"bench_sweep: {args.runs} runs of {args.duration} s at 0.1 ms steps, FMU {fmu} "
          f"({kind}); {os.cpu_count()} CPU cores")
    print(f"{'mode':>10} {'wall s':>8} {'runs/s':>8} {'speed-up':>9} {'run ms':>8} "
          f"{'overhead ms/run':>16} {'cluster start s':>16}")
    base_rate = None
    with tempfile.TemporaryDirectory(prefix="rvm1_bench_") as tmp:
        tmp = Path(tmp)
        path = sweep_file(tmp, args.runs, args.duration, fmu)
        for workers in modes:
            wall, run_times, startup = measure(path, tmp / f"out{workers}", workers,
                                               args.batch_size)
            rate = args.runs / wall
            if workers == 1:
                base_rate = rate
            overhead = (max(1, workers) * wall - sum(run_times)) / args.runs
            speed = f"{rate / base_rate:.2f}" if base_rate and workers >= 1 else "-"
            label = "serial" if workers == 0 else f"{workers} worker" + ("s" if workers > 1 else "")
            print(f"{label:>10} {wall:8.2f} {rate:8.1f} {speed:>9} "
                  f"{1e3 * sum(run_times) / len(run_times):8.2f} {1e3 * overhead:16.2f} "
                  f"{startup:16.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
