"""Lagrange-Euler dynamics of the RV-M1 (paper §2.2-2.3, with the errata of docs/model.md).

    tau = M(q) qdd + C(q, qd) qd + G(q) + tau_f(qd)            (eq. 37, plus friction)

* ``M`` from the CoM Jacobians, eq. 39 corrected (erratum 3: no 1/2 on the rotational
  term): ``M = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i^F Jw_i`` with ``I_i^F = R_i I_i R_i^T``
  (eq. 40).
* ``C`` in Christoffel form (eq. 30, erratum 4), so that ``dM/dt - 2C`` is skew-symmetric.
* ``G_i = -sum_j m_j g^T Jv_j[:, i]`` (eq. 31).
* ``tau_f = viscous * qd + coulomb * tanh(qd / coulomb_velocity)`` (off by default).

A payload point mass at the tool is merged into link 5 (see ``Robot.inertia_eff``).
Every function is a free function of ``(robot, q, ...)``; SI units, angles in radians.
"""

from __future__ import annotations

import numpy as np

from .kinematics import LOWER, Frames, _cross, com_jacobians, frames
from .parameters import Robot

__all__ = [
    "mass_matrix",
    "mass_matrix_derivatives",
    "coriolis_matrix",
    "coriolis_vector",
    "gravity",
    "friction",
    "inverse_dynamics",
    "forward_dynamics",
    "kinetic_energy",
    "potential_energy",
    "total_energy",
    "state_derivative",
]

_STRICT_LOWER = np.tril(np.ones((5, 5)), -1)


def _world_inertias(robot: Robot, fr: Frames) -> np.ndarray:
    """I_i^F = R_i I_i R_i^T (eq. 40), shape (5, 3, 3)."""
    return np.einsum("iab,ibc,idc->iad", fr.R, robot.inertia_eff, fr.R)


def _mass_matrix(robot, Jv, Jw, IF):
    m = robot.mass_eff
    return (np.einsum("i,iaj,iak->jk", m, Jv, Jv)
            + np.einsum("iaj,iab,ibk->jk", Jw, IF, Jw))


def mass_matrix(robot: Robot, q) -> np.ndarray:
    """Joint-space inertia matrix M(q) [kg·m²], shape (5, 5) (eq. 39, erratum 3)."""
    fr = frames(robot, q)
    Jv, Jw = com_jacobians(robot, q, fr)
    return _mass_matrix(robot, Jv, Jw, _world_inertias(robot, fr))


def mass_matrix_derivatives(robot: Robot, q) -> np.ndarray:
    """Partial derivatives dM/dq_k, shape (5, 5, 5), ``D[k] = dM/dq_k`` [kg·m²/rad].

    Analytic: a revolute joint k turns every vector fixed in links i >= k by z_k x (.),
    so ``dJv_i[:, j]/dq_k`` is ``z_k x Jv_i[:, j]`` for k <= j and ``z_j x Jv_i[:, k]``
    for j < k, and ``dI_i^F/dq_k = [z_k]x I_i^F - I_i^F [z_k]x`` for k <= i.
    """
    fr = frames(robot, q)
    Jv, Jw = com_jacobians(robot, q, fr)
    IF = _world_inertias(robot, fr)
    z = fr.z
    m = robot.mass_eff
    cv = Jv.transpose(0, 2, 1)            # columns: cv[i, j] = Jv_i[:, j], shape (5, 5, 3)
    cw = Jw.transpose(0, 2, 1)
    upper = LOWER.T                        # upper[k, j] = 1 where k <= j
    zk = z[:, None, None, :]
    # dcv[k, i, j] = d cv[i, j] / dq_k: z_k x cv[i, j] where k <= j, z_j x cv[i, k] where j < k
    A = _cross(np.broadcast_to(zk, (5, 5, 5, 3)), cv[None])
    B = _cross(np.broadcast_to(z[None, None, :, :], (5, 5, 5, 3)),
               np.broadcast_to(cv.transpose(1, 0, 2)[:, :, None, :], (5, 5, 5, 3)))
    dcv = A * upper[:, None, :, None] + B * _STRICT_LOWER[:, None, :, None]
    dcw = _cross(np.broadcast_to(zk, (5, 5, 5, 3)), cw[None]) * upper[:, None, :, None]
    P = np.einsum("i,kija,ila->kjl", m, dcv, cv)
    Iw = np.einsum("iab,ilb->ila", IF, cw)                          # I_i^F Jw_i[:, l]
    Q = np.einsum("kija,ila->kjl", dcw, Iw)
    # (dI_i/dq_k) v = z_k x (I v) - I (z_k x v), for k <= i
    zxw = _cross(np.broadcast_to(zk, (5, 5, 5, 3)), cw[None])          # [k, i, l]
    dIw = (_cross(np.broadcast_to(zk, (5, 5, 5, 3)), Iw[None])
           - np.einsum("iab,kilb->kila", IF, zxw)) * LOWER.T[:, :, None, None]
    R = np.einsum("ija,kila->kjl", cw, dIw)
    return P + P.transpose(0, 2, 1) + Q + Q.transpose(0, 2, 1) + R


def coriolis_matrix(robot: Robot, q, qd) -> np.ndarray:
    """Coriolis/centrifugal matrix C(q, qd) [kg·m²/s], shape (5, 5), Christoffel form.

    ``C_ij = 1/2 sum_k (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k`` (eq. 30 corrected,
    erratum 4), so that ``C qd`` equals eq. 30's vector and ``dM/dt - 2C`` is skew.
    """
    D = mass_matrix_derivatives(robot, q)
    qd = np.asarray(qd, dtype=float)
    return 0.5 * (np.einsum("kij,k->ij", D, qd) + np.einsum("jik,k->ij", D, qd)
                  - np.einsum("ijk,k->ij", D, qd))


def _rnea(robot, fr, IF, qd, qdd, base_acc):
    """Recursive Newton-Euler in F, vectorised over the links: the joint torques that give
    ``qdd`` (None: zero) at ``qd`` with the base accelerating by ``base_acc`` (``-g`` for
    gravity).

    The forward recursions are prefix sums: omega_i = sum_{j<=i} z_j qd_j, the origin of
    frame i is rigid in link i-1, and the joint torque is z_j . n_j with n_j the moment
    about o_j of the suffix sums of link forces and moments.
    """
    z, o, c = fr.z, fr.o, fr.com
    w = z * qd[:, None]
    omega = np.cumsum(w, axis=0)
    omega_prev = omega - w
    dalpha = _cross(omega_prev, w)
    if qdd is not None:
        dalpha += z * qdd[:, None]
    alpha = np.cumsum(dalpha, axis=0)
    alpha_prev = alpha - dalpha
    d = o.copy()
    d[1:] -= o[:-1]                                      # o_i - o_{i-1}, rigid in link i-1
    a_o = np.cumsum(_cross(alpha_prev, d) + _cross(omega_prev, _cross(omega_prev, d)), axis=0)
    a_o += base_acc
    r = c - o
    a_c = a_o + _cross(alpha, r) + _cross(omega, _cross(omega, r))
    F = robot.mass_eff[:, None] * a_c
    N = np.einsum("iab,ib->ia", IF, alpha) + _cross(omega, np.einsum("iab,ib->ia", IF, omega))
    suffix = np.cumsum((N + _cross(c, F))[::-1], axis=0)[::-1]
    suffix_F = np.cumsum(F[::-1], axis=0)[::-1]
    return np.einsum("ia,ia->i", z, suffix - _cross(o, suffix_F))


def _gravity(robot, fr):
    """G_j = -z_j . (sum_{i>=j} m_i (c_i - o_j)) x g, eq. 31 as a scalar triple product."""
    m = robot.mass_eff
    mass_suffix = np.cumsum(m[::-1])[::-1]
    moment_suffix = np.cumsum((m[:, None] * fr.com)[::-1], axis=0)[::-1]
    arm = moment_suffix - mass_suffix[:, None] * fr.o
    return -np.einsum("ia,ia->i", fr.z, _cross(arm, robot.gravity))


def coriolis_vector(robot: Robot, q, qd) -> np.ndarray:
    """C(q, qd) qd [N·m], shape (5,)."""
    qd = np.asarray(qd, dtype=float)
    fr = frames(robot, q)
    return _rnea(robot, fr, _world_inertias(robot, fr), qd, None, np.zeros(3))


def gravity(robot: Robot, q) -> np.ndarray:
    """Gravity torque G(q) [N·m], shape (5,) (eq. 31)."""
    return _gravity(robot, frames(robot, q))


def friction(robot: Robot, qd) -> np.ndarray:
    """Joint friction torque [N·m], shape (5,): viscous plus smooth Coulomb."""
    qd = np.asarray(qd, dtype=float)
    return robot.viscous * qd + robot.coulomb * np.tanh(qd / robot.coulomb_velocity)


def _terms(robot, q, qd):
    """M and the non-inertial torque h = C qd + G + tau_f at one state."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    fr = frames(robot, q)
    Jv, Jw = com_jacobians(robot, q, fr)
    IF = _world_inertias(robot, fr)
    M = _mass_matrix(robot, Jv, Jw, IF)
    h = _rnea(robot, fr, IF, qd, None, -robot.gravity)
    if robot.has_friction:
        h = h + friction(robot, qd)
    return M, h


def inverse_dynamics(robot: Robot, q, qd, qdd) -> np.ndarray:
    """Joint torque tau(q, qd, qdd) [N·m], shape (5,) (eq. 37), by Newton-Euler (no M needed)."""
    qd = np.asarray(qd, dtype=float)
    fr = frames(robot, q)
    tau = _rnea(robot, fr, _world_inertias(robot, fr), qd, np.asarray(qdd, dtype=float),
                -robot.gravity)
    return tau + friction(robot, qd) if robot.has_friction else tau


def forward_dynamics(robot: Robot, q, qd, tau) -> np.ndarray:
    """Joint acceleration qdd(q, qd, tau) [rad/s²], shape (5,): solves M qdd = tau - h."""
    M, h = _terms(robot, q, qd)
    return np.linalg.solve(M, np.asarray(tau, dtype=float) - h)


def state_derivative(robot: Robot, x, tau) -> np.ndarray:
    """d/dt of the state ``x = (q, qd)``, shape (10,), for a torque ``tau`` [N·m]."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x[5:], forward_dynamics(robot, x[:5], x[5:], tau)])


def kinetic_energy(robot: Robot, q, qd) -> float:
    """1/2 qd^T M(q) qd [J]."""
    qd = np.asarray(qd, dtype=float)
    return 0.5 * float(qd @ mass_matrix(robot, q) @ qd)


def potential_energy(robot: Robot, q) -> float:
    """-sum_i m_i g^T p_ci [J] (eq. 19), zero with every CoM at the origin of F."""
    fr = frames(robot, q)
    return -float(robot.mass_eff @ (fr.com @ robot.gravity))


def total_energy(robot: Robot, q, qd) -> float:
    """Kinetic plus potential energy [J]."""
    return kinetic_energy(robot, q, qd) + potential_energy(robot, q)
