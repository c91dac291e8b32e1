"""The docs/examples scripts run from start to end and write what they say."""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"


@pytest.mark.slow
def test_paper_walkthrough_runs_and_writes_its_files(tmp_path):
    proc = subprocess.run([sys.executable, str(EXAMPLES / "paper_walkthrough.py")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "cad: ok" in proc.stdout and "solid: ok" in proc.stdout
    out = tmp_path / "walkthrough"
    for name in ("joint_errors.png", "cad_run.png", "paper/summary.json", "paper/replay.gif",
                 "rvm1_cad.urdf", "rvm1_cad.xml", "rvm1_cad_payload.urdf"):
        assert (out / name).stat().st_size > 0, name
    urdf = ET.parse(out / "rvm1_cad_payload.urdf").getroot()
    assert [j.get("name") for j in urdf.iter("joint") if j.get("type") == "revolute"] == \
        [f"joint{i}" for i in range(1, 6)]
    assert any(link.get("name") == "payload" for link in urdf.iter("link"))


@pytest.mark.slow
def test_paper_walkthrough_as_a_notebook_shows_its_figures_inline(tmp_path):
    """As a notebook the walkthrough once forced matplotlib's Agg: no figure showed."""
    jupytext = pytest.importorskip("jupytext")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    notebook = jupytext.read(EXAMPLES / "paper_walkthrough.py")
    nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    code = [c for c in notebook.cells if c.cell_type == "code"]
    def shown(cell, kind):
        return [o for o in cell.get("outputs", []) if kind in o.get("data", {})]
    plotting = [c for c in code if ".plot(" in c.source]
    assert plotting and all(shown(c, "image/png") for c in plotting)
    # a result shown as the cell's value is one short line, not its arrays
    (value,) = [o for c in code for o in shown(c, "text/plain")
                if "RunResult" in o["data"]["text/plain"]]
    assert value["data"]["text/plain"].startswith("<RunResult 'solid': ok")
    assert len(value["data"]["text/plain"]) < 200
    assert (tmp_path / "walkthrough" / "paper" / "summary.json").is_file()


def test_run_result_repr_is_short_and_plot_draws_each_joint_with_units():
    import matplotlib
    matplotlib.use("Agg")
    import numpy as np
    from rvm1.scenarios.metrics import RunResult

    t = np.linspace(0, 1, 1001)
    signals = {f"{g}[{i}]": np.full_like(t, 0.1 * i) for g in ("q", "q_ref", "e") for i in range(1, 6)}
    result = RunResult("demo", t, signals, {"rms_joint_error": 0.0123}, "ok", loop="native")
    assert repr(result) == ("<RunResult 'demo': ok, 1001 samples over 1 s, "
                            "RMS joint error 12.3 mrad, native loop>")
    axes = result.plot(["q", "e"])
    assert [a.get_ylabel() for a in axes] == ["q [deg]", "e [deg]"]
    assert len(axes[0].lines) == 10 and len(axes[1].lines) == 5      # q with dashed q_ref
    np.testing.assert_allclose(axes[1].lines[4].get_ydata(), np.degrees(0.5))
    rad = result.plot("e", degrees=False)
    assert rad[0].get_ylabel() == "e [rad]"
    with pytest.raises(ValueError, match=r"no signal group \['tau'\].*'e', 'q', 'q_ref'"):
        result.plot(["tau"])
