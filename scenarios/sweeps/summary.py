"""Sweep summary: metric distributions, sensitivity ranking and figures (``summary.md``, and
the same as a page, ``index.html``).

Sensitivity is computed over the runs with status ``ok`` and the numeric inputs that
vary among them: Spearman's rank correlation of each input with each metric, and
standardized regression coefficients (SRC: the least-squares coefficients of the
standardized metric on the standardized inputs, with the fit's R²). Inputs that move
together exactly (one shared draw, e.g. a whole inertia tensor scaled by one factor) are
one regressor, named after its first column (signs refer to that column).
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np

from rvm1.atomic import atomic_write, write_text_atomic
from rvm1.number_text import shown

from ..reports.results import plain_label
from .table import INDEX, numeric_column

#: Metrics (the first kept ones) drawn in the gain heat map.
HEATMAP_METRICS = 4

__all__ = ["spearman", "standardized_regression", "sensitivity", "display_unit",
           "write_summary", "PAGE_NAME"]


def spearman(x, y) -> float:
    """Spearman's rank correlation of two samples (NaN if either is constant).

    ``scipy.stats.spearmanr`` (ties share their average rank).
    """
    from scipy.stats import spearmanr
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan      # spearmanr would warn and return NaN
    return float(spearmanr(x, y).statistic)


def standardized_regression(X, y):
    """SRC of ``y`` (n,) on the columns of ``X`` (n, p) and the fit's R².

    Returns ``(coefficients (p,), r2)``; NaNs if ``y`` is constant or n <= p + 1.
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    n, p = X.shape
    sy = y.std()
    if n <= p + 1 or sy == 0:
        return np.full(p, math.nan), math.nan
    Z = (X - X.mean(axis=0)) / X.std(axis=0)
    zy = (y - y.mean()) / sy
    coef, *_ = np.linalg.lstsq(Z, zy, rcond=None)
    resid = zy - Z @ coef
    return coef, float(1.0 - resid @ resid / (zy @ zy))


def _regressors(rows, inputs):
    """Varying numeric inputs, exactly collinear ones merged: ``[(label, column)]``."""
    kept = []
    for name in inputs:
        col = numeric_column(rows, name)
        if col is None or not np.all(np.isfinite(col)) or np.ptp(col) == 0:
            continue
        z = (col - col.mean()) / col.std()
        for i, (label, zk, members) in enumerate(kept):
            if np.allclose(z, zk, rtol=0, atol=1e-9) or np.allclose(z, -zk, rtol=0, atol=1e-9):
                members.append(name)
                break
        else:
            kept.append((name, z, [name]))
    return [(label if len(m) == 1 else f"{label} (+{len(m) - 1} collinear)", z)
            for label, z, m in kept]


def sensitivity(rows, inputs, metrics) -> dict:
    """Per metric, the inputs ranked by |Spearman rho|.

    Returns
    -------
    dict
        ``{metric: {"r2": float, "ranking": [(input, rho, src), ...]}}`` over ok runs.
    """
    ok = [r for r in rows if r.get("status") == "ok"]
    out = {}
    regressors = _regressors(ok, inputs) if len(ok) > 2 else []
    if not regressors:
        return out
    X = np.column_stack([z for _, z in regressors])
    for metric in metrics:
        y = numeric_column(ok, metric)
        if y is None or not np.all(np.isfinite(y)) or np.ptp(y) == 0:
            continue
        coef, r2 = standardized_regression(X, y)
        ranking = [(label, spearman(X[:, k], y), float(coef[k]))
                   for k, (label, _) in enumerate(regressors)]
        ranking.sort(key=lambda t: -abs(t[1]) if math.isfinite(t[1]) else 0.0)
        out[metric] = {"r2": r2, "ranking": ranking}
    return out


def display_unit(metric: str) -> tuple:
    """``(unit, factor from SI)`` a summary shows ``metric`` in: mrad, mm, s, N·m, or none."""
    base = metric.split("[")[0]
    if base.endswith("joint_error"):
        return "mrad", 1e3
    if base.endswith("tool_error"):
        return "mm", 1e3
    if base == "settling_time":
        return "s", 1.0
    if base == "peak_torque":
        return "N·m", 1.0
    return "", 1.0


def _fixed_margins(fig) -> None:
    """Margins and gaps in inches for a grid of 4 x 3 in panels; tight_layout measured every
    tick label of every panel and took a third of a sweep's figure time."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.75 / w, right=1 - 0.2 / w, bottom=0.6 / h, top=1 - 0.35 / h,
                        wspace=0.45, hspace=0.55)


def _subplots(nrow, ncol, figsize, squeeze=False):
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrow, ncol, squeeze=squeeze)


def _saved(fig, axes, used: int, path: Path, title: str) -> tuple:
    """Blank the axes past the first ``used``, write ``fig`` to ``path`` (PNG, whole or not
    at all); the (title, page link) of the figure."""
    for ax in list(axes.flat)[used:]:
        ax.axis("off")
    _fixed_margins(fig)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, dpi=90, format="png", pil_kwargs={"compress_level": 1})
    return title, f"figures/{path.name}"


def _figures(rows, sweep, metrics, sens, folder: Path) -> list:
    # Figure objects (_subplots), not pyplot: a sweep run from a notebook keeps its backend

    folder.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r.get("status") == "ok"]
    cols = [m for m in metrics if (c := numeric_column(ok, m)) is not None and np.isfinite(c).any()]
    made = []
    if not cols:
        return made
    ncol = min(3, len(cols))
    nrow = math.ceil(len(cols) / ncol)

    fig, axes = _subplots(nrow, ncol, figsize=(4 * ncol, 3 * nrow), squeeze=False)
    for ax, m in zip(axes.flat, cols):
        values = numeric_column(ok, m)
        unit, scale = display_unit(m)
        ax.hist(values[np.isfinite(values)] * scale,
                bins=max(5, min(40, int(math.sqrt(len(values))) * 2)))
        ax.set_title(f"{m} [{unit}]" if unit else m, fontsize=9)
        ax.set_ylabel("runs")
    made.append(_saved(fig, axes, len(cols), folder / "histograms.png",
                       "Metric distributions (ok runs)"))

    pairs = [(m, sens[m]["ranking"][0][0]) for m in cols if m in sens and sens[m]["ranking"]]
    if pairs:
        fig, axes = _subplots(math.ceil(len(pairs) / ncol), ncol,
                                 figsize=(4 * ncol, 3 * math.ceil(len(pairs) / ncol)), squeeze=False)
        for ax, (m, label) in zip(axes.flat, pairs):
            name = label.split(" (+")[0]
            ax.plot(numeric_column(ok, name), numeric_column(ok, m), ".", ms=4)
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel(m, fontsize=8)
        made.append(_saved(fig, axes, len(pairs), folder / "scatter.png",
                           "Each metric against its most influential input"))

    numeric = [a for a, v in sweep.grid.items() if isinstance(v[0], float) and len(v) > 1]
    if len(numeric) >= 2 and sweep.design == "product":
        made.append(_heatmap(ok, sweep, numeric[:2], cols[:HEATMAP_METRICS], folder))
    return made


def _heatmap(ok, sweep, axes_xy, cols, folder):
    """Mean of each metric over the first two numeric grid axes; one row per value of the
    first text axis (e.g. each base run), other axes and samples averaged."""
    ax_x, ax_y = axes_xy
    xs, ys = list(sweep.grid[ax_x]), list(sweep.grid[ax_y])
    text_axes = [a for a, v in sweep.grid.items() if isinstance(v[0], str) and len(v) > 1]
    groups = [(None, None)] if not text_axes else [(text_axes[0], v)
                                                     for v in sweep.grid[text_axes[0]]]
    fig, axes = _subplots(len(groups), len(cols), figsize=(4.2 * len(cols), 3.4 * len(groups)),
                             squeeze=False)
    for g, (axis, value) in enumerate(groups):
        rows = ok if axis is None else [r for r in ok if r[axis] == value]
        for c, m in enumerate(cols):
            unit, scale = display_unit(m)
            cell = np.full((len(ys), len(xs)), np.nan)
            for j, yv in enumerate(ys):
                for i, xv in enumerate(xs):
                    vals = [float(r[m]) for r in rows if float(r[ax_x]) == xv
                            and float(r[ax_y]) == yv and r[m] != ""]
                    if vals:
                        cell[j, i] = np.mean(vals) * scale
            ax = axes[g, c]
            im = ax.imshow(cell, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
            ax.set_xlabel(ax_x, fontsize=8)
            ax.set_ylabel(ax_y, fontsize=8)
            ax.set_title(m + ("" if axis is None else f" ({axis} {plain_label(value)})"),
                         fontsize=8)
            fig.colorbar(im, ax=ax).set_label(f"{m} [{unit}]" if unit else m, fontsize=7)
    fig.suptitle("mean over samples and other axes; blank: no ok run or the metric is undefined (NaN,"
                 " e.g. not settled)", fontsize=8)
    fig.tight_layout()
    with atomic_write(folder / "heatmap.png", "wb") as fh:
        fig.savefig(fh, dpi=90, format="png")
    return (f"Mean metric over the {ax_x} x {ax_y} grid", "figures/heatmap.png")


def write_summary(path: Path, sweep, rows: list, metrics: tuple, wall_time: float | None = None,
                  figures: bool = True) -> Path:
    """Write ``summary.md``, ``figures/*.png`` and the same summary as a page,
    ``index.html`` (self-contained: the figures inlined), next to it, for a finished sweep."""
    path = Path(path)
    blocks = _summary_blocks(sweep, rows, metrics, wall_time)
    if figures:
        made = _figures(rows, sweep, metrics, sensitivity(rows, sweep.factor_columns, metrics),
                        path.parent / "figures")
        if made:
            blocks += [("h2", "Figures")] + [("img", title, rel) for title, rel in made]
    write_text_atomic(path, _markdown(blocks))
    write_text_atomic(path.parent / PAGE_NAME, _page(blocks, path.parent, f"Sweep {sweep.name}"))
    return path


#: The sweep's page, beside summary.md.
PAGE_NAME = "index.html"


def _summary_blocks(sweep, rows: list, metrics: tuple, wall_time) -> list:
    """The summary as blocks, rendered by :func:`_markdown` and :func:`_page`: ``("h1" | "h2"
    | "h3" | "p", text)``, ``("ul", [text])``, ``("table", header, rows)``, ``("img", title,
    relative path)``; text marks code with backticks."""
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    counts = {}
    for r in rows:
        counts[r.get("status")] = counts.get(r.get("status"), 0) + 1
    inputs = sweep.input_columns
    sens = sensitivity(rows, sweep.factor_columns, metrics)
    if "run" in sweep.grid:
        base = (f"runs {', '.join(f'`{r}`' for r in sweep.grid['run'])} of `{sweep.scenario}` "
                "(the grid's run axis)")
    elif sweep.run:
        base = f"run `{sweep.run}` of `{sweep.scenario}`"
    else:
        base = f"the only run of `{sweep.scenario}`"
    facts = [f"sweep file: `{sweep.path}`; base: {base}",
             f"design: {sweep.design}; grid: "
             + (", ".join(f"{k} = {list(v)}" for k, v in sweep.grid.items()) or "none")
             + f"; samples: {sweep.samples}; seed: {sweep.seed}",
             f"perturbed FMU parameters: {len(sweep.perturbed_variables)}"
             + (("; draws that make the plant impossible are "
                 + ("redrawn (physical = \"resample\": the distributions are truncated to "
                    "physical plants)" if sweep.physical == "resample" else
                    "refused (physical = \"refuse\": such runs are recorded as refused, naming the "
                    "value)"))
                if sweep.perturbations else ""),
             f"runs: {len(rows)} of {sweep.n_runs}; "
             + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))]
    if wall_time is not None:
        facts.append(f"wall time of this invocation: {wall_time:.1f} s")
    blocks = [("h1", f"Sweep `{sweep.name}`"), ("ul", facts),
              ("h2", "Metric distributions (ok runs)"),
              ("p", "Joint errors in mrad and tool errors in mm, as in `rvm1 run`'s summary "
                    "(the table, results.csv, keeps SI units: rad, m).")]
    table = []
    for m in metrics:
        col = numeric_column(ok, m)
        col = np.array([]) if col is None else col[np.isfinite(col)]
        unit, scale = display_unit(m)
        if col.size:
            p = np.percentile(col, [5, 50, 95])
            stats = [col.mean(), col.std(), col.min(), p[0], p[1], p[2], col.max()]
        else:
            stats = [math.nan] * 7
        table.append([m, unit, str(col.size)] + [shown(s * scale, missing="—") for s in stats])
    blocks.append(("table", ["metric", "unit", "n", "mean", "std", "min", "p5", "median", "p95",
                             "max"], table))
    blocks += [("h2", "Sensitivity"),
               ("p", "Inputs ranked by |Spearman rank correlation| with each metric over the ok "
                     "runs; SRC = standardized regression coefficient of a linear fit of the "
                     "metric on all varying inputs (R² says how much of the metric's variance "
                     "that fit explains).")]
    if not sens:
        blocks.append(("p", "No numeric input varies among the ok runs (or too few ok runs)."))
    for m, s in sens.items():
        ranking = [[str(k), f"`{label}`", shown(rho, missing="—"), shown(src, missing="—")]
                   for k, (label, rho, src) in enumerate(s["ranking"][:10], 1)]
        if len(s["ranking"]) > 10:
            ranking.append(["…", f"{len(s['ranking']) - 10} more", "", ""])
        blocks += [("h3", f"{m} (linear fit R² = {shown(s['r2'], missing='—')})"),
                   ("table", ["rank", "input", "Spearman rho", "SRC"], ranking)]
    blocks.append(("h2", "Runs not ok (refused before they ran, or failed)"))
    if not failed:
        blocks.append(("p", "None."))
    else:
        grid_inputs = [c for c in inputs if c in sweep.grid or c == "sample"]
        listed = [[str(r[INDEX]), str(r.get("status")),
                  ", ".join(f"{c}={r.get(c, '')}" for c in grid_inputs) or "—",
                  r.get("message", "").replace("\n", " ")[:300]] for r in failed[:50]]
        blocks.append(("table", ["run", "status", "inputs", "message"], listed))
        if len(failed) > 50:
            blocks.append(("p", f"{len(failed) - 50} more: see the table."))
        blocks.append(("p", "Every input of such a run (including each perturbed value) is in "
                            "its table row."))
    return blocks


def _markdown(blocks) -> str:
    lines = []
    for kind, *rest in blocks:
        if kind in ("h1", "h2", "h3"):
            lines += ["#" * int(kind[1]) + " " + rest[0], ""]
        elif kind == "p":
            lines += [rest[0], ""]
        elif kind == "ul":
            lines += [f"- {item}" for item in rest[0]] + [""]
        elif kind == "table":
            header, body = rest
            cell = lambda x: str(x).replace("|", "\\|")  # noqa: E731
            lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in body] + [""]
        elif kind == "img":
            lines.append(f"![{rest[0]}]({rest[1]})")
        else:
            raise ValueError(f"summary block {kind!r}")
    return "\n".join(lines).rstrip("\n") + "\n"


def _inline(text: str) -> str:
    """HTML of a block's text: escaped, `code` as <code>."""
    parts = html.escape(text, quote=False).split("`")
    return "".join(f"<code>{p}</code>" if k % 2 else p for k, p in enumerate(parts))


def _page(blocks, folder: Path, title: str) -> str:
    """The summary as one self-contained page (figures inlined as PNG data)."""
    body = []
    for kind, *rest in blocks:
        if kind in ("h1", "h2", "h3", "p"):
            body.append(f"<{kind}>{_inline(rest[0])}</{kind}>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{_inline(x)}</li>" for x in rest[0]) + "</ul>")
        elif kind == "table":
            header, rows = rest
            body.append("<table><thead><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in header)
                        + "</tr></thead><tbody>"
                        + "".join("<tr>" + "".join(f"<td>{_inline(str(x))}</td>" for x in row)
                                  + "</tr>" for row in rows) + "</tbody></table>")
        elif kind == "img":
            data = base64.b64encode((folder / rest[1]).read_bytes()).decode("ascii")
            body.append(f'<figure><img alt="{html.escape(rest[0])}" '
                        f'src="data:image/png;base64,{data}"><figcaption>{_inline(rest[0])}'
                        "</figcaption></figure>")
        else:
            raise ValueError(f"summary block {kind!r}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


_STYLE = ("body{font:15px/1.45 system-ui,sans-serif;max-width:1100px;margin:1em auto;padding:0 1em}"
          "table{border-collapse:collapse;margin:.5em 0 1em}th,td{border:1px solid #ccc;"
          "padding:.2em .5em;text-align:left}th{background:#f3f3f3}img{max-width:100%}"
          "code{background:#f3f3f3;padding:0 .2em}")
