"""Kinematics: FK against independent forms, IK round trips, Jacobians against finite differences."""

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, strategies as st

from rvm1 import kinematics as kin
from rvm1.kinematics import UnreachableError

from pinocchio_oracle import build


def dh_chain(robot, q):
    """Eq. 2 applied link by link: R_x(alpha) T_x(a) R_z(theta) T_z(S), then T_z(p_z)."""
    a = (0, 0, robot.a23, robot.a34, 0)
    S = (0, 0, 0, 0, robot.S5)
    T = np.eye(4)
    for j in range(5):
        ca, sa = math.cos(kin.ALPHA[j]), math.sin(kin.ALPHA[j])
        c, s = math.cos(q[j]), math.sin(q[j])
        T = T @ np.array([[c, -s, 0, a[j]], [s * ca, c * ca, -sa, -sa * S[j]],
                          [s * sa, c * sa, ca, ca * S[j]], [0, 0, 0, 1]])
    tool = np.eye(4)
    tool[2, 3] = robot.p_z
    return T @ tool


def test_forward_kinematics_equals_closed_form_and_dh_chain(robot, rng):
    for q in rng.uniform(-np.pi, np.pi, (300, 5)):
        T = kin.tool_pose(robot, q)
        np.testing.assert_allclose(T[:3, 3], kin.tool_position_closed_form(robot, q), atol=1e-14)
        np.testing.assert_allclose(T, dh_chain(robot, q), atol=1e-14)


def test_forward_kinematics_equals_pinocchio_frames(robot, rng):
    model, tool = build(robot)
    data = model.createData()
    for q in rng.uniform(-np.pi, np.pi, (50, 5)):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        fr = kin.frames(robot, q)
        for j in range(5):
            np.testing.assert_allclose(fr.R[j], data.oMi[j + 1].rotation, atol=1e-14)
            np.testing.assert_allclose(fr.o[j], data.oMi[j + 1].translation, atol=1e-14)
        np.testing.assert_allclose(fr.tool[:3, 3], data.oMf[tool].translation, atol=1e-14)


def test_zero_configuration_is_horizontal_with_tool_pointing_down(robot):
    T = kin.tool_pose(robot, np.zeros(5))
    np.testing.assert_allclose(T[:3, 3], [robot.a23 + robot.a34, 0, -(robot.S5 + robot.p_z)],
                               atol=1e-15)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-15)
    fr = kin.frames(robot, np.zeros(5))
    np.testing.assert_allclose(fr.o[3], [robot.a23 + robot.a34, 0, 0], atol=1e-15)


@given(st.tuples(*[st.floats(-math.pi, math.pi)] * 2, st.floats(-1.45, 1.45)))
def test_rpy_round_trips_through_rotation(rpy):
    R = kin.rotation_from_rpy(rpy)
    np.testing.assert_allclose(kin.rotation_from_rpy(kin.rpy_from_rotation(R)), R, atol=1e-12)


def reachable_targets(robot, rng, n):
    """Poses made by FK of random joint angles away from the reach limits and the waist axis."""
    targets = []
    while len(targets) < n:
        q = rng.uniform([-np.pi, -np.pi, -np.pi + 0.05, -np.pi, -np.pi],
                        [np.pi, np.pi, np.pi - 0.05, np.pi, np.pi])
        if abs(math.sin(q[2])) < 0.05:           # elbow straight: the branches coincide
            continue
        T = kin.tool_pose(robot, q)
        if math.hypot(T[0, 3], T[1, 3]) < 0.02:  # on the waist axis phi1 is undetermined
            continue
        targets.append(T)
    return targets


def test_inverse_then_forward_returns_target_on_both_branches(robot, rng):
    for T in reachable_targets(robot, rng, 500):
        for branch, q in kin.inverse_all(robot, T).items():
            T2 = kin.tool_pose(robot, q)
            assert np.abs(T2[:3, 3] - T[:3, 3]).max() < 1e-9, branch
            # entries of R2 - R are the rotation error angle to first order
            assert np.abs(T2[:3, :3] - T[:3, :3]).max() < 1e-9, branch


def test_elbow_up_branch_has_the_elbow_above_the_shoulder_wrist_line(robot, rng):
    for T in reachable_targets(robot, rng, 100):
        sols = kin.inverse_all(robot, T)
        assert sols["up"][2] <= 0 <= sols["down"][2]


def test_out_of_reach_target_raises_unreachable_error(robot):
    T = kin.pose([0.9, 0.0, 0.0], [math.pi, 0, 0])
    with pytest.raises(UnreachableError, match="out of reach"):
        kin.inverse(robot, T)


def test_orientation_out_of_the_arm_plane_raises_unless_projected(robot):
    q = np.array([0.4, 0.6, -1.0, 0.3, 0.2])
    T = kin.tool_pose(robot, q)
    tilted = T.copy()
    tilted[:3, :3] = kin.rotation_from_rpy([0.2, 0.0, 0.0]) @ T[:3, :3]
    with pytest.raises(UnreachableError, match="5-axis"):
        kin.inverse(robot, tilted)
    q_proj = kin.inverse(robot, tilted, project=True)
    T_proj = kin.tool_pose(robot, q_proj)
    np.testing.assert_allclose(T_proj[:3, 3], tilted[:3, 3], atol=1e-9)
    # the projected approach is the normalised in-plane part of the requested one
    phi = q_proj[0]
    n = np.array([-math.sin(phi), math.cos(phi), 0.0])
    a = tilted[:3, 2] - (tilted[:3, 2] @ n) * n
    np.testing.assert_allclose(T_proj[:3, 2], a / np.linalg.norm(a), atol=1e-9)


def test_non_rotation_target_is_refused(robot):
    T = np.eye(4)
    T[:3, :3] *= 2
    with pytest.raises(UnreachableError, match="rotation"):
        kin.inverse(robot, T)


def test_tool_jacobian_equals_finite_differences_of_forward_kinematics(robot, rng):
    eps = 1e-7
    for q in rng.uniform(-np.pi, np.pi, (30, 5)):
        J = kin.tool_jacobian(robot, q)
        R0 = kin.tool_pose(robot, q)[:3, :3]
        for k, e in enumerate(np.eye(5)):
            Tp, Tm = kin.tool_pose(robot, q + eps * e), kin.tool_pose(robot, q - eps * e)
            np.testing.assert_allclose(J[:3, k], (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps), atol=1e-8)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * eps) @ R0.T     # skew(omega)
            np.testing.assert_allclose(J[3:, k], [dR[2, 1], dR[0, 2], dR[1, 0]], atol=1e-8)


def test_com_jacobians_equal_finite_differences_of_com_positions(robot, rng):
    eps = 1e-7
    for q in rng.uniform(-np.pi, np.pi, (30, 5)):
        Jv, Jw = kin.com_jacobians(robot, q)
        fr = kin.frames(robot, q)
        for k, e in enumerate(np.eye(5)):
            fp, fm = kin.frames(robot, q + eps * e), kin.frames(robot, q - eps * e)
            np.testing.assert_allclose(Jv[:, :, k], (fp.com - fm.com) / (2 * eps), atol=1e-8)
            for i in range(5):
                dR = (fp.R[i] - fm.R[i]) / (2 * eps) @ fr.R[i].T
                np.testing.assert_allclose(Jw[i, :, k], [dR[2, 1], dR[0, 2], dR[1, 0]], atol=1e-8)
