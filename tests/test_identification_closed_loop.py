"""Closed-loop recordings: the torque is computed from noisy measured angles, so least
squares is biased; instrumental variables (the tracked reference as instruments) are not.

The recording is simulated independently of the identification code
(tests/closed_loop_recording.py): the cad arm with friction (the truth, rvm1.dynamics
forward dynamics, RK4 at 1 kHz) under a 100 Hz computed-torque controller built on the
solid set, fed angles with 0.5 mrad noise, torque held between samples."""

from pathlib import Path

import numpy as np
import pytest

from closed_loop_recording import record
from rvm1.excitation import FourierTrajectory
from rvm1.identification import identify
from rvm1.identification_data import DataError, JointData
from rvm1.parameters import load
from rvm1.regressor import parameters_from_robot
from rvm1.scenarios.config import load_scenario

EXCITE = Path(__file__).resolve().parents[1] / "scenarios" / "excite.toml"
TRUTH = dict(viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.02]),
             coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.01]))


@pytest.fixture(scope="module")
def closed_loop():
    traj = FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)
    truth = load("cad").replace(**TRUTH)
    return truth, record(truth, load("solid"), traj, Ts=0.01, h=0.001, sigma_q=5e-4, seed=7)


@pytest.mark.slow
def test_instrumental_variables_remove_the_closed_loop_bias(closed_loop):
    truth, data = closed_loop
    r = identify(data, load("solid"), polyorder=3, torque_hold=True, closed_loop=True,
                 holdout=0)
    true_base = r.base.K @ parameters_from_robot(truth)
    scale = np.abs(true_base).max()
    z_wls = (r.wls.value - true_base) / r.wls.sd
    z_iv = (r.iv.value - true_base) / r.iv.sd
    assert r.estimate is r.iv and r.solve.ok
    # least squares is biased here (the reason for IV), IV is not; the parallel filter
    # removes much of the fed-back noise, so the bias is a 3-sigma one, not larger
    assert np.max(np.abs(z_wls)) > 3.0
    assert np.max(np.abs(z_iv)) < 2.5
    assert np.max(np.abs(r.iv.value - true_base)) < 0.35 * np.max(np.abs(r.wls.value - true_base))
    assert np.max(np.abs(r.iv.value - true_base)) < 0.015 * scale


@pytest.mark.slow          # its fixture simulates the closed-loop recording
def test_closed_loop_needs_the_reference(closed_loop):
    _, data = closed_loop
    plain = JointData(data.t, data.q, data.tau, None, "plain.csv")
    with pytest.raises(DataError, match=r"plain\.csv: closed-loop identification needs the "
                                        r"tracked reference"):
        identify(plain, load("solid"), polyorder=3, torque_hold=True, closed_loop=True)
