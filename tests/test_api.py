"""The documented Python API: docs/api.md's examples run, and RunResult's views agree."""

from __future__ import annotations

import doctest
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_api_page_examples_run_as_doctests(monkeypatch):
    monkeypatch.chdir(ROOT)            # the page's paths are relative to the repository
    failed, attempted = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False,
                                         optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert attempted > 30 and failed == 0


def test_import_rvm1_loads_no_numerics_until_a_name_is_used():
    import subprocess
    import sys
    code = ("import sys, rvm1; print(sorted(m for m in ('numpy', 'control', 'scipy', 'fmpy') "
            "if m in sys.modules)); rvm1.load; print('numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120).stdout.split("\n")
    assert out[:2] == ["[]", "True"]


def test_top_level_exports_are_the_documented_objects():
    import rvm1
    from rvm1.controllers.plant import plant_system
    from rvm1.parameters import load
    from rvm1.scenarios import config, load_scenario, loop
    assert rvm1.load is load and rvm1.plant_system is plant_system
    assert rvm1.load_scenario is load_scenario is config.load_scenario and rvm1.run is loop.run
    with pytest.raises(AttributeError):
        rvm1.no_such_name


@pytest.fixture(scope="module")
def result():
    import rvm1
    from rvm1.scenarios import ModelPlant, RunSpec
    return rvm1.run(RunSpec(duration=0.02, step=2e-4), ModelPlant())


def test_records_and_table_hold_the_same_columns_as_the_signals(result):
    table, records = result.table(), result.to_records()
    assert list(table) == ["time", *result.signals] == list(records.dtype.names)
    for name, column in table.items():
        np.testing.assert_array_equal(records[name], column)


def test_saved_result_loads_back_equal_and_is_written_atomically(result, tmp_path):
    from rvm1.scenarios import RunResult
    path = result.save(tmp_path / "r.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]       # no temporary left over
    back = RunResult.load(path)
    assert (back.name, back.status, back.message, back.spec) == \
        (result.name, result.status, result.message, result.spec)
    np.testing.assert_array_equal(back.time, result.time)
    assert back.signals.keys() == result.signals.keys()
    for k, v in result.metrics.items():
        assert back.metrics[k] == v or (isinstance(v, float) and math.isnan(v)
                                        and math.isnan(back.metrics[k]))


def test_loading_a_file_that_is_not_a_result_says_so(tmp_path):
    from rvm1.scenarios import RunResult
    np.savez(tmp_path / "x.npz", meta=np.array('{"format": "other"}'))
    with pytest.raises(ValueError, match="not a RunResult file"):
        RunResult.load(tmp_path / "x.npz")


def test_to_pandas_is_a_dataframe_or_says_pandas_is_missing(result):
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install pandas"):
            result.to_pandas()
        return
    frame = result.to_pandas()
    np.testing.assert_array_equal(frame.index.to_numpy(), result.time)
    np.testing.assert_array_equal(frame["q[3]"].to_numpy(), result.signals["q[3]"])


def test_plant_system_outputs_match_the_fmu_output_function():
    """The named outputs are those of rvm1.fmu_interface.outputs, the plant FMUs' source."""
    import rvm1
    from rvm1.fmu_interface import outputs
    robot = rvm1.load("solid")
    plant = rvm1.plant_system(robot)
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-1, 1, 5), rng.uniform(-1, 1, 5)
    y = dict(zip(plant.output_labels, plant.output(0.0, np.concatenate([q, qd]), np.zeros(5))))
    ref = outputs(robot, q, qd, np.zeros(5))
    for group in ("q", "qd", "p", "rpy", "G"):
        for k, value in enumerate(ref[group]):
            assert y[f"{group}[{k + 1}]"] == pytest.approx(value, abs=1e-14)
    short = rvm1.plant_system(robot, outputs=("p",))
    assert short.output_labels == ["p[1]", "p[2]", "p[3]"]
