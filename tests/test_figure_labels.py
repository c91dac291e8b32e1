"""Run names are drawn as written in the figures, never read as matplotlib mathtext.

Issue 26: a run named ``$\\frac{$`` stopped ``rvm1 run`` with a mathtext traceback after
both runs had finished, and no figure was written.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from rvm1.scenarios.reports.results import FIGURE_NAMES, plain_label

CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize("name", ["$\\frac{$", "$x$", "a $ b", "cost $5 and $6", "plain"])
def test_a_label_with_dollars_is_not_mathtext(name):
    from matplotlib import cbook
    assert not cbook.is_math_text(plain_label(name))
    # what matplotlib draws for a label that is not mathtext: the name, dollars included
    from matplotlib.text import Text
    text = Text(text=plain_label(name))
    assert text._preprocess_math(text.get_text()) == (name, False)


@pytest.mark.slow
def test_run_names_with_mathtext_draw_every_figure(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text('fmu = "native"\nduration = 0.02\nstep = 2e-4\nq0_deg = [0, 60, -70, 10, 0]\n'
                    '[[run]]\nname = \'$\\frac{$\'\n[[run]]\nname = "$x$"\n')
    proc = subprocess.run([sys.executable, "-c", CLI, "run", str(path), "--out",
                           str(tmp_path / "out"), "--quiet", "--no-animation"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert all((tmp_path / "out" / name).is_file() for name in FIGURE_NAMES)
