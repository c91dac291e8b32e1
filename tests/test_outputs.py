"""The figures and views of ``rvm1 run`` are the same drawn here or half in a forked worker."""

import os

import pytest

from rvm1.scenarios.reports import drawing as outputs
from rvm1.scenarios.reports.drawing import can_fork, write_figures_and_views
from rvm1.scenarios.reports.results import FIGURE_NAMES

from results_fixture import shared_paper_run

needs_fork = pytest.mark.skipif(not can_fork(), reason="a forked worker needs Linux, two "
                                                      "cores and no other thread")


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The shared paper run, its folder copied (these tests rewrite its views)."""
    import shutil
    folder, results = shared_paper_run(tmp_path_factory)
    return shutil.copytree(folder, tmp_path_factory.mktemp("views") / "paper"), results


def drawn(results, folder, **kwargs) -> dict:
    views = write_figures_and_views(results, folder, paper=True, **kwargs)
    assert not views["notes"], views["notes"]
    files = views["figures"] + [views["animation"], views["page"]]
    return {p.name: p.read_bytes() for p in files}


@needs_fork
@pytest.mark.slow
def test_forked_worker_draws_the_same_files_as_one_process(paper):
    folder, results = paper
    here = drawn(results, folder, parallel=False)
    forked = drawn(results, folder, parallel=True)
    assert set(here) == set(FIGURE_NAMES) | {"replay.gif", "index.html"}
    assert [name for name in here if here[name] != forked[name]] == []


_PARENT, _REAL_WORKER = os.getpid(), outputs._worker_part


def _dies_in_the_worker(*args):      # module level: the pool pickles it by name
    if os.getpid() != _PARENT:
        os._exit(9)                  # as if killed: no exception, no result
    return _REAL_WORKER(*args)


@needs_fork
@pytest.mark.slow
def test_a_worker_that_dies_leaves_every_file_written(paper, monkeypatch):
    folder, results = paper
    for name in FIGURE_NAMES:
        (folder / name).unlink()
    monkeypatch.setattr(outputs, "_worker_part", _dies_in_the_worker)
    files = drawn(results, folder, parallel=True)
    assert set(files) == set(FIGURE_NAMES) | {"replay.gif", "index.html"}


def test_figures_are_selected_by_name_and_an_unknown_name_is_refused(paper, tmp_path):
    from rvm1.scenarios.reports.results import write_figures
    _, results = paper
    written = write_figures(results, tmp_path, names=FIGURE_NAMES[1:2])
    assert [p.name for p in written] == [FIGURE_NAMES[1]]
    assert sorted(p.name for p in tmp_path.iterdir()) == [FIGURE_NAMES[1]]
    with pytest.raises(ValueError, match="names: no figure.*fig99"):
        write_figures(results, tmp_path, names=("fig99.png",))


def test_envelope_keeps_each_pixel_columns_extremes_and_both_ends():
    import numpy as np
    from rvm1.scenarios.reports.views import envelope
    rng = np.random.default_rng(3)
    y = np.cumsum(rng.normal(size=150_001))
    y[77_777] = 1e3                                        # a spike a figure must show
    idx = envelope(y, 770)
    assert idx[0] == 0 and idx[-1] == y.size - 1 and np.all(np.diff(idx) > 0)
    assert len(idx) < y.size / 40
    per = y.size // 770
    for b in range(0, y.size // per, 37):                  # every 37th column, checked apart
        run = slice(b * per, (b + 1) * per)
        kept = idx[(idx >= run.start) & (idx < run.stop)]
        assert y[kept].min() == y[run].min() and y[kept].max() == y[run].max()
    assert 77_777 in idx
    assert envelope(y[:5000], 770) == slice(None)          # few samples a column: all drawn


def test_column_block_is_a_view_of_consecutive_columns_and_a_copy_otherwise():
    import numpy as np
    from rvm1.scenarios.metrics import column_block
    Y = np.arange(60.0).reshape(10, 6)
    view = column_block([Y[:, 1], Y[:, 2], Y[:, 3:5]])
    assert np.shares_memory(view, Y) and not view.flags.writeable
    np.testing.assert_array_equal(view, Y[:, 1:5])
    copy = column_block([Y[:, 1], Y[:, 3]])                # not consecutive
    assert not np.shares_memory(copy, Y)
    np.testing.assert_array_equal(copy, Y[:, [1, 3]])
    apart = column_block([np.arange(3.0), np.arange(3.0)])  # two arrays
    np.testing.assert_array_equal(apart, [[0, 0], [1, 1], [2, 2]])
