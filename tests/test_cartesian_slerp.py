"""The straight-line reference turns the tool at a uniform rate about one axis (slerp)."""

import numpy as np

import rvm1
from rvm1.kinematics import rpy_from_rotation, tool_pose
from rvm1.scenarios import Pose
from rvm1.scenarios.references import quintic_scaling, reference


def test_cartesian_reference_yaws_in_proportion_to_the_path_parameter():
    robot = rvm1.load("cad")
    t = np.linspace(0.0, 1.0, 101)
    start, final = Pose((0.25, 0.0, 0.05), (180, 0, 0)), Pose((0.15, 0.25, -0.05), (180, 0, 60))
    ref = reference(robot, "cartesian", start, final, t, 0.0, 1.0)
    s, _, _ = quintic_scaling(t, 0.0, 1.0)
    for k in range(0, len(t), 10):
        T = tool_pose(robot, ref.q[k])
        roll, pitch, yaw = np.degrees(rpy_from_rotation(T[:3, :3]))
        assert abs(abs(roll) - 180) < 1e-9 and abs(pitch) < 1e-9
        assert abs(yaw - 60 * s[k]) < 1e-9
        np.testing.assert_allclose(T[:3, 3], (1 - s[k]) * np.array(start.position)
                                   + s[k] * np.array(final.position), atol=1e-12)
