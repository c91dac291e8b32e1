"""Optional model terms of `rvm1 identify`: rotor (armature) inertia and torque offsets.

Data: torques of rvm1's own model (rvm1.dynamics.inverse_dynamics along the analytic
excitation) plus known rotor inertias times the joint accelerations and known offsets.
Pinocchio's ``armature`` (an independent rigid-body code) checks the rotor term's
definition; the terms that no motion tells apart from the base parameters are refused."""

import re

import numpy as np
import pinocchio as pin
import pytest

from rvm1 import dynamics as dyn
from rvm1.cli import main
from rvm1.identification import identify
from rvm1.identification_data import DataError, JointData
from rvm1.identification_terms import Terms
from rvm1.parameters import load
from rvm1.regressor import parameters_from_robot

from pinocchio_oracle import build
from test_identification import excitation, model_data  # noqa: F401 (fixture)

ROTOR = {3: 0.015, 4: 0.004, 5: 0.002}                      # kg·m² at the joint
OFFSET = {1: 0.1, 2: -0.2, 3: 0.15, 4: 0.05, 5: -0.01}      # N·m


def test_the_rotor_term_is_pinocchios_armature(rng):
    cad = load("cad")
    model, _ = build(cad)
    armature = np.array([0.03, 0.02, 0.015, 0.004, 0.002])
    model.armature = armature
    data = model.createData()
    terms = Terms(rotor=(1, 2, 3, 4, 5))
    for _ in range(5):
        q, qd, qdd = (rng.uniform(-2, 2, 5) for _ in range(3))
        ours = dyn.inverse_dynamics(cad, q, qd, qdd) + terms.columns(qdd[None])[0] @ armature
        np.testing.assert_allclose(ours, pin.rnea(model, data, q, qd, qdd), rtol=0, atol=1e-10)


@pytest.mark.slow
def test_rotor_inertia_and_offsets_are_recovered_from_noise_free_data(excitation):  # noqa: F811
    cad = load("cad")
    d = model_data(cad, excitation)
    qdd = excitation.evaluate(d.t)[2]
    extra = sum(v * qdd[:, j - 1:j] * np.eye(5)[j - 1] for j, v in ROTOR.items()) \
        + np.array([OFFSET[j] for j in range(1, 6)])
    data = JointData(d.t, d.q, d.tau + extra, d.qd, "model + terms")
    terms = Terms(rotor=tuple(ROTOR), offset=tuple(OFFSET))
    r = identify(data, load("solid"), window=0.011, polyorder=6, terms=terms)
    truth = np.array(list(ROTOR.values()) + list(OFFSET.values()))
    assert r.terms.names == ("Ia3", "Ia4", "Ia5", "tau0_1", "tau0_2", "tau0_3", "tau0_4",
                             "tau0_5")
    np.testing.assert_allclose(r.term_values, truth, rtol=1e-6, atol=0)
    true_base = r.base.K @ parameters_from_robot(cad)
    assert np.max(np.abs(r.wls.value[:r.base.n_base] - true_base)) < 1e-6 * np.abs(true_base).max()
    # without the terms the same data are fitted far worse: the test can fail
    plain = identify(data, load("solid"), window=0.011, polyorder=6)
    assert np.max(plain.validation["held-out"]["identified"]) > 1e3 * np.max(
        r.validation["held-out"]["identified"])


@pytest.mark.parametrize("terms, message", [
    (Terms(rotor=(1,)), r"rotor inertia at joint 1 \(Ia1\) is not identifiable: its torque is "
                        r"that of b1 = ZZ1 .*Leave joint 1 out of --rotor-inertia"),
    (Terms(rotor=(2, 3)), r"rotor inertia at joint 2 \(Ia2\) is not identifiable: its torque "
                          r"is that of b8 = ZZ2"),
])
def test_rotor_inertia_the_torques_cannot_separate_is_refused(terms, message):
    t = np.arange(200) * 1e-3
    data = JointData(t, np.zeros((200, 5)), np.zeros((200, 5)), source="any")
    with pytest.raises(DataError, match=message):
        identify(data, load("cad"), terms=terms)


@pytest.mark.parametrize("args, message", [
    (["--rotor-inertia", "6"], r"--rotor-inertia / --torque-offset: expected distinct joint "
                               r"numbers 1 to 5, got \(6,\)"),
    (["--torque-offset", "2", "2"], r"expected distinct joint numbers 1 to 5, got \(2, 2\)"),
])
def test_bad_term_joints_exit_2_naming_the_option(tmp_path, capsys, args, message):
    out = tmp_path / "x.toml"
    assert main(["identify", str(tmp_path / "none.csv"), "--out", str(out)] + args) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()
