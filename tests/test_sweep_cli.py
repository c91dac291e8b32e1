"""How ``rvm1 sweep`` executes and ends: serial where Dask would be slower, an honest
estimate, an exit status that tells a designed refusal from a failure, a quick clear error
for a scheduler that is not there (issues 22 and 26)."""

from __future__ import annotations

import io
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rvm1.scenarios.sweeps import study as sw
from rvm1.scenarios.sweeps import execute as sweep_exec
from rvm1.scenarios.sweeps.table import TABLE_NAME, read_rows

from test_sweep import MC, Toy, write_sweep

ROOT = Path(__file__).resolve().parents[1]
CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


def rvm1(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


# ------------------------------------------------------------------ --scheduler

def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def not_a_scheduler():
    """A TCP server that answers every connection as an HTTP server would."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)

    threading.Thread(target=serve, daemon=True).start()
    yield server.getsockname()[1]
    server.close()


@pytest.mark.slow
@pytest.mark.parametrize("where", ["closed port", "not a scheduler"])
def test_a_scheduler_that_is_not_there_is_a_quick_clear_error(where, tmp_path, request):
    port = _closed_port() if where == "closed port" else request.getfixturevalue("not_a_scheduler")
    out = tmp_path / "out"
    start = time.monotonic()
    proc = rvm1("sweep", ROOT / "scenarios" / "gains.toml", "--out", out,
                "--scheduler", f"tcp://127.0.0.1:{port}")
    took = time.monotonic() - start
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler" in proc.stderr
    # distributed's own timeout was 60 s; what remains is starting Python and reading files
    assert took < sweep_exec.SCHEDULER_TIMEOUT + 45
    if where == "closed port":
        assert not out.exists()                  # refused before anything was written


def test_a_scheduler_address_is_checked_before_any_run(tmp_path):
    with pytest.raises(sweep_exec.SchedulerError, match="expected tcp://HOST:PORT"):
        sweep_exec.check_scheduler("127.0.0.1:8786")
    with pytest.raises(sweep_exec.SchedulerError, match="no Dask scheduler there"):
        sweep_exec.check_scheduler(f"tcp://127.0.0.1:{_closed_port()}")
    path = write_sweep(tmp_path, MC)
    with pytest.raises(sw.SweepError, match="no Dask scheduler there"):
        sw.run_sweep(path, tmp_path / "out", scheduler=f"tcp://127.0.0.1:{_closed_port()}",
                     backend=Toy(), progress=False)
    assert not (tmp_path / "out").exists()


# -------------------------------------------------------------- serial or Dask

class _NoCluster(Exception):
    pass


def _no_cluster(workers, timeout=60.0):
    raise _NoCluster(workers)


def test_a_small_sweep_runs_serially_without_starting_dask(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep_exec, "local_cluster", _no_cluster)
    monkeypatch.setattr(sweep_exec.os, "cpu_count", lambda: 2)
    path = write_sweep(tmp_path, MC)
    notes = []
    rows = []
    sweep_exec.execute(Toy(), [(i, str(path), dict(values={"m[3]": 1.0, "com[2,1]": 0.0,
                                                            "m[5]": 1.0}, kp=1.0, kd=1.0))
                                for i in range(6)], rows.extend, workers=None, note=notes.append)
    assert [r["run"] for r in rows] == list(range(6))
    assert len(notes) == 1 and "ran serially in this process" in notes[0]


def test_a_long_sweep_hands_its_remaining_runs_to_a_cluster(tmp_path, monkeypatch):
    """Runs projected over AUTO_SERIAL_S go to a local cluster once measured; the runs
    done serially are journaled and not run again."""
    monkeypatch.setattr(sweep_exec, "local_cluster", _no_cluster)
    monkeypatch.setattr(sweep_exec.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(sweep_exec, "PROBE_S", 0.0)
    monkeypatch.setattr(sweep_exec, "AUTO_SERIAL_S", 1e-9)
    path = write_sweep(tmp_path, MC)                # 20 runs
    with pytest.raises(_NoCluster):
        sw.run_sweep(path, tmp_path / "out", workers=None, backend=Toy(delay=0.01),
                     progress=False)
    _, rows = read_rows(tmp_path / "out" / TABLE_NAME)
    # measured on the first run (it took longer than PROBE_S), then handed over
    assert 1 <= len(rows) < 20


def test_one_core_never_starts_a_cluster(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep_exec, "local_cluster", _no_cluster)
    monkeypatch.setattr(sweep_exec.os, "cpu_count", lambda: 1)
    monkeypatch.setattr(sweep_exec, "AUTO_SERIAL_S", 1e-9)
    path = write_sweep(tmp_path, MC)
    result = sw.run_sweep(path, tmp_path / "out", workers=None, backend=Toy(), progress=False)
    assert len(result.rows) == 20


def test_the_estimate_leaves_the_cluster_start_up_out():
    """100 s of start-up, then 4 runs in 1 s: 6 runs left take about 1.5 s, not 2.5 min."""
    stream = io.StringIO()
    progress = sw.Progress(10, stream=stream, enabled=True, estimate_after=4)
    progress.start -= 100.0
    progress.started()
    progress.start -= 1.0
    progress.update(4, 0)
    progress.close()
    line = next(l for l in stream.getvalue().splitlines() if "more for the 6 left" in l)
    assert "4 runs in 1.0 s; about 2 s more" in line


# ---------------------------------------------------------------- exit status

@pytest.mark.parametrize("statuses, code", [
    (["ok", "ok"], 0),
    (["ok", "refused"], 0),              # refused by design: not a failure
    (["refused", "refused"], 1),         # nothing was computed
    (["ok", "error"], 1),
    (["ok", "diverged", "refused"], 1),
])
def test_exit_status_tells_a_designed_refusal_from_a_failure(statuses, code):
    refused = statuses.count("refused")
    result = sw.SweepResult(table=Path("t"), summary=Path("s"),
                            rows=[{"status": s} for s in statuses], ran=len(statuses),
                            failed=len(statuses) - refused - statuses.count("ok"),
                            wall_time_s=0.0, refused=refused)
    assert result.exit_status == code


def test_the_sweep_help_states_the_exit_rule():
    proc = rvm1("sweep", "--help", timeout=120)
    text = " ".join(proc.stdout.split())
    assert proc.returncode == 0 and "Exit status: 0 when every run is ok or refused" in text


# --------------------------------------------------------- stopped half way

@pytest.mark.parametrize("fault, code, says", [
    (KeyboardInterrupt, 130, "rvm1 sweep: interrupted; the 3 finished runs are kept"),
    (lambda: OSError(28, "No space left on device"), 1,
     "rvm1 sweep: stopped: [Errno 28] No space left on device; the 3 finished runs are kept"),
])
def test_a_sweep_stopped_half_way_says_what_it_kept(fault, code, says, tmp_path, monkeypatch,
                                                     capsys):
    """Ctrl-C or a full disk after 3 runs: a message and exit 130 or 1, no traceback; the
    finished runs stay in the journal and --resume runs the rest."""
    from rvm1.cli import main
    from rvm1.scenarios.sweeps import table as sweep_table

    path = write_sweep(tmp_path, MC)
    real = sweep_table.append_durably
    calls = []

    def append(fh, text):
        calls.append(text)
        if len(calls) == 5:                 # header, 3 runs, then the fault
            raise fault()
        real(fh, text)

    monkeypatch.setattr(sweep_table, "append_durably", append)
    monkeypatch.setattr(sw, "RunnerBackend", Toy)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == code
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err
    monkeypatch.setattr(sweep_table, "append_durably", real)
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet",
                 "--resume"]) == 0
    assert "20 runs (17 run now" in capsys.readouterr().out
