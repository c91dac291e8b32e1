"""The held-out figure over all joints, the data's floor, `--max-error`, and the torque
hold `rvm1 identify` takes from an `rvm1 run` results folder."""

import json
from pathlib import Path

import numpy as np
import pytest

from rvm1 import dynamics as dyn
from rvm1.cli import main
from rvm1.excitation import FourierTrajectory
from rvm1.identification import identify
from rvm1.identification_data import JointData
from rvm1.identification_read import run_step
from rvm1.identification_report import verdict
from rvm1.parameters import load
from rvm1.scenarios.config import load_scenario

EXCITE = Path(__file__).resolve().parents[1] / "scenarios" / "excite.toml"
HEADER = ["t"] + [f"q{i}" for i in range(1, 6)] + [f"tau{i}" for i in range(1, 6)]


@pytest.fixture(scope="module")
def noisy():
    """cad's torques along the excitation at 1 kHz; angles with 1 mrad of white noise."""
    traj = FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)
    cad = load("cad")
    t = np.arange(0, 2 * traj.period, 1e-3)
    q, qd, qdd = traj.evaluate(t)
    tau = np.array([dyn.inverse_dynamics(cad, *s) for s in zip(q, qd, qdd)])
    rng = np.random.default_rng(3)
    return JointData(t, q + rng.normal(0, 1e-3, q.shape), tau, None, "noisy.csv")


@pytest.mark.slow
def test_overall_figure_and_floor(noisy):
    r = identify(noisy, load("cad"))
    v = r.validation
    per_joint, overall = v["held-out"], v["overall"]["held-out"]
    for label in ("identified", "prior"):
        # the overall figure weighs each joint by its torque: between the joints' figures
        assert per_joint[label].min() <= overall[label] <= per_joint[label].max()
    # no set beats the held-out data's own fit: not the truth (the prior here), nor the
    # identified set; with 1 mrad of angle noise that floor is far above a clean fit's
    assert v["lower bound"] <= overall["prior"] and v["lower bound"] <= overall["identified"]
    assert v["lower bound"] > 5e-4
    # the noise floor estimate: what the truth scores, within the spread of noise draws
    assert 0.5 < v["noise floor"] / overall["prior"] < 2.0


def test_verdict_names_what_stands_in_the_way():
    def v(err, noise, bound):
        return {"overall": {"held-out": {"identified": err}}, "noise floor": noise,
                "lower bound": bound}
    assert verdict(v(5e-4, 4e-4, 3e-4), 1e-3).endswith(": met")
    assert "and out of reach of these data: no parameter set of the model predicts these " \
        "held-out torques better than 0.2 %" in verdict(v(3e-3, 2e-3, 2e-3), 1e-3)
    assert "likely out of reach of data this noisy: an exact set would score about 0.2 %" \
        in verdict(v(3e-3, 2e-3, 5e-4), 1e-3)
    assert "the fit may fall short" in verdict(v(3e-3, 5e-4, 4e-4), 1e-3)
    assert "the fit may fall short" in verdict(v(3e-3, None, 4e-4), 1e-3)     # closed loop


@pytest.mark.slow
def test_max_error_refuses_a_set_the_data_cannot_support(tmp_path, noisy, capsys):
    path = tmp_path / "noisy.csv"
    np.savetxt(path, np.column_stack([noisy.t, noisy.q, noisy.tau]), delimiter=",",
               header=",".join(HEADER), comments="")
    out = tmp_path / "arm.toml"
    assert main(["identify", str(path), "--out", str(out), "--max-error", "0.05"]) == 1
    err = capsys.readouterr().err
    assert "not met, and out of reach of these data" in err and "arm.toml not written" in err
    assert not out.exists()
    assert "out of reach" in (tmp_path / "arm.report.md").read_text()
    # the same data without a target: written, the figures and the floor printed
    assert main(["identify", str(path), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "held-out torque error over all joints" in err and "an exact set on data" in err
    assert out.exists() and "torque held" not in err      # a plain CSV: no run folder


def fake_run_folder(folder, step=1e-4, name="run1"):
    """The layout `rvm1 run` writes (scenarios/reports/results.py): summary.json naming
    each run's CSV and full-rate .npz."""
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps(
        {"title": "x", "scenario": "x.toml", "metric_names": [],
         "runs": [{"name": name, "status": "ok", "csv": f"{name}.csv", "npz": f"{name}.npz"}]}))
    np.savez_compressed(folder / f"{name}.npz", time=step * np.arange(1000))
    return folder


def test_run_step_is_read_from_the_runs_own_folder(tmp_path):
    folder = fake_run_folder(tmp_path / "res", step=2.5e-4)
    for file in ("run1.csv", "run1.npz"):
        step, where = run_step(folder / file)
        assert step == pytest.approx(2.5e-4, rel=1e-9)
        assert "run 'run1'" in where and "summary.json" in where
    assert run_step(folder / "other.csv") is None            # not named by the summary
    assert run_step(tmp_path / "run1.csv") is None           # no summary beside it
    (folder / "run1.npz").write_bytes(b"not a zip")
    assert run_step(folder / "run1.csv") is None


@pytest.mark.slow
def test_identify_takes_the_hold_from_the_run_and_a_flag_wins(tmp_path, capsys):
    """rvm1's own run: the torque hold found in its folder gives the same set as the
    README's `--torque-held 1e-4` by hand; `--torque-held 0` overrides it."""
    from rvm1.base_parameters import base_parameters
    from rvm1.regressor import parameters_from_robot
    res = tmp_path / "res"
    assert main(["run", str(EXCITE), "--out", str(res), "--no-animation"]) == 0
    sets = {}
    for label, extra in (("found", []), ("by hand", ["--torque-held", "1e-4"]),
                         ("none", ["--torque-held", "0"])):
        capsys.readouterr()
        out = tmp_path / f"{label.replace(' ', '_')}.toml"
        assert main(["identify", str(res / "run1.csv"), "--out", str(out), *extra]) == 0
        err = capsys.readouterr().err
        assert ("torque held 0.0001 s: the step of run 'run1'" in err) == (label == "found")
        sets[label] = parameters_from_robot(load(out))
    K = base_parameters(load("cad")).K
    truth = K @ parameters_from_robot(load("cad"))

    def error(label):
        return np.max(np.abs(K @ sets[label] - truth)) / np.max(np.abs(truth))
    assert error("found") == pytest.approx(error("by hand"), rel=1e-6)
    assert error("found") < 1e-6 < error("none")
