"""Results folder of a scenario: per-run data files, figures (paper Fig. 10, 12, 13), summaries.

Files written into ``out``:

* ``<run>.npz`` - every signal of :class:`RunResult` at every sample (full rate, float64
  bit for bit), plus ``time``, compressed (byte planes of sample differences, deflate),
  the errors recomputed on reading; read it back with :func:`read_npz`;
* ``<run>.csv`` - the same columns for people, decimated: every ``record_every``-th sample
  and the last one; the header gives each column's SI unit as FMI spells it, ``q[1] [rad]``,
  ``tau[1] [N.m]`` (:mod:`rvm1.units`); :func:`read_csv` returns the columns by name
  without the unit;
* ``fig10_joint_angles.png``, ``fig12_joint_errors_234.png``, ``fig12_joint_errors_all.png``,
  ``fig13_tool_error.png`` - every run overlaid and labelled (degrees and millimetres);
* ``summary.json`` (machine-readable, NaN written as null) and ``summary.md``; their
  metrics come from the full-rate data.

Every file is replaced atomically (:func:`rvm1.scenarios.durable.atomic_write`), so
``rvm1 run`` can write each run's files and the summaries as the run finishes.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from rvm1.number_text import shown
from rvm1.parameters import JOINT_LABELS, N_JOINTS
from rvm1.units import signal_unit

from .planes import PLANES_FORMAT, from_planes, planes
from .views import envelope, run_colour
from ..durable import atomic_write
from ..metrics import METRIC_NAMES, RunResult

__all__ = ["FIGURE_NAMES", "plain_label", "write_results", "write_run_files", "write_csv", "write_summaries",
           "write_figures", "read_csv", "write_npz", "read_npz", "csv_name", "npz_name",
           "default_record_every", "summary_rows", "summary_document"]

_JOINT_LABEL = tuple(label.replace(" ", " (", 1) + ")" for label in JOINT_LABELS)   # "φ1 (waist)"

_UNIT_SUFFIX = re.compile(r"^(.*?) \[[^\]]*\]$")



def default_record_every(step: float) -> int:
    """Decimation of the CSV for communication step ``step`` [s]: samples 1 ms apart or closer."""
    return max(1, int(math.floor(1e-3 / step + 1e-9)))


def _stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def csv_name(name: str) -> str:
    """File name of a run's CSV (the run name with unsafe characters replaced)."""
    return _stem(name) + ".csv"


def npz_name(name: str) -> str:
    """File name of a run's full-rate ``.npz`` (next to its CSV)."""
    return _stem(name) + ".npz"


def decimated_rows(n_samples: int, record_every: int) -> np.ndarray:
    """Sample indices kept in the CSV: ``0, N, 2N, ...`` and the last sample."""
    if not (isinstance(record_every, int) and not isinstance(record_every, bool)
            and record_every >= 1):
        raise ValueError(f"record_every: expected a whole number >= 1, got {record_every!r}")
    rows = np.arange(0, n_samples, record_every)
    if n_samples and rows[-1] != n_samples - 1:
        rows = np.append(rows, n_samples - 1)
    return rows


def write_csv(result: RunResult, path, record_every: int = 1) -> Path:
    """The time series of one run as CSV (``time`` first), every ``record_every``-th sample.

    The header names each column with its unit (``q[1] [rad]``); values are written with
    17 significant digits, so a CSV sample equals the recorded one exactly.
    """
    path = Path(path)
    names = list(result.signals)
    rows = decimated_rows(result.time.size, record_every)
    data = np.column_stack([result.time[rows]] + [result.signals[n][rows] for n in names])
    header = [f"{n} [{signal_unit(n)}]" if signal_unit(n) else n for n in ["time"] + names]
    with atomic_write(path, newline="") as fh:
        fh.write(",".join(header) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    return path


def read_csv(path) -> dict:
    """A CSV written by :func:`write_csv` as ``{column: ndarray}`` (names without units)."""
    with Path(path).open(encoding="utf-8-sig") as fh:     # with or without a BOM
        header = next(csv.reader(fh))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    names = [(_UNIT_SUFFIX.match(h) or [None, h])[1] for h in header]
    return {name: data[:, k] for k, name in enumerate(names)}


#: Signals a ``.npz`` leaves out because :func:`read_npz` recomputes them exactly (the
#: same float64 subtraction the run made): joint error ``e[i] = q_ref[i] - q[i]`` and tool
#: error ``e_p[k] = p_ref[k] - p[k]``.
_DERIVED = {"e": ("q_ref", "q"), "e_p": ("p_ref", "p")}


def _derived(name: str):
    """``(minuend, subtrahend)`` names of a signal :data:`_DERIVED` recomputes, or None."""
    group, _, index = name.partition("[")
    pair = _DERIVED.get(group)
    return None if pair is None or not index else tuple(f"{g}[{index}" for g in pair)


def write_npz(result: RunResult, path) -> Path:
    """Every signal of one run at every sample, float64 exactly as recorded, as a
    compressed ``.npz`` (read it with :func:`read_npz`).

    Members: ``time`` and the signal names (``q[1]``, ``tau[3]``, ...), each the byte
    planes of a float64 signal of shape (K,) (:func:`~.planes.planes`: uint8, shape
    (8, K); the member ``__format__`` says so), deflate level 1; the errors ``e[i]`` and ``e_p[k]``
    are left out, :func:`read_npz` recomputes them bit for bit from the signals kept;
    ``__units__`` holds ``"name=unit"`` strings, one per signal and in the run's order,
    the recomputed ones included. A 15 s run's samples (cad set, 0.1 ms): 12.5 MB where
    deflate of the raw float64 gave 21.1 MB, in 0.7x its CPU time (higher deflate levels
    take 1.5-3x the time and save under 3 %; lzma saves less and takes 10x the time).
    ``np.load`` alone sees the planes, not the values.
    """
    import zipfile

    path = Path(path)
    arrays = {"time": result.time, **result.signals}
    units = np.array([f"{n}={signal_unit(n)}" for n in arrays])
    with atomic_write(path, "wb") as fh:
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            def member(name, array):
                with zf.open(name + ".npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array(out, array, allow_pickle=False)
            member("__format__", np.array(PLANES_FORMAT))
            member("__units__", units)
            for name, values in arrays.items():
                if not (_derived(name) and all(k in arrays for k in _derived(name))):
                    member(name, planes(values))
    return path


def read_npz(path, with_units: bool = False, names=None):
    """A run's full-rate file as ``{signal: ndarray (K,)}`` (``time`` first).

    Signals the file leaves out because they are differences of two it keeps (the errors
    ``e[i]``, ``e_p[k]``, see :func:`write_npz`) are recomputed, so the dict is the run's
    :attr:`~rvm1.scenarios.metrics.RunResult.signals` in their order, bit for bit.

    Parameters
    ----------
    path : str or Path
        A ``<run>.npz`` written by :func:`write_npz` (``rvm1 run`` writes one per run), or
        by an earlier rvm1 (plain float64 members).
    with_units : bool
        Also return ``{signal: unit}``.
    names : iterable of str, optional
        Only these signals (those the file has), decoding no other.

    Returns
    -------
    dict, or (dict, dict) with ``with_units``
    """
    with np.load(path, allow_pickle=False) as z:
        units = dict(u.split("=", 1) for u in z["__units__"]) if "__units__" in z.files else {}
        stored = [k for k in z.files if k not in ("__units__", "__format__")]
        if names is not None:
            names = set(names)
            needed = names | {k for n in names - set(stored) for k in (_derived(n) or ())}
            stored = [k for k in stored if k in needed]
        stored_format = str(z["__format__"]) if "__format__" in z.files else None
        if stored_format not in (None, PLANES_FORMAT):
            raise ValueError(f"{path}: npz format {stored_format!r} is not one this rvm1 reads "
                             f"(expected {PLANES_FORMAT!r}, or none: plain float64 members)")
        as_planes = stored_format == PLANES_FORMAT
        data = {k: from_planes(z[k]) if as_planes else z[k] for k in stored}
    for name in units:
        pair = _derived(name)
        if name not in data and pair and all(k in data for k in pair):
            data[name] = data[pair[0]] - data[pair[1]]
    if names is not None:
        data = {n: v for n, v in data.items() if n in names}
    order = [n for n in units if n in data] + [n for n in data if n not in units]
    data = {n: data[n] for n in order}
    return (data, units) if with_units else data


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _set_name(params):
    """A parameter set as the summary names it: its name or path (a Robot by its name)."""
    return getattr(params, "name", params)


def summary_rows(results) -> list[dict]:
    """One dict per run: name, status, message, plant/controller/model, every metric."""
    rows = []
    for r in results:
        spec = r.spec
        plant = _set_name(spec.plant_params) if spec else None
        row = {"name": r.name, "status": r.status, "message": r.message,
               "plant_params": plant,
               "controller": spec.controller if spec else None,
               "controller_model": (_set_name(spec.controller_model) or plant) if spec else None,
               "csv": csv_name(r.name) if r.time.size else None,
               "npz": npz_name(r.name) if r.time.size else None,
               "wall_time_s": r.timing.get("total")}
        row.update({k: _json_value(r.metrics[k]) for k in METRIC_NAMES})
        rows.append(row)
    return rows


#: Characters that start Markdown markup inside a line: emphasis, code, links, HTML (a run
#: named ``<!--`` hid the rest of summary.md as a comment, ``<a href=...>`` was a live
#: link), table cells, strike-through, math (GitHub), entities.
_MARKDOWN_MARKUP = frozenset("\\`*_[]<>|~$&")


def markdown_text(text) -> str:
    """``text`` shown as written in a Markdown line or table cell (summary.md): each markup
    character escaped with a backslash (CommonMark), line breaks made spaces."""
    return "".join("\\" + c if c in _MARKDOWN_MARKUP else c
                   for c in " ".join(str(text).splitlines()))


def _markdown(title, rows, source):
    md = markdown_text
    lines = [f"# {md(title)}", "", f"Scenario: {md(source)}", "",
             "Joint error e = q_ref − q, tool error = |p_ref − p| with p_ref the tool point at "
             "q_ref. Settling: every joint within max(2 % of its move, 1 mrad) of the final "
             "reference until the end ('-': not settled within the run).", "",
             "| run | status | RMS joint err [mrad] | max joint err [mrad] | final joint err [mrad] "
             "| RMS tool err [mm] | max tool err [mm] | final tool err [mm] | settling [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {md(r['name'])} | {r['status']} | {shown(r['rms_joint_error'], 1e3)} | "
            f"{shown(r['max_joint_error'], 1e3)} | {shown(r['final_joint_error'], 1e3)} | "
            f"{shown(r['rms_tool_error'], 1e3)} | {shown(r['max_tool_error'], 1e3)} | "
            f"{shown(r['final_tool_error'], 1e3)} | {shown(r['settling_time'])} |")
    lines += ["", "Per joint (RMS / max error [mrad], peak |τ| [N·m]):", "",
              "| run | " + " | ".join(f"joint {i}" for i in range(1, 6)) + " |",
              "|---|" + "---|" * 5]
    for r in rows:
        cells = [f"{shown(r[f'rms_joint_error[{i}]'], 1e3)} / {shown(r[f'max_joint_error[{i}]'], 1e3)}"
                 f" / {shown(r[f'peak_torque[{i}]'])}" for i in range(1, 6)]
        lines.append(f"| {md(r['name'])} | " + " | ".join(cells) + " |")
    notes = [f"- {md(r['name'])}: {r['status']}: {md(r['message'])}" for r in rows if r["message"]]
    if notes:
        lines += ["", "Messages:", ""] + notes
    return "\n".join(lines) + "\n"


_DPI = 110
_WIDTH, _LEFT, _RIGHT = 8.0, 0.11, 0.98      # figure width [in], axes' edges [fraction]
#: Pixel columns of the figures' axes: what :func:`~.views.envelope` draws a line on.
_AXIS_COLUMNS = round(_WIDTH * _DPI * (_RIGHT - _LEFT))

#: The figure files of a results folder, in the order :func:`write_figures` writes them.
FIGURE_NAMES = ("fig10_joint_angles.png", "fig12_joint_errors_all.png",
                "fig12_joint_errors_234.png", "fig13_tool_error.png")


def plain_label(text: str) -> str:
    """``text`` shown as written in a matplotlib label or title.

    matplotlib reads a pair of ``$`` as mathtext: a run named ``$x$`` would be typeset,
    and one named ``$\\frac{$`` stops the figure with a parse error. An escaped ``\\$``
    is drawn as a dollar sign, and a string without an unescaped pair is not mathtext.
    """
    return text.replace("$", r"\$")


def write_figures(results, out, paper: bool = False, names=FIGURE_NAMES) -> list[Path]:
    """The figures of every run with samples, overlaid; returns the files written.

    ``paper=True`` (the shipped ``paper.toml``) titles them with the paper figure they
    reproduce; ``names`` (of :data:`FIGURE_NAMES`) selects the figures to write.
    """
    out = Path(out)
    done = [r for r in results if r.time.size]
    unknown = set(names) - set(FIGURE_NAMES)
    if unknown:
        raise ValueError(f"names: no figure {sorted(unknown)}; the figures are {FIGURE_NAMES}")
    if not done:
        return []
    # Figures on their own Agg canvas, not pyplot's: the caller's backend (a notebook's
    # inline one) stays as it was
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image


    deg, mm = 180 / math.pi, 1e3
    figures = {}     # axes count -> (figure, axes): matplotlib's axes and ticks cost more
                     # to make than to draw, so figures of the same layout share them

    def drawn(r, signal, scale):
        """Times and scaled values of the samples that draw ``signal`` (:func:`envelope`)."""
        values = r.signals[signal]
        idx = envelope(values, _AXIS_COLUMNS)
        return r.time[idx], values[idx] * scale

    def stacked(name, title, key, indices, scale, ylabel, reference=None):
        """One axis per signal index, every run overlaid (the paper's figure layout)."""
        if name not in names:
            return None
        n = len(indices)
        if n not in figures:
            # Fixed margins in inches instead of tight_layout: the layout pass measured
            # every text box and took half the figures' time; these labels fit the margins.
            height = 2.2 * n + 1
            fig = Figure(figsize=(_WIDTH, height), dpi=_DPI)
            FigureCanvasAgg(fig)
            figures[n] = fig, fig.subplots(
                n, 1, sharex=True, gridspec_kw=dict(left=_LEFT, right=_RIGHT, top=1 - 0.4 / height,
                                                    bottom=0.55 / height, hspace=0.12))
            for ax in figures[n][1]:
                # fixed label places (clear of 7-character tick labels), which also lines
                # the y labels up: matplotlib's own placing measures every tick label of
                # every shared axis, a tenth of the figure's time
                ax.yaxis.set_label_coords(-0.08, 0.5)
                ax.xaxis.set_label_coords(0.5, -0.14)
                ax.grid(True, alpha=0.3)
        fig, axes = figures[n]
        for ax, i in zip(axes, indices):
            for line in list(ax.lines):
                line.remove()
            if reference:
                ax.plot(*drawn(done[0], f"{reference}[{i + 1}]", scale), "k--", lw=1,
                        label="reference")
            for k, r in enumerate(done):      # the runs' colours of the page and the replay
                ax.plot(*drawn(r, f"{key}[{i + 1}]", scale), lw=1.2, color=run_colour(k),
                        label=plain_label(r.name))
            ax.relim()
            ax.autoscale_view()
            ax.set_ylabel(ylabel(i))
        axes[0].legend(fontsize=8)
        # y given: matplotlib otherwise measures every tick label to lift the title over
        # any above the axes (there are none here, so it lands at 1.0 either way)
        axes[0].set_title(title, y=1.0)
        axes[-1].set_xlabel("time [s]")
        path = out / name
        fig.canvas.draw()
        # RGB, not matplotlib's RGBA: the figures are opaque, and the PNG encoder (a fifth
        # of the drawing time) then has a quarter fewer bytes to filter and deflate
        image = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3])
        with atomic_write(path, "wb") as fh:
            image.save(fh, format="png", compress_level=1, dpi=(_DPI, _DPI))
        return path

    def joint_error_label(i):
        return f"e {_JOINT_LABEL[i].split()[0]} [deg]"

    def cf(figure):   # only the paper's own scenario is compared with the paper's figures
        return f" (cf. paper Fig. {figure})" if paper else ""

    written = [
        stacked(FIGURE_NAMES[0], "Joint angles" + cf(10), "q", range(N_JOINTS), deg,
                lambda i: f"{_JOINT_LABEL[i]} [deg]", reference="q_ref"),
        stacked(FIGURE_NAMES[1], "Joint errors, all joints", "e", range(N_JOINTS), deg,
                joint_error_label),
        stacked(FIGURE_NAMES[2], "Joint errors θ2, θ3, θ4" + cf(12), "e",
                (1, 2, 3), deg, joint_error_label),
        stacked(FIGURE_NAMES[3], "Tool position error" + cf(13), "e_p", range(3),
                mm, lambda k: f"e_{'xyz'[k]} [mm]"),
    ]
    return [path for path in written if path is not None]


def summary_document(results, title: str = "rvm1 scenario", source: str = "") -> dict:
    """What ``summary.json`` holds: title, scenario file, metric names, :func:`summary_rows`."""
    return {"title": title, "scenario": source, "metric_names": list(METRIC_NAMES),
            "runs": summary_rows(results)}


def write_summaries(results, out, title: str = "rvm1 scenario", source: str = "") -> tuple:
    """``summary.json`` and ``summary.md`` of ``results``; returns their paths."""
    out = Path(out)
    document = summary_document(results, title, source)
    js, md = out / "summary.json", out / "summary.md"
    with atomic_write(js) as fh:
        fh.write(json.dumps(document, indent=2, allow_nan=False))
    with atomic_write(md) as fh:
        fh.write(_markdown(title, document["runs"], source))
    return js, md


def write_run_files(result: RunResult, out, record_every: int | None = None) -> tuple:
    """The full-rate ``.npz`` and the decimated CSV of one run with samples; their paths.

    ``record_every`` defaults to :func:`default_record_every` of the run's step (samples
    1 ms apart).
    """
    out = Path(out)
    every = record_every or default_record_every(result.spec.step if result.spec else 1e-3)
    return (write_csv(result, out / csv_name(result.name), every),
            write_npz(result, out / npz_name(result.name)))


def write_results(results, out, title: str = "rvm1 scenario", source: str = "",
                  paper: bool = False, record_every: int | None = None) -> dict:
    """Write data files, figures and summaries of ``results`` into folder ``out``.

    Parameters
    ----------
    results : list of RunResult
    out : str or Path
        Results folder (created if missing).
    title, source : str
        Summary title and the scenario file it came from.
    paper : bool
        The shipped ``paper.toml``: title the figures with the paper figure they
        reproduce.
    record_every : int, optional
        Keep every N-th sample in the CSVs (the ``.npz`` files keep all); see
        :func:`write_run_files`.

    Returns
    -------
    dict
        ``{"csv": [...], "npz": [...], "figures": [...], "summary_md": path,
        "summary_json": path}``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_run_files(r, out, record_every) for r in results if r.time.size]
    figures = write_figures(results, out, paper)
    js, md = write_summaries(results, out, title, source)
    return {"csv": [c for c, _ in files], "npz": [n for _, n in files], "figures": figures,
            "summary_md": md, "summary_json": js}
