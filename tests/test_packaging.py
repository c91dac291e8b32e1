"""A wheel of rvm1 carries what its FMU builders and scenarios read at run time."""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_ships_c_sources_slave_parameter_sets_and_scenarios_and_builds_both_fmus(tmp_path):
    # Built from a copy: setuptools' own scratch folder is build/, which here holds the FMUs.
    src = tmp_path / "src"
    src.mkdir()
    for part in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / part, src / part)
    for part in ("fmu_src", "controllers", "scenarios"):
        shutil.copytree(ROOT / part, src / part, ignore=shutil.ignore_patterns("__pycache__"))
    # pip builds in an isolated environment, from the same index `make test` installs from
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--verbose", "--no-deps",
                            "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-2000:]
    # the build backend's output, which `make run` once showed as a flood of warnings
    log = built.stdout + built.stderr
    assert "DeprecationWarning" not in log and "would be ignored" not in log, log[-3000:]
    (wheel,) = (tmp_path / "dist").glob("rvm1-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    needed = {"rvm1/native_c/model.c", "rvm1/native_c/model.h", "rvm1/native_c/fmu_core.c",
              "rvm1/native_c/fmi2_glue.c", "rvm1/native_c/fmi3_glue.c",
              "rvm1/slave/RVM1Plant.py", "rvm1/data/cad.toml", "rvm1/data/solid.toml",
              "rvm1/scenarios/paper.toml", "rvm1/scenarios/cross.toml",
              "rvm1/controllers/library.py", "rvm1/native_c/web_api.c",
              "rvm1/scenarios/reports/live.js"}
    assert needed <= names, sorted(needed - names)
    # installed from the wheel (not this checkout), rvm1 finds its package data and builds both FMUs
    target = tmp_path / "site"
    installed = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                                "--target", str(target), str(wheel)], capture_output=True, text=True)
    assert installed.returncode == 0, installed.stderr[-2000:]
    script = ("import sys, rvm1; from rvm1.fmu_build import build_python_fmu; "
              "from rvm1.native_build import build_native_fmu; print(rvm1.__file__); "
              "from importlib.resources import files; "
              "from rvm1.scenarios.config import load_scenario; "
              "print(len(load_scenario(files('rvm1.scenarios') / 'paper.toml').runs)); "
              "print(build_python_fmu('solid', out_dir='out')); "
              "print(build_native_fmu('cad', out_dir='out', fmi_version=3))")
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(target)})
    assert run.returncode == 0, run.stderr[-2000:]
    origin, n_runs, *fmus = run.stdout.split()
    assert n_runs == "2"          # the walkthrough's way to the shipped paper scenario
    assert Path(origin).is_relative_to(target)
    assert [Path(f).name for f in fmus] == ["RVM1Plant_solid.fmu", "RVM1Plant_native_fmi3.fmu"]
    assert all((tmp_path / f).is_file() for f in fmus)
