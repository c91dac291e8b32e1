"""The exported artifacts in other people's masters: libcosim, ecos, fmpy (docs/export.md).

Every tool runs in a subprocess (tests/third_party_masters.py): a crash there fails one
test, it does not take pytest down. Each result is compared at every communication point
with ``rvm1 run`` of the same spec:

* the closed-loop FMUs have no inputs, so any master reproduces the run (1e-9 rad);
* the SSPs go through a Jacobi master in all three tools: every torque reaches the plant
  one step late. The bound is :data:`JACOBI_BOUND` (docs/export.md states the measured
  figures); and the same SSP under :func:`rvm1.scenarios.exports.ssp.simulate_ssp` with
  ``master="jacobi"`` must give each tool's numbers to 1e-12, which shows that the delay is
  the whole difference (nothing else, e.g. a parameter the tool did not apply).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.loop import run
from rvm1.scenarios.exports.ssp import simulate_ssp, validate_ssp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from third_party_masters import ToolLimit, run_in  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
Q = [f"q[{i}]" for i in range(1, 6)]
#: Largest |q - q_rvm1 run| [rad] allowed for an exported SSP under a Jacobi master: the
#: one-step torque delay of the paper's runs (measured 1.69e-4 cad, 8.0e-5 solid; docs/export.md).
JACOBI_BOUND = 2e-4
EXACT = 1e-9
#: Each tool's master as rvm1's own Jacobi master reproduces it.
AS_MASTER = {"libcosim": {"master": "jacobi"}, "ecos": {"master": "jacobi"},
             "fmpy": {"master": "jacobi", "zero_start": True}}

needs = {"libcosim": "libcosimpy", "ecos": "ecospy", "fmpy": "fmpy"}
# every test here exports a scenario and starts other people's masters in subprocesses
pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in needs.values()),
    reason="needs libcosimpy, ecospy (+tbb) and fmpy (pip install -e '.[test]')")]


def _run_q(spec):
    result = run(spec)
    return np.stack([result.signals[n] for n in Q], axis=1)


def _at_points(time, step, expected):
    """Indices k of the tool's times t = k h (checked to be on the grid)."""
    k = np.rint(np.asarray(time) / step).astype(int)
    assert np.abs(time - k * step).max() <= 1e-9 * step * len(expected)
    assert k.min() >= 0 and k.max() == len(expected) - 1, "the tool stopped early or ran too far"
    return k


def _export(tmp, scenario_text=None):
    scenario = PAPER
    if scenario_text is not None:
        scenario = tmp / "scenario.toml"
        scenario.write_text(scenario_text)
    out = tmp / "exp"
    proc = subprocess.run([str(ROOT / ".venv" / "bin" / "rvm1"), "export", str(scenario), "--out",
                           str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return {spec.name: spec for spec in load_scenario(scenario).runs}, out


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """The paper's runs over 30 ms, exported by the CLI as a user would."""
    text = PAPER.read_text().replace("duration = 1.5", "duration = 0.03")
    assert "duration = 0.03" in text
    return _export(tmp_path_factory.mktemp("short"), text)


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """``rvm1 export scenarios/paper.toml``, the whole study."""
    return _export(tmp_path_factory.mktemp("paper"))


def _check_ssp_in(tool, spec, ssp, expected):
    time, q = run_in(tool, ssp, spec.step, spec.duration, [f"plant.{n}" for n in Q])
    k = _at_points(time, spec.step, expected)
    diff = np.abs(q - expected[k]).max()
    ours = simulate_ssp(ssp, spec.step, record=[f"plant.{n}" for n in Q], **AS_MASTER[tool])
    q_ours = np.stack([ours[f"plant.{n}"] for n in Q], axis=1)
    assert np.abs(q - q_ours[k]).max() <= 1e-12, f"{tool} is not the Jacobi master described"
    return diff


@pytest.mark.parametrize("tool", ["libcosim", "ecos", "fmpy"])
def test_short_ssp_runs_as_exported_within_the_one_step_delay(short, tool):
    specs, out = short
    for name, spec in specs.items():
        ssp = out / name / f"{name}.ssp"
        expected = _run_q(spec)
        diff = _check_ssp_in(tool, spec, ssp, expected)
        assert 0 < diff <= JACOBI_BOUND, (name, diff)


@pytest.mark.parametrize("tool", ["libcosim", "ecos", "fmpy"])
def test_paper_ssps_run_as_exported_within_the_documented_figure(paper, tool):
    specs, out = paper
    for name, spec in specs.items():
        ssp = out / name / f"{name}.ssp"
        assert validate_ssp(ssp) == []
        expected = _run_q(spec)
        diff = _check_ssp_in(tool, spec, ssp, expected)
        assert diff <= JACOBI_BOUND, (tool, name, diff)
        loop = out / name / f"{name}_loop.ssp"
        time, q = run_in(tool, loop, spec.step, spec.duration, [f"loop.{n}" for n in Q])
        assert np.abs(q - expected[_at_points(time, spec.step, expected)]).max() <= EXACT


@pytest.mark.parametrize("tool, version", [("libcosim", 2), ("ecos", 2), ("ecos", 3)])
def test_paper_closed_loop_fmus_reproduce_rvm1_run_in_other_masters(paper, tool, version):
    specs, out = paper
    for name, spec in specs.items():
        fmu = out / name / f"RVM1Loop_{name}_fmi{version}.fmu"
        expected = _run_q(spec)
        time, q = run_in(tool, fmu, spec.step, spec.duration, [f"loop.{n}" for n in Q])
        k = _at_points(time, spec.step, expected)
        assert np.abs(q - expected[k]).max() <= EXACT, (tool, version, name)


def test_libcosim_fmi3_limit_is_stated_and_libcosim_itself_crashes_on_it(short):
    """libcosim 0.0.6 (libcosimpy) does not load FMI 3.0: the runner says so before asking it;
    asked anyway, ``add_local_slave`` kills the process (SIGSEGV here), so only a subprocess may try."""
    specs, out = short
    fmu = out / "cad" / "RVM1Loop_cad_fmi3.fmu"
    with pytest.raises(ToolLimit, match="FMI 2.0 FMUs only"):
        run_in("libcosim", fmu, 1e-4, 1e-3, ["loop.q[1]"])
    code = ("from libcosimpy.CosimExecution import CosimExecution\n"
            "from libcosimpy.CosimSlave import CosimLocalSlave\n"
            "ex = CosimExecution.from_step_size(100000)\n"
            f"ex.add_local_slave(CosimLocalSlave({str(fmu)!r}, 'loop'))\n"
            "print('loaded')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    # if this starts to pass, libcosim reads FMI 3.0: update docs/export.md and the runner
    assert proc.returncode != 0 and "loaded" not in proc.stdout, proc.returncode


def test_libcosim_applies_the_component_binding_by_itself(short, tmp_path):
    """The SSP's .ssv, not the plant FMU's defaults, sets the plant: with the generic plant
    FMU (home pose, q2 = 90 deg, where the run starts at 68.8 deg) libcosim still follows the run."""
    from rvm1.scenarios.plants import fmu_path
    specs, out = short
    spec = specs["cad"]
    ssp = out / "cad" / "cad.ssp"
    generic = tmp_path / "generic.ssp"
    plant = fmu_path("native")
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(generic, "w") as dst:
        for member in src.namelist():
            if member == "resources/RVM1Plant_cad.fmu":
                dst.write(plant, f"resources/{plant.name}")
                continue
            data = src.read(member)
            if member == "SystemStructure.ssd":
                data = data.replace(b"resources/RVM1Plant_cad.fmu", f"resources/{plant.name}".encode())
            dst.writestr(member, data)
    assert validate_ssp(generic) == []
    expected = _run_q(spec)
    diff = _check_ssp_in("libcosim", spec, generic, expected)
    assert diff <= JACOBI_BOUND


def test_plant_fmus_fall_like_the_python_model_in_libcosim_and_ecos(tmp_path):
    """The native plant FMU alone (FMI 2.0 in libcosim, 2.0 and 3.0 in ecos), built as the
    exporter builds it (defaults: the paper cad run's start pose, at rest), tau = 0: the
    arm falls; compared at every communication point with rvm1's Python model."""
    from rvm1.fmu_interface import DEFAULT_H_MAX
    from rvm1.integrate import advance
    from rvm1.native_build import build_native_fmu
    from rvm1.parameters import load
    spec = next(r for r in load_scenario(PAPER).runs if r.name == "cad")
    robot = load("cad")
    q0 = np.array([0.3, 1.2014086842354335, -1.25, 0.6, 0.2])    # off balance: it moves
    settings = {"q0": q0, "qd0": np.zeros(5), "h_max": DEFAULT_H_MAX}
    step, stop = spec.step, 0.05
    q, qd, expected = q0, np.zeros(5), [q0]
    for _ in range(int(round(stop / step))):
        q, qd = advance(robot, q, qd, np.zeros(5), step, DEFAULT_H_MAX)
        expected.append(q)
    expected = np.array(expected)
    assert np.abs(expected[-1] - q0).max() > 1e-3
    for tool, version in [("libcosim", 2), ("ecos", 2), ("ecos", 3)]:
        fmu = build_native_fmu(robot, tmp_path / f"fmi{version}", version, "RVM1Plant_fall", settings)
        time, q = run_in(tool, fmu, step, stop, [f"loop.{n}" for n in Q])
        k = _at_points(time, step, expected)
        assert np.abs(q - expected[k]).max() <= 1e-10, (tool, version)


@pytest.mark.parametrize("tool", ["libcosim", "ecos", "fmpy"])
def test_loop_ssp_is_exact_in_a_jacobi_master(short, tool):
    """``<run>_loop.ssp`` (the closed-loop FMU as the one component) reproduces rvm1 run."""
    specs, out = short
    for name, spec in specs.items():
        ssp = out / name / f"{name}_loop.ssp"
        assert validate_ssp(ssp) == []
        expected = _run_q(spec)
        time, q = run_in(tool, ssp, spec.step, spec.duration, [f"loop.{n}" for n in Q])
        k = _at_points(time, spec.step, expected)
        assert np.abs(q - expected[k]).max() <= EXACT, (tool, name)
