"""A long sweep's memory stays flat in its number of runs: no run's signals are kept.

Measured by counting the bytes Python and numpy hold (tracemalloc) after each run of a
serial Monte Carlo sweep, not by timing.
"""

import dataclasses
import tracemalloc
from pathlib import Path

import pytest

from rvm1.scenarios.sweeps import study as sw
from rvm1.scenarios.sweeps.backend import RunnerBackend
from rvm1.scenarios.sweeps.design import load_sweep

MONTECARLO = Path(__file__).resolve().parents[1] / "scenarios" / "montecarlo_cad.toml"


class _Counting(RunnerBackend):
    """The runner backend, noting the bytes still allocated after each run."""

    def __init__(self):
        super().__init__()
        self.held = []

    def run(self, job, fmu_path, plant):
        out = super().run(job, fmu_path, plant)
        self.held.append(tracemalloc.get_traced_memory()[0])
        return out


@pytest.mark.slow
def test_memory_after_each_run_of_a_serial_sweep_grows_by_its_table_row_only(tmp_path):
    base = load_sweep(MONTECARLO)
    sweep = dataclasses.replace(base, samples=60, overrides={**base.overrides, "duration": 0.05})
    backend = _Counting()
    tracemalloc.start()
    try:
        result = sw.run_sweep(sweep, tmp_path / "out", workers=0, backend=backend,
                              progress=False, summary=False)
    finally:
        tracemalloc.stop()
    assert len(backend.held) == 60 and all(r["status"] == "ok" for r in result.rows)
    # one 0.05 s run records 501 samples of 53 float64 signals (212 kB); what each run may
    # leave is its table row and its perturbed plant's cached terms (~12 kB measured)
    one_run = 501 * 53 * 8
    per_run = (backend.held[-1] - backend.held[19]) / 40
    assert per_run < one_run / 8, per_run
