"""Held-out torque accuracy of `rvm1 identify` under issue 23's conditions, beside the truth's.

The truth is the cad set perturbed (each link's mass and inertia scaled by 1 + U(-p, p),
its CoM moved by U(-p, p) x 0.05 m per axis; ``--perturb`` p, default 0.2) with viscous
and Coulomb friction, the model's law. Two recordings of the README's excitation
(``scenarios/excite.toml``):

(a) angles only, 1 kHz: the scenario run on the truth's plant (native FMU, computed
    torque on the truth, 0.1 ms step: torques held over it), its 10 kHz samples kept
    every tenth; angles plus white noise ``--sigma-q`` then quantised to ``--quantum``
    (an encoder), torques plus white noise ``--sigma-tau``; identified as the README
    does (`--torque-held 1e-4`, everything else default), once per angle noise level.
(b) closed loop, 100 Hz (tests/closed_loop_recording.py): a computed-torque controller
    on the solid set runs every 10 ms on the measured angles (noise ``--closed-factor`` x
    the quantum) and its torque is held until the next sample; recorded torques with
    ``--closed-factor`` x ``--sigma-tau``; identified with ``--closed-loop`` (torque held
    one sample).

Printed per case, for the identified set, the truth and the shipped cad set:

* **measured**: the overall held-out figure `rvm1 identify` reports (RMS over all joints
  and held-out samples of the torque error over the RMS of the torques, along the
  *measured* motion, against the measured torques, both parallel-filtered), and the
  data's floor (the held-out samples' own least-squares fit: no set does better);
* **noise-free**: the same figure along the *true* held-out motion (the excitation's
  last quarter, q, qd, qdd exact) against the truth's torques: what the set predicts,
  without the recording's noise; the truth scores 0.

and each against the target (0.1 % angles only, 0.5 % closed loop): met, not met, or
out of reach of the data (their floor above it), which is what `rvm1 identify
--max-error` says.

Usage: python benchmarks/identify_accuracy.py [--sigma-q 0 1e-3] [--quantum 1e-4]
       [--sigma-tau 0.01] [--closed-factor 5] [--seed 1] [--window S] [--skip-closed]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # as rvm1 identify (its module doc)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from closed_loop_recording import record  # noqa: E402
from machine import describe  # noqa: E402
from rvm1.excitation import FourierTrajectory  # noqa: E402
from rvm1.identification import HOLDOUT, identify, predict  # noqa: E402
from rvm1.identification_data import Filtered, JointData  # noqa: E402
from rvm1.identification_report import verdict  # noqa: E402
from rvm1.parameters import load, to_toml  # noqa: E402
from rvm1.scenarios import run  # noqa: E402
from rvm1.scenarios.config import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXCITE = ROOT / "scenarios" / "excite.toml"
VISCOUS = np.array([0.3, 0.2, 0.1, 0.05, 0.02])      # [N·m·s/rad]
COULOMB = np.array([0.2, 0.3, 0.1, 0.05, 0.01])      # [N·m]
TARGET_ANGLES, TARGET_CLOSED = 1e-3, 5e-3            # issue 23's "Done when" (shares)


def perturbed_truth(p: float, rng) -> "Robot":  # noqa: F821
    """The cad set, each link's mass, inertia and CoM perturbed, with friction."""
    cad = load("cad")
    links = []
    for link in cad.links:
        u = rng.uniform(-p, p, 5)
        links.append(type(link)(link.name, link.mass * (1 + u[0]),
                                link.com + 0.05 * u[1:4], link.inertia * (1 + u[4]),
                                link.provenance))
    return cad.replace(name="truth", links=tuple(links), viscous=VISCOUS, coulomb=COULOMB)


def noise_free_error(robot, truth, motion) -> np.ndarray:
    """Overall and per-joint relative RMS error of ``robot``'s torques against the
    truth's along an exact motion (q, qd, qdd), shape (6,): overall first."""
    f = Filtered(np.zeros(len(motion[0])), *motion, np.zeros_like(motion[0]))
    tau, err = predict(truth, f), predict(robot, f) - predict(truth, f)
    overall = np.sqrt(np.mean(err ** 2)) / np.sqrt(np.mean(tau ** 2))
    return np.concatenate([[overall], np.sqrt(np.mean(err ** 2, 0)) / np.sqrt(np.mean(tau ** 2, 0))])


def held_out_motion(traj: FourierTrajectory, t0: float, t1: float, fs: float = 1000.0):
    """The exact motion of the excitation's last quarter (the held-out part)."""
    t = np.arange(t0 + (1 - HOLDOUT) * (t1 - t0), t1, 1 / fs)
    return traj.evaluate(t)


def case(label, data, truth, target, motion, **options) -> None:
    """Identify ``data`` as a user would (prior cad) and print the figures (module doc)."""
    cad = load("cad")
    t0 = time.perf_counter()
    r = identify(data, cad, **options)
    seconds = time.perf_counter() - t0
    # the truth's row on the same held-out samples: the filters depend on the data only
    rt = identify(data, truth, **options)
    v, vt = r.validation, rt.validation
    measured = {"identified": v["overall"]["held-out"]["identified"],
                "truth": vt["overall"]["held-out"]["prior"],
                "cad": v["overall"]["held-out"]["prior"]}
    free = {"identified": noise_free_error(r.robot, truth, motion),
            "truth": np.zeros(6), "cad": noise_free_error(cad, truth, motion)}
    st = r.settings
    print(f"\n{label}: window {st['window']:.4g} s, cut-off {st['cutoff']:.4g} Hz, decimation "
          f"{st['decimation']}, {r.estimate.method.upper()}, identify {seconds:.1f} s")
    print(f"  {'set':10s} {'measured held-out':>18s} {'noise-free held-out':>20s}   per joint "
          "(noise-free)")
    for name in ("identified", "truth", "cad"):
        print(f"  {name:10s} {100 * measured[name]:17.3g}% {100 * free[name][0]:19.3g}%   "
              + " ".join(f"{100 * e:.3g}%" for e in free[name][1:]))
    noise = "not estimated" if v["noise floor"] is None else f"{100 * v['noise floor']:.3g} %"
    print(f"  measured: noise floor (estimated from the data's noise) {noise}; lower bound "
          f"(no set does better) {100 * v['lower bound']:.3g} %")
    print(f"  measured:   {verdict(v, target)}")
    ok = free["identified"][0] <= target
    print(f"  noise-free: {100 * free['identified'][0]:.3g} % against {100 * target:.3g} %: "
          f"{'met' if ok else 'not met'}")


def angles_only(args, truth, rng, tmp) -> None:
    path = Path(tmp) / "truth.toml"
    path.write_text(to_toml(truth), encoding="utf-8")
    spec = load_scenario(EXCITE).runs[0].replace(plant_params=str(path))
    result = run(spec)
    if result.status != "ok":
        raise SystemExit(f"excitation run on the truth: {result.status}: {result.message}")
    sig = result.signals
    every = int(round(1e-3 / spec.step))
    t = result.time[::every]
    q, tau = (np.column_stack([sig[f"{k}[{i + 1}]"] for i in range(5)])[::every]
              for k in ("q", "tau"))
    ref = [np.column_stack([sig[f"{k}[{i + 1}]"] for i in range(5)]) for k in
           ("q_ref", "qd_ref", "qdd_ref")]
    cut = result.time >= t[0] + (1 - HOLDOUT) * (t[-1] - t[0])
    motion = [x[cut][::every] for x in ref]
    for sigma_q in args.sigma_q:
        qm = np.round((q + rng.normal(0, sigma_q, q.shape)) / args.quantum) * args.quantum
        taum = tau + rng.normal(0, args.sigma_tau, tau.shape)
        data = JointData(t, qm, taum, None, "angles-only")
        case(f"(a) angles only, 1 kHz, q + N(0, {sigma_q:g} rad) quantised to {args.quantum:g} "
             f"rad, tau + N(0, {args.sigma_tau:g} N·m)", data, truth, TARGET_ANGLES, motion,
             torque_hold=spec.step, window=args.window)


def closed_loop(args, truth) -> None:
    traj = FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)
    k = args.closed_factor
    t0 = time.perf_counter()
    data = record(truth, load("solid"), traj, Ts=0.01, h=0.001, sigma_q=k * args.quantum,
                  sigma_tau=k * args.sigma_tau, seed=args.seed)
    print(f"\nclosed-loop recording simulated in {time.perf_counter() - t0:.1f} s")
    motion = held_out_motion(traj, data.t[0], data.t[-1])
    case(f"(b) closed loop, 100 Hz, torque held 10 ms, q + N(0, {k * args.quantum:g} rad) fed "
         f"back, tau + N(0, {k * args.sigma_tau:g} N·m)", data, truth, TARGET_CLOSED, motion,
         torque_hold=True, closed_loop=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma-q", type=float, nargs="+", default=[0.0, 1e-3],
                    help="white angle noise before quantisation [rad], one case each")
    ap.add_argument("--quantum", type=float, default=1e-4, help="angle quantisation [rad]")
    ap.add_argument("--sigma-tau", type=float, default=0.01, help="white torque noise [N·m]")
    ap.add_argument("--closed-factor", type=float, default=5.0,
                    help="closed loop: angle noise this x the quantum, torque noise this x")
    ap.add_argument("--perturb", type=float, default=0.2, help="relative perturbation of cad")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--window", type=float,
                    help="a fixed derivative window [s] (`--window`; default auto) for (a)")
    ap.add_argument("--skip-closed", action="store_true")
    args = ap.parse_args(argv)
    print(describe())
    rng = np.random.default_rng(args.seed)
    truth = perturbed_truth(args.perturb, rng)
    with tempfile.TemporaryDirectory() as tmp:
        angles_only(args, truth, rng, tmp)
    if not args.skip_closed:
        closed_loop(args, truth)
    print(f"\nload average {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
