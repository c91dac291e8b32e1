"""rvm1 export: component FMUs, the closed-loop FMU and the SSP reproduce `rvm1 run`.

The oracle everywhere is the runner (rvm1.scenarios.loop.run) and the Python model
(rvm1.dynamics, rvm1.controllers.Sampled), never the exported code's own output.
"""

from __future__ import annotations

import json
import subprocess
import zipfile
from pathlib import Path

import control as ct
import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from rvm1 import dynamics
from rvm1.component_build import build_component_fmu
from rvm1.controllers import Sampled, make_controller
from rvm1.controllers.signals import INPUTS, SIGNALS, TAU
from rvm1.parameters import load
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.durable import LOCK
from rvm1.scenarios.exports.export import export_run
from rvm1.scenarios.exports.components import (ExportError, controller_component, controller_law,
                                              model_component, reference_component)
from rvm1.scenarios.host import FMUError, FMUHost
from rvm1.scenarios.loop import _prepare, run
from rvm1.scenarios.exports.ssp import simulate_ssp, validate_ssp

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
CROSS = ROOT / "scenarios" / "cross.toml"
Q = [f"q[{i}]" for i in range(1, 6)]
STEP = 1e-4


def _spec(path, name, **changes):
    spec = next(r for r in load_scenario(path).runs if r.name == name)
    return spec.replace(**changes)


def _q(result):
    return np.stack([result.signals[n] for n in Q], axis=1)


@pytest.fixture(scope="module")
def short_export(tmp_path_factory):
    """The paper's cad run over 20 ms, exported (fast enough for the quick tier)."""
    spec = _spec(PAPER, "cad", duration=0.02)
    return spec, export_run(spec, tmp_path_factory.mktemp("short"))


def test_user_nlsys_is_refused_naming_it_and_saying_what_can_be_exported():
    names = list(SIGNALS["q_ref"] + SIGNALS["q"])
    system = ct.nlsys(None, lambda t, x, u, p: np.tanh(u[:5] - u[5:]), inputs=names, outputs=TAU,
                      name="my_saturating_law")
    with pytest.raises(ExportError) as exc:
        controller_law(Sampled(system, STEP))
    assert "my_saturating_law" in str(exc.value)
    assert "python-control ss" in str(exc.value) and "computed_torque" in str(exc.value)


def test_pd_gravity_as_lti_gives_the_python_law_torque():
    robot = load("cad")
    system = make_controller("pd_gravity", robot, {"Kp": [18, 56, 20, 40, 6], "Kd": [2, 8, 5, 2, 1]},
                             gravity_input=True)
    sampled = Sampled(system, STEP)
    law = controller_law(sampled)
    A, B, C, D, in_index, out_index = law.lti
    assert law.kind == 0 and A.shape == (0, 0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        u = rng.normal(size=len(INPUTS))
        assert np.allclose((D @ u[in_index])[out_index], sampled.output(0.0, u), rtol=0, atol=1e-12)


def test_controller_fmu_of_a_continuous_ss_follows_the_zoh_discretisation(tmp_path):
    # a PD law with a first-order filtered derivative: 5 states, inputs e-like signals
    labels = SIGNALS["q_ref"] + SIGNALS["q"]
    a, kp, kd = 200.0, np.array([18, 56, 20, 40, 6.0]), np.array([2, 8, 5, 2, 1.0])
    A = -a * np.eye(5)
    B = np.hstack([a * np.eye(5), -a * np.eye(5)])
    C = -np.diag(kd) * a
    D = np.hstack([np.diag(kp + kd * a), -np.diag(kp + kd * a)])
    system = ct.ss(A, B, C, D, inputs=labels, outputs=TAU, name="filtered_pd")
    sampled = Sampled(system, STEP)
    law = controller_law(sampled)
    fmu = build_component_fmu(controller_component("RVM1Controller_test", law, STEP, 0.01, "cad"),
                              tmp_path, 2)
    assert validate_fmu(str(fmu)) == []
    rng = np.random.default_rng(2)
    with FMUHost(fmu, "ctrl") as host:
        assert {"A[1,1]", "D[5,10]", "q_ref[1]", "tau[5]"} <= set(host.vr)
        host.initialize({}, 0.0)
        for k in range(40):
            u = np.zeros(len(INPUTS))
            u[:5], u[10:15] = rng.normal(size=5), rng.normal(size=5)
            host.set_real(labels, u[[INPUTS.index(s) for s in labels]])
            expected = sampled.output(k * STEP, u)
            assert np.allclose(host.get_real(TAU), expected, rtol=1e-12, atol=1e-12)
            sampled.update(k * STEP, u)
            host.do_step(k * STEP, STEP)
    with FMUHost(fmu, "bad") as host:      # a non-finite matrix entry is refused, named
        host.set_real(["C[2,3]"], [float("nan")])
        host.enter_initialization(0.0)
        with pytest.raises(FMUError, match=r"C\[2,3\] = nan: must be finite"):
            host.exit_initialization()


def test_model_fmu_gives_gravity_and_inverse_dynamics_of_its_set(tmp_path):
    robot = load("solid")
    fmu = build_component_fmu(model_component("RVM1Model_test", robot, STEP, 0.01), tmp_path, 3)
    assert validate_fmu(str(fmu)) == []
    rng = np.random.default_rng(3)
    with FMUHost(fmu, "model") as host:
        host.initialize({}, 0.0)
        for _ in range(5):
            q, qd, qdd = rng.uniform(-1, 1, 5), rng.uniform(-2, 2, 5), rng.uniform(-5, 5, 5)
            host.set_real(SIGNALS["q"] + SIGNALS["qd"] + [f"qdd[{i}]" for i in range(1, 6)],
                          np.concatenate([q, qd, qdd]))
            assert np.allclose(host.get_real(SIGNALS["G"]), dynamics.gravity(robot, q), atol=1e-10)
            assert np.allclose(host.get_real(TAU), dynamics.inverse_dynamics(robot, q, qd, qdd),
                               atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["quintic", "cartesian", "step"])
def test_reference_fmu_holds_the_runners_samples_bit_for_bit(tmp_path, kind):
    spec = _spec(PAPER, "solid", duration=0.05, move_time=0.04, reference=kind, start=0.005)
    *_, t, ref, _ = _prepare(spec)
    fmu = build_component_fmu(reference_component("RVM1Reference_test", ref, STEP, spec.duration, "solid"),
                              tmp_path, 2)
    names = SIGNALS["q_ref"] + SIGNALS["qd_ref"] + SIGNALS["qdd_ref"]
    expected = np.hstack([ref.q, ref.qd, ref.qdd])
    with FMUHost(fmu, "ref") as host:
        host.initialize({}, 0.0)
        for k in range(len(t)):
            assert np.array_equal(host.get_real(names), expected[k])
            if k < len(t) - 1:
                host.do_step(k * STEP, STEP)
        with pytest.raises(FMUError, match="whole multiple"):
            host.do_step((len(t) - 1) * STEP, 1.5 * STEP)


@pytest.mark.slow
def test_short_export_validates_and_its_fmus_pass_fmpy_validation(short_export):
    spec, files = short_export
    for fmu in [*files["closed_loop"].values(), *files["components"].values()]:
        assert validate_fmu(str(fmu)) == [], fmu.name
    assert validate_ssp(files["ssp"]) == []
    from fmpy.ssp.ssd import read_ssd
    system = read_ssd(str(files["ssp"]), validate=True).system    # fmpy's own SSD reader accepts it
    assert {c.name for c in system.elements} == {"reference", "controller", "plant"}
    with zipfile.ZipFile(files["ssp"]) as z:
        names = set(z.namelist())
    assert {"SystemStructure.ssd", "resources/plant.ssv", "resources/RVM1Plant_cad.fmu",
            "resources/RVM1Reference_cad.fmu", "resources/RVM1Controller_cad.fmu"} <= names
    # the run's own plant: its defaults are the run's start pose, for tools that bind nothing
    from fmpy import read_model_description
    md = read_model_description(str(files["components"]["plant"]))
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    assert start["q0[2]"] == pytest.approx(_prepare(spec)[-1][1], abs=1e-15)


def test_an_invalid_ssd_is_reported(short_export, tmp_path):
    _, files = short_export
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(files["ssp"]) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "SystemStructure.ssd":
                data = data.replace(b'kind="input"', b'kind="sideways"', 1)
            dst.writestr(item, data)
    problems = validate_ssp(broken)
    assert problems and "sideways" in " ".join(problems)


def _closed_loop_q(fmu, spec):
    res = simulate_fmu(str(fmu), step_size=spec.step, stop_time=spec.duration,
                       output_interval=spec.step, output=Q)
    return res["time"], np.stack([res[n] for n in Q], axis=1)


def test_short_closed_loop_and_ssp_reproduce_the_run(short_export):
    spec, files = short_export
    expected = _q(run(spec))
    for fmu in files["closed_loop"].values():
        t, q = _closed_loop_q(fmu, spec)
        assert np.allclose(t, spec.step * np.arange(len(expected)), rtol=0, atol=1e-12)
        assert np.abs(q - expected).max() <= 1e-9
    out = simulate_ssp(files["ssp"], spec.step, record=[f"plant.{n}" for n in Q])
    assert np.abs(np.stack([out[f"plant.{n}"] for n in Q], 1) - expected).max() <= 1e-9


def test_closed_loop_step_must_cover_whole_samples_and_failure_does_not_abort(short_export):
    _, files = short_export
    with FMUHost(files["closed_loop"][3], "loop") as host:
        host.initialize({}, 0.0)
        with pytest.raises(FMUError, match="whole multiple"):
            host.do_step(0.0, 0.5 * STEP)
        q_before = host.get_real(Q)
        host.do_step(0.0, 10 * STEP)    # ten samples in one call
        assert not np.array_equal(host.get_real(Q), q_before)


def test_closed_loop_qdd_and_g_are_the_arms_forward_dynamics_and_gravity(short_export):
    """The closed loop's qdd (computed only when read, RVM1_LAZY) and G (read from the
    kinematics the arm keeps of its state) against the Python model at the FMU's own q, qd
    and tau, at the start and after samples."""
    spec, files = short_export
    robot = load(spec.plant_params)
    qd_names, g_names = SIGNALS["qd"], SIGNALS["G"]
    qdd_names = [f"qdd[{i}]" for i in range(1, 6)]
    for fmu in files["closed_loop"].values():
        with FMUHost(fmu, "loop") as host:
            host.initialize({}, 0.0)
            for k in range(3):
                q, qd, tau = host.get_real(Q), host.get_real(qd_names), host.get_real(TAU)
                qdd, G = host.get_real(qdd_names), host.get_real(g_names)
                assert np.allclose(qdd, dynamics.forward_dynamics(robot, q, qd, tau), rtol=1e-9, atol=1e-9)
                assert np.allclose(G, dynamics.gravity(robot, q), rtol=1e-12, atol=1e-12)
                host.do_step(k * 5 * STEP, 5 * STEP)
            assert np.any(host.get_real(qd_names) != 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("path, name", [(PAPER, "cad"), (PAPER, "solid"),
                                        (CROSS, "pd plant=cad model=solid"),
                                        (CROSS, "ct plant=solid model=cad")])
def test_exported_run_reproduces_rvm1_run_at_every_communication_point(tmp_path, path, name):
    """The closed-loop FMUs over the whole run in fmpy; the SSP's components under
    :func:`simulate_ssp` (a master in Python, 3 components: 10 of this test's 17 s over the
    whole run) over its first 0.3 s, where each law already drives every joint."""
    spec = _spec(path, name)
    files = export_run(spec, tmp_path)
    expected = _q(run(spec))
    for fmu in [*files["closed_loop"].values(), *files["components"].values()]:
        assert validate_fmu(str(fmu)) == [], fmu.name
    assert validate_ssp(files["ssp"]) == []
    for version, fmu in files["closed_loop"].items():
        _, q = _closed_loop_q(fmu, spec)
        assert q.shape == expected.shape
        assert np.abs(q - expected).max() <= 1e-9, f"closed loop FMI {version}"
    k = round(0.3 / spec.step)
    out = simulate_ssp(files["ssp"], spec.step, k * spec.step, record=[f"plant.{n}" for n in Q])
    ssp_q = np.stack([out[f"plant.{n}"] for n in Q], 1)
    assert ssp_q.shape == expected[:k + 1].shape
    assert np.abs(ssp_q - expected[:k + 1]).max() <= 1e-9
    if "model=solid" in name and name.startswith("pd"):
        assert "model" in files["components"]      # G of the controller's own set, natively


@pytest.mark.slow
@pytest.mark.parametrize("model", [None, "solid"])
def test_lqr_is_exported_as_the_lti_controller_and_reproduces_the_run(tmp_path, model):
    spec = _spec(PAPER, "cad", controller="lqr", controller_params={}, controller_model=model,
                 duration=0.3)
    files = export_run(spec, tmp_path, fmi_versions=(2,))
    expected = _q(run(spec))
    _, q = _closed_loop_q(files["closed_loop"][2], spec)
    assert np.abs(q - expected).max() <= 1e-9
    out = simulate_ssp(files["ssp"], spec.step, record=[f"plant.{n}" for n in Q])
    assert np.abs(np.stack([out[f"plant.{n}"] for n in Q], 1) - expected).max() <= 1e-9
    assert ("model" in files["components"]) == (model is not None)


@pytest.mark.slow
def test_cli_export_writes_a_manifest_and_every_run(tmp_path):
    scenario = tmp_path / "tiny.toml"
    scenario.write_text((PAPER.read_text() + "\n").replace("duration = 1.5", "duration = 0.01"))
    out = tmp_path / "out"
    proc = subprocess.run([str(ROOT / ".venv" / "bin" / "rvm1"), "export", str(scenario), "--out",
                           str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["runs"]) == {"cad", "solid"}
    for entry in manifest["runs"].values():
        assert (out / entry["ssp"]).is_file() and (out / entry["closed_loop"]["fmi2"]).is_file()


@pytest.mark.slow
def test_plain_c_host_runs_the_closed_loop_fmu_like_rvm1_run(short_export, tmp_path):
    from fmpy import extract
    from fmpy.model_description import read_model_description
    import fmpy
    spec, files = short_export
    host = tmp_path / "fmi2_host"
    subprocess.run(["cc", "-std=c99", "-O2", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    str(ROOT / "tests" / "c_host" / "fmi2_host.c"), "-o", str(host), "-ldl", "-lm"],
                   check=True)
    fmu = files["closed_loop"][2]
    folder = Path(extract(str(fmu), str(tmp_path / "unzipped")))
    md = read_model_description(str(fmu))
    binary = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    proc = subprocess.run([str(host), str(binary), md.guid, "loop", repr(spec.duration), repr(spec.step)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    values = dict(line.split() for line in proc.stdout.splitlines())
    q_host = np.array([float(v) for k, v in [l.split() for l in proc.stdout.splitlines()] if k == "q"])
    assert float(values["t"]) == pytest.approx(spec.duration)
    assert np.abs(q_host - _q(run(spec))[-1]).max() <= 1e-9


@pytest.mark.slow
def test_a_run_that_cannot_be_exported_is_recorded_and_the_others_are_written(tmp_path, monkeypatch):
    (tmp_path / "userlaw.py").write_text(
        "import control as ct, numpy as np\n"
        "def factory(model, name='my_tanh_law'):\n"
        "    names = [f'q_ref[{i}]' for i in range(1, 6)] + [f'q[{i}]' for i in range(1, 6)]\n"
        "    return ct.nlsys(None, lambda t, x, u, p: np.tanh(u[:5] - u[5:]), inputs=names,\n"
        "                    outputs=[f'tau[{i}]' for i in range(1, 6)], name=name)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    scenario = tmp_path / "mixed.toml"
    scenario.write_text('duration = 0.005\nstep = 1e-4\n[[run]]\nname = "pd"\ncontroller = "pd_gravity"\n'
                        '[[run]]\nname = "user"\ncontroller = "userlaw:factory"\ncheck_step = false\n')
    from rvm1.scenarios.exports.export import export_scenario
    done = export_scenario(scenario, tmp_path / "out", fmi_versions=(2,))
    assert "error" not in done["pd"] and done["pd"]["ssp"].is_file()
    assert "my_tanh_law" in done["user"]["error"] and "python-control ss" in done["user"]["error"]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["runs"]["user"] == {"error": done["user"]["error"]}


def test_a_step_rvm1_run_refuses_is_not_exported(tmp_path):
    from rvm1.scenarios.spec import SampledLoopError
    spec = _spec(PAPER, "cad", duration=0.01, step=5e-3)
    with pytest.raises(SampledLoopError, match="too long"):
        export_run(spec, tmp_path)
    assert not list(tmp_path.rglob("*.fmu"))


@pytest.mark.slow
def test_exported_fmu_sources_built_without_visibility_flags_export_only_fmi_functions(
        short_export, tmp_path):
    """A tool that compiles an FMU's sources/ its own way (no -fvisibility=hidden) still
    gets a binary whose only exported functions are the FMI API's (and the plant's
    ``rvm1_test_*`` entry points, as in the built binaries)."""
    import shutil
    import subprocess
    if shutil.which("cc") is None or shutil.which("nm") is None:
        pytest.skip("needs a C compiler and nm (binutils)")
    from rvm1.native_build import fmi_header_dir
    _, files = short_export
    for fmu in [*files["closed_loop"].values(), *files["components"].values()]:
        folder = tmp_path / fmu.stem
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
        sources = folder / "sources"
        binary = tmp_path / f"{fmu.stem}.so"
        subprocess.run(["cc", "-std=c99", "-O1", "-shared", "-fPIC", f"-I{sources}",
                        f"-I{fmi_header_dir()}", *map(str, sorted(sources.glob("*.c"))),
                        "-o", str(binary), "-lm"], check=True, capture_output=True, text=True)
        out = subprocess.run(["nm", "-D", "--defined-only", str(binary)], check=True,
                             capture_output=True, text=True).stdout
        names = [line.split()[-1] for line in out.splitlines() if line.strip()]
        others = [n for n in names if not n.startswith(("fmi2", "fmi3", "rvm1_test_"))]
        assert names and not others, (fmu.name, others)


def _tiny(tmp_path, names, file="tiny.toml"):
    runs = "".join(f'[[run]]\nname = {json.dumps(n)}\n' for n in names)
    scenario = tmp_path / file
    scenario.write_text('duration = 0.003\nstep = 1e-4\ncontroller = "pd_gravity"\n' + runs,
                        encoding="utf-8")
    return scenario


@pytest.mark.slow
def test_run_names_map_to_distinct_visible_files_and_a_collision_is_refused(tmp_path):
    from rvm1.scenarios.exports.export import STEM_MAX, export_scenario
    long, greek = "x" * 300, "Ωμέγα"
    out = tmp_path / "out"
    done = export_scenario(_tiny(tmp_path, ["a b", "a_b", greek, long, "Ωμέγα!"]), out,
                           fmi_versions=(2,))
    assert "error" not in done["a b"] and done["a b"]["ssp"] == out / "a_b" / "a_b.ssp"
    assert "'a b'" in done["a_b"]["error"] and "rename" in done["a_b"]["error"]
    folders = {}
    for name in (greek, long, "Ωμέγα!"):      # later runs are exported too, each its own
        assert "error" not in done[name], done[name]
        folder = done[name]["ssp"].parent
        assert folder.parent == out and not folder.name.startswith(".")
        assert folder.name.isascii() and len(folder.name) <= STEM_MAX
        assert validate_fmu(str(done[name]["closed_loop"][2])) == []
        folders[name] = folder
    assert len(set(folders.values())) == 3 and folders[long].name.startswith("x" * 40)
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    assert set(manifest["runs"]) == {"a b", "a_b", greek, long, "Ωμέγα!"}
    assert manifest["runs"]["a_b"] == {"error": done["a_b"]["error"]}
    # the first run's files are its own, not overwritten by the refused one's
    assert (out / "a_b" / ".rvm1-export").read_text(encoding="utf-8") == "a b\n"


@pytest.mark.slow
def test_reexport_replaces_only_its_own_folders_and_drops_runs_no_longer_exported(tmp_path):
    from rvm1.scenarios.exports.export import export_scenario
    out = tmp_path / "out"
    export_scenario(_tiny(tmp_path, ["keep", "gone", "broken"]), out, fmi_versions=(2,))
    # the exporter's own lock file (one exporter per folder) besides the runs and manifest
    assert {p.name for p in out.iterdir()} == {"keep", "gone", "broken", "manifest.json", LOCK}
    (out / "notes").mkdir()
    (out / "notes" / "mine.txt").write_text("not the exporter's")
    (out / ".keep.abc.rvm1-export-building").mkdir()      # as a killed export leaves it
    (out / ".keep.abc.rvm1-export-building" / "cad.ssp.part").write_text("torn")
    second = _tiny(tmp_path, ["keep", "broken"], "second.toml")
    second.write_text(second.read_text().replace('name = "broken"\n',
                                                 'name = "broken"\nstep = 5e-3\nduration = 0.01\n'))
    done = export_scenario(second, out, fmi_versions=(2,))
    assert "error" not in done["keep"] and "too long" in done["broken"]["error"]
    assert {p.name for p in out.iterdir()} == {"keep", "notes", "manifest.json", LOCK}
    assert (out / "notes" / "mine.txt").read_text() == "not the exporter's"
    assert not [p for p in out.rglob("*") if p.name.endswith((".part", ".tmp"))]
    (out / "keep" / ".rvm1-export").unlink()        # no longer recognisably an export: kept
    (out / "manifest.json").unlink()
    done = export_scenario(second, out, fmi_versions=(2,))
    assert "not an earlier export" in done["keep"]["error"] and (out / "keep" / "keep.ssp").is_file()


@pytest.mark.slow
def test_a_killed_export_leaves_no_part_file_and_the_next_export_cleans_up(tmp_path):
    import os
    import signal
    out = tmp_path / "out"
    scenario = _tiny(tmp_path, ["first", "second"])
    proc = subprocess.Popen([str(ROOT / ".venv" / "bin" / "rvm1"), "export", str(scenario), "--out",
                             str(out)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith("first:")     # the first run is in place
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert not [p for p in out.rglob("*") if p.name.endswith((".ssp.part", ".fmu.part"))
                and ".rvm1-export-building" not in str(p)]
    assert (out / "first" / "first.ssp").is_file() and validate_ssp(out / "first" / "first.ssp") == []
    assert not (out / "second").exists() or (out / "second" / ".rvm1-export").is_file()
    from rvm1.scenarios.exports.export import export_scenario
    export_scenario(scenario, out, fmi_versions=(2,))
    assert not [p for p in out.rglob("*") if p.name.endswith((".part", ".tmp"))
                or p.name.endswith(".rvm1-export-building")]
