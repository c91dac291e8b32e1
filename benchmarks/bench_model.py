"""Microseconds per call of M, C, G and forward dynamics, beside Pinocchio on the same states.

Usage: python benchmarks/bench_model.py [--calls N]
Pinocchio (test extra) is C++; the ratio says what the pure-Python model costs. Both are
timed in the same run over the same random states, alternating, so machine noise hits both.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import pinocchio as pin  # noqa: E402

import rvm1  # noqa: E402
from rvm1 import dynamics as dyn  # noqa: E402
from machine import describe  # noqa: E402
from pinocchio_oracle import build  # noqa: E402


def per_call_us(fn, states, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for s in states:
            fn(*s)
        best = min(best, (time.perf_counter() - t0) / len(states))
    return best * 1e6


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    print(describe())
    rng = np.random.default_rng(1)
    for name in ("cad", "solid"):
        robot = rvm1.load(name)
        model, _ = build(robot)
        data = model.createData()
        q, qd, tau = (rng.uniform(-2, 2, (args.calls, 5)) for _ in range(3))
        cases = [
            ("M", lambda q, qd, t: dyn.mass_matrix(robot, q), lambda q, qd, t: pin.crba(model, data, q)),
            ("C qd (+G for pin)", lambda q, qd, t: dyn.coriolis_vector(robot, q, qd),
             lambda q, qd, t: pin.nonLinearEffects(model, data, q, qd)),
            ("C matrix", lambda q, qd, t: dyn.coriolis_matrix(robot, q, qd),
             lambda q, qd, t: pin.computeCoriolisMatrix(model, data, q, qd)),
            ("G", lambda q, qd, t: dyn.gravity(robot, q),
             lambda q, qd, t: pin.computeGeneralizedGravity(model, data, q)),
            ("forward dynamics", lambda q, qd, t: dyn.forward_dynamics(robot, q, qd, t),
             lambda q, qd, t: pin.aba(model, data, q, qd, t)),
        ]
        states = list(zip(q, qd, tau))
        print(f"\nset {name}: microseconds per call (best of {args.repeat} x {args.calls})")
        print(f"{'function':20s} {'rvm1':>10s} {'pinocchio':>10s} {'ratio':>8s}")
        for label, ours, theirs in cases:
            a = per_call_us(ours, states, args.repeat)
            b = per_call_us(theirs, states, args.repeat)
            print(f"{label:20s} {a:10.2f} {b:10.2f} {a / b:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
