"""The model commands of the rvm1 CLI: degrees at the edge, radians inside."""

import json

import numpy as np

import rvm1
from rvm1 import dynamics as dyn, kinematics as kin
from rvm1.cli import main


def run_json(capsys, argv):
    assert main(argv + ["--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_fk_prints_tool_pose_for_angles_in_degrees(capsys):
    out = run_json(capsys, ["fk", "--params", "solid", "--q", "10", "20", "-30", "40", "50"])
    q = np.radians([10, 20, -30, 40, 50])
    robot = rvm1.load("solid")
    np.testing.assert_allclose(out["tool_position_m"], kin.tool_position_closed_form(robot, q),
                               atol=1e-12)
    np.testing.assert_allclose(out["tool_rpy_deg"],
                               np.degrees(kin.rpy_from_rotation(kin.tool_pose(robot, q)[:3, :3])))


def test_ik_solutions_reproduce_the_requested_position(capsys):
    out = run_json(capsys, ["ik", "--position", "0.15", "0.25", "-0.05", "--rpy", "180", "0", "45"])
    robot = rvm1.load("cad")
    for key in ("q_elbow_up_deg", "q_elbow_down_deg"):
        T = kin.tool_pose(robot, np.radians(out[key]))
        np.testing.assert_allclose(T[:3, 3], [0.15, 0.25, -0.05], atol=1e-9)
        np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)


def test_ik_of_unreachable_pose_exits_with_status_two_and_says_why(capsys):
    assert main(["ik", "--position", "1.0", "0", "0"]) == 2
    assert "out of reach" in capsys.readouterr().err


def test_dynamics_prints_m_c_g_tau_matching_the_model(capsys):
    out = run_json(capsys, ["dynamics", "--q", "0", "30", "-40", "20", "10",
                            "--qd", "10", "20", "30", "40", "50", "--qdd", "1", "2", "3", "4", "5"])
    robot = rvm1.load("cad")
    q, qd, qdd = (np.radians(v) for v in ([0, 30, -40, 20, 10], [10, 20, 30, 40, 50], [1, 2, 3, 4, 5]))
    np.testing.assert_allclose(out["M_kg_m2"], dyn.mass_matrix(robot, q))
    np.testing.assert_allclose(out["G_N_m"], dyn.gravity(robot, q))
    np.testing.assert_allclose(np.array(out["C_kg_m2_per_s"]) @ qd, dyn.coriolis_vector(robot, q, qd),
                               atol=1e-12)
    np.testing.assert_allclose(out["tau_N_m"], dyn.inverse_dynamics(robot, q, qd, qdd))


def test_bad_parameter_file_is_a_usage_error_reported_without_a_traceback(tmp_path, capsys):
    assert main(["fk", "--params", str(tmp_path / "none.toml"), "--q", "0", "0", "0", "0", "0"]) == 2
    err = capsys.readouterr().err
    assert "no such parameter file" in err and "Traceback" not in err


def test_a_bad_velocity_or_acceleration_is_refused_in_its_own_unit(capsys):
    for option, unit in (("--q", "(degrees)"), ("--qd", "(deg/s)"), ("--qdd", "(deg/s²)")):
        assert main(["dynamics", option, "nan", "0", "0", "0", "0"]) == 2
        err = capsys.readouterr().err
        assert f"{option} expects finite numbers {unit}, got nan" in err, err
