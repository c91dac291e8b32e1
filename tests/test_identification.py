"""Identification: recovery from the model's own torques, refusal of bad data, the CLI's
parameter file, excitation limits and the fourier scenario reference."""

import csv

import numpy as np
import pytest

import rvm1
from rvm1 import dynamics as dyn
from rvm1.cli import main
from rvm1.excitation import FourierTrajectory, Limits, optimise
from rvm1.identification import identify
from rvm1.identification_data import DataError, JointData
from rvm1.identification_read import read_data
from rvm1.parameters import load
from rvm1.regressor import parameters_from_robot
from rvm1.scenarios.config import load_scenario, loads_scenario
from rvm1.scenarios.spec import ScenarioError

from pathlib import Path

EXCITE = Path(__file__).resolve().parents[1] / "scenarios" / "excite.toml"


@pytest.fixture(scope="module")
def excitation():
    return FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)


def model_data(robot, traj, dt=1e-3, periods=1, velocities=True):
    """Samples of the excitation with torques from rvm1.dynamics (not the regressor)."""
    t = np.arange(0, periods * traj.period, dt)
    q, qd, qdd = traj.evaluate(t)
    tau = np.array([dyn.inverse_dynamics(robot, *s) for s in zip(q, qd, qdd)])
    return JointData(t, q, tau, qd if velocities else None, source="model")


def relative_base_error(result, robot):
    truth = result.base.K @ parameters_from_robot(robot)
    big = np.abs(truth) > 1e-3 * np.abs(truth).max()
    return np.max(np.abs(result.wls.value - truth)[big] / np.abs(truth[big]))


@pytest.mark.slow
def test_noise_free_base_parameters_are_recovered_to_1e_6(excitation):
    truth = load("cad").replace(viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.02]),
                                coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.01]),
                                coulomb_velocity=0.05)
    result = identify(model_data(truth, excitation), load("solid").replace(coulomb_velocity=0.05),
                      window=0.011, polyorder=6)
    assert relative_base_error(result, truth) < 1e-6


@pytest.mark.slow
def test_identified_set_is_physically_valid_and_reproduces_the_torques(excitation):
    cad = load("cad")
    data = model_data(cad, excitation)
    result = identify(data, load("solid"), window=0.011, polyorder=6)
    robot = result.robot
    rvm1.parameters.validate(robot)
    assert all(p == "identified" for link in robot.links for p in link.provenance.values())
    for k in range(0, len(data.t), 997):
        s = (data.q[k], data.qd[k], excitation.evaluate([data.t[k]])[2][0])
        np.testing.assert_allclose(dyn.inverse_dynamics(robot, *s), data.tau[k], rtol=0, atol=1e-4)


@pytest.mark.slow
def test_weak_excitation_is_refused_with_condition_number_and_parameters(excitation):
    cad = load("cad")
    traj = FourierTrajectory(excitation.frequency, excitation.offset,
                             excitation.a * np.array([[1], [0], [0], [0], [0]]),
                             excitation.b * np.array([[1], [0], [0], [0], [0]]))
    with pytest.raises(DataError, match=r"weak excitation.*condition number .*unidentifiable: .*b"):
        identify(model_data(cad, traj), cad)


def write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


HEADER = ["t"] + [f"q{i}" for i in range(1, 6)] + [f"tau{i}" for i in range(1, 6)]


def rows(n=200, dt=1e-3):
    return [[k * dt] + [0.1] * 10 for k in range(n)]


def test_missing_and_misnamed_columns_are_named(tmp_path):
    header = ["t", "q1", "q2", "q3", "q4", "q_5", "tau1", "tau2", "tau3", "tau4"]
    with pytest.raises(DataError, match=r"missing column\(s\) q5 \(found 'q_5'\?\), tau5"):
        read_data(write(tmp_path / "d.csv", header, [r[:10] for r in rows()]))


def test_non_finite_value_is_named_by_column_and_row(tmp_path):
    data = rows()
    data[17][8] = "nan"
    with pytest.raises(DataError, match=r"non-finite value nan in column tau3 at data row 18"):
        read_data(write(tmp_path / "d.csv", HEADER, data))


def test_non_uniform_sampling_is_refused_naming_the_rows(tmp_path):
    data = rows()
    for r in data[100:]:
        r[0] += 3e-4
    with pytest.raises(DataError, match=r"non-uniform sampling: .* rows 100-101"):
        read_data(write(tmp_path / "d.csv", HEADER, data))


def test_too_short_data_is_refused(tmp_path):
    with pytest.raises(DataError, match="too short: 20 samples"):
        read_data(write(tmp_path / "d.csv", HEADER, rows(20)))


def test_non_numeric_cell_is_named(tmp_path):
    data = rows()
    data[3][2] = "abc"
    with pytest.raises(DataError, match=r"row 5, column q2: expected a number, got 'abc'"):
        read_data(write(tmp_path / "d.csv", HEADER, data))


@pytest.mark.slow
def test_cli_identify_writes_a_loadable_set_with_uncertainty(tmp_path, excitation, capsys):
    data = model_data(load("cad"), excitation, dt=2e-3, velocities=False)
    header = HEADER[:6] + HEADER[6:]
    table = np.column_stack([data.t, data.q, data.tau])
    path = write(tmp_path / "arm.csv", header, table.tolist())
    out = tmp_path / "my_arm.toml"
    assert main(["identify", str(path), "--out", str(out)]) == 0
    robot = load(out)
    assert robot.name == "my_arm"
    text = out.read_text()
    assert 'provenance = "identified"' in text and "sd " in text and "b1 = ZZ1" in text
    # a refused file writes nothing and exits 2 with the reason
    bad = write(tmp_path / "bad.csv", HEADER[:-1], [r[:-1] for r in rows()])
    assert main(["identify", str(bad), "--out", str(tmp_path / "no.toml")]) == 2
    assert "tau5" in capsys.readouterr().err and not (tmp_path / "no.toml").exists()


@pytest.mark.slow
def test_optimised_excitation_stays_within_limits_and_starts_at_rest():
    cad = load("cad")
    limits = Limits(np.radians([0, 69, -72, 3, 0]), np.radians([40, 20, 20, 30, 60]),
                    np.full(5, 1.0), np.full(5, 5.0))
    traj, cond = optimise(cad, limits, frequency=0.25, harmonics=3, samples=60, maxiter=5)
    t = np.linspace(0, traj.period, 5001)
    q, qd, qdd = traj.evaluate(t)
    assert limits.violation(q, qd, qdd) <= 0
    np.testing.assert_allclose(qd[0], 0, atol=1e-12)
    np.testing.assert_allclose(qdd[0], 0, atol=1e-12)
    np.testing.assert_allclose(q[0], q[-1], atol=1e-9)          # periodic
    # derivatives are those of q (finite differences)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], qd[1:-1], atol=1e-5)
    assert np.isfinite(cond) and cond > 1


def test_fourier_reference_needs_its_table():
    with pytest.raises(ScenarioError, match=r"fourier: .*needs a \[fourier\] table"):
        loads_scenario('reference = "fourier"\n')
    with pytest.raises(ScenarioError, match=r"fourier.offset: expected 5 numbers"):
        loads_scenario('reference = "fourier"\n[fourier]\nfrequency = 1.0\noffset = [0, 0]\n'
                       'a = [[0], [0], [0], [0], [0]]\nb = [[0], [0], [0], [0], [0]]\n')


@pytest.mark.slow
def test_excitation_scenario_runs_on_the_native_fmu_and_identifies_cad():
    from rvm1.scenarios import run
    spec = load_scenario(EXCITE).runs[0]
    spec = spec.replace(duration=5.5)       # one period
    result = run(spec)
    assert result.status == "ok", result.message
    sig = result.signals
    q, qd, tau = (np.column_stack([sig[f"{k}[{i + 1}]"] for i in range(5)])
                  for k in ("q", "qd", "tau"))
    ident = identify(JointData(result.time, q, tau, qd), load("cad"), window=0.0006,
                     torque_hold=True)
    # sampled data of the FMU (held torque, RK4 states, qdd by differencing the 10 kHz qd)
    # reach a few 1e-6; exact model data meet 1e-6 (test_noise_free_... above)
    assert relative_base_error(ident, load("cad")) < 5e-6
    # the identified set runs in the native FMU
    paper = load_scenario(EXCITE.parent / "paper.toml").runs[0]
    assert run(paper.replace(plant_params=ident.robot)).status == "ok"


def test_parameter_file_text_survives_quotes_and_backslashes():
    robot = load("cad").replace(name='arm "B"', description="from C:\\data\\it's.csv")
    back = rvm1.parameters.loads(rvm1.parameters.to_toml(robot, notes={
        "links.waist.mass": 'sd 0.1 "kg"'}))
    assert back.name == robot.name and back.description == robot.description


@pytest.mark.slow
def test_noisy_identification_predicts_a_new_trajectory_within_10_percent_of_the_noise_floor(
        excitation):
    from rvm1.identification import predict
    from rvm1.identification_data import filtered
    cad, rng = load("cad"), np.random.default_rng(3)
    step, sigma = 2 * np.pi / 409600, 0.05          # encoder quantisation [rad], torque noise [N·m]

    def measured(traj, periods):
        d = model_data(cad, traj, periods=periods, velocities=False)
        return JointData(d.t, np.round(d.q / step) * step,
                         d.tau + rng.normal(0, sigma, d.tau.shape), source="noisy")

    result = identify(measured(excitation, 2), load("solid"), window=0.05, polyorder=3)
    other = FourierTrajectory(0.3, excitation.offset, 0.6 * excitation.b[:, ::-1],
                              -0.6 * excitation.a[:, ::-1])
    check = measured(other, 1)
    f = filtered(check, window=0.05, polyorder=3)
    raw = check.tau[np.searchsorted(check.t, f.t)]
    rms = np.sqrt(np.mean((raw - predict(result.robot, f)) ** 2))
    assert rms < 1.1 * sigma
    assert np.sqrt(np.mean((raw - predict(load("solid"), f)) ** 2)) > 1.1 * sigma   # the test can fail
