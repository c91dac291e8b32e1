"""Dynamics: structure of M and C, inverse/forward consistency, energy, Pinocchio oracle."""

import numpy as np
import pinocchio as pin
import pytest

import rvm1
from rvm1 import dynamics as dyn
from rvm1.integrate import rk4_step

from pinocchio_oracle import build


def random_states(rng, n):
    return (rng.uniform(-np.pi, np.pi, (n, 5)), rng.uniform(-3, 3, (n, 5)),
            rng.uniform(-5, 5, (n, 5)))


@pytest.fixture(scope="module", params=["plain", "payload_friction"])
def variant(request):
    return request.param


def with_extras(robot, variant):
    if variant == "plain":
        return robot
    return robot.replace(payload=0.35, viscous=np.array([0.1, 0.2, 0.1, 0.05, 0.02]),
                         coulomb=np.array([0.3, 0.4, 0.2, 0.1, 0.05]))


def test_mass_matrix_is_symmetric_positive_definite(robot, rng):
    for q in rng.uniform(-np.pi, np.pi, (100, 5)):
        M = dyn.mass_matrix(robot, q)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(M)[0] > 0


def test_mass_matrix_derivatives_equal_finite_differences(robot, rng):
    eps = 1e-6
    for q in rng.uniform(-np.pi, np.pi, (20, 5)):
        D = dyn.mass_matrix_derivatives(robot, q)
        for k in range(5):
            dq = np.zeros(5)
            dq[k] = eps
            fd = (dyn.mass_matrix(robot, q + dq) - dyn.mass_matrix(robot, q - dq)) / (2 * eps)
            np.testing.assert_allclose(D[k], fd, atol=1e-8)


def test_mdot_minus_two_c_is_skew_symmetric(robot, rng):
    eps = 1e-6
    for q, qd, _ in zip(*random_states(rng, 30)):
        # dM/dt along the motion, by central differences of M alone (independent of C)
        Mdot = (dyn.mass_matrix(robot, q + eps * qd) - dyn.mass_matrix(robot, q - eps * qd)) / (2 * eps)
        N = Mdot - 2 * dyn.coriolis_matrix(robot, q, qd)
        np.testing.assert_allclose(N, -N.T, atol=1e-7)


def test_coriolis_matrix_times_qd_equals_coriolis_vector(robot, rng):
    for q, qd, _ in zip(*random_states(rng, 30)):
        np.testing.assert_allclose(dyn.coriolis_matrix(robot, q, qd) @ qd,
                                   dyn.coriolis_vector(robot, q, qd), rtol=1e-12, atol=1e-12)


def test_inverse_and_forward_dynamics_invert_each_other(robot, variant, rng):
    robot = with_extras(robot, variant)
    for q, qd, qdd in zip(*random_states(rng, 50)):
        tau = dyn.inverse_dynamics(robot, q, qd, qdd)
        np.testing.assert_allclose(dyn.forward_dynamics(robot, q, qd, tau), qdd,
                                   rtol=1e-9, atol=1e-9)


def test_gravity_is_derivative_of_potential_energy(robot, rng):
    eps = 1e-6
    for q in rng.uniform(-np.pi, np.pi, (20, 5)):
        fd = [(dyn.potential_energy(robot, q + eps * e) - dyn.potential_energy(robot, q - eps * e))
              / (2 * eps) for e in np.eye(5)]
        np.testing.assert_allclose(dyn.gravity(robot, q), fd, atol=1e-7)


def test_waist_feels_no_gravity_torque_with_vertical_gravity(robot, rng):
    for q in rng.uniform(-np.pi, np.pi, (20, 5)):
        assert abs(dyn.gravity(robot, q)[0]) < 1e-12


@pytest.mark.slow
def test_passive_motion_conserves_total_energy(robot):
    q = np.array([0.3, 0.8, -1.1, 0.6, 0.4])
    qd = np.array([1.0, -0.5, 0.8, -1.2, 2.0])
    e0 = dyn.total_energy(robot, q, qd)
    h = 2e-4                          # 1 s: a wrong C(q, qd) or G drifts from the first steps
    for _ in range(int(round(1.0 / h))):
        q, qd = rk4_step(robot, q, qd, np.zeros(5), h)
    e1 = dyn.total_energy(robot, q, qd)
    scale = dyn.kinetic_energy(robot, q, qd) + abs(dyn.potential_energy(robot, q)) + abs(e0)
    assert abs(e1 - e0) / scale < 1e-6


def test_viscous_friction_dissipates_energy_at_the_rate_of_its_power(robot):
    robot = robot.replace(viscous=np.full(5, 0.2))
    q, qd = np.array([0.1, 0.5, -0.4, 0.3, 0.0]), np.array([0.5, 1.0, -1.0, 0.5, 2.0])
    qdd = dyn.forward_dynamics(robot, q, qd, np.zeros(5))
    eps = 1e-6
    # dE/dt = qd . (tau - tau_f) with tau = 0
    e_plus = dyn.total_energy(robot, q + eps * qd, qd + eps * qdd)
    e_minus = dyn.total_energy(robot, q - eps * qd, qd - eps * qdd)
    np.testing.assert_allclose((e_plus - e_minus) / (2 * eps), -qd @ (0.2 * qd), rtol=1e-6)


def test_dynamics_equal_pinocchio(robot, variant, rng):
    robot = with_extras(robot, variant)
    model, _ = build(robot)
    data = model.createData()
    for q, qd, qdd in zip(*random_states(rng, 200)):
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        G_pin = pin.computeGeneralizedGravity(model, data, q)
        Cqd_pin = pin.nonLinearEffects(model, data, q, qd) - G_pin
        tau_pin = pin.rnea(model, data, q, qd, qdd) + dyn.friction(robot, qd)

        def close(ours, theirs):
            np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9 * np.abs(theirs).max())

        close(dyn.mass_matrix(robot, q), M_pin)
        close(dyn.gravity(robot, q), G_pin)
        close(dyn.coriolis_vector(robot, q, qd), Cqd_pin)
        close(dyn.coriolis_matrix(robot, q, qd) @ qd, Cqd_pin)
        close(dyn.inverse_dynamics(robot, q, qd, qdd), tau_pin)


def test_payload_adds_its_weight_times_the_horizontal_lever_to_the_holding_torque():
    robot = rvm1.load("cad")
    q = np.zeros(5)     # arm horizontal along x_F, tool straight below the wrist centre
    extra = dyn.gravity(robot.replace(payload=1.0), q) - dyn.gravity(robot, q)
    # +theta2 and +theta3 lift the arm, so holding 1 kg needs +9.81 N * lever at each
    lever = np.array([0.0, robot.a23 + robot.a34, robot.a34, 0.0, 0.0])
    np.testing.assert_allclose(extra, 9.81 * lever, rtol=1e-12, atol=1e-12)
