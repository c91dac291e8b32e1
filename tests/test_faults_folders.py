"""A results folder belongs to one process; a resumed sweep never mixes old and new runs.

Issue 26: two ``rvm1 run`` into one ``--out`` at once both exited 0 and left a mixed
folder (or one crashed on the other's temporary file); ``rvm1 sweep --resume`` after the
sweep file or its scenario was edited kept the old runs beside new ones. Commands run as
fresh ``rvm1`` processes; the processes synchronise on files they write, never on sleeps.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rvm1.scenarios.durable import LOCK, MARKER, lock_folder, prepare_results_dir, unlock_folder

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


def rvm1(*args, timeout=300, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


def scenario(folder: Path, runs: str = '[[run]]\nname = "a"\n', name="s.toml",
             extra: str = "") -> Path:
    path = folder / name
    path.write_text(f'fmu = "native"\nduration = 0.02\nstep = 2e-4\nq0_deg = [0, 60, -70, 10, 0]\n'
                    f'{extra}{runs}')
    return path


def wait_for(path: Path, proc, timeout=120.0) -> None:
    """Until ``path`` exists (written by ``proc``), or fail if ``proc`` ends first."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            pytest.fail(f"ended before writing {path.name}: {proc.stderr.read()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"{path.name} not written in {timeout} s")
        time.sleep(0.01)


# ------------------------------------------------------------------------ one writer

def test_a_held_folder_is_refused_naming_the_holder_and_freed_when_it_ends(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    assert lock_folder(out) is True
    assert lock_folder(out) is False                    # held already: nothing to do
    probe = ("import sys; from rvm1.scenarios.durable import lock_folder\n"
             "try:\n    lock_folder(sys.argv[1])\nexcept ValueError as exc:\n"
             "    print(exc); sys.exit(3)\n")
    proc = subprocess.run([sys.executable, "-c", probe, str(out)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 3 and f"pid {os.getpid()}" in proc.stdout, proc.stderr
    unlock_folder(out)
    assert subprocess.run([sys.executable, "-c", probe, str(out)], timeout=120).returncode == 0


def test_the_lock_of_a_killed_process_is_no_lock(tmp_path):
    """flock dies with its process: a lock file a SIGKILL left behind blocks nobody."""
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from rvm1.scenarios.durable import lock_folder;"
         "lock_folder(sys.argv[1]); open(sys.argv[2], 'w').close(); time.sleep(600)",
         str(out), str(tmp_path / "held")], stderr=subprocess.PIPE, text=True)
    wait_for(tmp_path / "held", holder)
    with pytest.raises(ValueError, match=f"pid {holder.pid}"):
        lock_folder(out)
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=60)
    assert (out / LOCK).read_text().strip() == str(holder.pid)      # the file stays ...
    try:
        assert lock_folder(out) is True                               # ... and blocks nobody
    finally:
        unlock_folder(out)


@pytest.mark.slow
@pytest.mark.parametrize("verb", ["run", "sweep"])
def test_run_and_sweep_refuse_a_folder_another_process_writes(verb, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER).write_text("rvm1 results folder\n")
    (out / "earlier.csv").write_text("kept\n")
    sweep = tmp_path / "sw.toml"
    sweep.write_text(f'[sweep]\nscenario = "{scenario(tmp_path).as_posix()}"\n'
                     '[grid]\nkp_scale = [1.0, 2.0]\n')
    lock_folder(out)
    try:
        args = (["run", scenario(tmp_path), "--overwrite"] if verb == "run"
                else ["sweep", sweep, "--workers", "0"])
        proc = rvm1(*args, "--out", out, "--quiet")
    finally:
        unlock_folder(out)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"in use by another rvm1 process (pid {os.getpid()})" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, LOCK, "earlier.csv"])


_WAITING_CONTROLLER = '''
import os, pathlib, time
from rvm1.controllers import resolve_factory

def factory(model):
    """The shipped PD controller, made once the test says go (the run holds --out by now)."""
    here = pathlib.Path(__file__).parent
    (here / "waiting").write_text(str(os.getpid()))
    while not (here / "go").exists():
        time.sleep(0.01)
    return resolve_factory("pd_gravity")(model=model)
'''


@pytest.mark.slow
def test_two_runs_into_one_folder_at_once_the_second_is_refused(tmp_path):
    (tmp_path / "waitctl.py").write_text(textwrap.dedent(_WAITING_CONTROLLER))
    first = scenario(tmp_path, '[[run]]\nname = "first"\ncontroller = "waitctl:factory"\n',
                     name="first.toml")
    second = scenario(tmp_path, '[[run]]\nname = "second"\n', name="second.toml")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", CLI, "run", str(first), "--out", str(out),
                             "--quiet", "--no-animation"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_for(tmp_path / "waiting", proc)
        refused = rvm1("run", second, "--out", out, "--quiet", "--overwrite")
    finally:
        (tmp_path / "go").write_text("")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    assert refused.returncode == 2, refused.stderr[-2000:]
    assert f"(pid {proc.pid})" in refused.stderr and "Traceback" not in refused.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == ["first"]
    assert sorted(p.name for p in out.glob("*.csv")) == ["first.csv"]
    # the first holds --out no longer: the second may replace its results now
    assert rvm1("run", second, "--out", out, "--quiet", "--overwrite",
                "--no-animation").returncode == 0
    assert sorted(p.name for p in out.glob("*.csv")) == ["second.csv"]


def test_temporary_files_a_killed_writer_left_are_removed(tmp_path):
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / MARKER).write_text("rvm1 results folder\n")
    left = [out / ".a.csv.x1y2.tmp", out / "figures" / ".heat.png.k3.tmp", out / "results.csv.part"]
    for path in left:
        path.write_text("torn")
    prepare_results_dir(out, overwrite=True)
    try:
        assert not any(p.exists() for p in left)
        assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, LOCK])
    finally:
        unlock_folder(out)
    # in a folder that is not rvm1's, such a file is another program's: refused, kept
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / ".notes.txt.tmp").write_text("mine")
    with pytest.raises(ValueError, match="holds no rvm1 results"):
        prepare_results_dir(foreign, overwrite=True)
    assert sorted(p.name for p in foreign.iterdir()) == [".notes.txt.tmp"]


@pytest.mark.slow
@pytest.mark.parametrize("name, says", [
    ("\u00e4\u00f6\u00fc", "the hidden file '.csv'"),
    (".hidden", "the hidden file '.hidden.csv'"),
    ("x" * 300, "304 bytes long"),
], ids=["non-ascii", "dot", "300 characters"])
def test_run_names_making_hidden_or_unwritable_files_are_refused_before_any_run(name, says,
                                                                              tmp_path):
    path = scenario(tmp_path, f'[[run]]\nname = "ok"\n[[run]]\nname = "{name}"\n')
    proc = rvm1("run", path, "--out", tmp_path / "out", "--quiet")
    assert proc.returncode == 2 and says in proc.stderr and "Traceback" not in proc.stderr
    assert "ok: ok" not in proc.stdout and not (tmp_path / "out").exists()
