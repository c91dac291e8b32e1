"""The Python loop's hot path: the controller evaluated on its own input vector, the FMU
read into and stepped from rows of the run's tables, and inputs in any order.

The oracles are python-control's own evaluation (``output``/``dynamics``), scipy's
matrix exponential and ODE solver, and the same law written with its inputs in the
usual order.
"""

import sys
import textwrap

import control as ct
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from rvm1 import dynamics, load
from rvm1.controllers import INPUTS, LAYOUT, Sampled, pid_gravity
from rvm1.controllers.signals import TAU
from rvm1.fmu_interface import vrs
from rvm1.scenarios import FMUError, FMUHost, RunSpec, run

H = 1e-3
#: Inputs of the test systems in an order unlike the runner's layout.
NAMES = ["qd[2]", "G[1]", "q_ref[1]", "q[1]", "qdd_ref[4]", "qd_ref[3]", "q[5]"]
#: Outputs in reverse order: the evaluation must give tau[1..5].
OUTPUTS = TAU[::-1]


def _layout_vector(rng):
    return rng.uniform(-1, 1, len(LAYOUT))


def _as_tau(y):
    """python-control's output vector (OUTPUTS order) in tau[1..5] order."""
    return np.asarray(y)[[OUTPUTS.index(t) for t in TAU]]


def _check_against_python_control(system, next_state, rng, steps=5):
    """own_output / own_update of Sampled(system) against python-control's evaluation;
    ``next_state(x, uc)`` is the oracle of one step."""
    sampled = Sampled(system, H)
    x = rng.uniform(-1, 1, system.nstates)
    sampled.reset(x)
    for k in range(steps):
        u = _layout_vector(rng)
        uc = u[sampled.input_index]
        t = k * H
        np.testing.assert_allclose(sampled.own_output(t, uc), _as_tau(system.output(t, x, uc)),
                                   rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(sampled.output(t, u), sampled.own_output(t, uc))
        sampled.own_update(t, uc)
        x = next_state(t, x, uc)
        np.testing.assert_allclose(sampled.x, x, rtol=1e-10, atol=1e-12)


def _random_ss(rng, nx, dt=0):
    A = rng.normal(size=(nx, nx)) - 3 * np.eye(nx)
    B, C, D = rng.normal(size=(nx, len(NAMES))), rng.normal(size=(5, nx)), rng.normal(size=(5, len(NAMES)))
    return ct.ss(A, B, C, D, dt=dt, inputs=NAMES, outputs=OUTPUTS)


def test_discrete_state_space_evaluation_equals_python_control(rng):
    system = _random_ss(rng, 3, dt=H)
    _check_against_python_control(system, lambda t, x, uc: system.dynamics(t, x, uc), rng)


def test_continuous_state_space_steps_by_the_exact_zero_order_hold(rng):
    system = _random_ss(rng, 3)
    A, B = np.asarray(system.A), np.asarray(system.B)
    n, m = B.shape
    # [x; u]' = [[A, B], [0, 0]] [x; u]: its exponential over H is the held-input step
    block = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * H)
    phi, gamma = block[:n, :n], block[:n, n:]
    _check_against_python_control(system, lambda t, x, uc: phi @ x + gamma @ uc, rng)


def test_static_state_space_is_its_feedthrough(rng):
    system = _random_ss(rng, 0)
    _check_against_python_control(system, lambda t, x, uc: x, rng)


def _nonlinear(dt):
    def upd(t, x, u, p):
        return p["a"] * np.sin(x) + u[:2] * np.cos(u[2:4]) + 0.1 * t

    def out(t, x, u, p):
        y = np.zeros(5)
        y[:2] = x * u[4]
        y[2:] = u[4:7] ** 2 - p["a"]
        return y
    return ct.nlsys(upd, out, inputs=NAMES, outputs=OUTPUTS, states=["x1", "x2"],
                    params={"a": -0.7}, dt=dt)


def test_discrete_nonlinear_evaluation_equals_python_control(rng):
    system = _nonlinear(H)
    _check_against_python_control(system, lambda t, x, uc: system.dynamics(t, x, uc), rng)


def test_continuous_nonlinear_state_follows_the_ode_over_a_step(rng):
    """One RK4 step with the input held: within its O(h^5) error of a tight ODE solution."""
    system = _nonlinear(0)

    def solved(t, x, uc):
        sol = scipy.integrate.solve_ivp(lambda s, z: system.dynamics(s, z, uc), (t, t + H), x,
                                        method="DOP853", rtol=1e-13, atol=1e-14)
        return sol.y[:, -1]
    _check_against_python_control(system, solved, rng)


def test_state_space_products_round_as_matmul_for_any_matrix_layout(rng):
    from rvm1.controllers.sampled import _product
    for _ in range(200):
        M = rng.normal(size=(rng.integers(1, 8), rng.integers(1, 30))) * 10.0 ** rng.integers(-6, 6)
        v = rng.normal(size=M.shape[1])
        for layout in (M, np.asfortranarray(M), M[::-1], M[:, ::-1]):
            np.testing.assert_array_equal(_product(layout)(v), layout @ v)


def test_rk4_step_rounds_as_the_classical_formula_written_out(rng):
    """Sampled's RK4 step, bit for bit the textbook expression (the native twins round alike)."""
    def f(t, x, u, p):
        return np.sin(3 * x + t) * u[:3] - x ** 3
    system = ct.nlsys(f, lambda t, x, u, p: np.zeros(5), inputs=list(LAYOUT[:4]),
                      outputs=TAU, states=3)
    h = 0.37                # a long step: the increment as large as x, its rounding visible
    sampled = Sampled(system, h)
    for k in range(50):
        x, uc, t = rng.uniform(-0.1, 0.1, 3), rng.uniform(-3, 3, 4), k * h
        sampled.reset(x)
        sampled.own_update(t, uc)
        k1 = f(t, x, uc, None)
        k2 = f(t + h / 2, x + h / 2 * k1, uc, None)
        k3 = f(t + h / 2, x + h / 2 * k2, uc, None)
        k4 = f(t + h, x + h * k3, uc, None)
        np.testing.assert_array_equal(sampled.x, x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))


def test_pid_law_is_the_clamped_integral_with_the_held_state_frozen(rng):
    """pid_gravity's output and state derivative against the law written out here."""
    robot = load("cad")
    ki, limit = np.array([10.0, 20.0, 30.0, 40.0, 50.0]), np.array([0.5, 0.4, 0.3, 0.2, 0.1])
    system = pid_gravity(robot, Ki=ki, integral_limit=limit, gravity="input")
    kp, kd = system.params["Kp"], system.params["Kd"]
    sampled = Sampled(system, H)
    for _ in range(50):
        u = rng.uniform(-1, 1, len(LAYOUT))
        x = rng.uniform(-0.03, 0.03, 5)
        uc = u[sampled.input_index]
        e, edot = u[INPUTS.find("q_ref")] - u[INPUTS.find("q")], u[INPUTS.find("qd_ref")] - u[INPUTS.find("qd")]
        tau = kp * e + np.clip(ki * x, -limit, limit) + kd * edot + u[INPUTS.find("G")]
        sampled.reset(x)
        np.testing.assert_allclose(sampled.own_output(0.0, uc), tau, rtol=1e-14, atol=1e-14)
        frozen = (np.abs(ki * x) >= limit) & (np.sign(e) == np.sign(x)) & (e != 0)
        np.testing.assert_array_equal(system.updfcn(0.0, x, uc, system.params),
                                      np.where(frozen, 0.0, e))


# ------------------------------------------------------------------ inputs in any order

FACTORY = '''
import control as ct
import numpy as np

GROUPS = {"usual": ("q_ref", "qd_ref", "q", "qd", "G"),
          "measured_first": ("q", "G", "qd_ref", "qd", "q_ref"),
          "measured_last": ("qd_ref", "q_ref", "qd", "G", "q")}


def pd(model, order="usual", Kp=(18.0, 56.0, 20.0, 40.0, 6.0), Kd=(2.0, 8.0, 5.0, 2.0, 1.0)):
    """PD + G with the plant's G, its inputs in the named order, tau in reverse order."""
    names = [f"{g}[{i}]" for g in GROUPS[order] for i in range(1, 6)]
    at = {g: slice(5 * k, 5 * k + 5) for k, g in enumerate(GROUPS[order])}
    kp, kd = np.array(Kp), np.array(Kd)

    def out(t, x, u, p):
        tau = kp * (u[at["q_ref"]] - u[at["q"]]) + kd * (u[at["qd_ref"]] - u[at["qd"]]) + u[at["G"]]
        return tau[::-1]
    return ct.nlsys(None, out, inputs=names, outputs=[f"tau[{i}]" for i in range(5, 0, -1)])
'''


@pytest.fixture
def ordered_pd(tmp_path, monkeypatch):
    (tmp_path / "ordered_pd.py").write_text(textwrap.dedent(FACTORY))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "ordered_pd:pd"
    sys.modules.pop("ordered_pd", None)


@pytest.mark.parametrize("order", ("measured_first", "measured_last"))
def test_controller_inputs_in_any_order_give_the_same_run(ordered_pd, order):
    spec = RunSpec(name="ordered", controller=ordered_pd, duration=0.05, fmu="native",
                   loop="python")
    usual = run(spec.replace(controller_params={"order": "usual"}))
    other = run(spec.replace(controller_params={"order": order}))
    assert usual.status == other.status == "ok", (usual.message, other.message)
    assert usual.signals.keys() == other.signals.keys()
    for name, values in usual.signals.items():
        np.testing.assert_array_equal(other.signals[name], values, err_msg=name)
    # the run tracks: the order of the inputs is the only thing that changed
    assert np.abs(usual.signals["e[2]"]).max() < 0.05


def test_the_python_loop_splits_its_time_into_fmu_controller_and_runner():
    result = run(RunSpec(name="timing", duration=0.05, fmu="native", loop="python"))
    assert result.status == "ok", result.message
    timing = result.timing
    assert timing["fmu"] > 0 and timing["controller"] > 0
    loop = timing["fmu"] + timing["controller"] + timing["runner"]
    assert timing["fmu"] + timing["controller"] <= 1.5 * loop


# ------------------------------------------------------------------ FMU rows

@pytest.fixture(scope="module")
def fmus(plant_fmus):
    return {v: plant_fmus("native", "cad", v) for v in (2, 3)}


@pytest.mark.parametrize("version", (2, 3))
def test_bound_rows_read_and_step_as_the_copying_calls(fmus, version, rng):
    robot = load("cad")
    q0 = np.array([0.4, 0.7, -1.1, 0.5, 0.3])
    start = {f"q0[{i + 1}]": v for i, v in enumerate(q0)}
    names = vrs("q") + vrs("G")
    n = 20
    torques = dynamics.gravity(robot, q0) + rng.uniform(-0.5, 0.5, (n, 5))
    with FMUHost(fmus[version], "copying") as a, FMUHost(fmus[version], "bound") as b:
        for host in (a, b):
            host.initialize(start)
        copying = a.real_io(names, vrs("tau"))
        rows = np.full((n + 1, 3 + len(names)), np.nan)
        read, step, _ = b.real_io(names, vrs("tau")).bind(rows, 3, torques)
        row = np.zeros(len(names))
        for k in range(n):
            copying.read(row)
            read(k)
            np.testing.assert_array_equal(rows[k, 3:], row)
            copying.step(k * 1e-4, 1e-4, torques[k])
            step(k, k * 1e-4, 1e-4)
        assert np.isnan(rows[:, :3]).all()           # nothing written outside its columns
        assert not np.allclose(rows[0, 3:8], rows[n - 1, 3:8])   # the torques moved the arm
        with pytest.raises(IndexError, match="row 21 outside the output table of 21 rows"):
            read(n + 1)
        with pytest.raises(IndexError, match="row -1 outside the input table"):
            step(-1, 0.0, 1e-4)


def test_bind_refuses_tables_it_cannot_write_in_place(fmus):
    with FMUHost(fmus[2], "tables") as host:
        host.initialize({})
        io = host.real_io(vrs("q"), vrs("tau"))
        good = np.zeros((4, 5))
        for bad, match in ((np.zeros((4, 4)), "out_rows.*at least 5 columns"),
                           (np.zeros((4, 10))[:, ::2], "out_rows.*C-contiguous"),
                           (np.zeros((4, 5), dtype=np.float32), "out_rows.*float64")):
            with pytest.raises(ValueError, match=match):
                io.bind(bad, 0, good)
        with pytest.raises(ValueError, match="out_rows.*at least 7 columns"):
            io.bind(good, 2, good)
        with pytest.raises(ValueError, match="in_rows.*at least 5 columns"):
            io.bind(good, 0, np.zeros((4, 3)))


@pytest.mark.parametrize("version", (2, 3))
def test_one_call_step_and_read_equals_the_three_calls_from_python(fmus, version, rng):
    """step_read through the native library against step + read made from Python."""
    from rvm1.native import library
    if library() is None:
        pytest.skip("native library unavailable (no C compiler): step_read is step + read")
    robot = load("cad")
    q0 = np.array([0.4, 0.7, -1.1, 0.5, 0.3])
    start = {f"q0[{i + 1}]": v for i, v in enumerate(q0)}
    names = vrs("q") + vrs("qd") + vrs("G")
    n = 30
    torques = dynamics.gravity(robot, q0) + rng.uniform(-0.5, 0.5, (n, 5))
    tables = {}
    with FMUHost(fmus[version], "python") as a, FMUHost(fmus[version], "native") as b:
        for host, native in ((a, False), (b, True)):
            host.initialize(start)
            rows = tables[native] = np.full((n + 1, len(names)), np.nan)
            read, _, step_read = host.real_io(names, vrs("tau")).bind(rows, 0, torques,
                                                                      native=native)
            read(0)
            for k in range(n):
                step_read(k, k * 1e-4, 1e-4)
    np.testing.assert_array_equal(tables[True], tables[False])
    assert not np.isnan(tables[True]).any()


@pytest.mark.parametrize("version", (2, 3))
def test_bound_reads_copy_the_named_columns_into_place_in_c_and_from_python(fmus, version, rng):
    from rvm1.native import library
    robot = load("cad")
    q0 = np.array([0.4, 0.7, -1.1, 0.5, 0.3])
    names = vrs("q") + vrs("G")
    n, start = 12, 4
    copies = [(0, start + 2), (1, start + 3), (3, start + 9)]       # q[3], q[4], G[5]
    torques = dynamics.gravity(robot, q0) + rng.uniform(-0.5, 0.5, (n, 5))
    tables = {}
    for native in (False, True) if library() is not None else (False,):
        with FMUHost(fmus[version], "copies") as host:
            host.initialize({f"q0[{i + 1}]": v for i, v in enumerate(q0)})
            rows = tables[native] = np.full((n + 1, start + len(names)), np.nan)
            read, _, step_read = host.real_io(names, vrs("tau")).bind(
                rows, start, torques, native=native, copies=copies)
            read(0)
            for k in range(n):
                step_read(k, k * 1e-4, 1e-4)
        for dst, src in copies:
            np.testing.assert_array_equal(rows[:, dst], rows[:, src])
        assert np.isnan(rows[:, 2]).all()                            # not named: untouched
        assert not np.isnan(rows[:, start:]).any()
    np.testing.assert_array_equal(tables[False], tables.get(True, tables[False]))
    with FMUHost(fmus[version], "bad copies") as host:
        host.initialize({})
        with pytest.raises(ValueError, match=r"copies \[\(0, 9\)\] name columns outside the 9"):
            host.real_io(vrs("q"), vrs("tau")).bind(np.zeros((3, 9)), 4, torques, copies=[(0, 9)])


@pytest.mark.parametrize("native", (False, True))
@pytest.mark.parametrize("version", (2, 3))
def test_a_refused_step_read_names_the_refusing_call_and_time(fmus, version, native):
    torques = np.zeros((3, 5))
    torques[1, 2] = np.nan
    with FMUHost(fmus[version], "refused") as host:
        host.initialize({})
        rows = np.zeros((3, 5))
        read, _, step_read = host.real_io(vrs("q"), vrs("tau")).bind(rows, 0, torques,
                                                                     native=native)
        step_read(0, 0.0, 1e-4)
        with pytest.raises(FMUError, match=r"DoStep returned ERROR at t = 0.0001 s: .*tau\[3\]"):
            step_read(1, 1e-4, 1e-4)
        for k in (2, -1, 2 ** 40):
            with pytest.raises(IndexError, match=f"rows {k}, {k + 1} outside"):
                step_read(k, 1e-4, 1e-4)


WRITER = '''
import control as ct
import numpy as np


def writer(model):
    """PD that overwrites its measured-q inputs (a bug the loop must not record)."""
    names = [f"{g}[{i}]" for g in ("q_ref", "qd_ref", "q", "qd") for i in range(1, 6)]

    def out(t, x, u, p):
        u[10:15] = 0.0
        return 10.0 * (u[0:5] - u[10:15])
    return ct.nlsys(None, out, inputs=names, outputs=[f"tau[{i}]" for i in range(1, 6)])
'''


def test_a_controller_writing_into_its_inputs_fails_instead_of_changing_the_record(tmp_path,
                                                                                  monkeypatch):
    (tmp_path / "input_writer.py").write_text(WRITER)
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        result = run(RunSpec(name="writer", controller="input_writer:writer", duration=0.01,
                             fmu="native", loop="python", check_step=False))
    finally:
        sys.modules.pop("input_writer", None)
    assert result.status == "error"
    assert "input vector u is read-only" in result.message, result.message
