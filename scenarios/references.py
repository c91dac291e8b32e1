"""Reference trajectories for the joint controllers, sampled on the communication grid.

Kinds (``RunSpec.reference``):

* ``"quintic"`` - joint-space quintic between the IK solutions of two tool poses, zero
  velocity and acceleration at both ends (docs/scenario.md), held before and after;
* ``"cartesian"`` - the tool point on the straight line between the two positions with
  the same quintic time scaling; the orientation turns about one fixed axis
  (slerp); joint references from the closed-form IK (a 5-axis arm: an intermediate
  orientation is projected onto the nearest reachable one; the end poses must be
  reachable), velocities and accelerations by second-order finite differences;
* ``"step"`` - the final pose's joint angles from ``start`` on (the plant still starts
  at the initial pose);
* ``"fourier"`` - an excitation trajectory for identification, a finite Fourier series
  per joint (:class:`rvm1.excitation.FourierTrajectory`, from the run's ``[fourier]``
  table) started at ``start`` and held at its t = 0 value before; the poses are unused
  and the plant starts at rest at the series' t = 0 angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvm1.excitation import FourierTrajectory
from rvm1.kinematics import UnreachableError, inverse, pose, wrap_angle
from rvm1.parameters import Robot

__all__ = ["Pose", "REFERENCE_KINDS", "Reference", "pose_joints", "quintic_scaling",
           "reference"]

REFERENCE_KINDS = ("quintic", "cartesian", "step", "fourier")


@dataclass(frozen=True)
class Pose:
    """A tool pose: position [m] in F and roll-pitch-yaw [deg] (tool down: (180, 0, yaw))."""

    position: tuple = (0.250, 0.0, 0.050)
    rpy_deg: tuple = (180.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous pose."""
        return pose(np.asarray(self.position, dtype=float), np.radians(self.rpy_deg))


@dataclass
class Reference:
    """Joint reference on the sample grid ``t`` (shape (N,)); q, qd, qdd shape (N, 5)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    q_initial: np.ndarray
    q_final: np.ndarray


def pose_joints(robot: Robot, target: Pose, elbow: str = "up", what: str = "pose") -> np.ndarray:
    """Joint angles [rad] of a tool pose on one elbow branch; UnreachableError names ``what``."""
    try:
        return inverse(robot, target.matrix(), elbow=elbow)
    except UnreachableError as exc:
        raise UnreachableError(f"{what} {target.position} m, rpy {target.rpy_deg} deg: {exc}") from None


def quintic_scaling(t, start: float, duration: float):
    """Quintic time scaling s(t) in [0, 1] and its first two derivatives [1/s, 1/s²]."""
    tau = np.clip((np.asarray(t, dtype=float) - start) / duration, 0.0, 1.0)
    inside = (tau > 0) & (tau < 1)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = np.where(inside, 30 * tau ** 2 * (1 - tau) ** 2 / duration, 0.0)
    dds = np.where(inside, 60 * tau * (1 - tau) * (1 - 2 * tau) / duration ** 2, 0.0)
    return s, ds, dds


def reference(robot: Robot, kind: str, initial: Pose, final: Pose, t, start: float,
              move_time: float, elbow: str = "up", fourier: dict | None = None) -> Reference:
    """The joint reference of ``kind`` from ``initial`` to ``final`` on the grid ``t`` [s].

    The final angles are unwrapped towards the initial ones, so no joint turns more than
    half a revolution. ``fourier`` is the series table of the ``"fourier"`` kind. Raises
    UnreachableError (naming the pose) or ValueError.
    """
    t = np.asarray(t, dtype=float)
    if kind == "fourier":
        q, qd, qdd = FourierTrajectory.from_table(fourier).evaluate(np.maximum(t - start, 0.0))
        before = t < start
        qd[before] = qdd[before] = 0.0
        return Reference(t, q, qd, qdd, q[0].copy(), q[-1].copy())
    q_i = pose_joints(robot, initial, elbow, "initial pose")
    q_f = q_i + wrap_angle(pose_joints(robot, final, elbow, "final pose") - q_i)
    if kind == "quintic":
        return _quintic(q_i, q_f, t, float(start), float(move_time))
    if kind == "step":
        after = (t >= start)[:, None]
        q = np.where(after, q_f, q_i)
        qd = np.zeros_like(q)
        qdd = np.zeros_like(q)
    elif kind == "cartesian":
        q, qd, qdd = _cartesian(robot, initial, final, t, start, move_time, elbow, q_i)
        q_f = q[-1].copy() if t[-1] >= start + move_time else q_f
    else:
        raise ValueError(f"reference kind: expected one of {REFERENCE_KINDS}, got {kind!r}")
    return Reference(t, q, qd, qdd, q_i, q_f)


#: The last quintic reference, by its inputs: a sweep's runs share one (a perturbed plant
#: has the same geometry), and its 3 x (K, 5) arrays cost more than the rest of a run's
#: preparation. One entry, arrays read-only (shared by the runs that get it).
_LAST_QUINTIC: dict = {}


def _quintic(q_i, q_f, t, start: float, move_time: float) -> Reference:
    key = (q_i.tobytes(), q_f.tobytes(), t.tobytes(), start, move_time)
    if key not in _LAST_QUINTIC:
        s, ds, dds = quintic_scaling(t, start, move_time)
        dq = q_f - q_i
        # q, qd, qdd side by side in one block: the C loop reads it as it is
        block = np.empty((len(t), 3 * len(dq)))
        q, qd, qdd = np.split(block, 3, axis=1)
        np.add(q_i, s[:, None] * dq, out=q)
        np.multiply(ds[:, None], dq, out=qd)
        np.multiply(dds[:, None], dq, out=qdd)
        arrays = (t.copy(), q, qd, qdd, q_i.copy(), q_f.copy())
        block.setflags(write=False)
        for a in arrays:
            a.setflags(write=False)
        _LAST_QUINTIC.clear()
        _LAST_QUINTIC[key] = arrays
    return Reference(*_LAST_QUINTIC[key])


def _cartesian(robot, initial, final, t, start, move_time, elbow, q_i):
    from scipy.spatial.transform import Rotation, Slerp

    s, _, _ = quintic_scaling(t, start, move_time)
    T0, T1 = initial.matrix(), final.matrix()
    p0, p1 = T0[:3, 3], T1[:3, 3]
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    q = np.empty((len(t), 5))
    prev = q_i
    # distinct values of s only (the path is held before and after the move)
    cache = {}
    for k, sk in enumerate(s):
        key = float(sk)
        if key not in cache:
            T = np.eye(4)
            T[:3, :3] = slerp(key).as_matrix()
            T[:3, 3] = p0 + sk * (p1 - p0)
            try:
                qk = inverse(robot, T, elbow=elbow, project=True)
            except UnreachableError as exc:
                raise UnreachableError(f"straight-line path at s = {sk:.4f} "
                                       f"(t = {t[k]:.4f} s): {exc}") from None
            cache[key] = qk
        qk = cache[key]
        prev = prev + wrap_angle(qk - prev)
        q[k] = prev
    if len(t) < 3:
        return q, np.zeros_like(q), np.zeros_like(q)
    qd = np.gradient(q, t, axis=0, edge_order=2)
    qdd = np.gradient(qd, t, axis=0, edge_order=2)
    return q, qd, qdd
