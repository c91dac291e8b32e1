"""Test-only oracle: the same parameter set as a Pinocchio model.

Joint placements come from the modified-DH chain of paper eq. 2 (R_x(alpha) T_x(a) T_z(S),
then a revolute joint about z), built here from Table I independently of
rvm1.kinematics.frames; inertias enter as Pinocchio Inertia(m, CoM, centroidal tensor), a payload as its own body.
"""

import numpy as np
import pinocchio as pin

from rvm1.kinematics import ALPHA


def build(robot):
    """Pinocchio model of ``robot`` and the frame id of the tool point."""
    model = pin.Model()
    a = (0.0, 0.0, robot.a23, robot.a34, 0.0)
    S = (0.0, 0.0, 0.0, 0.0, robot.S5)
    parent = 0
    for j in range(5):
        placement = (pin.SE3(pin.utils.rotate("x", ALPHA[j]), np.zeros(3))
                     * pin.SE3(np.eye(3), np.array([a[j], 0.0, S[j]])))
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{j + 1}")
        link = robot.links[j]
        model.appendBodyToJoint(
            parent, pin.Inertia(link.mass, np.array(link.com), np.array(link.inertia)),
            pin.SE3.Identity())
    if robot.payload > 0:   # a point mass of its own: checks rvm1's merge into link 5
        model.appendBodyToJoint(parent, pin.Inertia(robot.payload, np.array([0, 0, robot.p_z]),
                                                    np.zeros((3, 3))), pin.SE3.Identity())
    tool = model.addFrame(pin.Frame("tool", parent, 0, pin.SE3(np.eye(3), np.array([0, 0, robot.p_z])),
                                    pin.FrameType.OP_FRAME))
    model.gravity = pin.Motion(np.array(robot.gravity, dtype=float), np.zeros(3))
    return model, tool
