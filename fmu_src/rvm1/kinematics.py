"""Kinematics of the RV-M1: frames, tool pose, closed-form inverse kinematics, Jacobians.

Frames follow the Crane & Duffy unified notation of the paper, i.e. modified
Denavit-Hartenberg (Craig): ``{}^i_jT = R_x(alpha_ij) T_x(a_ij) R_z(theta_j) T_z(S_j)``
(paper eq. 2), with the RV-M1 values of Table I. The fixed frame F has its origin where
the waist and shoulder axes meet and z_F up. At ``q = 0`` the arm lies horizontal along
x_F and the tool points straight down.

Joint vector ``q = (phi1, theta2, theta3, theta4, theta5)`` [rad]: waist, shoulder,
elbow, wrist pitch, wrist roll. All functions are free functions of ``(robot, q)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .parameters import Robot

__all__ = [
    "ALPHA",
    "UnreachableError",
    "Frames",
    "frames",
    "tool_pose",
    "tool_position",
    "rpy_from_rotation",
    "rotation_from_rpy",
    "pose",
    "tool_position_closed_form",
    "inverse",
    "inverse_all",
    "tool_jacobian",
    "com_jacobians",
    "wrap_angle",
]

#: Link twist alpha_ij of joint j = 1..5 [rad] (Table I); fixed by the arm's design.
ALPHA = (0.0, math.pi / 2, 0.0, 0.0, math.pi / 2)


class UnreachableError(ValueError):
    """The requested tool pose has no joint solution; the message says why."""


class Frames(NamedTuple):
    """Forward kinematics of every link at one configuration (fixed frame F).

    Attributes
    ----------
    R : ndarray, shape (5, 3, 3)
        Rotation of link frame i = 1..5 (``R[i-1]``) in F.
    o : ndarray, shape (5, 3)
        Origin of link frame i in F [m].
    com : ndarray, shape (5, 3)
        Centre of mass of link i in F [m] (payload merged into link 5).
    p_z : float
        Tool point beyond frame 5 along z5 [m]; ``tool`` is the tool pose.
    """

    R: np.ndarray
    o: np.ndarray
    com: np.ndarray
    p_z: float

    @property
    def z(self) -> np.ndarray:
        """Joint axes z_i in F, shape (5, 3)."""
        return self.R[:, :, 2]

    @property
    def tool(self) -> np.ndarray:
        """Homogeneous tool pose, shape (4, 4): frame 5 moved by p_z along z5 (eq. 3-4).

        A property because the dynamics, the hot path, never needs it.
        """
        T = np.eye(4)
        T[:3, :3] = self.R[4]
        T[:3, 3] = self.o[4] + self.R[4, :, 2] * self.p_z
        return T


def frames(robot: Robot, q) -> Frames:
    """All link frames, CoM positions and the tool pose at ``q`` (eq. 2-4, 22-26).

    The chain of eq. 2 with Table I's twists (alpha_12 = alpha_45 = 90 deg, the others 0)
    and a_12 = a_45 = 0 written out: frames 2..4 share the arm's vertical plane, frame 5
    adds the wrist roll (erratum 5: z5 = (c_phi s234, s_phi s234, -c234)).

    Parameters
    ----------
    robot : Robot
    q : array_like, shape (5,)
        Joint angles [rad].
    """
    phi, t2, t3, t4, t5 = (float(x) for x in q)
    c1, s1 = math.cos(phi), math.sin(phi)
    c2, s2 = math.cos(t2), math.sin(t2)
    c23, s23 = math.cos(t2 + t3), math.sin(t2 + t3)
    c234, s234 = math.cos(t2 + t3 + t4), math.sin(t2 + t3 + t4)
    c5, s5 = math.cos(t5), math.sin(t5)
    # columns of R4 (eq. 25); R5 = R4 R_x(90 deg) R_z(theta5)
    x4 = (c1 * c234, s1 * c234, s234)
    z4 = (s1, -c1, 0.0)
    x5 = [c5 * a + s5 * b for a, b in zip(x4, z4)]
    y5 = [c5 * b - s5 * a for a, b in zip(x4, z4)]
    z5 = (c1 * s234, s1 * s234, -c234)
    reach3 = robot.a23 * c2
    reach4 = reach3 + robot.a34 * c23
    o3 = (c1 * reach3, s1 * reach3, robot.a23 * s2)
    o4 = (c1 * reach4, s1 * reach4, o3[2] + robot.a34 * s23)
    flat = np.array([
        c1, -s1, 0.0, s1, c1, 0.0, 0.0, 0.0, 1.0,
        c1 * c2, -c1 * s2, s1, s1 * c2, -s1 * s2, -c1, s2, c2, 0.0,
        c1 * c23, -c1 * s23, s1, s1 * c23, -s1 * s23, -c1, s23, c23, 0.0,
        x4[0], -c1 * s234, s1, x4[1], -s1 * s234, -c1, s234, c234, 0.0,
        x5[0], y5[0], z5[0], x5[1], y5[1], z5[1], x5[2], y5[2], z5[2],
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *o3, *o4,
        o4[0] + robot.S5 * z5[0], o4[1] + robot.S5 * z5[1], o4[2] + robot.S5 * z5[2],
    ])
    R = flat[:45].reshape(5, 3, 3)
    o = flat[45:].reshape(5, 3)
    com = o + np.einsum("ijk,ik->ij", R, robot.com_eff)
    return Frames(R, o, com, robot.p_z)


def tool_pose(robot: Robot, q) -> np.ndarray:
    """Tool pose ``{}^F_H T`` as a 4x4 homogeneous matrix (eq. 4)."""
    return frames(robot, q).tool


def tool_position(robot: Robot, q) -> np.ndarray:
    """Tool point in F [m], shape (3,) (eq. 5-10)."""
    return frames(robot, q).tool[:3, 3]


def tool_position_closed_form(robot: Robot, q) -> np.ndarray:
    """Closed form of the tool point, eq. 5-7 with the sign of eq. 6 corrected (erratum 1).

    Kept separate from :func:`frames` so that the two can check each other. ``q`` of
    shape (5,) gives shape (3,); shape (K, 5) gives (K, 3) (one numpy pass, no loop).
    """
    q = np.asarray(q, dtype=float)
    phi, t2, t3, t4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    lz = robot.S5 + robot.p_z
    reach = robot.a23 * np.cos(t2) + robot.a34 * np.cos(t2 + t3) + lz * np.sin(t2 + t3 + t4)
    z = robot.a23 * np.sin(t2) + robot.a34 * np.sin(t2 + t3) - lz * np.cos(t2 + t3 + t4)
    return np.stack([np.cos(phi) * reach, np.sin(phi) * reach, z], axis=-1)


def rpy_from_rotation(R) -> np.ndarray:
    """Roll-pitch-yaw (about fixed x, y, z) of a rotation, eq. 11-13 in atan2 form [rad].

    ``R = R_z(yaw) R_y(pitch) R_x(roll)``; pitch in [-pi/2, pi/2].
    """
    R = np.asarray(R)
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def rotation_from_rpy(rpy) -> np.ndarray:
    """Rotation ``R_z(yaw) R_y(pitch) R_x(roll)`` from roll-pitch-yaw [rad]."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def pose(position, rpy) -> np.ndarray:
    """4x4 pose from a position [m] and roll-pitch-yaw [rad]."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_rpy(rpy)
    T[:3, 3] = position
    return T


def wrap_angle(x):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(x) + math.pi) % (2 * math.pi) - math.pi


def inverse_all(robot: Robot, target, *, project: bool = False, tol: float = 1e-9,
                phi_hint: float = 0.0):
    """Both elbow branches of the closed-form inverse kinematics (eq. 14-18, erratum 6).

    Parameters
    ----------
    robot : Robot
    target : array_like, shape (4, 4)
        Desired tool pose in F.
    project : bool
        A 5-axis arm can only point its tool within its own vertical plane. If False, a
        target whose approach vector leaves that plane by more than ``tol`` raises
        :class:`UnreachableError`; if True, the orientation is projected onto the
        nearest reachable one (the position is kept).
    tol : float
        Tolerance of the approach-vector plane check and of the reach limits.
    phi_hint : float
        Waist angle used when the tool point and approach are both on the waist axis,
        where phi1 is undetermined [rad].

    Returns
    -------
    dict
        ``{"up": q_up, "down": q_down}``, each a joint vector of shape (5,) [rad] with
        angles wrapped to [-pi, pi).
    """
    R, p = _checked_pose(target)
    phi = _waist_angle(p, R[:, 2], tol, phi_hint)
    R = _in_arm_plane(R, phi, project, tol)
    return _elbow_branches(robot, R, p, phi, tol)


def _checked_pose(target):
    """Rotation (3, 3) and position (3,) of a finite 4x4 pose with a proper rotation."""
    T = np.asarray(target, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise UnreachableError(f"target must be a finite 4x4 pose, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise UnreachableError("target rotation is not a proper rotation matrix")
    return R, T[:3, 3]


def _waist_angle(p, approach, tol, phi_hint) -> float:
    """phi1 [rad]: the whole arm lies in the vertical plane through it, tool point included."""
    if math.hypot(p[0], p[1]) > tol:
        return math.atan2(p[1], p[0])
    if math.hypot(approach[0], approach[1]) > tol:
        return math.atan2(approach[1], approach[0])
    return float(phi_hint)


def _in_arm_plane(R, phi, project, tol):
    """``R`` if its approach lies in the arm's plane at ``phi``, else its projection (or raise)."""
    approach = R[:, 2].copy()
    normal = np.array([-math.sin(phi), math.cos(phi), 0.0])
    off_plane = float(normal @ approach)
    if abs(off_plane) <= tol:
        return R
    if not project:
        raise UnreachableError(
            f"orientation not reachable by a 5-axis arm: the approach vector leaves the "
            f"arm's vertical plane (waist angle {math.degrees(phi):.3f} deg) by "
            f"{math.degrees(math.asin(max(-1.0, min(1.0, off_plane)))):.6f} deg; "
            "pass project=True to use the nearest reachable orientation")
    approach = approach - off_plane * normal
    norm = np.linalg.norm(approach)
    if norm < 1e-12:
        raise UnreachableError("approach vector is normal to the arm's plane; "
                               "no reachable orientation is nearest")
    approach /= norm
    x_axis = R[:, 0] - (R[:, 0] @ approach) * approach
    if np.linalg.norm(x_axis) < 1e-12:
        x_axis = np.cross(R[:, 1], approach)
    x_axis /= np.linalg.norm(x_axis)
    return np.column_stack([x_axis, np.cross(approach, x_axis), approach])


def _elbow_branches(robot, R, p, phi, tol) -> dict:
    """Both elbow solutions for a pose whose approach lies in the arm's plane at ``phi``."""
    approach = R[:, 2]
    cphi, sphi = math.cos(phi), math.sin(phi)
    # theta234 from the approach z5 = (c_phi s234, s_phi s234, -c234).
    t234 = math.atan2(cphi * approach[0] + sphi * approach[1], -approach[2])
    wrist = p - (robot.S5 + robot.p_z) * approach   # origin of frames 4 and 5
    r = cphi * wrist[0] + sphi * wrist[1]
    zw = wrist[2]
    a23, a34 = robot.a23, robot.a34
    c3 = (r * r + zw * zw - a23 * a23 - a34 * a34) / (2 * a23 * a34)
    if abs(c3) > 1 + tol:
        dist = math.hypot(r, zw)
        raise UnreachableError(
            f"out of reach: the wrist centre is {dist:.6f} m from the shoulder, the arm "
            f"reaches from {abs(a23 - a34):.6f} m to {a23 + a34:.6f} m")
    c3 = max(-1.0, min(1.0, c3))
    s3_abs = math.sqrt(max(0.0, 1.0 - c3 * c3))
    solutions = {}
    for branch, s3 in (("up", -s3_abs), ("down", s3_abs)):
        t3 = math.atan2(s3, c3)
        t2 = math.atan2(zw, r) - math.atan2(a34 * s3, a23 + a34 * c3)
        t4 = t234 - t2 - t3
        R4 = _frame4_rotation(phi, t2 + t3 + t4)
        # R5 = R4 R_x(90 deg) R_z(theta5): read theta5 from (R4 R_x(90))^T R.
        Rz5 = (R4 @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])).T @ R
        t5 = math.atan2(Rz5[1, 0], Rz5[0, 0])
        solutions[branch] = wrap_angle(np.array([phi, t2, t3, t4, t5]))
    return solutions


def _frame4_rotation(phi: float, t234: float) -> np.ndarray:
    """Rotation of frame 4 in F (eq. 25)."""
    c, s, c4, s4 = math.cos(phi), math.sin(phi), math.cos(t234), math.sin(t234)
    return np.array([[c * c4, -c * s4, s], [s * c4, -s * s4, -c], [s4, c4, 0.0]])


def inverse(robot: Robot, target, elbow: str = "up", **kwargs) -> np.ndarray:
    """Closed-form inverse kinematics on one elbow branch (``"up"`` or ``"down"``).

    See :func:`inverse_all` for the parameters; raises :class:`UnreachableError`.
    """
    if elbow not in ("up", "down"):
        raise ValueError(f"elbow: expected 'up' or 'down', got {elbow!r}")
    return inverse_all(robot, target, **kwargs)[elbow]


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def _cross(a, b):
    """Cross product over the last axis of broadcastable arrays.

    One einsum over the Levi-Civita symbol: np.cross costs several times more for the
    handfuls of 3-vectors the dynamics works on.
    """
    return np.einsum("ijk,...j,...k->...i", _LEVI_CIVITA, a, b)


#: LOWER[i, j] = 1 where joint j moves link i (j <= i).
LOWER = np.tril(np.ones((5, 5)))


def com_jacobians(robot: Robot, q, fr: Frames | None = None):
    """Geometric Jacobians of every link's centre of mass (eq. 32-36, erratum 5).

    Returns
    -------
    Jv : ndarray, shape (5, 3, 5)
        ``Jv[i]`` maps qd [rad/s] to the velocity of CoM i+1 in F [m/s].
    Jw : ndarray, shape (5, 3, 5)
        ``Jw[i]`` maps qd to the angular velocity of link i+1 in F [rad/s].
    """
    fr = frames(robot, q) if fr is None else fr
    z = fr.z
    lever = fr.com[:, None, :] - fr.o[None, :, :]            # (link i, joint j, 3)
    Jv = _cross(np.broadcast_to(z[None], lever.shape), lever) * LOWER[:, :, None]
    Jw = z[None, :, :] * LOWER[:, :, None]
    return Jv.transpose(0, 2, 1), Jw.transpose(0, 2, 1)


def tool_jacobian(robot: Robot, q) -> np.ndarray:
    """Geometric Jacobian of the tool point, shape (6, 5): linear rows then angular rows."""
    fr = frames(robot, q)
    z = fr.z
    J = np.empty((6, 5))
    J[:3] = _cross(z, fr.tool[:3, 3][None, :] - fr.o).T
    J[3:] = z.T
    return J
