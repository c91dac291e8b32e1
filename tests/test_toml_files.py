"""The one checked reader of scenario, sweep and parameter files (``rvm1._toml``).

UTF-8 with or without a byte-order mark is read; UTF-16 (with or without a mark), other
bytes and binary files are refused naming the file, and every verb turns that into a
message and exit 2, never a traceback (issue 26).
"""

from __future__ import annotations

import codecs
import subprocess
import sys
from pathlib import Path

import pytest

from rvm1.parameters import ParameterError, load
from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.spec import ScenarioError
from rvm1.scenarios.sweeps.design import SweepError, load_sweep

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
CAD = ROOT / "fmu_src" / "rvm1" / "data" / "cad.toml"
CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


def _sweep_text() -> str:
    return f'[sweep]\nscenario = "{PAPER.as_posix()}"\nrun = "cad"\n[grid]\nkp_scale = [1.0, 2.0]\n'


#: (reader, its error class, a good document of its kind)
READERS = {
    "scenario": (load_scenario, ScenarioError, lambda: PAPER.read_text(encoding="utf-8")),
    "sweep": (load_sweep, SweepError, _sweep_text),
    "parameters": (load, ParameterError, lambda: CAD.read_text(encoding="utf-8")),
}

#: Encodings that are not UTF-8, as an editor would save the file, and what the message says.
REFUSED = {
    "utf-16": (lambda t: t.encode("utf-16"), "UTF-16"),
    "utf-16-le, no mark": (lambda t: t.encode("utf-16-le"), "NUL bytes"),
    "utf-32": (lambda t: t.encode("utf-32"), "UTF-32"),
    "latin-1": (lambda t: ("# Ma\u00dfe\n" + t).encode("latin-1"), "byte 0xdf on line 1"),
    "binary": (lambda t: bytes(range(256)) * 4, "NUL bytes"),
}


def _same(a, b) -> bool:
    """Equal parse results (a scenario's ``source`` names its file, which differs)."""
    if hasattr(a, "runs"):
        return [r.replace(source="") for r in a.runs] == [r.replace(source="") for r in b.runs]
    if hasattr(a, "grid"):
        return (a.grid, a.scenario, a.run) == (b.grid, b.scenario, b.run)
    from rvm1.parameters import to_toml
    return to_toml(a) == to_toml(b)


@pytest.mark.parametrize("kind", READERS)
def test_a_byte_order_mark_reads_as_the_plain_file(kind, tmp_path):
    reader, _, text = READERS[kind]
    plain, marked = tmp_path / "plain.toml", tmp_path / "marked.toml"
    plain.write_bytes(text().encode("utf-8"))
    marked.write_bytes(codecs.BOM_UTF8 + text().encode("utf-8"))
    assert _same(reader(plain), reader(marked))


@pytest.mark.parametrize("encoding", REFUSED)
@pytest.mark.parametrize("kind", READERS)
def test_other_encodings_are_refused_naming_the_file(kind, encoding, tmp_path):
    reader, error, text = READERS[kind]
    encode, says = REFUSED[encoding]
    path = tmp_path / "odd.toml"
    path.write_bytes(encode(text()))
    with pytest.raises(error) as info:
        reader(path)
    message = str(info.value)
    assert message.startswith(f"{path}: not UTF-8 text") and says in message
    assert "save it as UTF-8" in message


@pytest.mark.parametrize("kind", READERS)
def test_parse_errors_have_one_format(kind, tmp_path):
    reader, error, _ = READERS[kind]
    path = tmp_path / "broken.toml"
    path.write_text("[table\n", encoding="utf-8")
    with pytest.raises(error, match=rf"^{path}: not valid TOML: .*line 1"):
        reader(path)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(error, match=rf"^{folder}: is a folder"):
        reader(folder)


def _rvm1(*args, cwd=None):
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


@pytest.mark.slow
@pytest.mark.parametrize("argv, named", [
    (lambda p: ["run", p["scenario"], "--out", p["dir"] / "out"], "scenario"),
    (lambda p: ["sweep", p["sweep"], "--out", p["dir"] / "out", "--workers", "0"], "sweep"),
    (lambda p: ["fk", "--params", p["parameters"], "--q", "0", "0", "0", "0", "0"],
     "parameters"),
    # a parameter file named by a scenario is read before any run starts
    (lambda p: ["run", p["uses"], "--out", p["dir"] / "out"], "parameters"),
], ids=["run", "sweep", "fk", "run-parameters"])
def test_verbs_refuse_utf16_files_with_a_message_and_exit_2(argv, named, tmp_path):
    paths = {"dir": tmp_path}
    for kind, (_, _, text) in READERS.items():
        paths[kind] = tmp_path / f"{kind}16.toml"
        paths[kind].write_bytes(text().encode("utf-16"))
    paths["uses"] = tmp_path / "uses.toml"
    paths["uses"].write_text(
        PAPER.read_text(encoding="utf-8").replace('plant_params = "cad"',
                                                  f'plant_params = "{paths["parameters"].name}"'),
        encoding="utf-8")
    proc = _rvm1(*argv(paths))
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert f"{paths[named].name}: not UTF-8 text (it is UTF-16)" in proc.stderr
    assert not (tmp_path / "out").exists()          # refused before a folder was made
