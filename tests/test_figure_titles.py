"""Figures of a user's own scenario do not claim to be the paper's; paper.toml's do."""

from __future__ import annotations

from pathlib import Path

import pytest

from rvm1.scenarios import ModelPlant, RunSpec, run
from rvm1.scenarios.cli import is_paper_scenario
from rvm1.scenarios.reports.results import write_results


@pytest.fixture(scope="module")
def result():
    return run(RunSpec(duration=0.01, step=2e-4), ModelPlant())


def titles(monkeypatch, result, out, paper):
    """The title of each figure as it is rendered."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    seen = []
    original = FigureCanvasAgg.draw

    def record(canvas, *args, **kwargs):
        seen.append(canvas.figure.axes[0].get_title())
        return original(canvas, *args, **kwargs)

    monkeypatch.setattr(FigureCanvasAgg, "draw", record)
    write_results([result], out, paper=paper)
    return seen


@pytest.mark.slow
def test_own_scenario_figures_do_not_cite_the_paper(monkeypatch, result, tmp_path):
    seen = titles(monkeypatch, result, tmp_path, paper=False)
    assert len(seen) == 4 and not any("paper" in t for t in seen)


@pytest.mark.slow
def test_paper_scenario_figures_cite_the_paper_figures(monkeypatch, result, tmp_path):
    seen = titles(monkeypatch, result, tmp_path, paper=True)
    citing = [t for t in seen if "cf. paper Fig." in t]
    # the paper has Fig. 10, 12 and 13; the all-joints error figure is the project's own
    assert len(citing) == 3 and set(seen) - set(citing) == {"Joint errors, all joints"}


def test_only_the_shipped_paper_toml_is_the_paper_scenario(tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
    copy = tmp_path / "paper.toml"
    copy.write_text(shipped.read_text())
    assert is_paper_scenario(shipped) and not is_paper_scenario(copy)


def test_run_names_with_mathtext_are_drawn_literally(result, tmp_path):
    """A run named ``$\\frac{$`` once stopped the figures with a mathtext traceback."""
    import dataclasses

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from rvm1.scenarios.reports.results import FIGURE_NAMES, write_figures
    odd = [dataclasses.replace(result, name=n) for n in (r"$\frac{$", "a $x$ b")]
    labels = []
    original = FigureCanvasAgg.draw

    def record(canvas, *args, **kwargs):
        out = original(canvas, *args, **kwargs)
        legend = canvas.figure.axes[0].get_legend()
        labels.append([t.get_text() for t in legend.get_texts()])
        return out

    FigureCanvasAgg.draw = record
    try:
        written = write_figures(odd, tmp_path)
    finally:
        FigureCanvasAgg.draw = original
    assert [p.name for p in written] == list(FIGURE_NAMES)
    # escaped for mathtext, so shown as typed
    assert all(texts[-2:] == [r"\$\frac{\$", r"a \$x\$ b"] for texts in labels), labels
