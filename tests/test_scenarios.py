"""Scenario runner on the pythonfmu plant FMU: loop equivalence, step check, files, CLI."""

import json
import math
import pickle

import numpy as np
import pytest

import rvm1
from rvm1 import dynamics
from rvm1.cli import main as rvm1_main
from rvm1.controllers import PAPER_KD, PAPER_KP
from rvm1.integrate import advance
from rvm1.kinematics import inverse, tool_pose
from rvm1.parameters import to_toml
from rvm1.scenarios import METRIC_NAMES, FMUPlant, Pose, RunSpec, ScenarioError, run
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.references import reference
from rvm1.scenarios.reports.results import read_csv, read_npz

PAPER = "scenarios/paper.toml"


@pytest.fixture(scope="session")
def fmu_file(plant_fmus):
    return plant_fmus("python")


@pytest.fixture(scope="module")
def plant(fmu_file):
    with FMUPlant(fmu_file) as p:
        yield p


def _short(**kw):
    return RunSpec(**{"duration": 0.03, "step": 1e-4, **kw})


@pytest.mark.slow
def test_fmu_closed_loop_equals_the_model_package_loop(plant, robot):
    result = run(_short(plant_params=robot.name, duration=0.1), plant)
    assert result.status == "ok", result.message
    kp, kd = np.array(PAPER_KP), np.array(PAPER_KD)
    q_ref = np.column_stack([result.signals[f"q_ref[{i}]"] for i in range(1, 6)])
    qd_ref = np.column_stack([result.signals[f"qd_ref[{i}]"] for i in range(1, 6)])
    q, qd = q_ref[0].copy(), np.zeros(5)
    Q, TAU = [], []
    for k in range(len(result.time)):
        tau = kp * (q_ref[k] - q) + kd * (qd_ref[k] - qd) + dynamics.gravity(robot, q)
        Q.append(q)
        TAU.append(tau)
        q, qd = advance(robot, q, qd, tau, 1e-4, 1e-4)
    Q_fmu = np.column_stack([result.signals[f"q[{i}]"] for i in range(1, 6)])
    TAU_fmu = np.column_stack([result.signals[f"tau[{i}]"] for i in range(1, 6)])
    assert np.abs(Q_fmu[-1] - Q_fmu[0]).max() > 1e-4         # the arm moved
    np.testing.assert_allclose(Q_fmu, np.array(Q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(TAU_fmu, np.array(TAU), rtol=0, atol=1e-9)


def test_reset_sets_another_parameter_set_on_the_same_fmu(plant, tmp_path):
    heavy = rvm1.load("cad").with_link(5, mass=1.5)
    path = tmp_path / "heavy.toml"
    path.write_text(to_toml(heavy))
    result = run(_short(plant_params=str(path), duration=0.005), plant)
    assert result.status == "ok", result.message
    for k in (0, len(result.time) - 1):
        q = np.array([result.signals[f"q[{i}]"][k] for i in range(1, 6)])
        G = np.array([result.signals[f"G[{i}]"][k] for i in range(1, 6)])
        np.testing.assert_allclose(G, dynamics.gravity(heavy, q), rtol=1e-12, atol=1e-12)
    assert abs(G[1] - dynamics.gravity(rvm1.load("cad"), q)[1]) > 0.1


def test_a_reused_plant_repeats_a_run_exactly(plant):
    first = run(_short(plant_params="cad", duration=0.01), plant)
    run(_short(plant_params="solid", duration=0.01, controller="computed_torque"), plant)
    again = run(_short(plant_params="cad", duration=0.01), plant)
    for name in ("q[1]", "qd[3]", "tau[2]", "p[3]"):
        np.testing.assert_array_equal(first.signals[name], again.signals[name])


def test_too_long_step_is_refused_with_the_numbers(plant):
    result = run(_short(step=1e-3, duration=0.1), plant)
    assert result.status == "error"
    robot = rvm1.load("cad")
    q0 = inverse(robot, result.spec.initial.matrix(), elbow="up")
    limit_ms = 2 * dynamics.mass_matrix(robot, q0)[4, 4] / PAPER_KD[4] * 1e3
    assert 0.5 < limit_ms < 1.0                 # docs/scenario.md: marginal at 0.5 ms
    assert "communication step 1 ms is too long" in result.message
    assert "joint 5" in result.message and f"{limit_ms:.4g} ms" in result.message
    assert result.time.size == 0
    assert run(_short(step=5e-4, duration=0.005), plant).status == "ok"


def test_a_diverging_run_stops_saying_when_and_which_joint(plant):
    result = run(_short(step=1e-3, duration=0.2, check_step=False), plant)
    assert result.status == "diverged"
    assert result.metrics["diverged"] is True
    assert "joint 5" in result.message
    t_msg = float(result.message.split("t = ")[1].split(" s")[0])
    assert t_msg < 0.05                         # docs/scenario.md: within 0.05 s
    assert result.time[-1] < t_msg
    assert np.all(np.isfinite(result.signals["q[5]"]))


def test_quintic_reference_runs_between_the_two_poses_at_rest(robot):
    t = np.linspace(0, 1.2, 1201)
    spec = RunSpec()
    ref = reference(robot, "quintic", spec.initial, spec.final, t, 0.1, 1.0)
    np.testing.assert_allclose(tool_pose(robot, ref.q[0]), spec.initial.matrix(), atol=1e-12)
    np.testing.assert_allclose(tool_pose(robot, ref.q[-1]), spec.final.matrix(), atol=1e-12)
    np.testing.assert_allclose(ref.q[t <= 0.1], np.broadcast_to(ref.q[0], ref.q[t <= 0.1].shape))
    for arr in (ref.qd, ref.qdd):
        np.testing.assert_allclose(arr[[0, 100, -101, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.gradient(ref.q, t, axis=0)[5:-5], ref.qd[5:-5], atol=1e-4)


def test_cartesian_reference_keeps_the_tool_on_the_straight_line(robot):
    t = np.linspace(0, 1.0, 501)
    spec = RunSpec()
    ref = reference(robot, "cartesian", spec.initial, spec.final, t, 0.0, 1.0)
    p0, p1 = np.array(spec.initial.position), np.array(spec.final.position)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    P = np.array([tool_pose(robot, q)[:3, 3] for q in ref.q])
    off_line = np.linalg.norm((P - p0) - np.outer((P - p0) @ d, d), axis=1)
    assert off_line.max() < 1e-9
    np.testing.assert_allclose(P[-1], p1, atol=1e-12)
    assert np.all(np.diff((P - p0) @ d) >= -1e-12)          # monotonic along the line
    np.testing.assert_allclose(tool_pose(robot, ref.q[-1])[:3, :3], spec.final.matrix()[:3, :3],
                               atol=1e-9)


def test_run_spec_and_result_are_picklable(plant):
    spec = _short(duration=0.002, controller_params={"Kp": [1, 2, 3, 4, 5]})
    assert pickle.loads(pickle.dumps(spec)) == spec
    result = run(spec, plant)
    back = pickle.loads(pickle.dumps(result))
    assert back.status == result.status and set(back.metrics) == set(METRIC_NAMES)


def _write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_bad_scenario_file_fails_with_its_file_and_key(tmp_path):
    path = _write(tmp_path, 'duration = 0.1\n[[run]]\nname = "a"\nstepp = 1e-4\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml: \[\[run\]\] #1: unknown key 'stepp'"):
        load_scenario(path)
    path = _write(tmp_path, 'step = -1e-4\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml.*step: expected a finite number > 0"):
        load_scenario(path)
    path = _write(tmp_path, '[initial]\nposition = [0.25, 0]\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml.*initial\.position: expected 3 numbers"):
        load_scenario(path)
    path = _write(tmp_path, 'plant_params = "nosuch.toml"\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml.*plant_params: expected one of cad, solid"):
        load_scenario(path)
    assert rvm1_main(["run", str(_write(tmp_path, "refrence = 'quintic'\n"))]) == 2


def test_run_tables_override_the_base_and_paths_are_relative_to_the_file(tmp_path):
    (tmp_path / "mine.toml").write_text(to_toml(rvm1.load("solid")))
    path = _write(tmp_path, textwrap_scenario(), "multi.toml")
    runs = load_scenario(path).runs
    assert [r.name for r in runs] == ["a", "b"]
    assert runs[0].controller_params == {"Kp": [1, 2, 3, 4, 5], "Kd": [1, 1, 1, 1, 1]}
    assert runs[1].controller_params == {"Kp": [9, 9, 9, 9, 9], "Kd": [1, 1, 1, 1, 1]}
    assert runs[1].plant_params == str(tmp_path / "mine.toml")
    assert runs[1].final == Pose((0.2, 0.1, 0.0), (180.0, 0.0, 0.0))
    assert runs[0].q0 == pytest.approx(tuple(math.radians(x) for x in (0, 60, -70, 10, 0)))


def textwrap_scenario():
    return """
duration = 0.1
q0_deg = [0, 60, -70, 10, 0]
[controller_params]
Kp = [1, 2, 3, 4, 5]
Kd = [1, 1, 1, 1, 1]
[final]
position = [0.2, 0.1, 0.0]
[[run]]
name = "a"
[[run]]
name = "b"
plant_params = "mine.toml"
controller_params = { Kp = [9, 9, 9, 9, 9] }
"""


@pytest.mark.slow
def test_rvm1_run_paper_writes_figures_data_and_summaries_that_match_the_data(plant_fmus, tmp_path):
    out = tmp_path / "paper"
    fmu = plant_fmus("native")
    assert rvm1_main(["run", PAPER, "--out", str(out), "--fmu", str(fmu), "--quiet"]) == 0
    for name in ("fig10_joint_angles.png", "fig12_joint_errors_234.png",
                 "fig12_joint_errors_all.png", "fig13_tool_error.png", "summary.md",
                 "summary.json", "cad.csv", "solid.csv", "cad.npz", "solid.npz"):
        assert (out / name).stat().st_size > 1000, name
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == ["cad", "solid"]
    md = (out / "summary.md").read_text()
    for row in summary["runs"]:
        assert row["status"] == "ok"
        data = read_npz(out / row["npz"])
        assert data["time"][-1] == pytest.approx(1.5)
        assert len(data["time"]) == 15001
        # the CSV for people: one sample per millisecond (1501 rows), the same values
        table = read_csv(out / row["csv"])
        np.testing.assert_array_equal(table["time"], data["time"][::10])
        np.testing.assert_array_equal(table["tau[2]"], data["tau[2]"][::10])
        E = np.column_stack([data[f"q_ref[{i}]"] - data[f"q[{i}]"] for i in range(1, 6)])
        EP = np.column_stack([data[f"p_ref[{k}]"] - data[f"p[{k}]"] for k in range(1, 4)])
        dist = np.sqrt((EP ** 2).sum(axis=1))
        assert row["rms_joint_error"] == pytest.approx(np.sqrt((E ** 2).mean()), rel=1e-12)
        assert row["max_joint_error"] == pytest.approx(np.abs(E).max(), rel=1e-12)
        assert row["rms_tool_error"] == pytest.approx(np.sqrt((dist ** 2).mean()), rel=1e-12)
        assert row["max_tool_error"] == pytest.approx(dist.max(), rel=1e-12)
        assert row["final_tool_error"] == pytest.approx(dist[-1], rel=1e-12)
        for i in range(1, 6):
            assert row[f"max_joint_error[{i}]"] == pytest.approx(np.abs(E[:, i - 1]).max(), rel=1e-12)
            assert row[f"peak_torque[{i}]"] == pytest.approx(np.abs(data[f"tau[{i}]"]).max(), rel=1e-12)
        assert f"{row['rms_joint_error'] * 1e3:.4g}" in md
        # the tool point of the reference is the forward kinematics of q_ref
        robot = rvm1.load(row["plant_params"])
        q_end = np.array([data[f"q_ref[{i}]"][-1] for i in range(1, 6)])
        np.testing.assert_allclose([data[f"p_ref[{k}]"][-1] for k in range(1, 4)],
                                   tool_pose(robot, q_end)[:3, 3], atol=1e-12)
        # docs/scenario.md: the paper's low gains leave the tool short of the target at 1.5 s
        assert row["final_tool_error"] > 1e-3
