"""Test helper: a small results folder of the paper scenario, made without an FMU.

The paper's two runs (cad, solid) at a 0.5 ms step (five times fewer samples than the
paper's 0.1 ms; the wrist roll's sampled-loop limit is 0.66 ms) on the native closed loop
(the C model, no FMU opened; it equals the Python loop to 1e-12, tests/test_native.py),
written by the same ``write_results`` that ``rvm1 run`` uses.
"""

from pathlib import Path

from rvm1.scenarios import run
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.reports.results import write_results

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def paper_results(folder, step=5e-4):
    """Run the paper scenario at ``step`` [s] into ``folder``; returns (folder, results)."""
    scenario = load_scenario(PAPER)
    results = [run(spec.replace(step=step, loop="native")) for spec in scenario.runs]
    assert all(r.status == "ok" for r in results), [r.message for r in results]
    write_results(results, folder, title=scenario.title, source=str(PAPER))
    return Path(folder), results


_SHARED = {}


def shared_paper_run(tmp_path_factory):
    """One :func:`paper_results` (folder, results) per test session (the replay, report and
    outputs tests read it; a test that changes files copies the folder first)."""
    if "run" not in _SHARED:
        _SHARED["run"] = paper_results(tmp_path_factory.mktemp("paper"))
    return _SHARED["run"]


def shared_paper_results(tmp_path_factory):
    """The folder of :func:`shared_paper_run`."""
    return shared_paper_run(tmp_path_factory)[0]
