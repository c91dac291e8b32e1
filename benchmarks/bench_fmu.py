"""Speed of the plant FMUs in the rvm1 host: doStep calls per second and real-time factor.

Each FMU runs the reference step (1e-4 s) through the per-step path the scenario runner
uses (``rvm1.scenarios.host.FMUHost.real_io``: the FMU's C functions via fmpy's ctypes
bindings): every step sets the five torques (gravity compensation of the start pose),
calls doStep and reads all 28 outputs. The pythonfmu
FMU is always measured in the same run, and every other FMU is reported relative to it.

Usage: python benchmarks/bench_fmu.py [FMU ...] [--seconds S] [--stop T]
(without FMU arguments: every build/RVM1Plant*.fmu; the pythonfmu one is built if missing)
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

Q0 = np.array([0.4, 0.7, -1.1, 0.5, 0.3])


def machine() -> str:
    """Platform, CPU model, cores, and the versions that matter for the figures."""
    import fmpy
    import pythonfmu
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{platform.platform()} | {cpu} | {os.cpu_count()} cores | Python "
            f"{platform.python_version()} | numpy {np.__version__} | fmpy {fmpy.__version__} | "
            f"pythonfmu {pythonfmu.__version__}")


def measure(path: Path, h: float, stop: float, seconds: float) -> dict:
    """Run one FMU for ``stop`` s of simulated time or ``seconds`` of wall time."""
    from rvm1.scenarios.host import FMUHost

    with FMUHost(path, "bench") as host:
        md = host.md
        host.initialize({f"q0[{i + 1}]": q for i, q in enumerate(Q0)})
        out_refs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
        io = host.real_io(out_refs, [f"tau[{i + 1}]" for i in range(5)])
        tau = host.get_real([f"G[{i + 1}]" for i in range(5)])
        outputs = np.empty(len(out_refs))
        n, t = 0, 0.0
        start = time.perf_counter()
        while t < stop - 0.5 * h:
            io.step(t, h, tau)
            io.read(outputs)
            n += 1
            t = n * h
            if n % 100 == 0 and time.perf_counter() - start > seconds:
                break
        wall = time.perf_counter() - start
    drift = float(np.max(np.abs(outputs[:5] - Q0)))
    return {"fmu": path.name, "fmi": md.fmiVersion, "tool": md.generationTool, "steps": n,
            "sim": t, "wall": wall, "rate": n / wall, "rtf": t / wall, "drift": drift}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fmus", nargs="*", type=Path, help="plant FMUs (default: build/RVM1Plant*.fmu)")
    parser.add_argument("--step", type=float, default=1e-4, help="communication step [s] (1e-4)")
    parser.add_argument("--stop", type=float, default=1.5, help="simulated time per FMU [s] (1.5)")
    parser.add_argument("--seconds", type=float, default=5.0,
                        help="wall-time cap per FMU [s]; a capped run reports its own span (5)")
    args = parser.parse_args(argv)

    from rvm1.scenarios import fmu_path
    reference = fmu_path("python")            # built if missing
    build = reference.parent
    missing = [p for p in args.fmus if not p.exists()]
    if missing:
        raise SystemExit(f"bench_fmu: no such FMU: {', '.join(map(str, missing))}")
    fmus = list(dict.fromkeys(p.resolve() for p in
                              [reference] + (args.fmus or sorted(build.glob("RVM1Plant*.fmu")))))

    print(f"machine: {machine()}")
    print(f"each doStep: set 5 torques, doStep(h = {args.step:g} s), get all outputs; "
          f"up to {args.stop:g} s simulated or {args.seconds:g} s wall per FMU")
    # FMUHost unpacks every FMU into a fresh folder: the pythonfmu library stays mapped
    # after freeInstance, and extracting over a loaded .so crashes the process
    results = [measure(path, args.step, args.stop, args.seconds) for path in fmus]
    base = next(r["rate"] for r in results if r["fmu"] == reference.name)
    print(f"{'FMU':34s} {'FMI':4s} {'steps':>6s} {'sim [s]':>8s} {'wall [s]':>8s} "
          f"{'doStep/s':>10s} {'RTF':>8s} {'x python':>9s} {'|q-q0| [rad]':>12s}")
    for r in results:
        print(f"{r['fmu']:34s} {r['fmi']:4s} {r['steps']:6d} {r['sim']:8.4f} {r['wall']:8.3f} "
              f"{r['rate']:10.0f} {r['rtf']:8.3f} {r['rate'] / base:9.1f} {r['drift']:12.2e}")
    print("RTF = simulated time / wall time (> 1: faster than real time); "
          "|q-q0| checks that the gravity hold kept the arm still")
    return 0


if __name__ == "__main__":
    sys.exit(main())
