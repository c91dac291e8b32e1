"""rvm1 export-model: a bad --out or parameter set is a message naming it and exit 2, never
a traceback, and nothing is written."""

import subprocess
import sys

import pytest


def _export_model(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rvm1.cli", "export-model", *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


@pytest.mark.parametrize("out, words", [("{tmp}", "is a folder"), ("/proc/rvm1.urdf", "cannot write"),
                                        ("{tmp}/afile/rvm1.urdf", "cannot write")])
def test_an_out_that_cannot_be_written_is_refused_naming_it(tmp_path, out, words):
    (tmp_path / "afile").write_text("")
    out = out.format(tmp=tmp_path)
    proc = _export_model("--params", "cad", "--out", out, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert f"--out {out}" in proc.stderr and words in proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_a_bad_parameter_set_exits_two_naming_the_file(tmp_path):
    (tmp_path / "bad.toml").write_text("[links.waist]\nmass = -1\n")
    proc = _export_model("--params", "bad.toml", "--out", "x.urdf", cwd=tmp_path)
    assert proc.returncode == 2 and "bad.toml" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.urdf").exists()
