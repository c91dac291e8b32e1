"""The payload of a known arm (`rvm1 identify --payload`): recovered from noise-free data
of rvm1's own model and of Pinocchio (the payload as a body of its own), refused when the
motion does not determine it."""

import numpy as np
import pinocchio as pin
import pytest

from rvm1 import dynamics as dyn
from rvm1.excitation import FourierTrajectory
from rvm1.identification_data import DataError, JointData
from rvm1.identification_payload import identify_payload
from rvm1.parameters import Link, load
from rvm1.regressor import N_LINK_PARAMS, parameters_from_robot, robot_from_parameters

from pinocchio_oracle import build
from test_identification import excitation, model_data  # noqa: F401 (fixture)


@pytest.mark.slow
def test_an_extended_payload_is_recovered_from_the_models_torques(excitation):  # noqa: F811
    cad = load("cad")
    # a 0.6 kg body off the tool axis, with its own inertia, fixed to the hand
    m, c = 0.6, np.array([0.01, -0.02, 0.09])
    Ic = np.array([[4e-4, 5e-5, 0.0], [5e-5, 3e-4, -2e-5], [0.0, -2e-5, 2e-4]])
    payload = parameters_from_robot(cad.replace(links=cad.links[:4] + (
        Link("hand", m, c, Ic),)))[40:50]
    pi = parameters_from_robot(cad)
    pi[40:50] += payload
    truth = robot_from_parameters(pi, cad)
    r = identify_payload(model_data(truth, excitation), cad, window=0.011, polyorder=6)
    np.testing.assert_allclose(r.value, payload, rtol=0, atol=1e-6 * np.abs(payload).max())
    assert r.mass == pytest.approx(m, rel=1e-6)
    np.testing.assert_allclose(r.com, c, rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.inertia, Ic, rtol=0, atol=1e-7)
    assert np.max(r.validation["held-out"]["identified"]) < 1e-6
    assert np.max(r.validation["held-out"]["arm"]) > 1e-2        # the payload matters


@pytest.mark.slow
def test_a_point_payload_from_pinocchio_is_found_on_the_tool_axis(excitation):  # noqa: F811
    cad = load("cad")
    model, _ = build(cad.replace(payload=0.35))     # the payload as Pinocchio's own body
    data = model.createData()
    t = np.arange(0, excitation.period, 1e-3)
    q, qd, qdd = excitation.evaluate(t)
    tau = np.array([pin.rnea(model, data, *s).copy() for s in zip(q, qd, qdd)])
    r = identify_payload(JointData(t, q, tau, qd, "pinocchio"), cad, window=0.011, polyorder=6)
    assert r.mass == pytest.approx(0.35, rel=1e-6)
    np.testing.assert_allclose(r.com, [0, 0, cad.p_z], rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.inertia, 0, atol=1e-7)        # a point mass


def test_a_payload_the_motion_does_not_determine_is_refused(excitation):  # noqa: F811
    cad = load("cad")
    only_waist = FourierTrajectory(excitation.frequency, excitation.offset,
                                   excitation.a * np.array([[1], [0], [0], [0], [0]]),
                                   excitation.b * np.array([[1], [0], [0], [0], [0]]))
    with pytest.raises(DataError, match=r"weak excitation of the payload: condition number "
                                        r".*left undetermined: .*payload"):
        identify_payload(model_data(cad.replace(payload=0.35), only_waist, dt=5e-3), cad)
