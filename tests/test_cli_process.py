"""The ``rvm1`` executable's process: exit without teardown, collector pauses, run files
written beside the next run.

``rvm1.cli.console`` ends the process with ``os._exit`` after the exit handlers; these
tests check that nothing a normal exit does is lost (output, exit status, handlers,
threads) and that the background writing of ``rvm1 run`` still reports its failures.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import textwrap

import pytest

from rvm1 import verbs
from rvm1.cli import main


def console(code: str, *args, **kwargs) -> subprocess.CompletedProcess:
    """``code``, then ``rvm1.cli.console()`` with ``args`` as the command line, piped
    (block-buffered: ``PYTHONUNBUFFERED`` is taken out of the environment)."""
    script = textwrap.dedent(code) + (
        f"\nimport sys\nsys.argv = ['rvm1', *{list(map(str, args))!r}]\n"
        "from rvm1.cli import console\nconsole()\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, env=env, **kwargs)


def test_piped_output_and_exit_status_survive_the_fast_exit():
    ok = console("", "fk", "--q", "0", "0", "0", "0", "0", "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["params"] == "cad"       # the whole JSON, flushed
    refused = console("", "ik", "--position", "5", "5", "5")
    assert refused.returncode == 2
    assert "unreachable" in refused.stderr
    version = console("", "--version")                  # argparse ends these by SystemExit
    assert version.returncode == 0 and version.stdout.startswith("rvm1 ")
    missing = console("", "fk")
    assert missing.returncode == 2 and "--q" in missing.stderr


def test_exit_handlers_run_before_the_process_ends():
    proc = console("""
        import atexit
        atexit.register(lambda: print("handler ran"))
    """, "fk", "--q", "0", "0", "0", "0", "0")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.rstrip().endswith("handler ran")


def test_a_thread_still_running_is_waited_for(tmp_path):
    marker = tmp_path / "done"
    proc = console(f"""
        import threading, time
        def late():
            time.sleep(0.3)
            open({str(marker)!r}, "w").close()
        threading.Thread(target=late).start()
    """, "fk", "--q", "0", "0", "0", "0", "0")
    assert proc.returncode == 0, proc.stderr
    assert marker.is_file()


def test_heavy_imports_pause_the_collector_and_freeze_only_in_the_executable():
    frozen = gc.get_freeze_count()
    assert gc.isenabled()
    with verbs.heavy_imports():
        assert not gc.isenabled()
    assert gc.isenabled() and gc.get_freeze_count() == frozen
    gc.disable()
    try:
        with verbs.heavy_imports():
            pass
        assert not gc.isenabled()                  # a caller's own pause is kept
    finally:
        gc.enable()
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import gc
        from rvm1 import verbs
        verbs.EXECUTABLE = True
        with verbs.heavy_imports():
            import json, fractions
        print(gc.isenabled(), gc.get_freeze_count() > 0)
    """)], capture_output=True, text=True, timeout=60)
    assert proc.stdout.split() == ["True", "True"], proc.stderr


@pytest.fixture
def two_run_scenario(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('fmu = "native"\nduration = 0.02\nstep = 2e-4\n'
                    'q0_deg = [0, 60, -70, 10, 0]\n'
                    '[[run]]\nname = "first"\n[[run]]\nname = "second"\n')
    return path


@pytest.mark.parametrize("failing", ["first", "second"])
def test_a_run_file_that_cannot_be_written_fails_the_command_with_the_reason(
        two_run_scenario, tmp_path, monkeypatch, capsys, failing):
    # "first" is written in the background thread beside the second run; "second" after
    # the drawing's worker started
    from rvm1.scenarios.reports import results as report
    real = report.write_csv

    def full_disk(result, path, record_every=1):
        if result.name == failing:
            raise OSError(28, "No space left on device", str(path))
        return real(result, path, record_every)

    monkeypatch.setattr(report, "write_csv", full_disk)
    out = tmp_path / "out"
    code = main(["run", str(two_run_scenario), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert "No space left on device" in err and f"{failing}.csv" in err and str(out) in err
    assert "Traceback" not in err
    assert not (out / f"{failing}.csv").exists()
    if failing == "second":
        assert (out / "first.csv").is_file() and "files of 1 are kept" in err
