"""Messages of refused input quote the user's values as written (never numpy's
``np.float64(0.998)`` or column-aligned array text), every output file of a verb is checked
before its work starts, and what no verb can prevent (Ctrl-C, a full disk) is a message and
an exit status, not a traceback. Commands that could hang or be signalled run as fresh
processes."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rvm1.cli import main
from rvm1.number_text import quoted

CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


# ------------------------------------------------------------------- quoting values

@pytest.mark.parametrize("value, text", [
    (np.float64(0.998), "0.998"),
    (np.float32(0.5), "0.5"),
    (np.int64(3), "3"),
    (np.array([0.00423, 0.08576422, 0.1016418]), "[0.00423, 0.08576422, 0.1016418]"),
    (np.array([[1.0, 0.0], [0.0, np.nan]]), "[[1.0, 0.0], [0.0, nan]]"),
    ([1, "a", np.float64(2.5)], "[1, 'a', 2.5]"),
    ({"Kp": np.array([1.0, 2.0])}, "{'Kp': [1.0, 2.0]}"),
    ("text", "'text'"),
    (True, "True"),
])
def test_quoted_values_read_as_written(value, text):
    assert quoted(value) == text


def test_quoted_to_digits_rounds_each_number():
    assert quoted(np.array([0.00423, 0.08576422]), 3) == "[0.00423, 0.0858]"


def test_a_repeated_time_stamp_is_quoted_as_a_number(tmp_path, capsys):
    """It printed ``(t = np.float64(0.099), np.float64(0.099))``."""
    t = np.arange(200) * 1e-3
    t[100] = t[99]
    header = "t," + ",".join(f"q{i}" for i in range(1, 6)) + "," + ",".join(
        f"tau{i}" for i in range(1, 6))
    rows = [",".join([repr(float(x))] + ["0.1"] * 10) for x in t]
    data = tmp_path / "rec.csv"
    data.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    assert main(["identify", str(data), "--out", str(tmp_path / "id.toml")]) == 2
    err = capsys.readouterr().err
    assert f"(t = {float(t[99])!r}, {float(t[100])!r})" in err and "np." not in err, err


def test_a_run_spec_of_numpy_values_is_refused_quoting_them():
    from rvm1.scenarios import RunSpec, ScenarioError
    from rvm1.scenarios.spec import check_spec
    with pytest.raises(ScenarioError) as info:
        check_spec(RunSpec(duration=np.float64(-1.5)))
    assert str(info.value) == "duration: expected a finite number > 0, got -1.5"
    with pytest.raises(ScenarioError) as info:
        check_spec(RunSpec(q0=np.array([0.0, np.nan, 0.0, 0.0, 0.0])))
    assert "got [0.0, nan, 0.0, 0.0, 0.0]" in str(info.value)


def test_a_parameter_set_of_numpy_values_is_refused_quoting_them():
    import dataclasses

    from rvm1.parameters import ParameterError, load, validate
    cad = load("cad")
    with pytest.raises(ParameterError) as info:
        validate(dataclasses.replace(cad, gravity=np.array([0.0, np.nan, -9.81])))
    assert "got [0.0, nan, -9.81]" in str(info.value)
    # a waist inertia with I_xx = 0.5: principal moments as a list of numbers
    link = cad.links[0]
    inertia = np.array(link.inertia, dtype=float)
    inertia[0, 0] = 0.5
    bad = dataclasses.replace(cad, links=[dataclasses.replace(link, inertia=inertia)]
                              + list(cad.links[1:]))
    with pytest.raises(ParameterError) as info:
        validate(bad)
    message = str(info.value)
    moments = np.linalg.eigvalsh(inertia)
    assert f"principal moments [{moments[0]:.6g}, {moments[1]:.6g}, {moments[2]:.6g}]" in message
    assert "  " not in message


def test_controller_gains_of_numpy_values_are_refused_quoting_them():
    from rvm1.controllers import ControllerError
    from rvm1.controllers.library import _vector
    with pytest.raises(ControllerError) as info:
        _vector(np.array([1.0, np.inf, 1.0, 1.0, 1.0]), "Kp", "N*m/rad")
    assert "got [1.0, inf, 1.0, 1.0, 1.0]" in str(info.value)


# --------------------------------------------------------- output files, checked first

def _outs(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    return [(tmp_path, "is a folder"), (blocker / "x.toml", "cannot write in"),
            (Path("/proc/rvm1-x.toml"), "cannot write in")]


@pytest.mark.parametrize("case", range(3))
@pytest.mark.parametrize("verb", ["identify", "excite", "export-model"])
def test_an_output_file_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys,
                                                                         verb, case):
    """identify and excite wrote after their work and then died with IsADirectoryError or
    FileNotFoundError (exit 1, a traceback)."""
    out, words = _outs(tmp_path)[case]
    data = tmp_path / "no_such_recording.csv"     # never read: --out is refused first
    argv = {"identify": ["identify", str(data), "--out", str(out)],
            "excite": ["excite", "--out", str(out), "--maxiter", "1"],
            "export-model": ["export-model", "--out", str(out)]}[verb]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"rvm1 {verb}: --out {out}: {words}" in err, err
    assert "optimising" not in err


def test_a_write_failing_after_the_work_is_a_message_and_exit_1(tmp_path, capsys, monkeypatch):
    """A full disk while export-model writes (its --out passed the check): exit 1 naming the
    file, no traceback (what no verb catches itself, rvm1.cli.main maps)."""
    import rvm1.atomic

    def full(path, text):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(rvm1.atomic, "write_text_atomic", full)
    out = tmp_path / "arm.urdf"
    assert main(["export-model", "--out", str(out)]) == 1
    assert capsys.readouterr().err == f"rvm1 export-model: {out}: No space left on device\n"


@pytest.mark.slow
def test_ctrl_c_while_excite_optimises_exits_130_with_a_message(tmp_path):
    """It ended with a KeyboardInterrupt traceback from scipy's optimiser."""
    proc = subprocess.Popen([sys.executable, "-c", CLI, "excite", "--out",
                             str(tmp_path / "e.toml"), "--maxiter", "100000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()                 # the event: the optimiser has started
    assert first.startswith("optimising"), first
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-2000:]
    assert err.strip() == "rvm1 excite: interrupted" and not (tmp_path / "e.toml").exists()


# --------------------------------------------------------------- run names in summary.md

def test_run_names_and_messages_in_summary_md_render_as_text(tmp_path):
    """A run named ``<!--<script>`` hid the rest of summary.md in a comment when rendered,
    ``<a href=...>`` became a link, a ``|`` split its table row. Rendered here by markdown-it
    (CommonMark with tables), an independent renderer."""
    import dataclasses
    from html.parser import HTMLParser

    markdown_it = pytest.importorskip("markdown_it")
    import rvm1
    from rvm1.scenarios import RunSpec
    from rvm1.scenarios.plants import ModelPlant
    from rvm1.scenarios.reports.results import write_summaries

    run = rvm1.run(RunSpec(duration=0.02, step=2e-4), ModelPlant())
    names = ["<!--<script>", "<a href='https://example.com'>x</a> & co", "a|b *c* _d_ `e`",
             "$\\frac{$ [l](u) ~~s~~ \\"]
    results = [dataclasses.replace(run, name=n) for n in names]
    results[-1] = dataclasses.replace(results[-1], status="error",
                                      message="refused: <b>bold</b> | line\nbreak")
    _, md = write_summaries(results, tmp_path, title="<i>t</i>", source="s|`x`.toml")

    class Cells(HTMLParser):
        def __init__(self):
            super().__init__()
            self.tags, self.rows, self.items, self._cell, self._item = [], [], [], None, None

        def handle_starttag(self, tag, attrs):
            self.tags.append(tag)
            if tag == "td":
                self._cell = ""
            if tag == "li":
                self._item = ""

        def handle_endtag(self, tag):
            if tag == "td" and self._cell is not None:
                self.rows.append(self._cell)
                self._cell = None
            if tag == "li":
                self.items.append(self._item)
                self._item = None

        def handle_data(self, data):
            if self._cell is not None:
                self._cell += data
            if self._item is not None:
                self._item += data

        def handle_comment(self, data):
            self.tags.append("comment")

    html = markdown_it.MarkdownIt("commonmark").enable("table").render(md.read_text("utf-8"))
    cells = Cells()
    cells.feed(html)
    assert set(cells.tags) <= {"h1", "p", "table", "thead", "tbody", "tr", "th", "td", "ul",
                               "li"}, html
    first = cells.rows[::9][:4] + cells.rows[36::6][:4]      # the run column of both tables
    assert first == names + names, cells.rows
    assert "<i>t</i>" in html.replace("&lt;", "<").replace("&gt;", ">")
    assert cells.items == [f"{names[-1]}: error: refused: <b>bold</b> | line break"]


# ------------------------------------------------------ results folders, as animate reads them

@pytest.fixture(scope="module")
def results_folder(tmp_path_factory):
    """A results folder of one 20 ms run: summary.json and the run's CSV."""
    import rvm1
    from rvm1.scenarios import RunSpec
    from rvm1.scenarios.plants import ModelPlant
    from rvm1.scenarios.reports.results import write_run_files, write_summaries
    out = tmp_path_factory.mktemp("results")
    run = rvm1.run(RunSpec(duration=0.02, step=2e-4), ModelPlant())
    write_run_files(run, out)
    write_summaries([run], out)
    return out


@pytest.mark.parametrize("name", ["summary.json", "run.csv"])
def test_results_files_with_a_byte_order_mark_are_read(results_folder, tmp_path, name):
    """summary.json with a BOM was refused ("Unexpected UTF-8 BOM")."""
    import shutil

    from rvm1.scenarios.reports.replay import read_tracks
    folder = tmp_path / "r"
    shutil.copytree(results_folder, folder)
    path = folder / name
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    plain, marked = read_tracks(results_folder)[0], read_tracks(folder)[0]
    assert marked.name == plain.name and np.array_equal(marked.q, plain.q)


@pytest.mark.parametrize("content, says", [
    (None, "header only, no data rows"),
    ("\ufefftime".encode("utf-16"), "not readable as a run CSV"),
])
def test_a_run_csv_that_is_no_run_is_refused_saying_why(results_folder, tmp_path, capsys,
                                                        content, says):
    import shutil
    folder = tmp_path / "r"
    shutil.copytree(results_folder, folder)
    csv = folder / "run.csv"
    csv.write_bytes(content if content is not None else csv.read_bytes().splitlines()[0])
    assert main(["animate", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"rvm1 animate: {csv}: " in err and says in err and "usecols" not in err, err


@pytest.mark.slow
def test_limits_too_tight_for_any_excitation_are_one_message_and_exit_1(tmp_path):
    """The verdict (condition number inf, nothing written) without scipy's RuntimeWarning
    (a fresh process: pytest would capture the warning)."""
    out = tmp_path / "e.toml"
    proc = subprocess.run([sys.executable, "-c", CLI, "excite", "--out", str(out),
                           "--range-deg", *["1e-9"] * 5, "--maxiter", "2"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr[-2000:]
    err = proc.stderr
    assert "no usable excitation found: condition number inf" in err and not out.exists()
    assert "Warning" not in err, err
