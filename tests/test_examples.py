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
    for name in ("joint_errors.png", "paper/summary.json", "paper/replay.gif",
                 "rvm1_cad.urdf", "rvm1_cad.xml", "rvm1_cad_payload.urdf"):
        assert (out / name).stat().st_size > 0, name
    urdf = ET.parse(out / "rvm1_cad_payload.urdf").getroot()
    assert [j.get("name") for j in urdf.iter("joint") if j.get("type") == "revolute"] == \
        [f"joint{i}" for i in range(1, 6)]
    assert any(link.get("name") == "payload" for link in urdf.iter("link"))
