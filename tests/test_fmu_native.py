"""The native C plant FMU (FMI 2.0 and 3.0): interface, numerics against the Python model,
fault handling, a plain C importer, valgrind and memory stability.

About 680 lines in one file: the cases share the session's FMUs unzipped once, the plain C
host and the binary readers; split, each part would unzip and build them again."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import threading
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import rvm1
from rvm1 import dynamics
from rvm1.fmu_interface import (BY_NAME, DEFAULT_EXPERIMENT, OUTPUT_GROUPS, TIME_VR, UNITS,
                                VARIABLES, outputs, start_values, vrs)
from rvm1.integrate import advance
from rvm1.native_build import (CFLAGS, REFERENCE_DURATION, NativeBuildError,
                               build_native_fmu, fmi_header_dir, reference_run)
from rvm1.parameters import ParameterError
from rvm1.scenarios.host import FMUError, FMUHost

SETS = ("cad", "solid")
VERSIONS = (2, 3)
HOST_SRC = Path(__file__).resolve().parent / "c_host" / "fmi2_host.c"
N = len(VARIABLES)


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="session")
def native_fmus(plant_fmus):
    """{(set, version): path} of every native FMU, built once."""
    return {(s, v): plant_fmus("native", s, v) for s in SETS for v in VERSIONS}


@pytest.fixture(scope="session")
def unzipped(native_fmus, tmp_path_factory):
    """{(set, version): extracted FMU folder}."""
    root = tmp_path_factory.mktemp("unzipped")
    dirs = {}
    for key, path in native_fmus.items():
        d = root / path.stem
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        dirs[key] = d
    return dirs


def binary_of(folder: Path, version: int) -> Path:
    platform_dir = {2: "linux64", 3: "x86_64-linux"}[version]
    (so,) = (folder / "binaries" / platform_dir).glob("*.so")
    return so


@pytest.fixture(scope="session")
def c_host(tmp_path_factory):
    """The plain C importer, compiled."""
    exe = tmp_path_factory.mktemp("host") / "fmi2_host"
    subprocess.run(["cc", "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                    f"-I{fmi_header_dir()}", str(HOST_SRC), "-o", str(exe), "-ldl", "-lm"],
                   check=True, capture_output=True, text=True)
    return exe


class Plant(FMUHost):
    """One instance of a native FMU in the rvm1 host, with the tests' clock ``t``.

    ``log`` holds ``(status, message, category)``; raw fmpy calls for fault injection go
    through ``plant.fmu`` (they raise fmpy's ``FMICallException``).
    """

    def __init__(self, folder: Path, version: int, name: str = "plant"):
        super().__init__(folder, name)
        assert self.fmi_version == version
        self.version = version
        self.t = 0.0

    set, get = FMUHost.set_real, FMUHost.get_real

    def initialize(self, **params):
        """Enter initialisation, set ``params`` there (as an importer may), exit it."""
        self.enter_initialization()
        self.set_values(params)
        self.exit_initialization()

    def enter_init(self):
        self.enter_initialization()

    def step(self, h):
        self.do_step(self.t, h)
        self.t += h

    def free(self):
        self.fmu.freeInstance()

    def messages(self):
        return self.log_text()


# ----------------------------------------------------------------- interface and build

@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("params", SETS)
@pytest.mark.slow
def test_fmu_passes_fmpy_validation(native_fmus, params, version):
    assert validate_fmu(str(native_fmus[params, version])) == []


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("params", SETS)
def test_model_description_is_the_variable_table(native_fmus, params, version):
    md = read_model_description(str(native_fmus[params, version]))
    starts = start_values(rvm1.load(params))
    variables = [v for v in md.modelVariables if v.causality != "independent"]
    assert [v.name for v in variables] == [v.name for v in VARIABLES]
    for mv, var in zip(variables, VARIABLES):
        assert (mv.valueReference, mv.causality, mv.variability, mv.unit, mv.description) == \
               (var.vr, var.causality, var.variability, var.unit, var.description)
        if var.causality == "output":
            assert mv.start is None and mv.initial == "calculated"
        else:
            assert float(mv.start) == starts[var.name]
        assert mv.displayUnit == var.display_unit
    units = {u.name: u for u in md.unitDefinitions}
    assert set(units) == set(UNITS)
    rad = units["rad"]
    assert rad.baseUnit.rad == 1 and [d.name for d in rad.displayUnits] == ["deg"]
    assert rad.displayUnits[0].factor == pytest.approx(180 / np.pi, rel=1e-15)
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == \
        (DEFAULT_EXPERIMENT["startTime"], DEFAULT_EXPERIMENT["stopTime"], DEFAULT_EXPERIMENT["stepSize"])
    cs = md.coSimulation
    assert not cs.needsExecutionTool and cs.canHandleVariableCommunicationStepSize
    assert (cs.canGetAndSetFMUstate, cs.canSerializeFMUstate) == (True, True)
    # direct feedthrough: qdd depends on the torques and nothing else does (the
    # dependencies on the states are model exchange's: tests/test_model_exchange.py)
    tau = {BY_NAME[f"tau[{i}]"].vr for i in range(1, 6)}
    for out in md.outputs:
        deps = {d.valueReference for d in out.dependencies} & {v.vr for v in VARIABLES if v.causality == "input"}
        assert deps == (tau if out.variable.name.startswith("qdd[") else set())
    assert [u.variable.name for u in md.initialUnknowns] == \
        [v.name for v in VARIABLES if v.causality == "output"]
    if version == 3:
        (time,) = [v for v in md.modelVariables if v.causality == "independent"]
        assert (time.name, time.valueReference) == ("time", TIME_VR)


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_contains_sources_and_reference_run(native_fmus, version):
    with zipfile.ZipFile(native_fmus["cad", version]) as z:
        names = set(z.namelist())
        csv = z.read("documentation/reference_fall.csv").decode()
    assert {"sources/model.c", "sources/fmu_core.c", f"sources/fmi{version}_glue.c",
            "sources/rvm1_variables.h", "sources/model.h", "sources/fmu_core.h"} <= names
    assert ("sources/buildDescription.xml" in names) == (version == 3)
    header, *rows = csv.strip().splitlines()
    assert header.split(",")[:2] == ["time", "q[1]"]
    data = np.array([[float(x) for x in r.split(",")] for r in rows])
    assert data[-1, 0] == pytest.approx(REFERENCE_DURATION, rel=1e-12)
    # the shipped run is a genuine fall, not a resting arm
    assert abs(data[-1, 2]) > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("builder", ["cc", "fmpy-cmake"])
@pytest.mark.parametrize("version", VERSIONS)
def test_sources_in_the_fmu_compile_to_an_equivalent_binary(unzipped, version, builder, tmp_path):
    """An importer builds the FMU from sources/ alone (plus its own FMI headers)."""
    folder = unzipped["cad", version]
    copy = tmp_path / "fmu"
    shutil.copytree(folder, copy)
    so = binary_of(copy, version)
    so.unlink()
    if builder == "cc":
        if version == 2:
            files = [f.get("name") for f in
                     ET.parse(folder / "modelDescription.xml").getroot().find("CoSimulation").iter("File")]
        else:
            files = [f.get("name") for f in
                     ET.parse(folder / "sources" / "buildDescription.xml").getroot().iter("SourceFile")]
        subprocess.run(["cc", *CFLAGS, f"-I{copy / 'sources'}", f"-I{fmi_header_dir()}",
                        *(str(copy / "sources" / f) for f in files), "-o", str(so), "-lm"],
                       check=True, capture_output=True, text=True)
    else:
        if shutil.which("cmake") is None:
            pytest.skip("cmake not installed")
        from fmpy.build import build_platform_binary
        (tmp_path / "cmake").mkdir()
        build_platform_binary(copy, build_dir=tmp_path / "cmake", all_warnings=True)
    assert so.is_file()
    results = []
    for d in (folder, copy):
        res = fmpy.simulate_fmu(str(d), stop_time=0.01, output=["q[2]", "qd[3]"])
        results.append(np.array(res.tolist()))
    np.testing.assert_array_equal(results[0], results[1])


def test_build_refuses_bad_arguments_with_a_clear_error(tmp_path):
    with pytest.raises(NativeBuildError, match="fmi_version"):
        build_native_fmu(out_dir=tmp_path, fmi_version=4)
    with pytest.raises(NativeBuildError, match="C identifier"):
        build_native_fmu(out_dir=tmp_path, name="bad-name")
    with pytest.raises(ParameterError, match="no-such.toml"):
        build_native_fmu(params=tmp_path / "no-such.toml", out_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_binary_needs_only_libc_and_libm(unzipped, version):
    out = subprocess.run(["readelf", "-d", str(binary_of(unzipped["cad", version], version))],
                         check=True, capture_output=True, text=True).stdout
    needed = {line.split("[")[1].rstrip("]") for line in out.splitlines() if "(NEEDED)" in line}
    assert needed <= {"libm.so.6", "libc.so.6"}
    assert "python" not in out.lower()


@pytest.mark.parametrize("version", VERSIONS)
def test_binary_has_no_mutable_global_state(unzipped, version):
    """Instances share nothing: no writable data symbols besides the C runtime's own."""
    out = subprocess.run(["objdump", "-t", str(binary_of(unzipped["cad", version], version))],
                         check=True, capture_output=True, text=True).stdout
    runtime = {"completed.0", "__dso_handle", "__TMC_END__"}
    writable = [line.split()[-1] for line in out.splitlines()
                if any(f" {s}\t" in line or f" {s} " in line for s in (".data", ".bss"))]
    assert set(writable) <= runtime, writable


# ---------------------------------------------------------- numerics vs the Python model

def _values_array(robot):
    values = np.zeros(N)
    for name, value in start_values(robot).items():
        values[BY_NAME[name].vr] = value
    return values


@pytest.mark.parametrize("params", SETS)
def test_mass_matrix_coriolis_and_gravity_match_python_model(unzipped, params, rng):
    lib = ctypes.CDLL(str(binary_of(unzipped[params, 2], 2)))
    fn = lib.rvm1_test_terms
    dp = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [dp] * 6 + [ctypes.c_char_p, ctypes.c_size_t]
    fn.restype = ctypes.c_int
    base = rvm1.load(params)
    # the shipped set and a variant with a payload (parallel-axis merge into link 5)
    for robot in (base, base.replace(payload=0.35)):
        values = _values_array(robot)
        for _ in range(100):
            q = rng.uniform(-np.pi, np.pi, 5)
            qd = rng.uniform(-3, 3, 5)
            M, Cqd, G = np.zeros((5, 5)), np.zeros(5), np.zeros(5)
            assert fn(*(a.ctypes.data_as(dp) for a in (values, q, qd, M, Cqd, G)), None, 0) == 0
            M_ref = dynamics.mass_matrix(robot, q)
            C_ref = dynamics.coriolis_vector(robot, q, qd)
            G_ref = dynamics.gravity(robot, q)
            np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())
            np.testing.assert_allclose(Cqd, C_ref, rtol=0, atol=1e-12 * max(np.abs(C_ref).max(), 1e-3))
            np.testing.assert_allclose(G, G_ref, rtol=0, atol=1e-12 * np.abs(G_ref).max())


@pytest.mark.parametrize("params", SETS)
def test_c_model_outputs_equal_the_python_outputs_function(unzipped, params, rng):
    """model.c's model_outputs and rvm1.fmu_interface.outputs agree at random states."""
    lib = ctypes.CDLL(str(binary_of(unzipped[params, 2], 2)))
    fn = lib.rvm1_test_outputs
    dp = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [dp, dp, dp, ctypes.c_char_p, ctypes.c_size_t]
    fn.restype = ctypes.c_int
    base = rvm1.load(params)
    friction = dict(payload=0.3, viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.01]),
                    coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.02]), coulomb_velocity=0.05)
    for robot in (base, base.replace(**friction)):
        for _ in range(100):
            q, qd, tau = rng.uniform(-np.pi, np.pi, 5), rng.uniform(-3, 3, 5), rng.uniform(-5, 5, 5)
            values = _values_array(robot)
            values[vrs("tau")] = tau
            assert fn(values.ctypes.data_as(dp), q.ctypes.data_as(dp), qd.ctypes.data_as(dp),
                      None, 0) == 0
            for group, ref in outputs(robot, q, qd, tau).items():
                np.testing.assert_allclose(values[vrs(group)], ref, rtol=0,
                                           atol=1e-12 * max(1.0, np.abs(ref).max()), err_msg=group)


def test_test_entry_point_rejects_invalid_parameters_with_message(unzipped):
    lib = ctypes.CDLL(str(binary_of(unzipped["cad", 2], 2)))
    values = _values_array(rvm1.load("cad"))
    values[BY_NAME["Izz[3]"].vr] = 1.0       # I_zz > I_xx + I_yy: impossible body
    buf = ctypes.create_string_buffer(512)
    dp = ctypes.POINTER(ctypes.c_double)
    out = [np.zeros(25), np.zeros(5), np.zeros(5)]
    q = np.zeros(5)
    rc = lib.rvm1_test_terms(values.ctypes.data_as(dp), q.ctypes.data_as(dp), q.ctypes.data_as(dp),
                             *(a.ctypes.data_as(dp) for a in out), buf, ctypes.c_size_t(512))
    assert rc != 0
    assert "Izz[3]" in buf.value.decode() and "triangle" in buf.value.decode()


def _torque_history(robot, k, q):
    """Gravity compensation plus a joint-wise sinusoid, changing every step [N.m]."""
    return dynamics.gravity(robot, q) + 0.4 * np.sin(0.7 * k + np.arange(5))


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("variant", ["cad", "solid+payload+friction"])
def test_outputs_match_python_model_under_a_varying_torque(unzipped, version, variant):
    params = variant.split("+")[0]
    robot = rvm1.load(params)
    extra = {}
    if variant != params:
        robot = robot.replace(payload=0.25, viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.01]),
                              coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.02]), coulomb_velocity=0.05)
        extra = {"m_payload": 0.25, "v_coulomb": 0.05}
        extra.update({f"fv[{i+1}]": robot.viscous[i] for i in range(5)})
        extra.update({f"fc[{i+1}]": robot.coulomb[i] for i in range(5)})
    q = np.array([0.3, 0.5, -0.9, 0.4, 0.2])
    qd = np.array([0.1, -0.2, 0.3, 0.0, 0.5])
    h, h_max = 2.5e-4, 1e-4                     # three RK4 substeps per step
    extra.update({f"q0[{i+1}]": q[i] for i in range(5)})
    extra.update({f"qd0[{i+1}]": qd[i] for i in range(5)})
    extra["h_max"] = h_max
    plant = Plant(unzipped[params, version], version)
    plant.initialize(**extra)
    out_vrs = {k: vrs(k) for k in OUTPUT_GROUPS}
    worst = 0.0
    for k in range(200):
        tau = _torque_history(robot, k, q)
        plant.set(vrs("tau"), tau)
        ref = outputs(robot, q, qd, tau)
        for key, v in out_vrs.items():
            got = plant.get(v)
            worst = max(worst, np.abs(got - ref[key]).max() / max(1.0, np.abs(ref[key]).max()))
        plant.step(h)
        q, qd = advance(robot, q, qd, tau, h, h_max)
    plant.free()
    assert worst < 1e-10
    assert not plant.log


@pytest.mark.parametrize("h, h_max, n", [(0.01, 0.01, 1), (0.03, 0.01, 3), (0.012, 0.004, 3),
                                         (0.01, 0.004, 3), (0.002, 0.0015, 2)])
def test_substep_count_follows_the_python_rule(unzipped, h, h_max, n):
    """One long step: the FMU cuts it into the same n substeps as rvm1.integrate.substeps."""
    from rvm1.integrate import rk4_step, substeps
    assert substeps(h, h_max) == n
    robot = rvm1.load("cad")
    q, qd = np.array([0.2, 0.6, -1.0, 0.3, 0.1]), np.array([1.5, -2.0, 3.0, 2.0, 4.0])
    tau = np.array([0.5, 2.0, -1.0, 0.3, 0.05])
    plant = Plant(unzipped["cad", 2], 2)
    plant.initialize(h_max=h_max, **{f"q0[{i+1}]": q[i] for i in range(5)},
                     **{f"qd0[{i+1}]": qd[i] for i in range(5)})
    plant.set(vrs("tau"), tau)
    plant.step(h)
    got = plant.get(vrs("q") + vrs("qd"))
    plant.free()
    ref = np.concatenate(advance(robot, q, qd, tau, h, h_max))

    def with_substeps(m):
        qa, va = q, qd
        for _ in range(m):
            qa, va = rk4_step(robot, qa, va, tau, h / m)
        return np.concatenate([qa, va])

    agreement = np.abs(got - ref).max()
    assert agreement < 1e-12 * max(1.0, np.abs(ref).max())
    # a different substep count would have been visible far above that agreement
    assert np.abs(with_substeps(n + 1) - ref).max() > 100 * max(agreement, 1e-15)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.slow
def test_fmpy_simulation_reproduces_the_shipped_python_reference(native_fmus, unzipped, version):
    # the reference is a fall from q0 = 0, not from the default start values (the home pose)
    res = fmpy.simulate_fmu(str(native_fmus["cad", version]), stop_time=REFERENCE_DURATION,
                            output_interval=1e-3, output=[f"q[{i}]" for i in range(1, 6)]
                            + [f"qd[{i}]" for i in range(1, 6)],
                            start_values={f"q0[{i}]": 0.0 for i in range(1, 6)})
    ref = reference_run(rvm1.load("cad"))     # recomputed with rvm1.integrate.advance
    got = np.array([list(r)[1:] for r in res])
    times = res["time"]
    np.testing.assert_allclose(times[-1], REFERENCE_DURATION, rtol=1e-12)
    idx = [int(np.argmin(np.abs(times - t))) for t in ref[:, 0]]
    np.testing.assert_allclose(got[idx], ref[:, 1:], rtol=0, atol=1e-10)


def test_instances_in_threads_are_independent(unzipped):
    folder = unzipped["cad", 2]
    torques = [np.full(5, 0.5), np.array([0.0, -1.0, 0.5, 0.2, 0.0])]

    def run(tau, out, slot):
        plant = Plant(folder, 2, name=f"p{slot}")
        plant.initialize()
        for _ in range(300):
            plant.set(vrs("tau"), tau)
            plant.step(1e-4)
        out[slot] = plant.get(vrs("q") + vrs("qd"))
        plant.free()

    sequential = [None, None]
    for i, tau in enumerate(torques):
        run(tau, sequential, i)
    parallel = [None, None]
    threads = [threading.Thread(target=run, args=(tau, parallel, i)) for i, tau in enumerate(torques)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(sequential, parallel):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(sequential[0], sequential[1])


# ------------------------------------------------------------------ faults and bad input

@pytest.mark.parametrize("version", VERSIONS)
def test_non_finite_torque_is_refused_and_state_kept(unzipped, version):
    plant = Plant(unzipped["cad", version], version)
    plant.initialize()
    plant.step(1e-4)
    before = plant.get(vrs("q") + vrs("qd"))
    for bad in (np.nan, np.inf):
        plant.set(vrs("tau"), [0.0, 0.0, bad, 0.0, 0.0])
        with pytest.raises(FMICallException):
            plant.fmu.doStep(plant.t, 1e-4)
        assert "tau[3]" in plant.log[-1][1] and plant.log[-1][0] == 3
    plant.set(vrs("tau"), np.zeros(5))
    np.testing.assert_array_equal(plant.get(vrs("q") + vrs("qd")), before)
    plant.step(1e-4)                      # the refusal left the instance usable
    plant.free()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name, value, expect", [
    ("m[2]", -1.0, "mass"),
    ("m[5]", 0.0, "mass"),
    ("Ixx[1]", -0.1, "not positive definite"),
    ("Izz[4]", 0.1, "triangle inequality"),
    ("a34", -0.16, "length"),
    ("h_max", 0.0, "> 0 s"),
    ("h_max", float("nan"), "> 0 s"),
    ("v_coulomb", -1.0, "rad/s"),
    ("m_payload", -0.1, ">= 0 kg"),
    ("fv[3]", -0.5, "viscous"),
    ("q0[2]", float("inf"), "finite"),
])
def test_invalid_parameter_fails_initialization_naming_it(unzipped, version, name, value, expect):
    plant = Plant(unzipped["cad", version], version)
    plant.enter_init()
    plant.set([BY_NAME[name].vr], [value])
    with pytest.raises(FMICallException):
        plant.fmu.exitInitializationMode()
    assert plant.log and plant.log[-1][0] == 3
    assert name in plant.log[-1][1] and expect in plant.log[-1][1]
    plant.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_illegal_calls_are_refused_with_a_message(unzipped, version):
    plant = Plant(unzipped["cad", version], version)
    cases = []

    def refused(call, *args, expect):
        # raw fmpy calls raise FMICallException, the host's FMUError quoting the FMU
        with pytest.raises((FMICallException, FMUError)) as info:
            call(*args)
        if info.type is FMUError:
            assert plant.log[-1][1] in str(info.value)
        cases.append((expect, plant.log[-1][1]))

    refused(plant.fmu.doStep, 0.0, 1e-4, expect="illegal call sequence")
    refused(plant.get, vrs("q"), expect="illegal call sequence")
    refused(plant.set, [N + 50], [1.0], expect="unknown value reference")
    refused(plant.set, vrs("qdd")[:1], [1.0], expect="qdd[1]")
    plant.initialize()
    refused(plant.set, [BY_NAME["m[1]"].vr], [5.0], expect="m[1]")
    refused(plant.set, [TIME_VR], [1.0], expect="time")
    refused(plant.fmu.doStep, 0.0, 0.0, expect="communicationStepSize")
    refused(plant.fmu.doStep, 0.0, -1e-4, expect="communicationStepSize")
    refused(plant.fmu.doStep, 0.0, float("nan"), expect="communicationStepSize")
    refused(plant.fmu.doStep, 0.5, 1e-4, expect="currentCommunicationPoint")
    refused(plant.fmu.doStep, 0.0, 1e3, expect="substeps")
    if version == 2:
        refused(plant.fmu.getInteger, [0], expect="Real")
        assert plant.fmu.dll.fmi2CancelStep(plant.fmu.component) == 3
    else:
        refused(plant.fmu.getInt32, [0], expect="Float64")
        assert plant.fmu.dll.fmi3EnterEventMode(plant.fmu.component) == 3
    cases.append(("not supported", plant.log[-1][1]))
    for expect, message in cases:
        assert expect in message, (expect, message)
    assert all(status == 3 for status, *_ in plant.log)
    plant.step(1e-4)                           # none of it broke the instance
    plant.fmu.terminate()
    refused(plant.fmu.doStep, plant.t, 1e-4, expect="Terminated")
    plant.free()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("torque", [1e300, 1e150])   # fails in an RK4 stage; at the step's end
def test_diverging_state_is_reported_not_returned(unzipped, version, torque):
    plant = Plant(unzipped["cad", version], version)
    plant.initialize()
    plant.step(1e-4)
    state = plant.fmu.getFMUstate() if version == 2 else plant.fmu.getFMUState()
    # every output of the state (the model keeps the kinematics of its state: they too
    # must be those of the start of the refused step)
    state_outputs = [vr for g in OUTPUT_GROUPS if g != "qdd" for vr in vrs(g)]
    before = plant.get(state_outputs)
    plant.set(vrs("tau"), np.full(5, torque))
    with pytest.raises(FMICallException):
        plant.fmu.doStep(plant.t, 1e-4)
    assert "non-finite" in plant.log[-1][1]
    np.testing.assert_array_equal(plant.get(state_outputs), before)
    with pytest.raises(FMICallException):         # Error state until restored
        plant.fmu.doStep(plant.t, 1e-4)
    if version == 2:
        plant.fmu.setFMUstate(state)
        plant.fmu.freeFMUstate(state)
    else:
        plant.fmu.setFMUState(state)
        plant.fmu.freeFMUState(state)
    plant.set(vrs("tau"), np.zeros(5))
    plant.step(1e-4)
    assert np.all(np.isfinite(plant.get(vrs("q"))))
    plant.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_serialized_state_restores_the_trajectory_exactly(unzipped, version):
    plant = Plant(unzipped["solid", version], version)
    plant.initialize(**{"q0[2]": 0.4, "qd0[4]": 1.0})
    tau = np.array([0.2, 1.0, -0.5, 0.1, 0.0])
    plant.set(vrs("tau"), tau)
    for _ in range(20):
        plant.step(1e-4)
    get_state = plant.fmu.getFMUstate if version == 2 else plant.fmu.getFMUState
    deserialize = plant.fmu.deSerializeFMUstate if version == 2 else plant.fmu.deserializeFMUState
    set_state = plant.fmu.setFMUstate if version == 2 else plant.fmu.setFMUState
    free_state = plant.fmu.freeFMUstate if version == 2 else plant.fmu.freeFMUState
    state = get_state()
    blob = plant.fmu.serializeFMUstate(state) if version == 2 else plant.fmu.serializeFMUState(state)
    free_state(state)
    t0 = plant.t
    out_vrs = vrs("q") + vrs("qd") + vrs("qdd")
    for _ in range(30):
        plant.step(1e-4)
    first = plant.get(out_vrs)
    restored = deserialize(blob)
    set_state(restored)
    free_state(restored)
    plant.t = t0
    for _ in range(30):
        plant.step(1e-4)
    np.testing.assert_array_equal(plant.get(out_vrs), first)
    with pytest.raises(FMICallException):
        deserialize(blob[:-8])
    assert "bytes" in plant.log[-1][1]
    plant.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_reset_returns_to_start_values(unzipped, version):
    plant = Plant(unzipped["cad", version], version)
    plant.initialize(**{"q0[1]": 0.7})
    plant.set(vrs("tau"), np.ones(5))
    plant.step(1e-3)
    plant.fmu.reset()
    plant.t = 0.0
    plant.initialize()
    from rvm1.fmu_interface import HOME_Q_DEG      # the start values: home pose, at rest
    np.testing.assert_array_equal(plant.get(vrs("q") + vrs("qd") + vrs("tau")),
                                  np.concatenate([np.radians(HOME_Q_DEG), np.zeros(10)]))
    plant.free()


# -------------------------------------------------------------- plain C host, valgrind

def _guid(folder: Path) -> str:
    return read_model_description(str(folder)).guid


def test_host_value_references_match_the_table():
    """tests/c_host/fmi2_host.c addresses tau, q and qd by these value references."""
    assert vrs("tau") == [0, 1, 2, 3, 4]
    assert vrs("q") + vrs("qd") == list(range(5, 15))


#: The C host's falls (tau = 0 from rest at q = 0): the default experiment's 1.5 s for the
#: default set, a shorter one for the other (the Python reference costs ~10 s per 1.5 s).
HOST_FALLS = {"cad": 0.75, "solid": 0.3}


@pytest.mark.parametrize("params", [pytest.param("cad", marks=pytest.mark.slow), "solid"])
def test_c_host_fall_matches_python_model(unzipped, c_host, params):
    folder = unzipped[params, 2]
    h = DEFAULT_EXPERIMENT["stepSize"]
    t_end = HOST_FALLS[params]
    # from the default start values (the upright home pose) a constant torque moves the arm
    tau = np.array([0.5, 2.0, 1.0, 0.3, 0.1])
    out = subprocess.run([str(c_host), str(binary_of(folder, 2)), _guid(folder), "run", repr(t_end),
                          repr(h), *map(repr, tau.tolist())],
                         check=True, capture_output=True, text=True).stdout
    values = dict()
    for line in out.splitlines():
        key, value = line.split()
        values.setdefault(key, []).append(float(value))
    assert values["t"] == [pytest.approx(t_end, rel=1e-12)]
    got = np.array(values["q"] + values["qd"])
    robot = rvm1.load(params)
    from rvm1.fmu_interface import HOME_Q_DEG
    q, qd = np.radians(HOME_Q_DEG), np.zeros(5)
    for _ in range(int(round(t_end / h))):
        q, qd = advance(robot, q, qd, tau, h, 1e-4)
    ref = np.concatenate([q, qd])
    assert np.abs(ref[:5] - np.radians(HOME_Q_DEG)).max() > 0.1      # the arm really moved
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_c_host_fault_sequence_returns_expected_statuses(unzipped, c_host):
    folder = unzipped["cad", 2]
    proc = subprocess.run([str(c_host), str(binary_of(folder, 2)), _guid(folder), "faults",
                           str(BY_NAME["m[5]"].vr)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "m[5] = -1: mass of link 5" in proc.stderr
    assert "does not match this FMU" in proc.stderr


def _valgrind(args):
    return subprocess.run(["valgrind", "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
                           "--show-leak-kinds=all", "--errors-for-leak-kinds=all",
                           "--track-origins=yes", *map(str, args)],
                          capture_output=True, text=True)


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
@pytest.mark.parametrize("mode", [["run", "0.02", "1e-4", "0.1", "-0.2", "0.3", "0", "0.05"],
                                  ["faults", str(BY_NAME["m[5]"].vr)],
                                  ["cycles", "20"]], ids=["run", "faults", "cycles"])
@pytest.mark.slow
def test_c_host_under_valgrind_is_clean(unzipped, c_host, mode):
    folder = unzipped["cad", 2]
    proc = _valgrind([c_host, binary_of(folder, 2), _guid(folder), *mode])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ERROR SUMMARY: 0 errors" in proc.stderr
    assert "All heap blocks were freed" in proc.stderr


def test_thousand_instance_cycles_do_not_grow_memory(unzipped, c_host):
    folder = unzipped["cad", 2]
    out = subprocess.run([str(c_host), str(binary_of(folder, 2)), _guid(folder), "cycles", "1000"],
                         check=True, capture_output=True, text=True).stdout
    rss = {k: int(v) for k, v in (line.split() for line in out.splitlines())}
    growth_kb = rss["rss_kb_after_1000"] - rss["rss_kb_after_10"]
    # one leaked instance is ~2 kB: 990 leaks would add ~2 MB
    assert growth_kb < 200, rss


def test_free_running_fmu_from_its_default_start_values_does_not_fall(native_fmus):
    """The modelDescription's q0 start values are the home pose (upright): with tau = 0 the
    arm stays within 1e-6 rad of it for 1 s, while from q = 0 it falls by over 30 degrees
    in 0.2 s (both by fmpy, from the FMU alone)."""
    from rvm1.fmu_interface import HOME_Q_DEG
    fmu = str(native_fmus["cad", 2])
    names = [f"q[{i}]" for i in range(1, 6)]
    md = fmpy.read_model_description(fmu)
    starts = {v.name: float(v.start) for v in md.modelVariables if v.name.startswith("q0[")}
    np.testing.assert_allclose([starts[f"q0[{i}]"] for i in range(1, 6)], np.radians(HOME_Q_DEG))
    rest = fmpy.simulate_fmu(fmu, stop_time=1.0, output_interval=1e-2, output=names)
    drift = max(np.abs(rest[n] - rest[n][0]).max() for n in names)
    assert drift < 1e-6
    fall = fmpy.simulate_fmu(fmu, stop_time=0.2, output_interval=1e-2, output=names,
                             start_values={f"q0[{i}]": 0.0 for i in range(1, 6)})
    assert max(np.abs(fall[n]).max() for n in names) > np.radians(30)
