"""The closed loop of the paper scenario stepped from Python on MuJoCo and on Pinocchio,
with the torque held over each step (as rvm1 holds it) and G(q) from the controller's
nominal model: the held-torque peers of ``bench_peers.py``."""

from __future__ import annotations

import numpy as np


def mujoco_gravity(nominal):
    """G(q) [N·m] of MuJoCo model ``nominal`` (torque motors, no compensation): a function
    of q (shape (5,)) filling and returning one array (recursive Newton-Euler at rest)."""
    import mujoco
    data, G = mujoco.MjData(nominal), np.empty(5)
    kinematics, com, rne = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_rne

    def gravity(q):
        data.qpos[:] = q
        kinematics(nominal, data)
        com(nominal, data)
        rne(nominal, data, 0, G)
        return G
    return gravity


def mujoco_held_loop(model, gravity, q0, q_ref, qd_ref, kp, kd):
    """The closed loop stepped from Python on MuJoCo's RK4, torque held over each step:
    ``ctrl = Kp e + Kd ed + G(q_k)`` with G from the nominal model; q at every sample."""
    import mujoco
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    n = len(q_ref) - 1
    Q = np.empty((n + 1, 5))
    Q[0] = q0
    step, qpos, qvel, ctrl = mujoco.mj_step, data.qpos, data.qvel, data.ctrl
    for k in range(n):
        ctrl[:] = kp * (q_ref[k] - qpos) + kd * (qd_ref[k] - qvel) + gravity(qpos)
        step(model, data)
        Q[k + 1] = qpos
    return Q


def pinocchio_setup(robot, nominal):
    """Pinocchio models of the plant ``robot`` and the controller's ``nominal`` set."""
    import pinocchio as pin

    from rvm1.robot_description import to_urdf
    built = []
    for r in (robot, nominal):
        model = pin.buildModelFromXML(to_urdf(r))
        built.append((model, model.createData()))
    return built


def pinocchio_loop(built, robot, q0, q_ref, qd_ref, kp, kd, h):
    """The closed loop in Python on Pinocchio: G of the nominal model, then RK4 of ABA with
    the torque held (friction terms only where the plant set has friction)."""
    import pinocchio as pin
    (model, data), (nom, nom_data) = built
    aba, grav = pin.aba, pin.computeGeneralizedGravity
    b, fc, vc = robot.viscous, robot.coulomb, robot.coulomb_velocity
    friction = bool(np.any(b) or np.any(fc))

    def qdd(q, v, tau):
        return aba(model, data, q, v, tau - b * v - fc * np.tanh(v / vc) if friction else tau)

    n = len(q_ref) - 1
    Q = np.empty((n + 1, 5))
    q, v = np.array(q0, dtype=float), np.zeros(5)
    Q[0] = q
    for k in range(n):
        tau = kp * (q_ref[k] - q) + kd * (qd_ref[k] - v) + grav(nom, nom_data, q)
        a1 = qdd(q, v, tau)
        v2 = v + 0.5 * h * a1
        a2 = qdd(q + 0.5 * h * v, v2, tau)
        v3 = v + 0.5 * h * a2
        a3 = qdd(q + 0.5 * h * v2, v3, tau)
        v4 = v + h * a3
        a4 = qdd(q + h * v3, v4, tau)
        q = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
        v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        Q[k + 1] = q
    return Q
