"""Sweeps users can shape: ranges, truncated normals, physical bounds, --samples."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from rvm1.scenarios.sweeps.backend import RunnerBackend
from rvm1.scenarios.sweeps.design import (SweepError, draw_sample, expand, loads_sweep,
                                         with_samples)

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def sweep_text(perturb: str, extra: str = "", samples: int = 400) -> str:
    return textwrap.dedent(f"""
        [sweep]
        scenario = "{PAPER.as_posix()}"
        run = "cad"
        seed = 11
        samples = {samples}
        {extra}
        [[perturb]]
    """) + textwrap.dedent(perturb)


def parse(tmp_path, perturb, extra="", samples=400):
    return loads_sweep(sweep_text(perturb, extra, samples), tmp_path / "s.toml")


def draws_of(sweep, var):
    return np.array([draw_sample(sweep, s)[var][1] for s in range(sweep.samples)])


def test_uniform_range_draws_fill_low_to_high(tmp_path):
    sweep = parse(tmp_path, 'target = "m[5]"\nabsolute = [0.0, 0.5]\n')
    d = draws_of(sweep, "m[5]")
    assert d.min() >= 0.0 and d.max() <= 0.5
    assert d.min() < 0.01 and d.max() > 0.49        # 400 uniform draws reach both ends
    assert abs(d.mean() - 0.25) < 0.03              # 4 standard errors of the mean


def test_truncated_normal_stays_within_its_bounds_and_is_normal_inside(tmp_path):
    sweep = parse(tmp_path, 'target = "m[3]"\nrelative = 0.1\ndistribution = "normal"\n'
                  'truncate = [-0.05, 0.2]\n')
    d = draws_of(sweep, "m[3]")
    assert d.min() >= -0.05 and d.max() <= 0.2
    assert d.max() > 0.1                            # the long side is used
    # within [-0.05, 0.05] a centred normal is symmetric: as many draws above 0 as below
    inner = d[np.abs(d) < 0.05]
    assert abs(np.mean(inner > 0) - 0.5) < 0.1


def test_plain_relative_uniform_draws_are_unchanged_by_the_new_options(tmp_path):
    sweep = parse(tmp_path, 'target = "m[3]"\nrelative = 0.1\n', samples=3)
    expected = [np.random.default_rng([11, s]).uniform(-0.1, 0.1) for s in range(3)]
    np.testing.assert_array_equal(draws_of(sweep, "m[3]"), expected)


@pytest.mark.parametrize("perturb, message", [
    ('target = "m[1]"\nrelative = 1.5\n', "makes values <= 0"),
    ('target = "m[1]"\nrelative = [-0.1]\n', r"expected \[low, high\]"),
    ('target = "m[1]"\nabsolute = [0.3, 0.1]\n', "low < high"),
    ('target = "m[1]"\nabsolute = [0.0, 0.1]\ndistribution = "normal"\n', "standard deviation"),
    ('target = "m[1]"\nabsolute = 0.01\ndistribution = "normal"\ntruncate = [0.5, 0.6]\n',
     "leaves no room"),
    ('target = "m[1]"\nabsolute = 0.01\ntrunc = [0.5, 0.6]\n', "did you mean 'truncate'"),
])
def test_impossible_distributions_are_refused_before_any_run(tmp_path, perturb, message):
    with pytest.raises(SweepError, match=message):
        parse(tmp_path, perturb)


def prepared(tmp_path, physical):
    fake_fmu = tmp_path / "plant.fmu"       # prepare only passes the path on
    fake_fmu.write_bytes(b"")
    extra = f'fmu = "{fake_fmu.as_posix()}"\nphysical = "{physical}"'
    sweep = parse(tmp_path, 'target = "m[5]"\nabsolute = 0.6\ndistribution = "normal"\n',
                  extra, samples=40)
    return sweep, RunnerBackend().prepare(sweep, expand(sweep))


def test_physical_refuse_records_the_impossible_masses_as_errors(tmp_path):
    _, runs = prepared(tmp_path, "refuse")
    bad = [p for p in runs if p.error]
    assert bad and all("mass" in p.error for p in bad)
    assert all(p.inputs["m[5]"] <= 0 for p in bad)
    assert all(p.inputs["m[5]"] > 0 for p in runs if not p.error)


def test_physical_resample_redraws_only_the_impossible_samples(tmp_path):
    _, refused = prepared(tmp_path, "refuse")
    _, resampled = prepared(tmp_path, "resample")
    assert not any(p.error for p in resampled)
    assert all(p.inputs["m[5]"] > 0 for p in resampled)
    for a, b in zip(refused, resampled):
        if a.error is None:                  # a physical first draw is kept as it is
            assert a.inputs["m[5]"] == b.inputs["m[5]"]


def test_samples_override_keeps_the_first_samples_draws(tmp_path):
    sweep = parse(tmp_path, 'target = "m[3]"\nrelative = 0.1\n', samples=50)
    short = with_samples(sweep, 5)
    assert short.n_runs == 5
    np.testing.assert_array_equal(draws_of(short, "m[3]"), draws_of(sweep, "m[3]")[:5])
    with pytest.raises(SweepError, match="integer >= 1"):
        with_samples(sweep, 0)
