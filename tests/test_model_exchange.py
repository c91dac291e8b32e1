"""The native plant FMU's model exchange (FMI 2.0 and 3.0) and its exact directional
derivatives: against the co-simulation FMU, fmpy's and scipy's solvers, Pinocchio's
analytical derivatives of the forward dynamics, high-order finite differences of the
FMU's own outputs and python-control's linearisation of rvm1.plant_system.

Every FMU call runs in a subprocess (tests/fmu_me_worker.py): a fault there fails the
test instead of ending the session.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

import rvm1
from pinocchio_oracle import build
from rvm1.fmu_interface import VARIABLES, start_values

WORKER = Path(__file__).resolve().parent / "fmu_me_worker.py"
VERSIONS = (2, 3)
JOINTS = range(1, 6)
Q = [f"q[{i}]" for i in JOINTS]
QD = [f"qd[{i}]" for i in JOINTS]
QDD = [f"qdd[{i}]" for i in JOINTS]
OUTPUTS = [v.name for v in VARIABLES if v.causality == "output"]
#: The payload set: the cad arm carrying 0.5 kg at the tool point.
PAYLOAD = 0.5


@pytest.fixture(scope="module")
def fmus(plant_fmus):
    """``fmus[set, version]``: the session's native plant FMU (read-only)."""
    class Built(dict):
        def __missing__(self, key):
            return plant_fmus("native", *key)
    return Built()


def run(tmp_path, **request) -> dict:
    """One worker task in a subprocess; its result arrays."""
    request = {k: (str(v) if isinstance(v, Path) else v) for k, v in request.items()}
    name = f"{request['task']}_{uuid.uuid4().hex}"
    req, out = tmp_path / f"{name}.json", tmp_path / f"{name}.npz"
    req.write_text(json.dumps(request))
    proc = subprocess.run([sys.executable, str(WORKER), str(req), str(out)], capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, f"worker {request['task']} failed ({proc.returncode}):\n{proc.stderr}"
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def set_values(robot, **extra) -> dict:
    return {k: float(v) for k, v in {**start_values(robot), **extra}.items()}


def random_points(rng, k):
    x = np.hstack([rng.uniform(-np.pi, np.pi, (k, 5)), rng.uniform(-3.0, 3.0, (k, 5))])
    return x, rng.uniform(-5.0, 5.0, (k, 5))


# ------------------------------------------------------------------ model description

@pytest.mark.parametrize("version", VERSIONS)
def test_description_offers_model_exchange_with_states_q_qd(fmus, version):
    path = fmus["cad", version]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    me, cs = md.modelExchange, md.coSimulation
    assert me is not None and me.modelIdentifier == cs.modelIdentifier   # one binary
    with zipfile.ZipFile(path) as z:   # fmpy does not read FMI 3.0's derivative flags
        root = ET.fromstring(z.read("modelDescription.xml"))
    provides = "providesDirectionalDerivatives" if version == 3 else "providesDirectionalDerivative"
    for tag in ("ModelExchange", "CoSimulation"):
        assert root.find(tag).get(provides) == "true"
        if version == 3:
            assert root.find(tag).get("providesAdjointDerivatives") == "true"
    assert md.numberOfContinuousStates == 10 and md.numberOfEventIndicators == 0
    ders = [u.variable for u in md.derivatives]
    assert [d.name for d in ders] == QD + QDD
    assert [d.derivative.name for d in ders] == Q + QD
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.derivatives}
    for i in JOINTS:
        assert deps[f"qd[{i}]"] == {f"qd[{i}]"}
        assert deps[f"qdd[{i}]"] == set(Q + QD + [f"tau[{j}]" for j in JOINTS])
    outs = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert outs["p[1]"] == outs["rpy[2]"] == outs["G[3]"] == set(Q)


# ------------------------------------------------------------- simulation vs CS FMU

def _free_fall(tmp_path, path, **kwargs):
    """q0 = qd0 = 0, tau = 0: the shipped reference fall, over 0.2 s, every 10 ms."""
    sv = {**{f"q0[{i}]": 0.0 for i in JOINTS}, **kwargs.pop("start_values", {})}
    res = run(tmp_path, task="simulate", fmu=path, start_values=sv,
              kwargs={"stop_time": 0.2, "output": Q + QD, **kwargs})
    return res["time"], np.column_stack([res[n] for n in Q + QD])


@pytest.fixture(scope="module")
def fine_cs(fmus, tmp_path_factory):
    """The CS FMU's fall with RK4 substeps of 1e-6 s (its error is below 1e-12 rad)."""
    tmp = tmp_path_factory.mktemp("cs")
    return {v: _free_fall(tmp, fmus["cad", v], step_size=1e-4, output_interval=0.01,
                          start_values={"h_max": 1e-6}) for v in VERSIONS}


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.slow
def test_cvode_reproduces_the_cs_free_fall(fmus, fine_cs, version, tmp_path):
    t_cs, x_cs = fine_cs[version]
    t, x = _free_fall(tmp_path, fmus["cad", version], fmi_type="ModelExchange", solver="CVode",
                      relative_tolerance=1e-10, output_interval=0.01)
    np.testing.assert_allclose(t, t_cs, atol=1e-12)
    assert np.abs(x_cs[-1, 1]) > 0.5       # the arm has really fallen
    assert np.max(np.abs(x[:, :5] - x_cs[:, :5])) < 1e-8      # rad
    # rad/s: the fall ends at ~30 rad/s, CVode's tolerance is relative
    assert np.max(np.abs(x[:, 5:] - x_cs[:, 5:])) < 1e-8 * np.max(np.abs(x_cs[:, 5:]))


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.slow
def test_explicit_solvers_reproduce_the_cs_free_fall(fmus, fine_cs, version, tmp_path):
    t_cs, x_cs = fine_cs[version]
    # scipy's DOP853 (8th order, adaptive) on the ME interface
    res = run(tmp_path, task="scipy", fmu=fmus["cad", version], start_values={f"q0[{i}]": 0.0 for i in JOINTS},
              t_eval=list(t_cs), rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(res["x"][:, :5] - x_cs[:, :5])) < 1e-8
    # fmpy's forward Euler converges to it at first order: the error halves with the step
    errors = []
    for h in (2e-4, 1e-4):
        _, x = _free_fall(tmp_path, fmus["cad", version], fmi_type="ModelExchange", solver="Euler",
                          step_size=h, output_interval=h)
        errors.append(np.max(np.abs(x[::int(round(0.01 / h)), :5] - x_cs[:, :5])))
    assert 1.8 < errors[0] / errors[1] < 2.2, errors


# -------------------------------------------------------------- directional derivatives

def _pinocchio_jacobian(robot, x, tau):
    model, _ = build(robot)
    data = model.createData()
    out = []
    for xi, ti in zip(x, tau):
        pin.computeABADerivatives(model, data, xi[:5], xi[5:], ti)
        out.append(np.hstack([data.ddq_dq, data.ddq_dv, data.Minv]))   # dqdd/dtau = M^-1
    return np.array(out)


def _relative_error(J, ref):
    """Max error of each block (d/dq, d/dqd, d/dtau) over the block's largest entry."""
    return max(np.max(np.abs(J[..., s] - ref[..., s])) / np.max(np.abs(ref[..., s]))
               for s in (slice(0, 5), slice(5, 10), slice(10, 15)))


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", ["cad", "solid", "payload"])
def test_forward_dynamics_derivatives_match_pinocchio(fmus, case, version, tmp_path):
    robot = rvm1.load("cad" if case == "payload" else case)
    if case == "payload":
        robot = dataclasses.replace(robot, payload=PAYLOAD)
    x, tau = random_points(np.random.default_rng(24 + version), 200)
    res = run(tmp_path, task="points", fmu=fmus["cad" if case == "payload" else case, version],
              start_values=set_values(robot), states=x.tolist(), taus=tau.tolist(), names=QDD)
    model, _ = build(robot)
    data = model.createData()
    qdd_pin = np.array([pin.aba(model, data, xi[:5], xi[5:], ti) for xi, ti in zip(x, tau)])
    np.testing.assert_allclose(res["dx"][:, 5:], qdd_pin, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(res["dx"][:, :5], x[:, 5:])
    assert _relative_error(res["jac"], _pinocchio_jacobian(robot, x, tau)) < 1e-9
    if version == 3:   # the adjoint is the same matrix, read by rows
        np.testing.assert_allclose(res["adj"], res["jac"], rtol=1e-13, atol=1e-13)


def _central_weights():
    """8th-order central difference: f'(0) ~ sum_k w_k f(k h) / h, k = -4..4."""
    return np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])


def test_every_output_derivative_matches_8th_order_differences(fmus, tmp_path):
    """All outputs (q, qd, qdd, p, rpy, G) w.r.t. (q, qd, tau), with friction and payload on:
    the dual numbers of model_deriv.c against model.c's own values."""
    robot = rvm1.load("cad")
    extra = {"m_payload": PAYLOAD, **{f"fv[{i}]": 0.3 * i for i in JOINTS},
             **{f"fc[{i}]": 0.2 for i in JOINTS}}
    sv = set_values(robot, **extra)
    x, tau = random_points(np.random.default_rng(8), 6)
    h, w = 1e-3, _central_weights()
    rows_x, rows_t = [], []
    for xi, ti in zip(x, tau):
        z = np.concatenate([xi, ti])
        for k in range(15):
            for j in range(-4, 5):
                zj = z.copy()
                zj[k] += j * h
                rows_x.append(zj[:10])
                rows_t.append(zj[10:])
    base = run(tmp_path, task="points", fmu=fmus["cad", 2], start_values=sv, states=x.tolist(),
               taus=tau.tolist(), names=OUTPUTS)
    shifted = run(tmp_path, task="points", fmu=fmus["cad", 2], start_values=sv,
                  states=np.array(rows_x).tolist(), taus=np.array(rows_t).tolist(), names=OUTPUTS)
    values = shifted["values"].reshape(len(x), 15, 9, len(OUTPUTS))
    # relative to the stencil's centre (the weights sum to 0), angles of rpy unwrapped
    # across atan2's cut at +-pi
    values = values - values[:, :, 4:5, :]
    rpy = [i for i, n in enumerate(OUTPUTS) if n.startswith("rpy[")]
    values[..., rpy] = (values[..., rpy] + np.pi) % (2 * np.pi) - np.pi
    fd = np.einsum("j,pkjo->pok", w, values) / h       # (point, output, known)
    assert _relative_error(base["jac"], fd) < 1e-8
    # outputs that do not depend on a known have exactly zero derivative
    q_only = [i for i, n in enumerate(OUTPUTS) if n.split("[")[0] in ("p", "rpy", "G")]
    assert np.all(base["jac"][:, q_only, 5:] == 0.0)


@pytest.mark.parametrize("version", VERSIONS)
def test_co_simulation_instance_gives_the_same_derivatives(fmus, version, tmp_path):
    robot = rvm1.load("solid")
    x, tau = random_points(np.random.default_rng(3), 1)
    sv = set_values(robot, **{f"q0[{i}]": x[0, i - 1] for i in JOINTS},
                    **{f"qd0[{i}]": x[0, 4 + i] for i in JOINTS}, **{f"tau[{i}]": tau[0, i - 1] for i in JOINTS})
    cs = run(tmp_path, task="cs_jacobian", fmu=fmus["solid", version], start_values=sv, names=OUTPUTS)
    me = run(tmp_path, task="points", fmu=fmus["solid", version], start_values=set_values(robot),
             states=x.tolist(), taus=tau.tolist(), names=OUTPUTS)
    np.testing.assert_array_equal(cs["jac"], me["jac"][0])


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_model_exchange_calls_are_refused_and_change_nothing(fmus, version, tmp_path):
    res = run(tmp_path, task="faults", fmu=fmus["cad", version], start_values={})
    refused = json.loads(str(res["refused"]))
    assert all(refused.values()), refused
    np.testing.assert_array_equal(res["before"], res["after"])


# ------------------------------------------------------------------- linearisation

def _richardson_linearize(system, x0, u0, eps=1e-4):
    """python-control's linearisation (forward differences, error O(eps)) at eps, eps/2,
    eps/4, combined by Richardson extrapolation (error O(eps^3))."""
    mats = [system.linearize(x0, u0, eps=e) for e in (eps, eps / 2, eps / 4)]
    out = []
    for name in "ABCD":
        l1, l2, l4 = (getattr(m, name) for m in mats)
        r1, r2 = 2 * l2 - l1, 2 * l4 - l2
        out.append((4 * r2 - r1) / 3)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("params", ["cad", "solid"])
def test_fmu_linearisation_equals_control_linearize_of_plant_system(fmus, params, tmp_path):
    robot = rvm1.load(params)
    system = rvm1.plant_system(robot)
    x, tau = random_points(np.random.default_rng(11), 2)
    for x0, u0 in zip(x, tau):
        reference = _richardson_linearize(system, x0, u0)      # one per point, every FMI version
        # plain forward differences (control's default eps = 1e-6) agree only to ~1e-6
        plain = system.linearize(x0, u0)
        for version in VERSIONS:
            lin = run(tmp_path, task="linearize", fmu=fmus[params, version], x0=x0.tolist(),
                      u0=u0.tolist())
            assert list(lin["outputs"]) == list(system.output_labels)
            assert list(lin["states"]) == list(system.state_labels)
            for name, ref in zip("ABCD", reference):
                scale = max(np.max(np.abs(ref)), 1.0)
                assert np.max(np.abs(lin[name] - ref)) < 1e-8 * scale, (name, version)
            assert np.max(np.abs(lin["A"] - plain.A)) < 1e-4 * np.max(np.abs(plain.A))


@pytest.mark.slow
def test_lqr_example_stabilises_the_pose_from_the_fmu_alone(fmus, tmp_path):
    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "lqr_from_fmu.py"
    res = run(tmp_path, task="lqr_example", fmu=fmus["cad", 3], example=str(example))
    assert np.max(res["open"].real) > 1.0          # the pose is unstable without control
    assert np.max(res["closed"].real) < -1.0       # and stable with the LQR
    assert res["K"].shape == (5, 10)


def test_linearize_refuses_what_it_cannot_use(fmus, tmp_path):
    from rvm1.fmu_linearize import LinearizeError, ModelExchange, linearize
    with pytest.raises(LinearizeError, match="outputs: expected some of q, qd, p, rpy, G"):
        linearize(fmus["cad", 2], np.zeros(10), outputs=("qdd",))
    with pytest.raises(LinearizeError, match="'m_hand' is not a variable"):
        ModelExchange(fmus["cad", 2], {"m_hand": 1.0})
    # the same FMU without its ModelExchange element: a co-simulation-only FMU
    cs_only = tmp_path / "cs_only.fmu"
    with zipfile.ZipFile(fmus["cad", 2]) as src, zipfile.ZipFile(cs_only, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                root.remove(root.find("ModelExchange"))
                data = ET.tostring(root)
            dst.writestr(item, data)
    with pytest.raises(LinearizeError, match="does not offer model exchange"):
        ModelExchange(cs_only)


# ------------------------------------------------------------ plain C importer, valgrind

ME_HOST = Path(__file__).resolve().parent / "c_host" / "fmi2_me_host.c"
HOST_TAU = (0.5, 2.0, 1.0, 0.3, 0.1)     # the torque tests/c_host/fmi2_me_host.c applies [N.m]


@pytest.mark.slow
def test_c_host_model_exchange_is_clean_and_matches_co_simulation(fmus, tmp_path):
    """A plain C importer integrates RK4 on the ME interface (setTime, setContinuousStates,
    getDerivatives), reads the Jacobian, makes refused calls and restores an FMU state,
    under valgrind where installed: no memory error, nothing leaked, and the same state as
    the CS FMU's RK4 with one substep per step."""
    from rvm1.fmu_interface import BY_NAME
    from rvm1.native_build import fmi_header_dir
    exe = tmp_path / "fmi2_me_host"
    subprocess.run(["cc", "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                    f"-I{fmi_header_dir()}", str(ME_HOST), "-o", str(exe), "-ldl", "-lm"],
                   check=True, capture_output=True, text=True)
    folder = tmp_path / "fmu"
    with zipfile.ZipFile(fmus["cad", 2]) as z:
        z.extractall(folder)
    binary = next((folder / "binaries" / "linux64").glob("*.so"))
    guid = read_model_description(str(folder)).guid
    steps, h = 100, 1e-4
    cmd = [str(exe), str(binary), guid, str(steps), repr(h), str(BY_NAME["qdd[1]"].vr), str(BY_NAME["m[5]"].vr)]
    if shutil.which("valgrind"):
        cmd = ["valgrind", "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
               "--show-leak-kinds=all", "--errors-for-leak-kinds=all", "--track-origins=yes", *cmd]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if shutil.which("valgrind"):
        assert "ERROR SUMMARY: 0 errors" in proc.stderr and "All heap blocks were freed" in proc.stderr
    assert proc.stderr.count("LOG 3 logStatusError") == 5      # the five refused calls, each logged
    lines = {line.split()[0]: np.array(line.split()[1:], dtype=float) for line in proc.stdout.splitlines()}
    x, J = lines["x"], lines["J"].reshape(10, 15)
    sv = {f"tau[{i}]": t for i, t in zip(JOINTS, HOST_TAU)}
    cs = run(tmp_path, task="simulate", fmu=fmus["cad", 2], start_values=sv,
             kwargs={"stop_time": steps * h, "step_size": h, "output_interval": h, "output": Q + QD})
    np.testing.assert_allclose(x, [cs[n][-1] for n in Q + QD], rtol=0, atol=1e-12)
    ref = _pinocchio_jacobian(rvm1.load("cad"), x[None, :], np.array([HOST_TAU]))[0]
    np.testing.assert_array_equal(J[:5], np.hstack([np.zeros((5, 5)), np.eye(5), np.zeros((5, 5))]))
    assert _relative_error(J[5:], ref) < 1e-9
