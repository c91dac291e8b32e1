"""URDF and MJCF export: the readers (Pinocchio, MuJoCo) rebuild rvm1's dynamics from the files.

Pinocchio parses the exported URDF and MuJoCo compiles the exported MJCF; neither uses
rvm1's algorithms. Their M, C qd, G and inverse dynamics must equal rvm1.dynamics to 1e-9
relative at 200 random states, for both shipped sets and a user set with a payload.
"""

import subprocess
import sys

import numpy as np
import pytest

import rvm1
from rvm1 import dynamics as dyn
from rvm1.kinematics import frames, tool_pose
from rvm1.parameters import to_toml
from rvm1.robot_description import to_mjcf, to_urdf

pin = pytest.importorskip("pinocchio")
from pinocchio_oracle import build as oracle_build  # noqa: E402

N_STATES = 200
REL = 1e-9


def user_set(tmp_path):
    """A user TOML file: off-axis CoMs, a tilted gravity, a payload, viscous friction."""
    base = rvm1.load("solid")
    robot = base.replace(payload=0.4, gravity=np.array([0.3, -0.2, -9.8]),
                         viscous=np.array([0.1, 0.2, 0.1, 0.05, 0.02]))
    for i, com in enumerate(([0.01, 0.02, -0.03], [0.12, 0.01, 0.02], [0.07, -0.01, 0.01],
                             [0.005, -0.03, 0.004], [0.002, 0.003, 0.05]), start=1):
        robot = robot.with_link(i, com=np.array(com))
    robot = robot.with_link(2, inertia=robot.links[1].inertia
                            + np.array([[0, 2e-4, -1e-4], [2e-4, 0, 3e-4], [-1e-4, 3e-4, 0]]))
    path = tmp_path / "my_arm.toml"
    path.write_text(to_toml(robot.replace(name="my_arm")), encoding="utf-8")
    return rvm1.load(path)


@pytest.fixture(params=["cad", "solid", "user_payload"])
def any_set(request, tmp_path):
    if request.param == "user_payload":
        return user_set(tmp_path)
    return rvm1.load(request.param)


def states(seed=13):
    rng = np.random.default_rng(seed)
    return zip(rng.uniform(-np.pi, np.pi, (N_STATES, 5)), rng.uniform(-3, 3, (N_STATES, 5)),
               rng.uniform(-5, 5, (N_STATES, 5)))


def rel_diff(a, b):
    """max |a - b| relative to max |b| (never near zero at random states)."""
    return float(np.abs(np.asarray(a) - b).max() / np.abs(b).max())


def pin_from_urdf(robot):
    model = pin.buildModelFromXML(to_urdf(robot))
    model.gravity = pin.Motion(np.array(robot.gravity, dtype=float), np.zeros(3))
    return model, model.createData()


def test_urdf_in_pinocchio_gives_rvm1_dynamics(any_set):
    robot = any_set
    model, data = pin_from_urdf(robot)
    assert (model.nq, model.nv) == (5, 5)
    worst = dict.fromkeys(("M", "Cqd", "G", "tau"), 0.0)
    for q, qd, qdd in states():
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        G = pin.computeGeneralizedGravity(model, data, q)
        Cqd = pin.nonLinearEffects(model, data, q, qd) - G
        tau = pin.rnea(model, data, q, qd, qdd)
        worst["M"] = max(worst["M"], rel_diff(M, dyn.mass_matrix(robot, q)))
        worst["Cqd"] = max(worst["Cqd"], rel_diff(Cqd, dyn.coriolis_vector(robot, q, qd)))
        worst["G"] = max(worst["G"], rel_diff(G, dyn.gravity(robot, q)))
        rvm1_tau = dyn.inverse_dynamics(robot, q, qd, qdd) - dyn.friction(robot, qd)
        worst["tau"] = max(worst["tau"], rel_diff(tau, rvm1_tau))
    assert max(worst.values()) < REL, worst


def test_urdf_frames_match_rvm1_kinematics_and_the_test_oracle(any_set):
    robot = any_set
    model, data = pin_from_urdf(robot)
    oracle, _ = oracle_build(robot)
    odata = oracle.createData()
    tool = model.getFrameId("tool")
    for q, qd, _ in list(states(7))[:50]:
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        fr = frames(robot, q)
        for j in range(5):
            np.testing.assert_allclose(data.oMi[j + 1].rotation, fr.R[j], atol=1e-12)
            np.testing.assert_allclose(data.oMi[j + 1].translation, fr.o[j], atol=1e-12)
        np.testing.assert_allclose(data.oMf[tool].homogeneous, tool_pose(robot, q), atol=1e-12)
        np.testing.assert_allclose(pin.crba(model, data, q), pin.crba(oracle, odata, q),
                                   rtol=0, atol=1e-12)


def test_exports_are_well_formed_xml(any_set):
    import xml.etree.ElementTree as ET
    urdf, mjcf = ET.fromstring(to_urdf(any_set)), ET.fromstring(to_mjcf(any_set))
    assert urdf.tag == "robot" and mjcf.tag == "mujoco"


def test_urdf_damping_is_the_viscous_friction(tmp_path):
    robot = user_set(tmp_path)
    model, _ = pin_from_urdf(robot)
    np.testing.assert_allclose(model.damping, robot.viscous, rtol=0, atol=0)


def test_export_cli_writes_a_user_set_with_payload(tmp_path):
    robot = user_set(tmp_path)
    out = tmp_path / "sub" / "arm.urdf"
    proc = subprocess.run([sys.executable, "-m", "rvm1.cli", "export-model", "--params",
                           robot.source, "--format", "urdf", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    model = pin.buildModelFromUrdf(str(out))
    q = np.array([0.3, -0.4, 0.5, 0.2, -1.0])
    M = pin.crba(model, model.createData(), q)
    np.testing.assert_allclose(np.triu(M) + np.triu(M, 1).T, dyn.mass_matrix(robot, q),
                               rtol=0, atol=1e-12)
    assert sum(i.mass for i in model.inertias[1:]) == pytest.approx(
        robot.masses.sum() + robot.payload, rel=1e-14)


def test_export_cli_names_a_missing_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rvm1.cli", "export-model", "--params",
                           str(tmp_path / "nope.toml"), "--format", "mjcf"],
                          capture_output=True, text=True)
    assert proc.returncode != 0
    assert "nope.toml" in proc.stderr and "no such parameter file" in proc.stderr


# --------------------------------------------------------------------------- MuJoCo

def mujoco_model(robot):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    return mujoco, m, mujoco.MjData(m)


def full_mass_matrix(mujoco, m, d):
    M = np.zeros((m.nv, m.nv))
    try:                      # mujoco >= 3.4: mj_fullM(m, d, dst)
        mujoco.mj_fullM(m, d, M)
    except TypeError:         # older: mj_fullM(m, dst, qM)
        mujoco.mj_fullM(m, M, d.qM)
    return M


def test_mjcf_in_mujoco_gives_rvm1_mass_matrix_and_bias(any_set):
    robot = any_set
    mujoco, m, d = mujoco_model(robot)
    assert (m.nq, m.nv, m.nu) == (5, 5, 5)
    np.testing.assert_allclose(m.dof_damping, robot.viscous, rtol=0, atol=0)
    tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
    worst_M = worst_bias = 0.0
    for q, qd, _ in states(11):
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        worst_M = max(worst_M, rel_diff(full_mass_matrix(mujoco, m, d), dyn.mass_matrix(robot, q)))
        bias = dyn.coriolis_vector(robot, q, qd) + dyn.gravity(robot, q)
        worst_bias = max(worst_bias, rel_diff(d.qfrc_bias, bias))
        np.testing.assert_allclose(d.site_xpos[tool], tool_pose(robot, q)[:3, 3], atol=1e-12)
    assert worst_M < REL and worst_bias < REL, (worst_M, worst_bias)


def simulate_paper_run_in_mujoco(spec, csv, integrator, samples=None):
    """The run's PD + G law closed on MuJoCo (MJCF of the run's set), torque held per step.

    G(q) is MuJoCo's own (bias force at rest); the references come from rvm1's recording
    ``csv`` (signal name -> array), over its first ``samples`` samples (all by default).
    Returns the joint errors e = q_ref - q at the samples, shape (K, 5) [rad].
    """
    robot = rvm1.load(spec.plant_params)
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot, timestep=spec.step, integrator=integrator))
    d, rest = mujoco.MjData(m), mujoco.MjData(m)
    kp = np.array(spec.controller_params["Kp"], dtype=float)
    kd = np.array(spec.controller_params["Kd"], dtype=float)
    q_ref, qd_ref = (np.column_stack([csv[f"{k}[{i + 1}]"][:samples] for i in range(5)])
                     for k in ("q_ref", "qd_ref"))
    d.qpos[:] = [csv[f"q[{i + 1}]"][0] for i in range(5)]
    errors = np.empty_like(q_ref)
    for k in range(len(q_ref)):
        q, qd = d.qpos.copy(), d.qvel.copy()
        rest.qpos[:] = q
        mujoco.mj_forward(m, rest)
        errors[k] = q_ref[k] - q
        d.ctrl[:] = kp * (q_ref[k] - q) + kd * (qd_ref[k] - qd) + rest.qfrc_bias
        mujoco.mj_step(m, d)
    return errors


@pytest.mark.slow
def test_paper_scenario_in_mujoco_matches_rvm1_run():
    """MuJoCo's RK4 at the run's step is the FMU's RK4 (one substep of h_max = h): the joint
    errors agree to rounding, 1e-12 rad, over the whole run; MuJoCo's Euler integrator,
    first order, does not (the check can tell integrators apart: its error is above 1e-7
    rad within the first 0.1 s)."""
    pytest.importorskip("mujoco")
    from rvm1.scenarios import run
    from rvm1.scenarios.config import load_scenario

    for spec in load_scenario("scenarios/paper.toml").runs:
        result = run(spec)                               # the plant FMU in build/, every step
        assert result.status == "ok", result.message
        e_rvm1 = np.column_stack([result.signals[f"e[{i + 1}]"] for i in range(5)])
        assert np.abs(e_rvm1).max() > 0.05          # the arm really moves and lags
        e_rk4 = simulate_paper_run_in_mujoco(spec, result.signals, "RK4")
        assert np.abs(e_rk4 - e_rvm1).max() < 1e-12, spec.name
        first = round(0.1 / spec.step)
        e_euler = simulate_paper_run_in_mujoco(spec, result.signals, "Euler", first)
        e_rvm1 = e_rvm1[:first]
        assert np.abs(e_euler - e_rvm1).max() > 1e-7, spec.name
