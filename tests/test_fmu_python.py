"""The pythonfmu plant FMU (build/RVM1Plant.fmu): interface, physics, faults, FMI life cycle.

The FMUs are built once per session into a temporary folder and driven through the rvm1
host (rvm1.scenarios.host, over fmpy); fault injection uses raw fmpy calls. Reference
values come from the model package (rvm1.dynamics, rvm1.integrate, rvm1.kinematics),
energy, and the parameter files, never from the FMU itself. About 570 lines in one file:
the cases share the session's FMUs and the ``Plant`` driver, as test_fmu_native.py does
for the C FMU.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import sysconfig
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import rvm1
from rvm1 import dynamics, kinematics
from rvm1.artifacts import fmu_filename
from rvm1.fmu_build import build_python_fmu
from rvm1.fmu_interface import BY_NAME, DEFAULT_EXPERIMENT, VARIABLES, start_values, vrs
from rvm1.integrate import advance
from rvm1.parameters import ParameterError
from rvm1.scenarios.host import FMUError, FMUHost

HERE = Path(__file__).resolve().parent
SETS = ("cad", "solid")
Q0 = np.array([0.4, 0.7, -1.1, 0.5, 0.3])          # a general pose: every joint loaded
TAU, Q, QD, QDD, P, RPY, G = (vrs(k) for k in ("tau", "q", "qd", "qdd", "p", "rpy", "G"))


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def fmus(plant_fmus):
    return {name: plant_fmus("python", name) for name in SETS}


@pytest.fixture(scope="session")
def unzipped(fmus, tmp_path_factory):
    return {name: extract(str(path), str(tmp_path_factory.mktemp(f"unzip_{name}")))
            for name, path in fmus.items()}


@pytest.fixture(scope="session")
def descriptions(fmus):
    return {name: read_model_description(str(path)) for name, path in fmus.items()}


class Plant(FMUHost):
    """One FMU instance in the rvm1 host (logging on) with the tests' clock ``t`` (SI units).

    Raw fmpy calls for fault injection go through ``plant.fmu`` (they raise fmpy's
    ``FMICallException``); the host's calls raise :class:`FMUError`.
    """

    def __init__(self, unzip_dir, name="plant"):
        super().__init__(unzip_dir, name, logging_on=True)
        self.t = 0.0

    get = FMUHost.get_real

    def start(self, q0=Q0, **params):
        """Set up, set the start values (``q0`` and ``{name: value}``) and initialize."""
        self.enter_initialization()
        self.set_real(vrs("q0"), q0)
        self.set_values(params)
        self.exit_initialization()
        self.t = 0.0
        return self

    def step(self, tau, h):
        self.set_real(TAU, tau)
        self.do_step(self.t, h)
        self.t += h

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture
def plant_factory(unzipped):
    made = []

    def make(params="cad", name="plant"):
        plant = Plant(unzipped[params], name)
        made.append(plant)
        return plant
    yield make
    for plant in made:
        plant.fmu.freeInstance()


def direct_run(robot, q0, torques, h, h_max=1e-4):
    """Reference trajectory of the model package: q after each held-torque step, (n, 5)."""
    q, qd = np.array(q0, float), np.zeros(5)
    out = []
    for tau in torques:
        q, qd = advance(robot, q, qd, tau, h, h_max)
        out.append(np.concatenate([q, qd]))
    return np.array(out)


def torque_history(robot, n, seed=7):
    """Gravity compensation plus smooth random torques [N·m], shape (n, 5)."""
    rng = np.random.default_rng(seed)
    base = dynamics.gravity(robot, Q0)
    t = np.arange(n)[:, None]
    return base + 0.3 * np.sin(0.05 * t * rng.uniform(0.5, 2.0, 5) + rng.uniform(0, 6, 5))


# --------------------------------------------------------------------------- interface


@pytest.mark.parametrize("params", SETS)
def test_fmu_passes_fmpy_validation(fmus, params):
    assert validate_fmu(str(fmus[params])) == []


@pytest.mark.parametrize("params", SETS)
def test_model_variables_are_the_interface_table(descriptions, params):
    md = descriptions[params]
    expected_start = start_values(rvm1.load(params))
    assert [(v.name, v.valueReference, v.causality, v.variability) for v in md.modelVariables] == \
        [(v.name, v.vr, v.causality, v.variability) for v in VARIABLES]
    for var, table in zip(md.modelVariables, VARIABLES):
        assert var.unit == table.unit
        assert var.displayUnit == table.display_unit
        assert var.description == table.description
        if table.causality == "output":
            assert var.start is None and var.initial == "calculated"
        else:
            assert float(var.start) == expected_start[table.name], table.name


def test_unit_definitions_carry_si_exponents_and_degree_display(descriptions):
    units = {u.name: u for u in descriptions["cad"].unitDefinitions}
    assert set(units) == {v.unit for v in VARIABLES}
    assert units["N.m"].baseUnit.kg == 1 and units["N.m"].baseUnit.m == 2 \
        and units["N.m"].baseUnit.s == -2
    assert units["rad/s"].baseUnit.rad == 1 and units["rad/s"].baseUnit.s == -1
    deg = units["rad"].displayUnits[0]
    assert deg.name == "deg" and deg.factor == pytest.approx(180 / np.pi, rel=1e-15)


def test_model_structure_has_only_qdd_depending_on_tau(descriptions):
    md = descriptions["cad"]
    taus = {md.modelVariables[vr] for vr in TAU}
    for unknown in md.outputs:
        deps = set(unknown.dependencies or [])
        if unknown.variable.name.startswith("qdd["):
            assert deps == taus
        else:
            assert unknown.dependencies == [], unknown.variable.name
    assert {u.variable.name for u in md.initialUnknowns} == \
        {v.name for v in VARIABLES if v.causality == "output"}


def test_default_experiment_and_capabilities(descriptions):
    md = descriptions["cad"]
    assert (md.defaultExperiment.startTime, md.defaultExperiment.stopTime,
            md.defaultExperiment.stepSize) == tuple(
        str(DEFAULT_EXPERIMENT[k]) for k in ("startTime", "stopTime", "stepSize"))
    cs = md.coSimulation
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate
    assert not cs.canBeInstantiatedOnlyOncePerProcess


def test_dump_lists_variables_with_units(fmus):
    import fmpy
    text = io.StringIO()
    with redirect_stdout(text):
        fmpy.dump(str(fmus["cad"]), causalities=["input", "output", "parameter"])
    rows = {line.split()[0]: line.split() for line in text.getvalue().splitlines()
            if line.strip() and line.split()[0] in BY_NAME}
    assert set(rows) == set(BY_NAME)
    for name, row in rows.items():
        assert BY_NAME[name].unit in row, name


def test_solid_fmu_differs_from_default_only_in_start_values(fmus):
    def read(path):
        with zipfile.ZipFile(path) as zf:
            files = {n: zf.read(n) for n in zf.namelist()}
        root = ET.fromstring(files.pop("modelDescription.xml"))
        start = json.loads(files.pop("resources/rvm1_start.json"))
        for key in ("guid", "generationDateAndTime"):
            root.attrib.pop(key)
        starts = {}
        for sv in root.iter("ScalarVariable"):
            value = sv.find("Real").attrib.pop("start", None)
            if value is not None:
                starts[sv.get("name")] = float(value)
        return files, ET.tostring(root), starts, start["values"]

    files_cad, xml_cad, start_cad, json_cad = read(fmus["cad"])
    files_solid, xml_solid, start_solid, json_solid = read(fmus["solid"])
    assert files_cad == files_solid and xml_cad == xml_solid
    assert start_solid == start_values(rvm1.load("solid")) == json_solid
    assert start_cad == start_values(rvm1.load("cad")) == json_cad
    assert start_solid["Ixx[3]"] != start_cad["Ixx[3]"]


def test_fmu_documents_its_external_dependencies(fmus):
    """FMI 2.0 section 2.3: documentation/externalDependencies.txt names what the host needs."""
    with zipfile.ZipFile(fmus["cad"]) as z:
        text = z.read("documentation/externalDependencies.txt").decode("utf-8")
    assert "numpy" in text and "libpython" in text


def test_default_file_names_follow_the_project_convention():
    assert fmu_filename("python") == "RVM1Plant.fmu"
    assert fmu_filename("python", 2, "solid") == "RVM1Plant_solid.fmu"
    assert fmu_filename("native", 3, "solid") == "RVM1Plant_native_fmi3_solid.fmu"
    assert fmu_filename("native", 2, "my-set") == "RVM1Plant_native_fmi2_my_set.fmu"
    with pytest.raises(ValueError, match="FMI version"):
        fmu_filename("python", 3)


def test_build_of_missing_parameter_file_names_it(tmp_path):
    with pytest.raises(ParameterError, match="nosuch.toml"):
        build_python_fmu(params=tmp_path / "nosuch.toml", out_dir=tmp_path)


@pytest.mark.slow
def test_rvm1_build_command_writes_the_fmu_of_a_parameter_set(tmp_path):
    from rvm1.cli import main
    assert main(["build", "--params", "solid", "--out", str(tmp_path)]) == 0
    md = read_model_description(str(tmp_path / "RVM1Plant_solid.fmu"))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    assert starts["m[2]"] == rvm1.load("solid").links[1].mass


# --------------------------------------------------------------------------- physics


@pytest.mark.slow
@pytest.mark.parametrize("params", SETS)
def test_holding_gravity_torque_keeps_arm_still(plant_factory, params):
    robot = rvm1.load(params)
    plant = plant_factory(params).start()
    tau = dynamics.gravity(robot, Q0)                 # model package, not the FMU's output
    np.testing.assert_allclose(plant.get(G), tau, rtol=1e-12, atol=1e-12)
    h = 1e-2                                          # 3000 internal RK4 steps of 1e-4 s
    worst = 0.0
    for _ in range(30):                               # 0.3 s: an unbalanced torque moves it at once
        plant.step(tau, h)
        worst = max(worst, np.max(np.abs(plant.get(Q) - Q0)))
    assert plant.t == pytest.approx(0.3)
    assert worst < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("params", SETS)
def test_free_fall_conserves_total_energy(plant_factory, params):
    robot = rvm1.load(params)
    plant = plant_factory(params).start()
    e0 = dynamics.total_energy(robot, Q0, np.zeros(5))
    drift, kinetic = 0.0, 0.0
    for _ in range(250):                              # 0.5 s in 2 ms steps
        plant.step(np.zeros(5), 2e-3)
        q, qd = plant.get(Q), plant.get(QD)
        drift = max(drift, abs(dynamics.total_energy(robot, q, qd) - e0))
        kinetic = max(kinetic, dynamics.kinetic_energy(robot, q, qd))
    assert np.max(np.abs(q - Q0)) > 0.2              # it did fall
    assert drift < 1e-6 * kinetic                    # relative to the energy that moved


@pytest.mark.parametrize("params", SETS)
@pytest.mark.slow
def test_fmu_trajectory_equals_direct_integration(plant_factory, params):
    robot = rvm1.load(params)
    h, n = 1e-3, 100
    torques = torque_history(robot, n)
    expected = direct_run(robot, Q0, torques, h)
    plant = plant_factory(params).start()
    for k, tau in enumerate(torques):
        plant.step(tau, h)
        q, qd = plant.get(Q), plant.get(QD)
        np.testing.assert_allclose(np.concatenate([q, qd]), expected[k], rtol=0, atol=1e-9)
    pose = kinematics.tool_pose(robot, q)
    np.testing.assert_allclose(plant.get(P), pose[:3, 3], atol=1e-12)
    np.testing.assert_allclose(plant.get(RPY), kinematics.rpy_from_rotation(pose[:3, :3]),
                               atol=1e-12)
    np.testing.assert_allclose(plant.get(G), dynamics.gravity(robot, q), atol=1e-12)
    # qdd is direct feedthrough: it follows a new torque before any step
    new_tau = torques[-1] + 1.0
    plant.fmu.setReal(TAU, list(new_tau))
    np.testing.assert_allclose(plant.get(QDD), dynamics.forward_dynamics(robot, q, qd, new_tau),
                               rtol=1e-12, atol=1e-9)


def test_halving_communication_step_changes_nothing_beyond_integrator_tolerance(plant_factory):
    robot = rvm1.load("cad")
    h, n = 1e-4, 300                                  # one RK4 step per 1e-4 s vs two of 5e-5 s
    torques = torque_history(robot, n)
    coarse, fine = plant_factory(name="coarse").start(), plant_factory(name="fine").start()
    for tau in torques:
        coarse.step(tau, h)
        fine.step(tau, h / 2)
        fine.step(tau, h / 2)
    assert fine.t == pytest.approx(coarse.t)
    diff = np.abs(np.concatenate([coarse.get(Q) - fine.get(Q), coarse.get(QD) - fine.get(QD)]))
    assert 0 < np.max(diff) < 1e-9


# --------------------------------------------------------------------------- FMU state, reset


def test_restoring_saved_state_repeats_step_bit_identically(plant_factory):
    robot = rvm1.load("cad")
    torques = torque_history(robot, 40)
    plant = plant_factory().start()
    for tau in torques[:20]:
        plant.step(tau, 1e-3)
    t_saved, tau_saved = plant.t, plant.get(TAU)
    state = plant.fmu.getFMUstate()
    plant.step(torques[20], 1e-3)
    first = plant.get(Q + QD + QDD + P + RPY + G)
    for tau in torques[21:]:                          # move on, change inputs
        plant.step(tau, 1e-3)
    plant.fmu.setFMUstate(state)
    assert np.array_equal(plant.get(TAU), tau_saved)  # held inputs are part of the state
    plant.t = t_saved
    plant.step(torques[20], 1e-3)                     # accepted: the FMU's time was restored
    assert np.array_equal(plant.get(Q + QD + QDD + P + RPY + G), first)

    # the serialized state restores a fresh instance just as well
    other = plant_factory(name="other").start(q0=np.zeros(5))
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(plant.fmu.serializeFMUstate(state)))
    other.t = t_saved
    other.step(torques[20], 1e-3)
    assert np.array_equal(other.get(Q + QD + QDD + P + RPY + G), first)
    plant.fmu.freeFMUstate(state)


def test_reset_instance_reproduces_fresh_run(plant_factory):
    robot = rvm1.load("solid")
    torques = torque_history(robot, 30)

    def run(plant):
        plant.start(q0=Q0, **{"m_payload": 0.2})
        for tau in torques:
            plant.step(tau, 1e-3)
        return plant.get(Q + QD + P)

    used = plant_factory("solid", "used")
    run(used)
    used.step(np.full(5, 3.0), 1e-2)
    used.fmu.reset()
    assert np.array_equal(run(used), run(plant_factory("solid", "fresh")))


# --------------------------------------------------------------------------- faults


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_torque_is_refused_and_state_kept(plant_factory, bad):
    plant = plant_factory().start()
    plant.step(np.zeros(5), 1e-3)
    before = plant.get(Q + QD)
    tau = np.zeros(5)
    tau[2] = bad
    with pytest.raises(FMUError, match="DISCARD"):
        plant.step(tau, 1e-3)
    assert "tau[3]" in plant.log_text() and "non-finite" in plant.log_text()
    assert np.array_equal(plant.get(Q + QD), before)
    plant.step(np.zeros(5), 1e-3)                     # same time point: it did not advance
    assert np.all(np.isfinite(plant.get(Q)))


def test_state_turning_non_finite_is_reported_not_returned(plant_factory):
    plant = plant_factory().start()
    before = plant.get(Q + QD)
    with pytest.raises(FMUError, match="DISCARD"):
        plant.step(np.full(5, 1e300), 1e-2)           # finite input, overflowing state
    assert "non-finite" in plant.log_text()
    assert np.array_equal(plant.get(Q + QD), before)


@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan")])
def test_non_positive_step_size_is_refused(plant_factory, h):
    plant = plant_factory().start()
    before = plant.get(Q + QD)
    with pytest.raises(FMUError, match="DISCARD"):
        plant.step(np.zeros(5), h)
    assert "step size" in plant.log_text()
    assert np.array_equal(plant.get(Q + QD), before)


def test_step_from_wrong_time_is_refused(plant_factory):
    plant = plant_factory().start()
    plant.t = 0.5
    with pytest.raises(FMUError, match="DISCARD"):
        plant.step(np.zeros(5), 1e-3)
    assert "currentCommunicationPoint" in plant.log_text()


@pytest.mark.parametrize("name, value, expected", [
    ("m[5]", -1.0, "m[5]"),
    ("m[2]", 0.0, "m[2]"),
    ("Ixx[3]", 10.0, "Ixx[3]"),                      # violates the triangle inequality
    ("h_max", 0.0, "h_max"),
    ("q0[2]", float("nan"), "q0[2]"),
    ("v_coulomb", -1.0, "v_coulomb"),
])
def test_invalid_parameter_fails_initialization_naming_it(plant_factory, name, value, expected):
    plant = plant_factory()
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    plant.fmu.setReal([BY_NAME[name].vr], [value])
    with pytest.raises(FMICallException):
        plant.fmu.exitInitializationMode()
    assert expected in plant.log_text()


def test_parameters_are_fixed_after_initialization(plant_factory):
    plant = plant_factory().start()
    with pytest.raises(FMICallException):
        plant.fmu.setReal([BY_NAME["m[1]"].vr], [2.0])
    assert "m[1]" in plant.log_text() and "fixed" in plant.log_text()


def test_outputs_cannot_be_set(plant_factory):
    plant = plant_factory().start()
    with pytest.raises(FMICallException):
        plant.fmu.setReal([Q[0]], [1.0])
    assert "q[1] is an output" in plant.log_text()


# --------------------------------------------------------------------------- processes


_SIDE_BY_SIDE = textwrap.dedent("""
    import json, sys, gc
    import numpy as np
    sys.path.insert(0, sys.argv[1])
    from test_fmu_python import Plant, Q, QD, direct_run, torque_history, Q0
    import rvm1
    dirs = json.loads(sys.argv[2])
    result = {}
    for round_ in range(2):                    # instantiate again after everything was freed
        plants = {key: Plant(dirs[params], key)
                  for key, params in (("a", "cad"), ("b", "cad"), ("c", "solid"))}
        seeds = {"a": 1, "b": 2, "c": 3}
        torques = {k: torque_history(rvm1.load("cad"), 50, seeds[k]) for k in plants}
        q0 = {"a": Q0, "b": -Q0, "c": 0.5 * Q0}
        for key, plant in plants.items():
            plant.start(q0=q0[key])
        for n in range(50):                    # interleaved steps
            for key, plant in plants.items():
                plant.step(torques[key][n], 1e-3)
        for key, plant in plants.items():
            params = "solid" if key == "c" else "cad"
            ref = direct_run(rvm1.load(params), q0[key], torques[key], 1e-3)[-1]
            got = np.concatenate([plant.get(Q), plant.get(QD)])
            result[f"{round_}{key}"] = float(np.max(np.abs(got - ref)))
        for plant in plants.values():
            plant.free()
        gc.collect()
    print(json.dumps(result))
""")


@pytest.mark.slow
def test_instances_run_side_by_side_and_free_cleanly(unzipped):
    # a crash at free would kill pytest itself: run the instances in a child process
    dirs = {k: str(v) for k, v in unzipped.items()}
    proc = subprocess.run([sys.executable, "-c", _SIDE_BY_SIDE, str(HERE), json.dumps(dirs)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    errors = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(errors) == 6 and max(errors.values()) < 1e-9, errors


_FAILED_INSTANCES = textwrap.dedent("""
    import sys, gc
    sys.path.insert(0, sys.argv[1])
    from test_fmu_python import Plant, BY_NAME, Q
    for k in range(3):
        plant = Plant(sys.argv[2], f"bad{k}")
        plant.fmu.setupExperiment(startTime=0.0)
        plant.fmu.enterInitializationMode()
        plant.fmu.setReal([BY_NAME["m[1]"].vr], [-1.0])
        try:
            plant.fmu.exitInitializationMode()
        except Exception:
            pass
        plant.fmu.freeInstance()
        gc.collect()
    plant = Plant(sys.argv[2], "good").start()
    plant.step([0.0] * 5, 1e-3)
    plant.free()
    gc.collect()
    print("ok")
""")


@pytest.mark.slow
def test_instances_failed_in_initialization_free_without_crash(unzipped):
    # pythonfmu releases the Python objects of a failed call twice (once at the failure,
    # once at fmi2FreeInstance); without the slave's compensation this child segfaults
    proc = subprocess.run([sys.executable, "-c", _FAILED_INSTANCES,
                           str(HERE), str(unzipped["cad"])],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split()[-1] == "ok"


def test_set_and_step_after_terminate_are_refused(plant_factory):
    plant = plant_factory().start()
    plant.fmu.terminate()
    with pytest.raises(FMUError, match="not allowed after fmi2Terminate"):
        plant.set_real(TAU, np.zeros(5))
    with pytest.raises(FMUError, match="DISCARD"):
        plant.do_step(0.0, 1e-3)
    assert "exitInitializationMode" in plant.log_text()


_STANDALONE = textwrap.dedent("""
    import importlib.util, json, sys
    sys.path.append(sys.argv[1])              # numpy, fmpy; no .pth: rvm1 is not installed
    assert importlib.util.find_spec("rvm1") is None, "rvm1 importable before the FMU runs"
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    unzip = sys.argv[2]
    md = read_model_description(unzip)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="RVM1Plant",
                    instanceName="standalone")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(20):
        fmu.doStep(k * 1e-3, 1e-3)
    import rvm1
    print(json.dumps({"rvm1": rvm1.__file__, "q": fmu.getReal(list(range(5, 10)))}))
    fmu.terminate()
    fmu.freeInstance()
""")


def test_fmu_uses_its_packed_model_package_from_any_folder(unzipped, tmp_path):
    # from q0 = 0 (not the home pose of the default start values): the arm falls
    q0_vrs = [BY_NAME[f"q0[{i}]"].vr for i in range(1, 6)]
    script = _STANDALONE.replace("fmu.exitInitializationMode()",
                                 f"fmu.setReal({q0_vrs}, [0.0] * 5)\n"
                                 "fmu.exitInitializationMode()")
    assert script != _STANDALONE
    proc = subprocess.run([sys.executable, "-S", "-c", script,
                           sysconfig.get_paths()["purelib"], str(unzipped["cad"])],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["rvm1"].startswith(str(unzipped["cad"]))
    expected = direct_run(rvm1.load("cad"), np.zeros(5), np.zeros((20, 5)), 1e-3)[-1][:5]
    np.testing.assert_allclose(out["q"], expected, rtol=0, atol=1e-12)
