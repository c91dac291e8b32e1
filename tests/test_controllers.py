"""Controllers: the control laws, their python-control form, sampling, and closed loops.

Closed loops here run on :class:`ModelPlant` (the model package's RK4, no FMU), but for
the tracking check of every shipped law, which runs on the plant FMU (the fast loop);
tests/test_scenarios.py shows that the FMU gives the same loop.
"""

import math
import sys
import textwrap

import control as ct
import numpy as np
import pytest
import scipy.linalg

import rvm1
from rvm1 import dynamics
from rvm1.controllers import (INPUTS, LAYOUT, PAPER_KD, PAPER_KP, ControllerError, Sampled,
                              computed_torque, lqr, make_controller, pd_gravity, pid_gravity,
                              plant_system, velocity_gain)
from rvm1.parameters import to_toml
from rvm1.scenarios import ModelPlant, Pose, RunSpec, run

#: Gains of about 20 rad/s, near critical damping, so that a held reference settles to
#: 1e-6 rad within about a second (the PD + G property does not depend on the gains).
FAST_KP = [200.0, 200.0, 40.0, 5.0, 0.15]
FAST_KD = [20.0, 20.0, 3.6, 0.5, 0.014]
NEAR = Pose((0.24, 0.03, 0.03), (180.0, 0.0, 10.0))
Q_REF, QD_REF, Q, QD, QDD_REF, G = (INPUTS.find(k) for k in
                                    ("q_ref", "qd_ref", "q", "qd", "qdd_ref", "G"))
COMMON = INPUTS.find("q_ref", "qd_ref", "q", "qd")     # the four required groups


def _u(rng, model=None):
    u = np.zeros(len(LAYOUT))
    u[COMMON] = rng.uniform(-1, 1, 20)
    u[QDD_REF] = rng.uniform(-5, 5, 5)
    if model is not None:
        u[G] = dynamics.gravity(model, u[Q])
    return u


def test_input_layout_finds_groups_by_name_and_refuses_unknown_or_split_spans():
    assert LAYOUT[Q] == tuple(f"q[{i}]" for i in range(1, 6))
    assert LAYOUT[COMMON][-1] == "qd[5]" and len(LAYOUT[COMMON]) == 20
    with pytest.raises(KeyError, match=r"'tau'.*q_ref, qd_ref, q, qd, qdd_ref, G"):
        INPUTS.find("tau")
    with pytest.raises(ValueError, match="not adjacent"):
        INPUTS.find("q_ref", "q")


def _out(system, u):
    return Sampled(system, 1e-4).output(0.0, u)


def test_pd_gravity_output_is_pd_law_plus_gravity(robot, rng):
    u = _u(rng, robot)
    e, ed, q = u[Q_REF] - u[Q], u[QD_REF] - u[QD], u[Q]
    expected = np.array(PAPER_KP) * e + np.array(PAPER_KD) * ed + dynamics.gravity(robot, q)
    np.testing.assert_allclose(_out(pd_gravity(robot), u), expected, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(_out(pd_gravity(robot, gravity="input"), u), expected,
                               rtol=1e-13, atol=1e-13)
    no_g = _out(pd_gravity(robot, gravity="none"), u)
    np.testing.assert_allclose(no_g, expected - dynamics.gravity(robot, q), atol=1e-13)


def test_computed_torque_with_exact_model_imposes_outer_loop_acceleration(robot, rng):
    u = _u(rng)
    kp, kd = np.array([400.0] * 5), np.array([40.0] * 5)
    tau = _out(computed_torque(robot, Kp=kp, Kd=kd), u)
    qdd = dynamics.forward_dynamics(robot, u[Q], u[QD], tau)
    v = u[QDD_REF] + kp * (u[Q_REF] - u[Q]) + kd * (u[QD_REF] - u[QD])
    np.testing.assert_allclose(qdd, v, rtol=1e-9, atol=1e-9)


def test_plant_system_linearisation_has_the_gravity_stiffness(robot):
    q = np.array([0.3, 0.9, -1.2, 0.4, 0.2])
    lin = ct.linearize(plant_system(robot), np.concatenate([q, np.zeros(5)]),
                       dynamics.gravity(robot, q))
    eps = 1e-6
    dG = np.column_stack([(dynamics.gravity(robot, q + eps * d) - dynamics.gravity(robot, q - eps * d))
                          / (2 * eps) for d in np.eye(5)])
    Minv = np.linalg.inv(dynamics.mass_matrix(robot, q))
    np.testing.assert_allclose(lin.A[:5], np.hstack([np.zeros((5, 5)), np.eye(5)]), atol=1e-9)
    np.testing.assert_allclose(lin.A[5:, :5], -Minv @ dG, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(lin.B[5:], Minv, rtol=1e-5, atol=1e-7)


def test_lqr_gain_solves_the_riccati_equation_and_stabilises(robot):
    q_op = np.array([0.0, 1.0, -1.2, 0.2, 0.0])
    system = lqr(robot, q_op=q_op)
    K = system.params["K"]
    lin = ct.linearize(plant_system(robot), np.concatenate([q_op, np.zeros(5)]),
                       dynamics.gravity(robot, q_op))
    Q = np.diag([1e3] * 5 + [1e-3] * 5)
    R = np.diag([1e-2] * 5)
    S = scipy.linalg.solve_continuous_are(lin.A, lin.B, Q, R)
    np.testing.assert_allclose(K, np.linalg.solve(R, lin.B.T @ S), rtol=1e-6, atol=1e-8)
    assert np.all(np.linalg.eigvals(lin.A - lin.B @ K).real < 0)


@pytest.mark.parametrize("factory", (pd_gravity, pid_gravity, computed_torque))
def test_gains_given_at_call_time_or_changed_in_place_are_the_ones_used(factory, robot, rng):
    """The laws take Kp, Kd from the params they are called with (python-control merges
    overrides into a new dict) and see a gain changed in place in ``system.params``."""
    system = factory(robot, **({} if factory is computed_torque else {"gravity": "none"}))
    u = _u(rng)[:len(system.input_labels)]
    x = np.zeros(system.nstates)
    kp, kd = rng.uniform(1, 9, 5), rng.uniform(0.1, 2, 5)
    given = system.output(0.0, x, u, params={"Kp": kp, "Kd": kd})
    doubled = system.params["Kp"].copy() * 2, system.params["Kd"].copy()
    system.params["Kp"] *= 2
    changed = system.output(0.0, x, u)
    for tau, (p, d) in ((given, (kp, kd)), (changed, doubled)):
        e, ed = u[Q_REF] - u[Q], u[QD_REF] - u[QD]
        if factory is computed_torque:
            expected = dynamics.inverse_dynamics(robot, u[Q], u[QD], u[QDD_REF] + p * e + d * ed)
        else:
            expected = p * e + d * ed
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)


def test_velocity_gain_of_pd_is_kd_and_of_computed_torque_is_inertia_times_kd(robot, rng):
    u = _u(rng, robot)
    u[QD] = 0.0         # at rest the Coriolis term has no velocity derivative
    np.testing.assert_allclose(np.diag(velocity_gain(pd_gravity(robot), u)), PAPER_KD, rtol=1e-6)
    kd = np.array([40.0, 30.0, 20.0, 10.0, 5.0])
    gain = velocity_gain(computed_torque(robot, Kd=kd), u)
    M = dynamics.mass_matrix(robot, u[Q])
    np.testing.assert_allclose(gain, M * kd[None, :], rtol=1e-5, atol=1e-5)


def test_pid_integral_torque_is_clamped_by_anti_windup(robot):
    ki = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    sampled = Sampled(pid_gravity(robot, Ki=ki, integral_limit=0.5, gravity="none"), 1e-3)
    u = np.zeros(len(LAYOUT))
    u[Q_REF] = 0.1                            # constant error 0.1 rad, no velocity
    for k in range(2000):
        sampled.update(k * 1e-3, u)
    z = sampled.x
    assert np.all(ki * z >= 0.5 - 1e-12)
    # integration stopped once clamped: z overshoots the clamp by at most one step
    assert np.all(ki * z <= 0.5 + ki * 0.1 * 1e-3 + 1e-12)
    tau = sampled.output(2.0, u)
    np.testing.assert_allclose(tau, np.array(PAPER_KP) * 0.1 + 0.5, rtol=1e-12)
    # the error reverses: the integral unwinds at once
    u[Q_REF] = -0.1
    sampled.update(2.0, u)
    assert np.all(sampled.x < z)


def test_continuous_state_space_controller_is_zoh_discretised():
    a, b, h = 50.0, 3.0, 1e-3
    # first-order lag on the joint-1 error: x' = -a x + b e1, tau1 = x
    B = np.zeros((1, 20))
    B[0, INPUTS.index("q_ref[1]")], B[0, INPUTS.index("q[1]")] = b, -b
    C = np.zeros((5, 1))
    C[0, 0] = 1.0
    system = ct.ss([[-a]], B, C, np.zeros((5, 20)), inputs=list(LAYOUT[COMMON]),
                   outputs=[f"tau[{i}]" for i in range(1, 6)])
    sampled = Sampled(system, h)
    u = np.zeros(len(LAYOUT))
    u[INPUTS.index("q_ref[1]")] = 0.2
    for k in range(100):
        sampled.update(k * h, u)
    t = 100 * h
    exact = b / a * 0.2 * (1 - math.exp(-a * t))
    assert sampled.output(t, u)[0] == pytest.approx(exact, rel=1e-12)


def test_discrete_controller_with_another_sampling_time_is_refused():
    system = ct.ss(np.zeros((0, 0)), np.zeros((0, 20)), np.zeros((5, 0)), np.zeros((5, 20)),
                   dt=1e-3, inputs=list(LAYOUT[COMMON]), outputs=[f"tau[{i}]" for i in range(1, 6)])
    with pytest.raises(ControllerError, match=r"sampling time 0.001 s.*communication step is 0.0001 s"):
        Sampled(system, 1e-4, "mine")
    Sampled(system, 1e-3)      # the matching step is accepted


def test_unknown_controller_and_parameter_are_named():
    robot = rvm1.load("cad")
    with pytest.raises(ControllerError, match=r"'Kx'.*parameters: Kp, Kd, gravity"):
        make_controller("pd_gravity", robot, {"Kx": [1] * 5})
    with pytest.raises(ControllerError, match=r"parameter Kp: expected 5"):
        make_controller("pd_gravity", robot, {"Kp": [1, 2, 3]})
    with pytest.raises(ControllerError, match=r"unknown controller 'pd'"):
        make_controller("pd", robot, {})


def test_controller_with_signal_names_outside_the_interface_is_refused(tmp_path, monkeypatch):
    robot = rvm1.load("cad")
    (tmp_path / "bad_ctrl.py").write_text(textwrap.dedent("""
        import control as ct
        def factory(model):
            return ct.ss([], [], [], [[1.0]], inputs=["angle"], outputs=["tau[1]"])
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ControllerError, match=r"unknown input signal\(s\) \['angle'\]"):
        make_controller("bad_ctrl:factory", robot, {})


def test_user_state_space_factory_runs_like_the_shipped_pd(tmp_path, monkeypatch):
    (tmp_path / "user_ctrl.py").write_text(textwrap.dedent("""
        import control as ct
        import numpy as np
        def pd_ss(model, Kp, Kd):
            # static ss: inputs q_ref, qd_ref, q, qd -> tau = Kp (q_ref - q) + Kd (qd_ref - qd)
            Kp, Kd = np.diag(Kp), np.diag(Kd)
            D = np.hstack([Kp, Kd, -Kp, -Kd])
            names = [f"{g}[{i}]" for g in ("q_ref", "qd_ref", "q", "qd") for i in range(1, 6)]
            return ct.ss(np.zeros((0, 0)), np.zeros((0, 20)), np.zeros((5, 0)), D,
                         inputs=names, outputs=[f"tau[{i}]" for i in range(1, 6)])
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    gains = {"Kp": list(PAPER_KP), "Kd": list(PAPER_KD)}
    base = RunSpec(duration=0.05, step=2e-4, h_max=2e-4)
    user = run(base.replace(controller="user_ctrl:pd_ss", controller_params=gains), ModelPlant())
    shipped = run(base.replace(controller_params={**gains, "gravity": "none"}), ModelPlant())
    assert user.status == shipped.status == "ok", (user.message, shipped.message)
    for name in ("q[2]", "tau[2]", "tau[5]"):
        np.testing.assert_allclose(user.signals[name], shipped.signals[name], rtol=0, atol=1e-12)
    # without gravity compensation the arm sags: the loop really ran
    assert abs(user.signals["e[2]"][-1]) > 1e-3
    sys.modules.pop("user_ctrl", None)


def _step_spec(**kw):
    return RunSpec(reference="step", final=NEAR, duration=1.6, step=1e-3, h_max=1e-3,
                   controller_params={"Kp": FAST_KP, "Kd": FAST_KD}, **kw)


@pytest.mark.slow
def test_pd_gravity_with_the_plants_own_set_settles_to_zero_error(robot):
    result = run(_step_spec(plant_params=robot.name), ModelPlant())
    assert result.status == "ok", result.message
    E = np.column_stack([result.signals[f"e[{i}]"] for i in range(1, 6)])
    assert np.abs(E[0]).max() > 0.05            # it started away from the reference
    assert np.abs(E[result.time >= 1.4]).max() < 1e-6


def _static_balance(plant, model, q_ref, kp):
    """Newton solve of Kp (q_ref - q) = G_plant(q) - G_model(q)."""
    def F(q):
        return kp * (q_ref - q) - dynamics.gravity(plant, q) + dynamics.gravity(model, q)
    q = q_ref.copy()
    for _ in range(20):
        J = np.column_stack([(F(q + 1e-7 * d) - F(q - 1e-7 * d)) / 2e-7 for d in np.eye(5)])
        dq = np.linalg.solve(J, -F(q))
        q = q + dq
        if np.abs(dq).max() < 1e-14:
            break
    return q_ref - q


@pytest.mark.slow
def test_pd_gravity_with_another_model_set_keeps_the_static_balance_error(robot, tmp_path):
    model = robot.with_link(5, mass=robot.links[4].mass + 0.3).with_link(3, mass=2.0)
    path = tmp_path / "model.toml"
    path.write_text(to_toml(model))
    result = run(_step_spec(plant_params=robot.name, controller_model=str(path)), ModelPlant())
    assert result.status == "ok", result.message
    e_final = np.array([result.signals[f"e[{i}]"][-1] for i in range(1, 6)])
    q_ref = np.array([result.signals[f"q_ref[{i}]"][-1] for i in range(1, 6)])
    expected = _static_balance(robot, rvm1.load(path), q_ref, np.array(FAST_KP))
    assert np.abs(expected).max() > 1e-3
    np.testing.assert_allclose(e_final, expected, rtol=0, atol=1e-7)


@pytest.mark.parametrize("controller", ["pd_gravity", "pid_gravity", "computed_torque", "lqr"])
def test_every_shipped_controller_tracks_the_reference_scenario(controller):
    result = run(RunSpec(controller=controller, step=2e-4, h_max=2e-4))    # the plant FMU
    assert result.status == "ok", result.message
    m = result.metrics
    move = np.linalg.norm(np.subtract(result.spec.final.position, result.spec.initial.position))
    joint_move = np.abs([result.signals[f"q_ref[{i}]"][-1] - result.signals[f"q_ref[{i}]"][0]
                         for i in range(1, 6)]).max()
    assert m["final_tool_error"] < 0.25 * move
    assert m["max_joint_error"] < 0.5 * joint_move
    if controller == "computed_torque":
        assert m["max_joint_error"] < 1e-3
