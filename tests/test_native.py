"""The native library: C model terms against the Python model, the native closed loop
against the Python loop over the native FMU, loop selection, and the fallback without cc."""

import ctypes
import logging
import textwrap

import numpy as np
import pytest

import rvm1
from rvm1 import dynamics, native
from rvm1.controllers import PAPER_KD, PAPER_KP
from rvm1.fmu_interface import BY_NAME, start_values, vrs
from rvm1.scenarios import RunSpec, ScenarioError, run
from rvm1.scenarios.config import loads_scenario
from rvm1.scenarios.host import FMUHost
from rvm1.scenarios.plants import fmu_path

from conftest import SETS


def _variants(name):
    base = rvm1.load(name)
    rich = base.replace(payload=0.3, viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.01]),
                        coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.02]), coulomb_velocity=0.05)
    return base, rich


def _close(got, ref):
    scale = max(1.0, np.abs(ref).max())
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale)


# ------------------------------------------------------------------- model terms

@pytest.mark.parametrize("name", SETS)
def test_native_model_terms_equal_the_python_model_at_random_states(name, rng):
    for robot in _variants(name):
        model = native.NativeModel(robot)
        q = rng.uniform(-np.pi, np.pi, (200, 5))
        qd = rng.uniform(-3, 3, (200, 5))
        qdd = rng.uniform(-20, 20, (200, 5))
        G, M, tau = model.gravity(q), model.mass_matrix(q), model.inverse_dynamics(q, qd, qdd)
        for k in range(200):
            _close(G[k], dynamics.gravity(robot, q[k]))
            _close(M[k], dynamics.mass_matrix(robot, q[k]))
            _close(tau[k], dynamics.inverse_dynamics(robot, q[k], qd[k], qdd[k]))
        # one sample in, one sample out, the same numbers as the batch
        assert model.gravity(q[3]).shape == (5,)
        np.testing.assert_array_equal(model.gravity(q[3]), G[3])
        np.testing.assert_array_equal(model.inverse_dynamics(q[3], qd[3], qdd[3]), tau[3])


def test_one_sample_kernels_give_the_batch_numbers_and_outlive_their_model(rng):
    robot = _variants("solid")[1]
    model = native.NativeModel(robot)
    q, qd, qdd = (rng.uniform(-2, 2, (20, 5)) for _ in range(3))
    G, tau = model.gravity(q), model.inverse_dynamics(q, qd, qdd)
    gravity, inverse = model.gravity_kernel(), model.inverse_dynamics_kernel()
    del model
    import gc
    gc.collect()          # the kernels keep the parameters and buffers they point to
    for k in range(20):
        np.testing.assert_array_equal(gravity(q[k]), G[k])
        np.testing.assert_array_equal(inverse(np.concatenate([q[k], qd[k]]), qdd[k]), tau[k])
    # the Python model's kernels (no compiler) compute the same terms
    terms = native._PythonTerms(robot)
    _close(terms.gravity_kernel()(q[4]), G[4])
    _close(terms.inverse_dynamics_kernel()(np.concatenate([q[4], qd[4]]), qdd[4]), tau[4])


def test_native_inverse_dynamics_satisfies_the_lagrange_identity(rng):
    """tau(q, qd, qdd) - tau(q, qd, 0) = M(q) qdd: an identity the C code must keep."""
    model = native.NativeModel(_variants("cad")[1])
    q, qd, qdd = (rng.uniform(-2, 2, (50, 5)) for _ in range(3))
    lhs = model.inverse_dynamics(q, qd, qdd) - model.inverse_dynamics(q, qd, np.zeros_like(q))
    np.testing.assert_allclose(lhs, np.einsum("kij,kj->ki", model.mass_matrix(q), qdd),
                               rtol=0, atol=1e-12)


def test_native_model_refuses_invalid_parameters_naming_the_variable():
    robot = rvm1.load("cad")
    values = native.values_array(robot)
    values[BY_NAME["m[3]"].vr] = -1.0
    with pytest.raises(native.NativeError, match=r"m\[3\] = -1: mass of link 3"):
        native.NativeModel(robot, values)
    with pytest.raises(ValueError, match=r"q: expected shape \(5,\) or \(n, 5\)"):
        native.NativeModel(robot).mass_matrix(np.zeros(4))


def test_without_a_compiler_the_python_model_is_used_with_a_warning(monkeypatch, tmp_path, caplog):
    fmu_path("native")                       # the plant FMU itself is built beforehand
    monkeypatch.setattr(native, "build_dir", lambda: tmp_path)
    monkeypatch.setenv("CC", "no-such-compiler-rvm1")
    monkeypatch.setattr(native, "_LIBRARY", {})
    robot = rvm1.load("cad")
    with caplog.at_level(logging.WARNING, logger="rvm1.native"):
        terms = native.model_terms(robot)
    assert "no-such-compiler-rvm1" in caplog.text and "Python model" in caplog.text
    q = np.array([0.1, 0.2, -0.3, 0.4, 0.5])
    np.testing.assert_array_equal(terms.gravity(q), dynamics.gravity(robot, q))
    with pytest.raises(native.NativeError, match="not found"):
        native.library(required=True)
    # a run still works: auto falls back to the Python loop, native is refused by name
    spec = RunSpec(duration=0.002)
    assert run(spec).loop == "python"
    forced = run(spec.replace(loop="native"))
    assert forced.status == "error" and "loop: 'native'" in forced.message


# ------------------------------------------------------------------ closed loop

def _both(spec):
    py, nat = run(spec.replace(loop="python")), run(spec.replace(loop="native"))
    assert (py.loop, nat.loop) == ("python", "native")
    return py, nat


def _max_diff(a, b):
    assert a.signals.keys() == b.signals.keys()
    return max(float(np.max(np.abs(a.signals[k] - b.signals[k]), initial=0.0)) for k in a.signals)


CASES = [
    dict(plant_params="cad"),
    dict(plant_params="solid"),
    dict(plant_params="cad", controller_model="solid"),
    dict(plant_params="solid", controller="pid_gravity",
         controller_params={"integral_limit": 0.05}),
    dict(plant_params="cad", controller="pid_gravity", controller_model="solid"),
    dict(plant_params="cad", controller="computed_torque"),
    dict(plant_params="solid", controller="computed_torque", controller_model="cad"),
    dict(plant_params="cad", controller_params={"gravity": "none"}, h_max=4e-5),
    dict(plant_params="solid", controller="lqr"),
    dict(plant_params="cad", controller="lqr", controller_model="solid"),
]


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(
    str(v) for v in (c.get("controller", "pd_gravity"), c["plant_params"],
                     c.get("controller_model", ""), c.get("h_max", ""))))
def test_native_loop_equals_the_python_loop_over_the_native_fmu(case):
    spec = RunSpec(duration=0.3, move_time=0.25, **case)
    py, nat = _both(spec)
    assert py.status == nat.status == "ok", (py.message, nat.message)
    np.testing.assert_array_equal(py.time, nat.time)
    assert np.ptp(nat.signals["q[2]"]) > 1e-3                    # the arm moved
    assert _max_diff(py, nat) <= 1e-12
    for key, value in py.metrics.items():
        if isinstance(value, float):
            assert nat.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), key
        else:
            assert nat.metrics[key] == value, key


@pytest.mark.slow     # compiles the library a second time (~3 s)
def test_optimisation_level_changes_no_bit_of_the_loop(monkeypatch, tmp_path):
    """-O3 (the FMUs' and the library's CFLAGS) reorders no floating-point operation: the
    loop's signals are the bits of the same sources built with -O2."""
    from rvm1.native_build import CFLAGS

    assert "-O3" in CFLAGS
    specs = [RunSpec(duration=0.1, move_time=0.08, loop="native", **case) for case in CASES]
    optimised = [run(spec) for spec in specs]
    monkeypatch.setattr(native, "CFLAGS", tuple("-O2" if f == "-O3" else f for f in CFLAGS))
    monkeypatch.setattr(native, "build_dir", lambda: tmp_path)
    monkeypatch.setattr(native, "_LIBRARY", {})
    assert native.library_path().parent == tmp_path and not native.library_path().exists()
    for spec, fast in zip(specs, optimised):
        plain = run(spec)
        assert plain.status == fast.status == "ok" and plain.loop == "native"
        for key, value in fast.signals.items():
            np.testing.assert_array_equal(plain.signals[key], value, err_msg=key)
    assert native.library_path().exists()           # the -O2 library did run


def test_pid_anti_windup_clamp_engages_in_the_native_loop():
    """With a tight clamp the integral torque saturates at the limit; both loops agree."""
    limit, kp, kd = 0.002, np.array(PAPER_KP), np.array(PAPER_KD)
    spec = RunSpec(duration=0.4, controller="pid_gravity", plant_params="cad",
                   controller_params={"integral_limit": limit, "Ki": [400.0] * 5})
    py, nat = _both(spec)
    assert py.status == nat.status == "ok"
    assert _max_diff(py, nat) <= 1e-12
    col = lambda key: np.column_stack([nat.signals[f"{key}[{i}]"] for i in range(1, 6)])  # noqa: E731
    # the controller reads the plant's G: what is left of tau is the integral torque
    integral = col("tau") - kp * col("e") - kd * (col("qd_ref") - col("qd")) - col("G")
    assert np.abs(integral).max() <= limit + 1e-12
    assert np.all(np.abs(integral).max(axis=0) >= limit - 1e-12)     # every joint clamped


def _user_module(tmp_path, monkeypatch):
    (tmp_path / "lti_ctrl.py").write_text(textwrap.dedent("""
        import control as ct
        import numpy as np
        def lag_pd(model, Kp, Kd, a=80.0):
            # tau = Kp e + Kd edot + G + x, x' = -a x + a (Kp e): a lagged extra P term,
            # continuous (ZOH-discretised by the runner), inputs in a scrambled order
            names = [f"{g}[{i}]" for g in ("qd", "G", "q_ref", "qd_ref", "q") for i in range(1, 6)]
            col = {n: k for k, n in enumerate(names)}
            D = np.zeros((5, 25)); B = np.zeros((5, 25))
            for j in range(5):
                i = j + 1
                D[j, col[f"q_ref[{i}]"]], D[j, col[f"q[{i}]"]] = Kp[j], -Kp[j]
                D[j, col[f"qd_ref[{i}]"]], D[j, col[f"qd[{i}]"]] = Kd[j], -Kd[j]
                D[j, col[f"G[{i}]"]] = 1.0
                B[j, col[f"q_ref[{i}]"]], B[j, col[f"q[{i}]"]] = a * Kp[j], -a * Kp[j]
            if a == 0:      # static: D only
                return ct.ss(np.zeros((0, 0)), np.zeros((0, 25)), np.zeros((5, 0)), D,
                             inputs=names, outputs=[f"tau[{i}]" for i in range(1, 6)])
            return ct.ss(-a * np.eye(5), B, np.eye(5), D, inputs=names,
                         outputs=[f"tau[{i}]" for i in range(1, 6)])
    """))
    monkeypatch.syspath_prepend(str(tmp_path))


@pytest.mark.parametrize("name, a", [("cad", 80.0), ("solid", 80.0), ("cad", 0.0)])
def test_state_space_controller_runs_natively_as_in_python(name, a, tmp_path, monkeypatch):
    _user_module(tmp_path, monkeypatch)
    spec = RunSpec(duration=0.3, plant_params=name, controller="lti_ctrl:lag_pd",
                   controller_params={"Kp": [9.0, 28.0, 10.0, 20.0, 3.0],
                                      "Kd": [2.0, 8.0, 5.0, 2.0, 1.0], "a": a})
    py, nat = _both(spec)
    assert py.status == nat.status == "ok", (py.message, nat.message)
    assert run(spec).loop == "native"                           # auto picks it
    assert _max_diff(py, nat) <= 1e-12


def test_diverging_run_stops_at_the_same_sample_with_the_same_message():
    spec = RunSpec(duration=0.2, step=2e-3, h_max=2e-3, check_step=False,
                   controller_params={"Kd": [20.0] * 5}, divergence_limit=0.5)
    py, nat = _both(spec)
    assert py.status == nat.status == "diverged"
    # the same verdict; what the failing plant step said afterwards is worded per loop
    assert py.message.split(" (then")[0] == nat.message.split(" (then")[0]
    assert "diverged at t =" in nat.message
    assert len(py.time) == len(nat.time) < 101
    assert _max_diff(py, nat) <= 1e-12


def test_loop_key_is_validated_and_a_forced_native_loop_says_why_not(tmp_path, monkeypatch):
    with pytest.raises(ScenarioError, match=r"loop: expected one of 'auto', 'native', 'python'"):
        loads_scenario('loop = "fast"\n', source="s.toml")
    (tmp_path / "nl_ctrl.py").write_text(textwrap.dedent("""
        import control as ct
        from rvm1.controllers import pd_gravity
        def plain_pd(model):
            # the shipped law as a user's own nlsys: no native twin
            pd = pd_gravity(model, gravity="none")
            return ct.nlsys(None, pd.outfcn, inputs=pd.input_labels, outputs=pd.output_labels,
                            params=pd.params)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = RunSpec(duration=0.002, controller="nl_ctrl:plain_pd")
    assert run(spec).loop == "python"                          # no native twin: auto -> Python
    forced = run(spec.replace(loop="native"))
    assert forced.status == "error"
    assert "loop: 'native'" in forced.message and "C form" in forced.message
    from rvm1.scenarios import ModelPlant
    model = run(RunSpec(duration=0.002, loop="native"), ModelPlant(rvm1.load("cad")))
    assert model.status == "error" and "ModelPlant" in model.message


@pytest.mark.slow
def test_the_fast_loop_steps_any_plant_fmu_with_the_interface_here_the_pythonfmu_one():
    """No FMU is special: the C loop steps the pythonfmu plant through its FMI functions,
    and its run is the Python loop's on that FMU."""
    spec = RunSpec(duration=0.05, move_time=0.04, fmu="python")
    assert run(spec).loop == "native"                      # auto takes it
    py, nat = _both(spec)
    assert py.status == nat.status == "ok", (py.message, nat.message)
    assert np.ptp(nat.signals["q[2]"]) > 1e-4
    assert _max_diff(py, nat) <= 1e-12


# ------------------------------------------------------------ lazy qdd in the FMU

def test_fmu_qdd_is_computed_when_read_and_follows_the_torque(plant_fmus):
    robot = rvm1.load("solid")
    fmu = plant_fmus("native", "solid")
    q0 = np.array([0.3, 0.5, -0.9, 0.4, 0.2])
    with FMUHost(fmu, "lazy") as host:
        host.initialize({**start_values(robot, q0=q0)})
        for tau in (np.zeros(5), np.array([1.0, -2.0, 0.5, 0.3, 0.1])):
            host.set_real(vrs("tau"), tau)
            np.testing.assert_array_equal(host.get_real(vrs("q")), q0)
            _close(host.get_real(vrs("qdd")), dynamics.forward_dynamics(robot, q0, np.zeros(5), tau))
        host.do_step(0.0, 1e-3)
        q, qd = host.get_real(vrs("q")), host.get_real(vrs("qd"))
        _close(host.get_real(vrs("qdd")), dynamics.forward_dynamics(robot, q, qd, tau))


def test_a_run_on_a_reused_native_fmu_plant_takes_the_native_loop():
    """The sweeps hand run() an open FMUPlant: the native FMU's runs go native there too."""
    from rvm1.scenarios import FMUPlant
    spec = RunSpec(duration=0.05, plant_params="solid", controller_model="cad")
    with FMUPlant(fmu_path("native")) as plant:
        reused = run(spec, plant)
        python = run(spec.replace(loop="python"), plant)
    assert (reused.loop, python.loop) == ("native", "python")
    assert reused.status == python.status == "ok"
    assert _max_diff(reused, python) <= 1e-12


def test_ctypes_prototypes_come_from_the_c_definitions():
    from rvm1.native_build import c_source_dir
    source = (c_source_dir() / "native_api.c").read_text()
    protos = native.prototypes(source)
    # every exported definition is declared, with the C argument count
    assert len(protos) == source.count("RVM1_API ") - 2 >= 10   # less the two #define lines
    args, res = protos["rvm1_loop_run"]
    assert res is ctypes.c_int and len(args) == 16 and args[-2] is ctypes.c_char_p
    assert protos["rvm1_params_size"] == ([], ctypes.c_size_t)
    with pytest.raises(native.NativeError, match="rvm1_odd.*float"):
        native.prototypes("RVM1_API int rvm1_odd(float x)\n{")
