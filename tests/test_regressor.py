"""Regressor: Y pi equals the model's inverse dynamics; Pinocchio's regressor agrees;
pi <-> Robot round trips; the base parameters reproduce Y pi."""

import numpy as np
import pinocchio as pin
import pytest

import rvm1
from rvm1 import dynamics as dyn
from rvm1.parameters import ParameterError
from rvm1.regressor import (N_PARAMS, PARAMETER_NAMES, parameters_from_robot, regressor,
                            robot_from_parameters)
from rvm1.base_parameters import base_parameters

from pinocchio_oracle import build


def random_states(rng, n):
    return (rng.uniform(-np.pi, np.pi, (n, 5)), rng.uniform(-3, 3, (n, 5)),
            rng.uniform(-5, 5, (n, 5)))


def with_friction_and_payload(robot):
    return robot.replace(payload=0.35, viscous=np.array([0.1, 0.2, 0.1, 0.05, 0.02]),
                         coulomb=np.array([0.3, 0.4, 0.2, 0.1, 0.05]), coulomb_velocity=0.05)


@pytest.mark.parametrize("extras", [False, True])
def test_regressor_times_parameters_equals_inverse_dynamics(robot, rng, extras):
    robot = with_friction_and_payload(robot) if extras else robot
    q, qd, qdd = random_states(rng, 50)
    tau = np.array([dyn.inverse_dynamics(robot, *s) for s in zip(q, qd, qdd)])
    Y = regressor(robot, q, qd, qdd)
    assert Y.shape == (50, 5, N_PARAMS)
    np.testing.assert_allclose(Y @ parameters_from_robot(robot), tau, rtol=0, atol=1e-10)


def test_single_sample_regressor_matches_batch(robot, rng):
    q, qd, qdd = random_states(rng, 3)
    Y = regressor(robot, q, qd, qdd)
    np.testing.assert_array_equal(regressor(robot, q[1], qd[1], qdd[1]), Y[1])


def test_regressor_equals_pinocchio_joint_torque_regressor(robot, rng):
    model, _ = build(robot)
    data = model.createData()
    for q, qd, qdd in zip(*random_states(rng, 30)):
        Y_pin = pin.computeJointTorqueRegressor(model, data, q, qd, qdd)
        Y = regressor(robot, q, qd, qdd)
        np.testing.assert_allclose(Y[:, :50], Y_pin, rtol=0, atol=1e-9)


def test_pinocchio_dynamic_parameters_equal_ours(robot):
    # the same convention: m, m c, inertia about the joint frame origin (xx xy yy xz yz zz)
    model, _ = build(robot)
    pin_pi = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, 6)])
    np.testing.assert_allclose(parameters_from_robot(robot)[:50], pin_pi, rtol=0, atol=1e-14)


def test_robot_round_trips_through_parameters(robot, rng):
    robot = with_friction_and_payload(robot)
    pi = parameters_from_robot(robot)
    back = robot_from_parameters(pi, robot)
    np.testing.assert_allclose(parameters_from_robot(back), pi, rtol=1e-14, atol=1e-15)
    q, qd, qdd = random_states(rng, 5)
    for s in zip(q, qd, qdd):
        np.testing.assert_allclose(dyn.inverse_dynamics(back, *s), dyn.inverse_dynamics(robot, *s),
                                   rtol=0, atol=1e-11)


def test_unphysical_parameters_are_refused_naming_the_link(robot):
    pi = parameters_from_robot(robot)
    pi[PARAMETER_NAMES.index("ZZ3")] = -1.0
    with pytest.raises(ParameterError, match="forearm"):
        robot_from_parameters(pi, robot)


def test_regressor_refuses_mismatched_shapes(robot):
    with pytest.raises(ValueError, match="qd"):
        regressor(robot, np.zeros((4, 5)), np.zeros((3, 5)), np.zeros((4, 5)))


@pytest.fixture(scope="module")
def base():
    return base_parameters(rvm1.load("cad"))


def test_base_regressor_times_regrouped_parameters_equals_full(base, robot, rng):
    # fresh random states (not those the QR saw) and a parameter vector unrelated to cad
    pi = rng.normal(size=N_PARAMS)
    q, qd, qdd = random_states(rng, 40)
    Y = regressor(robot, q, qd, qdd)
    np.testing.assert_allclose(base.reduce(Y) @ (base.K @ pi), Y @ pi, rtol=0, atol=1e-9)


def test_base_parameters_have_full_column_rank_and_the_rest_is_null(base, robot, rng):
    q, qd, qdd = random_states(rng, 60)
    Y = regressor(robot, q, qd, qdd).reshape(-1, N_PARAMS)
    s = np.linalg.svd(Y, compute_uv=False)
    assert np.sum(s > 1e-9 * s[0]) == base.n_base          # rank of Y equals the base count
    # a parameter change in the null space of K does not change any torque
    null = np.linalg.svd(base.K)[2][base.n_base:]
    assert np.abs(Y @ null.T).max() < 1e-10


def test_known_regroupings_appear_in_the_formulas(base):
    # independent expectations for this arm: link 1 only turns about the vertical z1,
    # so its mass and first moments never act and only its ZZ enters (regrouped)
    unidentifiable = set(base.unidentifiable)
    assert {"m1", "mx1", "my1", "mz1", "XX1", "XY1", "YY1", "XZ1", "YZ1"} <= unidentifiable
    text = "\n".join(base.formulas())
    assert "ZZ1" in text and "fv1" in text
    # a point mass at the elbow acts on link 2 like a first moment a23 m3 along x2 and an
    # inertia a23² m3 about z2 (parallel axes); the YY2 of a link turning about z1 adds to ZZ1
    K, row = base.K, {n: k for k, n in enumerate(base.names)}
    col = {n: k for k, n in enumerate(PARAMETER_NAMES)}
    a23 = rvm1.load("cad").a23
    assert K[row["mx2"], col["m3"]] == pytest.approx(a23, rel=1e-9)
    assert K[row["ZZ2"], col["m3"]] == pytest.approx(a23 ** 2, rel=1e-9)
    assert K[row["ZZ1"], col["YY2"]] == pytest.approx(1.0, rel=1e-9)
    # friction parameters are their own base parameters
    for j in range(1, 6):
        assert f"fv{j}" in base.names and f"fc{j}" in base.names
