"""Cost per communication step of the native closed loop against the Python loop.

Same scenario in both (RunSpec defaults: the paper's PD + G move, 1.5 s at h = 0.1 ms,
one RK4 substep), one run of each per case, over the native FMU: ``loop = "native"``
(controller and reference in C, the FMU stepped through its own FMI functions) and
``loop = "python"`` (the python-control
controller evaluated in Python each step, the FMU's set/doStep/getReal in one ctypes call
of the native library; docs/scenario.md, the Python loop). Cases: both parameter sets, a cross
case (the controller's G from the other set, native model terms in the Python loop),
pid_gravity and computed_torque. CPU (process) time of the loop only, setup and metrics
excluded, so that other load on the machine does not count.
Targets: native <= 3 us per step; the Python-controller path <= 10 us per step,
judged on every case. pid_gravity forced onto the Python path does not meet it: its
continuous state takes one RK4 step a sample, four calls of its updfcn and a dozen numpy
operations on top of the output's (the runner takes its native twin unless told not to).

Usage: python benchmarks/bench_native_loop.py [--duration S] [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rvm1.scenarios import RunSpec, run
from rvm1.scenarios.plants import fmu_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402

NATIVE_TARGET, PYTHON_TARGET = 3.0, 10.0     # us per step

CASES = {
    "pd_gravity cad": {},
    "pd_gravity solid": dict(plant_params="solid"),
    "pd_gravity cad, G of solid": dict(controller_model="solid"),
    "pid_gravity cad": dict(controller="pid_gravity"),
    "computed_torque solid, model cad": dict(plant_params="solid", controller="computed_torque",
                                             controller_model="cad"),
    "user ct.ss PD + G cad": dict(controller="bench_native_loop:pd_ss",
                                  controller_dir=str(Path(__file__).resolve().parent)),
}


def pd_ss(model, Kp=(18.0, 56.0, 20.0, 40.0, 6.0), Kd=(2.0, 8.0, 5.0, 2.0, 1.0)):
    """A user's controller as a python-control ``ss``: ``tau = Kp e + Kd edot + G`` with the
    plant's ``G`` input (static: D only), the paper's gains."""
    import control as ct
    import numpy as np
    Kp, Kd = np.diag(Kp), np.diag(Kd)
    D = np.hstack([Kp, Kd, -Kp, -Kd, np.eye(5)])
    names = [f"{g}[{i}]" for g in ("q_ref", "qd_ref", "q", "qd", "G") for i in range(1, 6)]
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 25)), np.zeros((5, 0)), D, inputs=names,
                 outputs=[f"tau[{i}]" for i in range(1, 6)])


def best_timing(spec: RunSpec, repeat: int) -> dict:
    """``timing`` of the best of ``repeat`` runs by CPU seconds [s] of the loop (``loop_cpu``)."""
    best = None
    for _ in range(repeat):
        result = run(spec)
        if result.status != "ok" or result.loop != spec.loop:
            raise SystemExit(f"{spec.name}: {result.loop} loop {result.status}: {result.message}")
        if best is None or result.timing["loop_cpu"] < best["loop_cpu"]:
            best = result.timing
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.5, help="simulated time [s] (default 1.5)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per case, best taken (default 1)")
    args = parser.parse_args(argv)
    print(describe())
    fmu_path("native")
    steps = int(round(args.duration / 1e-4))
    # the Python loop's split (its own estimate, wall time of one step in 16): FMU
    # set/doStep/get, controller output + update
    print(f"{'case':34s} {'native us/step':>15s} {'python us/step':>15s} {'python/native':>14s}"
          f" {'(fmu':>6s} {'ctrl)':>6s}")
    figures = {}
    for name, kw in CASES.items():
        spec = RunSpec(name=name, duration=args.duration, **kw)
        per_step = 1e6 / steps
        native = best_timing(spec.replace(loop="native"), args.repeat)["loop_cpu"] * per_step
        timing = best_timing(spec.replace(loop="python"), args.repeat)
        python = timing["loop_cpu"] * per_step
        figures[name] = native, python
        print(f"{name:34s} {native:15.2f} {python:15.2f} {python / native:13.1f}x"
              f" {timing['fmu'] * per_step:6.2f} {timing['controller'] * per_step:6.2f}")
    worst_native = max(native for native, _ in figures.values())
    over = [f"{name} {python:.2f}" for name, (_, python) in figures.items()
            if python > PYTHON_TARGET]
    print(f"target: native <= {NATIVE_TARGET:g} us/step (every case): "
          f"{'met' if worst_native <= NATIVE_TARGET else 'NOT met'}, worst {worst_native:.2f}")
    print(f"target: python <= {PYTHON_TARGET:g} us/step (every case): "
          + (f"NOT met for {'; '.join(over)}" if over else "met")
          + f"; met for {len(figures) - len(over)} of {len(figures)} cases")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
