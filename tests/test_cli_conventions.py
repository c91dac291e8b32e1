"""The rvm1 CLI follows the usual conventions: help everywhere, exit codes 0/1/2, lazy imports.

Exit codes: 0 all ok, 1 something ran and failed, 2 usage or input error (docstring of
``rvm1.cli``). The commands run in subprocesses, as a user's shell runs them.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rvm1.cli import build_parser
from rvm1.verbs import COMMANDS

HEAVY = ("control", "scipy", "matplotlib", "fmpy", "distributed")
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def rvm1(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rvm1.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.mark.parametrize("argv", [["--version"], ["--help"],
                                  ["fk", "--q", "0", "30", "-60", "-60", "0"],
                                  ["ik", "--position", "0.25", "0", "0.05"]]
                         + [[verb, "-h"] for verb in COMMANDS])
def test_version_help_fk_ik_and_every_verbs_help_import_no_heavy_library(argv):
    """What keeps them fast on any machine (a verb's -h in well under 0.5 s): none of
    python-control, scipy, matplotlib, fmpy or Dask is imported."""
    code = textwrap.dedent(f"""
        import sys, rvm1.cli
        try:
            status = rvm1.cli.main({argv!r})
        except SystemExit as exc:
            status = exc.code
        print("STATUS", status, "HEAVY", sorted(m for m in {HEAVY!r} if m in sys.modules))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120).stdout
    assert "STATUS 0 HEAVY []" in out, out


def test_every_verb_is_listed_with_a_description():
    result = rvm1("--help")
    assert result.returncode == 0
    for verb, (_, text) in COMMANDS.items():
        assert verb in result.stdout and text[:40] in " ".join(result.stdout.split())


def _actions(parser):
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_option_of_every_verb_has_help_text():
    verbs = _actions(build_parser())
    assert set(verbs) == set(COMMANDS)
    for verb, parser in verbs.items():
        assert parser.description, verb
        for action in parser._actions:
            assert action.help and action.help.strip(), f"rvm1 {verb} {action.option_strings}"


@pytest.mark.slow
@pytest.mark.parametrize("verb", list(COMMANDS))
def test_verb_help_exits_zero(verb):
    result = rvm1(verb, "--help")
    assert result.returncode == 0 and f"usage: rvm1 {verb}" in result.stdout


@pytest.mark.parametrize("argv", [["fk"], ["fk", "--q", "1", "2"], ["nosuchverb"],
                                  ["fk", "--q", "0", "0", "0", "0", "0", "--params", "nope"],
                                  ["ik", "--position", "2", "0", "0"],
                                  ["run", "no_such_scenario.toml"],
                                  ["sweep", "no_such_sweep.toml"],
                                  ["build", "--params", "nope"],
                                  ["sweep", str(SCENARIOS / "gains.toml"), "--samples", "3"]])
@pytest.mark.slow
def test_usage_and_input_errors_exit_two_without_a_traceback(argv):
    result = rvm1(*argv)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and result.stderr.strip()


def test_build_defaults_to_every_kind_like_make_fmu():
    build = _actions(build_parser())["build"]
    args = build.parse_args([])
    assert args.kind == "all" and args.params == ["cad", "solid"]


@pytest.mark.slow
def test_sweep_whose_refused_runs_are_by_design_exits_zero_and_counts_them(tmp_path):
    """Two of four runs use a step too long for the gains: refused before they run, which
    is the sweep's design, not a failure (exit 0; README, sweep exit codes)."""
    (tmp_path / "s.toml").write_text(textwrap.dedent(f"""
        [sweep]
        scenario = "{(SCENARIOS / 'paper.toml').as_posix()}"
        run = "cad"
        duration = 0.02
        fmu = "python"
        [grid]
        step = [1e-4, 5e-3]
        kp_scale = [1.0, 2.0]
    """))
    result = rvm1("sweep", "s.toml", "--workers", "0", "--out", "out", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "4 runs" in result.stdout and "2 refused, 0 failed" in result.stdout
    assert "\r" not in result.stderr      # not a terminal: no progress frames
