"""Faults of the runner, the CLI and the sweeps: bad folders, files, options, interrupts, kills.

Commands run as fresh ``rvm1`` processes (an interrupt or a kill hits only them); the
FMU-level faults are in ``tests/test_faults.py``. Each test names the defect it guards.
About 570 lines in one file: the cases share the scenario writer, the process helpers and
the session's plant FMU, and read as one list of the defects guarded.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- CLI and runner

CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


def scenario(tmp_path, runs: str, duration=0.02, name="s.toml") -> Path:
    """A short scenario file on the native FMU with the given ``[[run]]`` tables."""
    path = tmp_path / name
    path.write_text(f'fmu = "native"\nduration = {duration}\nstep = 2e-4\n'
                    f'q0_deg = [0, 60, -70, 10, 0]\n{runs}')
    return path


def rvm1(*args, timeout=300, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


@pytest.fixture(scope="session")
def native_fmu_file(plant_fmus):
    return plant_fmus("native")


@pytest.mark.slow
def test_unwritable_out_is_refused_before_any_run(native_fmu_file, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    path = scenario(tmp_path, '[[run]]\nname = "a"\n')
    proc = rvm1("run", path, "--out", blocker / "sub", "--fmu", native_fmu_file, "--quiet")
    assert proc.returncode == 2
    assert "--out" in proc.stderr and "a: " not in proc.stdout


@pytest.mark.slow
def test_earlier_results_are_refused_or_replaced_never_mixed(native_fmu_file, tmp_path):
    out = tmp_path / "out"
    first = scenario(tmp_path, '[[run]]\nname = "old"\n[[run]]\nname = "kept"\n', name="1.toml")
    assert rvm1("run", first, "--out", out, "--fmu", native_fmu_file, "--quiet").returncode == 0
    second = scenario(tmp_path, '[[run]]\nname = "new"\n', name="2.toml")
    refused_run = rvm1("run", second, "--out", out, "--fmu", native_fmu_file, "--quiet")
    assert refused_run.returncode == 2 and "--overwrite" in refused_run.stderr
    assert (out / "old.csv").is_file()                       # untouched
    assert rvm1("run", second, "--out", out, "--fmu", native_fmu_file, "--quiet",
                "--overwrite").returncode == 0
    assert sorted(p.name for p in out.glob("*.csv")) == ["new.csv"]
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == ["new"]
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    proc = rvm1("run", second, "--out", foreign, "--fmu", native_fmu_file, "--overwrite")
    assert proc.returncode == 2 and (foreign / "notes.txt").is_file()


@pytest.mark.slow
def test_run_names_sharing_a_file_are_refused(native_fmu_file, tmp_path):
    path = scenario(tmp_path, '[[run]]\nname = "a b"\n[[run]]\nname = "a_b"\n')
    proc = rvm1("run", path, "--out", tmp_path / "o", "--fmu", native_fmu_file)
    assert proc.returncode == 2 and "a_b.csv" in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("where", ["import", "output"])
def test_a_raising_user_controller_fails_only_its_run(native_fmu_file, tmp_path, where):
    """A module raising at import (not ImportError), or an output function raising in the
    sampled-loop check: a clean per-run error; the other run and its files are kept."""
    (tmp_path / "badctl.py").write_text(textwrap.dedent('''
        import numpy as np
        import control as ct
        if IMPORT_FAILS:
            raise RuntimeError("broken at import")
        def factory(model, **_):
            def out(t, x, u, params):
                raise ZeroDivisionError("output function broken")
            from rvm1.controllers.signals import INPUTS
            return ct.nlsys(None, out, inputs=INPUTS.names, outputs=[f"tau[{i}]" for i in range(1, 6)],
                            dt=True, name="bad")
    ''').replace("IMPORT_FAILS", str(where == "import")))
    path = scenario(tmp_path, '[[run]]\nname = "good"\n[[run]]\nname = "bad"\n'
                              'controller = "badctl:factory"\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", CLI, "run", str(path), "--out", str(out), "--fmu",
                           str(native_fmu_file), "--quiet"], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "good: ok" in proc.stdout
    bad = next(line for line in proc.stdout.splitlines() if line.startswith("bad:"))
    assert "error" in bad and ("broken at import" in bad or "output function broken" in bad)
    assert (out / "good.csv").is_file()


@pytest.mark.slow
def test_interrupted_run_keeps_finished_runs_and_says_so(native_fmu_file, tmp_path):
    import signal
    import time
    runs = "".join(f'[[run]]\nname = "r{i}"\n' for i in range(3))
    path = scenario(tmp_path, runs, duration=1.5)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", CLI, "run", str(path), "--out", str(out),
                             "--fmu", str(native_fmu_file), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()                # the first run finished
    assert first.startswith("r0: ok"), first + proc.stderr.read()
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    rest, err = proc.communicate(timeout=120)
    if "r2:" in rest:
        pytest.skip("the runs finished before the interrupt arrived")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "kept" in err
    assert (out / "r0.csv").is_file()
    names = [r["name"] for r in json.loads((out / "summary.json").read_text())["runs"]]
    assert names[0] == "r0" and "r2" not in names


@pytest.fixture(scope="session")
def fmu_files(plant_fmus):
    return {"python": plant_fmus("python"), "native": plant_fmus("native"),
            "native3": plant_fmus("native", "cad", 3)}


@pytest.mark.parametrize("kind", ["python", "native", "native3"])
def test_a_failed_step_keeps_the_samples_and_the_fmu_message(fmu_files, kind):
    """The FMU's own refusal reaches the run's message (pythonfmu only logs with loggingOn,
    which FMUPlant sets for it); samples before it are kept."""
    from rvm1.scenarios.loop import run
    from rvm1.scenarios.plants import FMUPlant
    from rvm1.scenarios.spec import RunSpec

    spec = RunSpec(name="blow", fmu="native", duration=0.05, step=2e-4, h_max=1e-12)
    with FMUPlant(fmu_files[kind]) as plant:
        result = run(spec, plant)
    assert result.status == "error"
    assert "substeps" in result.message              # the FMU's words, not only a status
    assert result.time.size >= 1 and all(k in result.signals for k in ("q[1]", "tau[1]"))


def test_non_finite_controller_torque_is_reported_as_such(native_fmu_file, tmp_path, monkeypatch):
    from rvm1.scenarios.loop import run
    from rvm1.scenarios.plants import FMUPlant
    from rvm1.scenarios.spec import RunSpec

    (tmp_path / "nanctl.py").write_text(textwrap.dedent('''
        import numpy as np
        import control as ct
        from rvm1.controllers.signals import INPUTS
        def factory(model, **_):
            def out(t, x, u, params):
                return np.full(5, np.nan) if t > 0.01 else np.zeros(5)
            return ct.nlsys(None, out, inputs=INPUTS.names,
                            outputs=[f"tau[{i}]" for i in range(1, 6)], dt=True, name="nan")
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = RunSpec(name="nan", fmu="native", duration=0.05, step=2e-4, controller="nanctl:factory",
                   check_step=False)
    with FMUPlant(native_fmu_file) as plant:
        result = run(spec, plant)
    assert result.status == "diverged"
    assert "torque tau[1]" in result.message and "not finite" in result.message
    assert "error 0 rad" not in result.message


# --------------------------------------------------------------------------- sweep journal


def test_journal_torn_at_any_byte_keeps_complete_rows_and_appends_cleanly(tmp_path):
    from rvm1.scenarios.sweeps.table import TableWriter, read_rows

    columns = ("run_index", "x", "status", "message")
    rows = [{"run_index": i, "x": 0.1 * i, "status": "ok", "message": f"m,{i}"} for i in range(3)]
    full = tmp_path / "full.csv"
    writer = TableWriter(full, columns)
    writer.write(rows)
    writer.close()
    data = full.read_bytes()
    header_end = data.index(b"\n") + 1
    for cut in range(header_end, len(data) + 1):
        path = tmp_path / f"cut{cut}.csv"
        path.write_bytes(data[:cut])
        _, got = read_rows(path)
        complete = data[:cut].count(b"\n") - 1        # rows whose newline survived
        assert [int(r["run_index"]) for r in got] == list(range(complete)), cut
        writer = TableWriter(path, columns)          # resume: append the missing rows
        writer.write(rows[complete:])
        writer.close()
        assert read_rows(path)[1] == read_rows(full)[1], cut


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("argv, named", [
    (["fk", "--q", "nan", "0", "0", "0", "0"], "--q"),
    (["fk", "--q", "inf", "0", "0", "0", "0"], "--q"),
    (["dynamics", "--q", "0", "0", "0", "0", "0", "--qd", "0", "inf", "0", "0", "0"], "--qd"),
    (["ik", "--position", "0.15", "nan", "0", "--rpy", "180", "0", "45"], "--position")])
def test_non_finite_numbers_on_the_command_line_are_refused_naming_the_option(argv, named):
    proc = rvm1(*argv)
    assert proc.returncode != 0 and named in proc.stderr and "finite" in proc.stderr
    assert "Traceback" not in proc.stderr and "nan" not in proc.stdout.lower()


def test_huge_duration_is_refused_before_allocating(tmp_path):
    from rvm1.scenarios.config import load_scenario
    from rvm1.scenarios.spec import MAX_SAMPLES, ScenarioError

    path = tmp_path / "huge.toml"
    path.write_text('duration = 1e9\nstep = 1e-4\n[[run]]\nname = "a"\n')
    with pytest.raises(ScenarioError, match=rf"huge\.toml.*duration.*at most {MAX_SAMPLES}"):
        load_scenario(path)


@pytest.mark.slow
def test_huge_sweep_samples_and_zero_batch_size_are_refused(tmp_path):
    from rvm1.scenarios.sweeps.design import MAX_RUNS, SweepError, load_sweep

    path = tmp_path / "sw.toml"
    path.write_text('[sweep]\nscenario = "PAPER"\nsamples = 1000000000000\nseed = 1\n'
                    '[[perturb]]\ntarget = "m[2]"\nrelative = 0.1\n'.replace(
                        "PAPER", str(ROOT / "scenarios" / "paper.toml")))
    with pytest.raises(SweepError, match=rf"sweep\.samples.*{MAX_RUNS}"):
        load_sweep(path)
    proc = rvm1("sweep", ROOT / "scenarios" / "gains.toml",
                "--batch-size", "0", "--out", tmp_path / "o")
    assert proc.returncode == 2 and "--batch-size" in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("command", ["build", "sweep"])
def test_unwritable_out_of_build_and_sweep_is_a_clean_error(tmp_path, command):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    args = (["build"] if command == "build" else
            ["sweep", ROOT / "scenarios" / "gains.toml",
             "--workers", "0"])
    proc = rvm1(*args, "--out", blocker / "sub")
    assert proc.returncode != 0 and "--out" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_sweep_killed_mid_run_resumes_without_redoing_finished_runs(tmp_path):
    """SIGKILL while the serial sweep journals; --resume runs only what is missing."""
    import signal
    import time
    from rvm1.scenarios.sweeps.table import TABLE_NAME, read_rows

    paper = ROOT / "scenarios" / "paper.toml"
    sweep = tmp_path / "k.toml"
    sweep.write_text(f'[sweep]\nscenario = "{paper}"\nrun = "cad"\nduration = 0.3\n'
                     '[grid]\nkp_scale = [0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]\n')
    out = tmp_path / "out"
    table = out / TABLE_NAME
    proc = subprocess.Popen([sys.executable, "-c", CLI, "sweep", str(sweep), "--out", str(out),
                             "--workers", "0", "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if table.is_file() and table.read_bytes().count(b"\n") >= 3:   # header + 2 runs
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the kill")
    _, before = read_rows(table)
    assert 2 <= len(before) < 8
    done = rvm1("sweep", sweep, "--out", out, "--workers", "0", "--resume", "--quiet")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{8 - len(before)} run now" in done.stdout
    _, after = read_rows(table)
    assert sorted(int(r["run_index"]) for r in after) == list(range(8))


# `rvm1 run` with one of its steps patched (before the CLI imports it): the patch brings the
# signal at an exact moment, so the tests wait on that event, never on a sleep.
DRIVER = """
import os, signal, sys
from rvm1.scenarios.reports import drawing as outputs
from rvm1.scenarios.reports import results as report
parent = os.getpid()
def interrupting(fn, when):
    def patched(*args, **kwargs):
        if os.getpid() == parent and when(*args):   # not in the forked drawing worker
            os.kill(parent, signal.SIGINT)
        return fn(*args, **kwargs)
    return patched
%s
from rvm1.cli import main
sys.exit(main(sys.argv[1:]))
"""

# the moments right after the last run ("b") finished, where SIGINT once lost its files
INTERRUPT_AT = {
    "last run's files": "report.write_run_files = interrupting(report.write_run_files, "
                        "lambda result, *a: result.name == 'b')",
    "summaries": "report.write_summaries = interrupting(report.write_summaries, "
                 "lambda done, *a: len(done) == 2)",
    "drawing": "outputs.write_figures = interrupting(outputs.write_figures, lambda *a: True)",
}


def _page_runs(page: Path) -> list[str]:
    """Run names in the summary table of a report page."""
    import html
    import re
    table = page.read_text(encoding="utf-8").split("<table>", 1)[1].split("</table>", 1)[0]
    return [html.unescape(n) for n in re.findall(r"<tr><td>(.*?)</td>", table)]


@pytest.mark.slow
@pytest.mark.parametrize("moment", list(INTERRUPT_AT))
def test_interrupt_after_the_last_run_keeps_every_run_file_and_exits_130(
        native_fmu_file, tmp_path, moment):
    """Ctrl-C just after "b: ok" once lost b's files while index.html showed b."""
    path = scenario(tmp_path, '[[run]]\nname = "a"\n[[run]]\nname = "b"\n', duration=0.2)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", DRIVER % INTERRUPT_AT[moment], "run", str(path),
                           "--out", str(out), "--fmu", str(native_fmu_file), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stdout + proc.stderr
    assert "every run finished" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    names = {p.name for p in out.iterdir()}
    assert {"a.csv", "a.npz", "b.csv", "b.npz", "summary.json", "summary.md"} <= names
    assert not [n for n in names if n.endswith(".tmp")]
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == ["a", "b"]
    if (out / "index.html").exists():          # the page, if written, shows what the summary does
        assert _page_runs(out / "index.html") == ["a", "b"]


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="needs Linux pidfd_open")
def test_sigkill_of_run_takes_its_drawing_worker_with_it(native_fmu_file, tmp_path):
    """After a SIGKILL of `rvm1 run` its forked worker lived on and wrote the page and figures."""
    import select
    import signal
    held = ("drawn, go = outputs._worker_part, int(sys.argv.pop())\n"
            "def held(*args):\n"
            "    print('worker', os.getpid(), flush=True)\n"
            "    os.read(go, 1)                            # the test's go\n"
            "    return drawn(*args)\n"
            "outputs._worker_part = held\n")
    path = scenario(tmp_path, '[[run]]\nname = "a"\n', duration=0.2)
    out = tmp_path / "out"
    go_read, go_write = os.pipe()
    proc = subprocess.Popen([sys.executable, "-c", DRIVER % held, "run", str(path), "--out",
                             str(out), "--fmu", str(native_fmu_file), "--quiet", str(go_read)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            pass_fds=(go_read,))
    os.close(go_read)
    try:
        lines = []
        while not lines or not lines[-1].startswith("worker"):
            line = proc.stdout.readline()
            assert line, "".join(lines) + proc.stderr.read()
            lines.append(line)
        worker = os.pidfd_open(int(lines[-1].split()[1]))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        before = sorted(p.name for p in out.iterdir())
        with contextlib.suppress(BrokenPipeError):
            os.write(go_write, b"x")               # a worker still alive would now draw
        assert select.select([worker], [], [], 60)[0], "the worker outlived its parent"
        os.close(worker)
    finally:
        os.close(go_write)
        proc.kill()
        proc.communicate()
    assert sorted(p.name for p in out.iterdir()) == before
    assert "index.html" not in before and "replay.gif" not in before


# --------------------------------------------------------------------------- rvm1 animate

def _spoil(folder: Path, how: str) -> Path:
    """Spoil a copy of a results folder; returns the file named in the expected message."""
    csv = folder / "cad.csv"
    if how == "truncated CSV":
        text = csv.read_text()
        csv.write_text(text[: len(text) // 2 + 7])          # the last row cut mid-way
    elif how == "header-only CSV":
        csv.write_text(csv.read_text().splitlines()[0] + "\n")
    elif how == "binary CSV":
        csv.write_bytes(bytes(range(256)) * 40)
    elif how == "empty CSV":
        csv.write_bytes(b"")
    else:
        summary = folder / "summary.json"
        summary.write_text({"runs as a dict": '{"runs": {"cad": 1}}', "a list": "[1, 2]",
                            "rows without names": '{"runs": [1, 2]}',
                            "binary summary": "\udcff"}.get(how, "{}"),
                           errors="surrogateescape")
        return summary
    return csv


@pytest.mark.slow
@pytest.mark.parametrize("how", ["truncated CSV", "header-only CSV", "binary CSV", "empty CSV",
                                 "runs as a dict", "a list", "rows without names",
                                 "binary summary"])
def test_animate_on_a_spoilt_results_folder_names_the_file(tmp_path_factory, tmp_path, how):
    """A truncated, header-only or binary CSV, or a summary.json of the wrong shape, once
    gave `rvm1 animate` a traceback."""
    import shutil
    from results_fixture import shared_paper_results
    folder = tmp_path / "r"
    shutil.copytree(shared_paper_results(tmp_path_factory), folder)
    spoilt = _spoil(folder, how)
    proc = rvm1("animate", folder)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and str(spoilt) in proc.stderr, proc.stderr
    assert not (folder / "replay.gif").exists()


@pytest.mark.slow
@pytest.mark.parametrize("option", [["--fps", "0"], ["--fps", "nan"], ["--fps", "-3"],
                                    ["--fps", "inf"], ["--out", "/proc/rvm1.gif"],
                                    ["--out", "{tmp}/a_file/r.gif"]])
def test_animate_refuses_bad_options_before_drawing(tmp_path_factory, tmp_path, option):
    from results_fixture import shared_paper_results
    folder = shared_paper_results(tmp_path_factory)
    (tmp_path / "a_file").write_text("")          # an --out under a file cannot be made
    before = sorted(p.name for p in folder.iterdir())
    option = [o.replace("{tmp}", str(tmp_path)) for o in option]
    proc = rvm1("animate", folder, *option)
    assert proc.returncode == 2, proc.stderr
    assert option[0] in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in folder.iterdir()) == before


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["0", "2"])
def test_ctrl_c_on_a_sweep_exits_130_keeping_its_finished_runs(native_fmu_file, tmp_path,
                                                                 workers):
    """Ctrl-C as a terminal sends it (SIGINT to the whole process group: the sweep and, on
    Dask, its worker processes) once the first run is in the journal: a message naming the
    runs kept, exit 130, no traceback from any process, and --resume keeps those rows."""
    import re
    import signal
    import time
    from rvm1.scenarios.sweeps.table import INDEX, TABLE_NAME, read_rows

    base = scenario(tmp_path, '[[run]]\nname = "a"\n', duration=0.2)
    sweep = tmp_path / "c.toml"
    sweep.write_text(f'[sweep]\nscenario = "{base.name}"\nfmu = "{native_fmu_file}"\nseed = 3\n'
                     'samples = 1000\nmetrics = ["rms_joint_error"]\n'
                     '[[perturb]]\ntarget = "m[5]"\nrelative = 0.01\n')
    out = tmp_path / "out"
    table = out / TABLE_NAME
    proc = subprocess.Popen([sys.executable, "-c", CLI, "sweep", str(sweep), "--out", str(out),
                             "--workers", workers, "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if table.is_file() and table.read_bytes().count(b"\n") >= 2:   # header + 1 run
            break
        time.sleep(0.01)                 # polling for the event, not waiting a guessed time
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the interrupt")
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    kept = re.search(r"rvm1 sweep: interrupted; the (\d+) finished runs are kept", err)
    assert kept, err[-3000:]
    _, rows = read_rows(table)
    assert int(kept.group(1)) == len(rows) >= 1
    assert all(r["status"] == "ok" for r in rows)
    # Dask finishes runs out of order: the first n samples hold every kept row, and the
    # resume runs the others
    n = max(int(r[INDEX]) for r in rows) + 2
    again = rvm1("sweep", sweep, "--out", out, "--workers", "0", "--resume", "--quiet",
                 "--samples", n)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{n} runs ({n - len(rows)} run now" in again.stdout


def _child_processes(pid: int) -> list:
    """Pids of the processes ``pid`` has started (Linux: /proc/PID/task/*/children)."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += (task / "children").read_text().split()
        except OSError:
            pass
    return found


@pytest.mark.slow
def test_ctrl_c_while_the_dask_cluster_starts_is_one_message_and_exit_130(native_fmu_file,
                                                                          tmp_path):
    """SIGINT to the whole process group as soon as the sweep has started a process (its
    cluster's first worker, before the workers are ready to ignore it): one message, exit
    130, no traceback from the sweep or any worker."""
    import signal
    import time

    base = scenario(tmp_path, '[[run]]\nname = "a"\n', duration=0.2)
    sweep = tmp_path / "c.toml"
    sweep.write_text(f'[sweep]\nscenario = "{base.name}"\nfmu = "{native_fmu_file}"\nseed = 3\n'
                     'samples = 1000\nmetrics = ["rms_joint_error"]\n'
                     '[[perturb]]\ntarget = "m[5]"\nrelative = 0.01\n')
    proc = subprocess.Popen([sys.executable, "-c", CLI, "sweep", str(sweep), "--out",
                             str(tmp_path / "out"), "--workers", "2", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and not _child_processes(proc.pid):
        time.sleep(0.005)                # polling for the event, not waiting a guessed time
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert "rvm1 sweep: interrupted" in err, err[-3000:]


def _export_files(out: Path) -> dict:
    """Every file of an export folder and its bytes, but the lock (it holds the last pid)."""
    return {p.relative_to(out): p.read_bytes() for p in out.rglob("*")
            if p.is_file() and p.name != ".rvm1-lock"}


@pytest.mark.slow
def test_a_full_disk_during_export_is_exit_1_and_keeps_the_earlier_export(tmp_path):
    """A file-size limit (EFBIG, as a full disk gives ENOSPC: Python ignores SIGXFSZ) while
    re-exporting: it was exit 2 ("input error") with errno text only. Now exit 1 with a
    message, the earlier export whole and no temporary file or folder left."""
    import resource

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    path = scenario(tmp_path, '[[run]]\nname = "a"\n')
    out = tmp_path / "out"
    assert rvm1("export", path, "--out", out).returncode == 0
    before = _export_files(out)
    path.write_text(path.read_text().replace("duration = 0.02", "duration = 0.04"))
    proc = subprocess.run([sys.executable, "-c", CLI, "export", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=600, preexec_fn=limited)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "rvm1 export: writing " in proc.stderr and "runs exported before are kept" in proc.stderr
    assert _export_files(out) == before
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".rvm1-lock"]
