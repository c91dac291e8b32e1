"""Results folder of a scenario: CSV per run, figures (paper Fig. 10, 12, 13), summaries.

Files written into ``out``:

* ``<run>.csv`` - column ``time`` [s] then every signal of :class:`RunResult` (SI units:
  rad, rad/s, rad/s², m, N·m), one row per sample;
* ``fig10_joint_angles.png``, ``fig12_joint_errors_234.png``, ``fig12_joint_errors_all.png``,
  ``fig13_tool_error.png`` - every run overlaid and labelled (degrees and millimetres);
* ``summary.json`` (machine-readable, NaN written as null) and ``summary.md``.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from .metrics import METRIC_NAMES, RunResult

__all__ = ["write_results", "write_csv", "read_csv", "csv_name", "summary_rows"]

_JOINT_LABEL = ("φ1 (waist)", "θ2 (shoulder)", "θ3 (elbow)", "θ4 (wrist pitch)", "θ5 (wrist roll)")


def csv_name(name: str) -> str:
    """File name of a run's CSV (the run name with unsafe characters replaced)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") + ".csv"


def write_csv(result: RunResult, path) -> Path:
    """All time series of one run as CSV (``time`` first)."""
    path = Path(path)
    names = list(result.signals)
    data = np.column_stack([result.time] + [result.signals[n] for n in names])
    with path.open("w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(["time"] + names) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    return path


def read_csv(path) -> dict:
    """A CSV written by :func:`write_csv` as ``{column: ndarray}``."""
    with Path(path).open(encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, k] for k, name in enumerate(header)}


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
               "wall_time_s": r.timing.get("total")}
        row.update({k: _json_value(r.metrics[k]) for k in METRIC_NAMES})
        rows.append(row)
    return rows


def _fmt(v, scale=1.0, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v * scale:.{digits}g}"


def _markdown(title, rows, source):
    lines = [f"# {title}", "", f"Scenario: `{source}`", "",
             "Joint error e = q_ref − q, tool error = |p_ref − p| with p_ref the tool point at "
             "q_ref. Settling: every joint within max(2 % of its move, 1 mrad) of the final "
             "reference until the end ('-': not settled within the run).", "",
             "| run | status | RMS joint err [mrad] | max joint err [mrad] | final joint err [mrad] "
             "| RMS tool err [mm] | max tool err [mm] | final tool err [mm] | settling [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['status']} | {_fmt(r['rms_joint_error'], 1e3)} | "
            f"{_fmt(r['max_joint_error'], 1e3)} | {_fmt(r['final_joint_error'], 1e3)} | "
            f"{_fmt(r['rms_tool_error'], 1e3)} | {_fmt(r['max_tool_error'], 1e3)} | "
            f"{_fmt(r['final_tool_error'], 1e3)} | {_fmt(r['settling_time'])} |")
    lines += ["", "Per joint (RMS / max error [mrad], peak |τ| [N·m]):", "",
              "| run | " + " | ".join(f"joint {i}" for i in range(1, 6)) + " |",
              "|---|" + "---|" * 5]
    for r in rows:
        cells = [f"{_fmt(r[f'rms_joint_error[{i}]'], 1e3)} / {_fmt(r[f'max_joint_error[{i}]'], 1e3)}"
                 f" / {_fmt(r[f'peak_torque[{i}]'])}" for i in range(1, 6)]
        lines.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    notes = [f"- {r['name']}: {r['status']}: {r['message']}" for r in rows if r["message"]]
    if notes:
        lines += ["", "Messages:", ""] + notes
    return "\n".join(lines) + "\n"


def _figures(results, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in results if r.time.size]
    paths = []
    if not done:
        return paths
    deg, mm = 180 / math.pi, 1e3

    def stacked(name, title, key, indices, scale, ylabel, reference=None):
        """One axis per signal index, every run overlaid (the paper's figure layout)."""
        fig, axes = plt.subplots(len(indices), 1, figsize=(8, 2.2 * len(indices) + 1),
                                 sharex=True)
        for ax, i in zip(axes, indices):
            if reference:
                ax.plot(done[0].time, done[0].signals[f"{reference}[{i + 1}]"] * scale, "k--",
                        lw=1, label="reference")
            for r in done:
                ax.plot(r.time, r.signals[f"{key}[{i + 1}]"] * scale, lw=1.2, label=r.name)
            ax.set_ylabel(ylabel(i))
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[0].set_title(title)
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    def joint_error_label(i):
        return f"e {_JOINT_LABEL[i].split()[0]} [deg]"

    stacked("fig10_joint_angles.png", "Joint angles (cf. paper Fig. 10)", "q", range(5), deg,
            lambda i: f"{_JOINT_LABEL[i]} [deg]", reference="q_ref")
    stacked("fig12_joint_errors_234.png", "Joint errors θ2, θ3, θ4 (cf. paper Fig. 12)", "e",
            (1, 2, 3), deg, joint_error_label)
    stacked("fig12_joint_errors_all.png", "Joint errors, all joints", "e", range(5), deg,
            joint_error_label)
    stacked("fig13_tool_error.png", "Tool position error (cf. paper Fig. 13)", "e_p", range(3),
            mm, lambda k: f"e_{'xyz'[k]} [mm]")
    return paths


def write_results(results, out, title: str = "rvm1 scenario", source: str = "") -> dict:
    """Write CSVs, figures and summaries of ``results`` into folder ``out``.

    Returns ``{"csv": [...], "figures": [...], "summary_md": path, "summary_json": path}``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csvs = [write_csv(r, out / csv_name(r.name)) for r in results if r.time.size]
    figures = _figures(results, out)
    rows = summary_rows(results)
    js = out / "summary.json"
    js.write_text(json.dumps({"title": title, "scenario": source, "metric_names": list(METRIC_NAMES),
                              "runs": rows}, indent=2, allow_nan=False), encoding="utf-8")
    md = out / "summary.md"
    md.write_text(_markdown(title, rows, source), encoding="utf-8")
    return {"csv": csvs, "figures": figures, "summary_md": md, "summary_json": js}
