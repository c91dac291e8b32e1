"""``rvm1 sweep --resume`` keeps earlier runs only when they were computed from the same inputs.

Issue 26: after the sweep file or its scenario was edited (duration, gains), ``--resume``
exited 0 and kept the runs of the old file beside runs of the new one. Every run's inputs
are digested (:mod:`rvm1.scenarios.sweeps.inputs`) and checked on resume.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rvm1.scenarios.sweeps.inputs import RECORD
from rvm1.scenarios.sweeps.table import TABLE_NAME

ROOT = Path(__file__).resolve().parents[1]
CAD = ROOT / "fmu_src" / "rvm1" / "data" / "cad.toml"
CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"

SCENARIO = """fmu = "native"
duration = 0.05
step = 2e-4
q0_deg = [0, 60, -70, 10, 0]
controller = "pd_gravity"
plant_params = "plant.toml"
[controller_params]
Kp = [18, 56, 20, 40, 6]
Kd = [2, 8, 5, 2, 1]
[[run]]
name = "a"
"""


def rvm1(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=600)


@pytest.fixture
def sweep(tmp_path):
    """A finished 3-run sweep of a scenario with its own parameter file; its paths."""
    (tmp_path / "plant.toml").write_text(CAD.read_text(encoding="utf-8"), encoding="utf-8")
    (tmp_path / "s.toml").write_text(SCENARIO)
    (tmp_path / "sw.toml").write_text('[sweep]\nscenario = "s.toml"\n'
                                      '[grid]\nkp_scale = [0.5, 1.0, 2.0]\n')
    out = tmp_path / "out"
    # in this process (the resumes run as fresh processes: the digests must not depend on it)
    from rvm1.cli import main
    assert main(["sweep", str(tmp_path / "sw.toml"), "--out", str(out), "--workers", "0",
                 "--quiet"]) == 0
    return tmp_path, out


def _resume(folder, out):
    return rvm1("sweep", folder / "sw.toml", "--out", out, "--workers", "0", "--quiet", "--resume")


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert old in text
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


@pytest.mark.slow
@pytest.mark.parametrize("file, old, new, named", [
    ("s.toml", "duration = 0.05", "duration = 0.04", "scenario file"),
    ("s.toml", "Kd = [2, 8, 5, 2, 1]", "Kd = [2, 8, 5, 2, 0.5]", "scenario file"),
    ("sw.toml", "[sweep]\n", "[sweep]\nduration = 0.04\n", "sweep file"),
    ("plant.toml", "mass = { value = 4.961,", "mass = { value = 5.0,", "parameter file"),
], ids=["scenario-duration", "scenario-gains", "sweep-duration", "parameter-file"])
def test_resume_after_an_edit_that_changes_results_is_refused(sweep, file, old, new, named):
    folder, out = sweep
    before = (out / TABLE_NAME).read_bytes()
    _edit(folder / file, old, new)
    proc = _resume(folder, out)
    assert proc.returncode == 2, proc.stdout + proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "computed from other inputs" in proc.stderr and "another --out" in proc.stderr
    assert f"changed: {named + ' ' if named != 'parameter file' else ''}{folder / file}" \
        in proc.stderr
    assert (out / TABLE_NAME).read_bytes() == before          # nothing added, nothing mixed


@pytest.mark.slow
def test_resume_after_an_edit_that_changes_no_run_keeps_every_run(sweep):
    folder, out = sweep
    _edit(folder / "sw.toml", "[grid]", "# a comment changes no run\n[grid]")
    _edit(folder / "s.toml", "[[run]]", "# nor does this one\n[[run]]")
    proc = _resume(folder, out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "3 runs (0 run now" in proc.stdout


@pytest.mark.slow
def test_resume_without_a_record_of_the_inputs_is_refused(sweep):
    folder, out = sweep
    (out / RECORD).unlink()
    proc = _resume(folder, out)
    assert proc.returncode == 2 and RECORD in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_resume_removes_what_a_killed_sweep_left_half_written(sweep):
    folder, out = sweep
    left = [out / "results.csv.part", out / ".summary.md.ab12.tmp",
            out / "figures" / ".histograms.png.cd34.tmp"]
    for path in left:
        path.write_text("torn")
    proc = _resume(folder, out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not any(p.exists() for p in left)


@pytest.mark.slow
def test_resume_after_the_users_controller_module_changed_is_refused(tmp_path):
    from rvm1.cli import main
    (tmp_path / "plant.toml").write_text(CAD.read_text(encoding="utf-8"), encoding="utf-8")
    (tmp_path / "myctl.py").write_text(
        "from rvm1.controllers import resolve_factory\n\n"
        "def factory(model, Kp=(18, 56, 20, 40, 6), Kd=(2, 8, 5, 2, 1)):\n"
        "    return resolve_factory('pd_gravity')(model=model, Kp=list(Kp), Kd=list(Kd))\n")
    (tmp_path / "s.toml").write_text(SCENARIO.replace('controller = "pd_gravity"',
                                                      'controller = "myctl:factory"'))
    (tmp_path / "sw.toml").write_text('[sweep]\nscenario = "s.toml"\n[grid]\nkp_scale = [1.0, 2.0]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(tmp_path / "sw.toml"), "--out", str(out), "--workers", "0",
                 "--quiet"]) == 0
    _edit(tmp_path / "myctl.py", "Kd=(2, 8, 5, 2, 1)", "Kd=(2, 8, 5, 2, 0.5)")
    proc = _resume(tmp_path, out)
    assert proc.returncode == 2, proc.stdout + proc.stderr[-2000:]
    assert f"changed: {tmp_path / 'myctl.py'}" in proc.stderr
