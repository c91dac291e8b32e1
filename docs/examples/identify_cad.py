"""End-to-end identification on data the project makes itself; prints the figures.

1. Run the excitation scenario ``scenarios/excite.toml`` (written by ``rvm1 excite``) on
   the cad plant, native FMU, through the scenario runner (computed-torque tracking,
   0.1 ms step, torque held over each step).
2. Noise-free: identify from the recorded q, qd, tau at 10 kHz (``torque_hold``, a short
   filter) and compare the base parameters with cad's ``K pi``.
3. Noisy: decimate to 1 kHz, quantise q like an encoder (ENCODER_STEP), add white torque
   noise (TORQUE_SIGMA); identify from q alone (Savitzky-Golay derivatives).
4. Validation on a different trajectory (another Fourier series, other frequency and
   seed), with its own noise: torque-prediction RMS against the raw noisy torques,
   beside the noise floor TORQUE_SIGMA.
5. The paper study (scenarios/paper.toml) rerun on the identified set beside cad, solid.

    .venv/bin/python docs/examples/identify_cad.py [--out results/identify]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rvm1.excitation import Limits, optimise
from rvm1.identification import identify, predict
from rvm1.identification_data import JointData, filtered
from rvm1.atomic import write_text_atomic
from rvm1.identify_cli import identified_toml
from rvm1.parameters import load
from rvm1.regressor import parameters_from_robot
from rvm1.scenarios import run
from rvm1.scenarios.config import load_scenario

ROOT = Path(__file__).resolve().parents[2]
ENCODER_STEP = 2 * np.pi / (4096 * 100)      # 4096 counts/rev behind a 100:1 gear [rad]
TORQUE_SIGMA = 0.05                         # white torque-sensor noise [N·m]
DECIMATE = 10                               # 10 kHz simulation -> 1 kHz "measurement"


def simulate(spec):
    """Run a spec; return (t, q, qd, tau) arrays of the recorded samples."""
    result = run(spec)
    if result.status != "ok":
        raise SystemExit(f"{spec.name}: {result.status}: {result.message}")
    sig = result.signals
    cols = [np.column_stack([sig[f"{k}[{i + 1}]"] for i in range(5)]) for k in ("q", "qd", "tau")]
    return (result.time, *cols)


def noisy(t, q, tau, rng):
    """Decimated, encoder-quantised angles and noisy torques."""
    t, q, tau = t[::DECIMATE], q[::DECIMATE], tau[::DECIMATE]
    q = np.round(q / ENCODER_STEP) * ENCODER_STEP
    return JointData(t, q, tau + rng.normal(0, TORQUE_SIGMA, tau.shape), source="noisy")


def base_errors(result, cad):
    truth = result.base.K @ parameters_from_robot(cad)
    err = np.abs(result.wls.value - truth)
    scale = np.max(np.abs(truth))
    big = np.abs(truth) > 1e-3 * scale
    return float(np.max(err[big] / np.abs(truth[big]))), float(np.max(err) / scale), err, truth


def validation_spec(spec, cad):
    limits = Limits(np.radians([0, 69, -72, 3, 0]), np.radians([50, 20, 25, 40, 80]),
                    np.radians([80] * 5), np.radians([400] * 5))
    traj, _ = optimise(cad, limits, frequency=0.25, harmonics=4, seed=7, maxiter=3)
    return spec.replace(name="validation", fourier=traj.to_table(), duration=0.5 + 2 * traj.period)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/identify", help="folder for the identified set")
    args = ap.parse_args(argv)
    out = Path(args.out)
    cad, solid = load("cad"), load("solid")
    spec = load_scenario(ROOT / "scenarios" / "excite.toml").runs[0]
    rng = np.random.default_rng(15)

    t, q, qd, tau = simulate(spec)
    print(f"excitation run: {len(t)} samples over {t[-1]:.2f} s (native FMU, cad plant)")
    clean = identify(JointData(t, q, tau, qd, source="noise-free"), cad, window=0.0006,
                     polyorder=4, torque_hold=True)
    rel, rel_norm, _, _ = base_errors(clean, cad)
    print(f"noise-free: condition number {clean.condition_number:.4g}; base parameters: max "
          f"relative error {rel:.3g} (parameters above 1e-3 of the largest), max error / "
          f"largest {rel_norm:.3g}")

    data = noisy(t, q, tau, rng)
    result = identify(data, cad, window=0.05, polyorder=3, name="identified_cad")
    rel, rel_norm, err, truth = base_errors(result, cad)
    z = np.abs(result.wls.value - truth) / result.wls.sd
    print(f"noisy (encoder step {ENCODER_STEP:.3g} rad, torque sigma {TORQUE_SIGMA} N·m, "
          f"1 kHz, q only): base parameters max error / largest {rel_norm:.3g}; "
          f"|error| / sd: median {np.median(z):.2f}, max {z.max():.2f}")
    for name, e, b, s in zip(result.base.names, err, truth, result.wls.sd):
        print(f"    {name:5s} true {b: .5g}  error {e:.2g}  sd {s:.2g}")

    vt, vq, _, vtau = simulate(validation_spec(spec, cad))
    vdata = noisy(vt, vq, vtau, rng)
    f = filtered(vdata, window=0.05, polyorder=3)
    raw = vdata.tau[np.searchsorted(vdata.t, f.t)]
    for label, robot in (("identified", result.robot), ("cad (truth)", cad), ("solid", solid)):
        rms = float(np.sqrt(np.mean((raw - predict(robot, f)) ** 2)))
        print(f"validation torque RMS error, {label:11s}: {rms:.4g} N·m = "
              f"{rms / TORQUE_SIGMA:.3f} x noise floor {TORQUE_SIGMA} N·m")

    path = write_text_atomic(out / "identified_cad.toml", identified_toml(result))
    identified = load(path)
    print(f"wrote {path}; it loads and passes rvm1's validation ({identified.name})")
    paper = load_scenario(ROOT / "scenarios" / "paper.toml").runs[0]
    print("paper study (PD + gravity compensation, native FMU):")
    for name, params in (("cad", "cad"), ("solid", "solid"), ("identified", str(path))):
        r = run(paper.replace(name=name, plant_params=params))
        m = r.metrics
        print(f"    {name:10s} {r.status}: RMS joint error {m['rms_joint_error'] * 1e3:.4g} mrad, "
              f"max tool error {m['max_tool_error'] * 1e3:.4g} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
