"""Self-contained browser report of a results folder: ``index.html``, opens offline.

One file holds the summary table, the paper's figures as interactive plotly.js plots
(zoom, hover values, a click on a legend entry toggles that run in every panel) and the
arm in 3D (an orthographic view on a canvas: drag to turn, wheel to zoom) with a time
slider and a play button; the slider moves a time cursor on every plot. plotly.js comes from the ``plotly`` Python package (``pip install rvm1[report]``),
inlined so that the page needs no network, gzip-compressed and base64-encoded (1.9 MB
instead of 4.8 MB; the page unpacks it with the browser's DecompressionStream, in every
current browser); the data are decimated (about ``max_points`` samples per curve, the
arm at about ``fps`` frames per second) and rounded far below what a screen shows, so the
page stays mailable: about 2.3 MB for the paper scenario (2.4 MB live). Where the
WebAssembly toolchain is installed, the page is live (:mod:`~rvm1.scenarios.reports.live`,
docs/live_page.md).

Once plotly.js is unpacked the page exposes ``window.rvm1Report`` (``times``: the frame
times [s], ``frame``: the frame shown, ``show(k)``: show frame k, ``shown``: frames shown
so far, ``played``: frames shown and seconds taken by the last playback to the end,
``toggle(name)``: what a legend click does) so that a browser test can drive it;
``drawn``: the arm's vertices as last drawn on its canvas, each line or null if hidden;
each plot's time cursor is its ``.cursor`` element. The controls stay at the top of the
window while the plots scroll by; playback shows one frame per screen refresh at most
and skips frames rather than fall behind.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import math
import os
from pathlib import Path

import numpy as np

from rvm1.atomic import write_text_atomic
from rvm1.number_text import shown
from rvm1.parameters import JOINT_LABELS, N_JOINTS

from .views import ANIMATION_NAME, PAGE_NAME, asset, run_colour
from .replay import Track, arm_points, frame_indices, read_summary, read_tracks, view_box
from .live import live_parts, page_parts

__all__ = ["ReportError", "write_html_report", "write_views", "PAGE_NAME"]

_DEG, _MM = 180 / math.pi, 1e3
_JOINTS = JOINT_LABELS


class ReportError(RuntimeError):
    """The report cannot be written (e.g. plotly is not installed); the message says how."""


_GZIP_BASE64 = "H4sI"      # base64 of a gzip stream's first bytes


def _packed_plotly_js() -> str:
    """plotly.js gzip-compressed and base64-encoded, as the page's loader unpacks it.

    Compressing 4.8 MB takes about 0.2 s, most of the page's time, and gives the same bytes
    for a given plotly release: the result is kept in ``$XDG_CACHE_HOME/rvm1`` (default
    ``~/.cache/rvm1``) under the plotly version; where that folder cannot be written the
    page is still made, only slower.
    """
    try:
        import plotly
        from plotly.offline import get_plotlyjs
    except ImportError:
        raise ReportError("the browser report needs plotly.js from the plotly package: "
                          "pip install 'rvm1[report]' (or pip install plotly)") from None
    cache = (Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rvm1"
             / f"plotly-{plotly.__version__}.js.gz.b64")
    try:
        packed = cache.read_text(encoding="ascii")
        if packed.startswith(_GZIP_BASE64):
            return packed
    except (OSError, UnicodeDecodeError):
        pass
    packed = base64.b64encode(gzip.compress(get_plotlyjs().encode("utf-8"), 9, mtime=0)).decode("ascii")
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(cache, packed)
    except OSError:
        pass
    return packed


def _label(name: str) -> str:
    """A run name as plotly shows it literally: plotly reads names as HTML (a run named
    ``<a href=...>`` would be a live link in the legend) and decodes the entities."""
    return html.escape(name, quote=False)


def _inline_json(value) -> str:
    """JSON that stays data inside a ``<script>`` element: every ``<``, ``>`` and ``&`` (only
    ever inside strings) as a ``\\u`` escape, so that no ``</script>`` or ``<!--`` in a run
    name changes how the HTML parser reads the page."""
    text = json.dumps(value, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _r(values, digits):
    return np.round(np.asarray(values, dtype=float), digits).tolist()


def _panels(tracks, key, indices, scale, unit, labels, stride, reference=None):
    """Plotly traces and layout of stacked panels sharing the time axis."""
    n = len(indices)
    gap = 0.04
    height = (1 - gap * (n - 1)) / n
    layout = {"height": 170 * n + 90, "margin": {"l": 70, "r": 20, "t": 30, "b": 40},
              "hovermode": "x unified", "legend": {"orientation": "h", "y": 1.02, "yanchor": "bottom"}}
    data = []
    for row, i in enumerate(indices):
        ax = "" if row == 0 else str(row + 1)
        top = 1 - row * (height + gap)
        layout[f"yaxis{ax}"] = {"domain": [top - height, top], "title": {"text": f"{labels[i]} [{unit}]"},
                                "anchor": f"x{ax}", "zeroline": False}
        layout[f"xaxis{ax}"] = {"anchor": f"y{ax}", "showticklabels": row == n - 1,
                                **({"matches": "x"} if row else {})}
        if row == n - 1:
            layout[f"xaxis{ax}"]["title"] = {"text": "time [s]"}
        sources = [("reference", tracks[0], reference, "#777", "dash")] if reference else []
        sources += [(t.name, t, key, run_colour(k), "solid")
                    for k, t in enumerate(tracks)]
        for name, track, column, colour, dash in sources:
            sl = slice(None, None, stride)
            data.append({"type": "scatter", "mode": "lines", "name": _label(name),
                         "legendgroup": _label(name),
                         "showlegend": row == 0, "x": _r(track.time[sl], 5),
                         "y": _r(track.table[f"{column}[{i + 1}]"][sl] * scale, 5),
                         "line": {"color": colour, "dash": dash, "width": 1.5},
                         "xaxis": f"x{ax}", "yaxis": f"y{ax}"})
    return {"data": data, "layout": layout}


def _arm(tracks: list[Track], idx):
    """The arm's drawn lines (name, colour, width [px], opacity), its view cube and every
    frame's vertices [m], rounded to 0.1 mm: the page draws them on a 2D canvas.

    A canvas, not plotly's WebGL scene: one plotly 3D redraw took ~0.35 s in headless
    Chromium (software WebGL), a canvas frame well under a millisecond."""
    first = tracks[0]
    shown = [("reference", first.robot, first.q_ref, "#999999", 8, 0.45)]
    shown += [(t.name, t.robot, t.q, run_colour(k), 3, 1.0)
              for k, t in enumerate(tracks)]
    frames = []   # frames[trace][frame] = [xs, ys, zs]
    for _, robot, Q, *_ in shown:
        frames.append([np.round(arm_points(robot, Q[min(k, len(Q) - 1)]), 4).T.tolist()
                       for k in idx])
    centre, half = view_box(tracks, idx)
    lines = [{"name": _label(name), "text": name, "colour": colour, "width": width,
              "opacity": opacity} for name, _, _, colour, width, opacity in shown]
    return {"lines": lines, "centre": _r(centre, 4), "half": round(half, 4)}, frames


def _table(rows) -> str:
    head = ("run", "status", "plant set", "RMS joint err [mrad]", "max joint err [mrad]",
            "RMS tool err [mm]", "max tool err [mm]", "final tool err [mm]", "settling [s]")
    cells = ["<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for r in rows:
        values = (r["name"], r["status"], Path(str(r["plant_params"])).name,
                  shown(r.get("rms_joint_error"), 1e3), shown(r.get("max_joint_error"), 1e3),
                  shown(r.get("rms_tool_error"), 1e3), shown(r.get("max_tool_error"), 1e3),
                  shown(r.get("final_tool_error"), 1e3), shown(r.get("settling_time")))
        cells.append("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in values) + "</tr>")
    return "<table>" + "".join(cells) + "</table>"



_SCRIPT = """
function rvm1Main() {
const R = JSON.parse(document.getElementById('rvm1-data').textContent);
const plotIds = Object.keys(R.plots);
const byId = id => document.getElementById(id);
for (const id of plotIds) Plotly.newPlot(id, R.plots[id].data, R.plots[id].layout, {responsive: true});
const slider = byId('slider'), label = byId('time');
const report = {times: R.times, frame: 0, shown: 0, hidden: new Set(), show: null, toggle: null,
                drawn: null};
// The arm: orthographic view of the view cube (as the replay GIF), drag to turn it,
// wheel to zoom, double-click to reset. report.drawn: each line's vertices as last drawn
// (null: hidden).
const box = byId('arm'), canvas = document.createElement('canvas'), legend = byId('arm-legend');
box.appendChild(canvas);
const home = {azimuth: -Math.PI / 3, elevation: Math.PI / 6, zoom: 1};
const view = Object.assign({}, home);
const dot = (u, v) => u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
function drawArm() {
  const w = box.clientWidth, h = box.clientHeight, dpr = window.devicePixelRatio || 1;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    canvas.style.width = w + 'px'; canvas.style.height = h + 'px';
  }
  const ctx = canvas.getContext('2d');
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  const a = view.azimuth, e = view.elevation, c = R.arm.centre;
  const right = [-Math.sin(a), Math.cos(a), 0];
  const toward = [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
  const up = [toward[1] * right[2] - toward[2] * right[1], toward[2] * right[0] - toward[0] * right[2],
              toward[0] * right[1] - toward[1] * right[0]];
  const scale = view.zoom * 0.46 * Math.min(w, h) / (R.arm.half * Math.sqrt(3));
  const project = p => {
    const d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    return [w / 2 + scale * dot(d, right), h / 2 - scale * dot(d, up)];
  };
  ctx.lineWidth = 1; ctx.font = '12px system-ui, sans-serif'; ctx.fillStyle = ctx.strokeStyle = '#222';
  const o = project([0, 0, 0]);
  ['x', 'y', 'z'].forEach((name, i) => {                     // 0.1 m axes at the base
    const tip = project([0, 1, 2].map(j => j === i ? 0.1 : 0));
    ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(tip[0], tip[1]); ctx.stroke();
    ctx.fillText(name, tip[0] + 3, tip[1] - 3);
  });
  ctx.lineJoin = ctx.lineCap = 'round';
  report.drawn = R.arm.lines.map((line, j) => {
    if (report.hidden.has(line.name)) return null;
    const [xs, ys, zs] = R.frames[j][report.frame];
    const px = xs.map((x, i) => project([x, ys[i], zs[i]]));
    ctx.globalAlpha = line.opacity; ctx.strokeStyle = ctx.fillStyle = line.colour;
    ctx.lineWidth = line.width;
    ctx.beginPath();
    px.forEach(([x, y], i) => i ? ctx.lineTo(x, y) : ctx.moveTo(x, y));
    ctx.stroke();
    for (const [x, y] of px) { ctx.beginPath(); ctx.arc(x, y, line.width / 2 + 1.5, 0, 2 * Math.PI); ctx.fill(); }
    return [xs, ys, zs];
  });
  ctx.globalAlpha = 1;
}
let drag = null;
canvas.addEventListener('pointerdown', ev => { drag = [ev.clientX, ev.clientY]; canvas.setPointerCapture(ev.pointerId); });
canvas.addEventListener('pointerup', () => { drag = null; });
canvas.addEventListener('pointermove', ev => {
  if (!drag) return;
  view.azimuth -= (ev.clientX - drag[0]) * 0.01;
  view.elevation = Math.max(-1.55, Math.min(1.55, view.elevation + (ev.clientY - drag[1]) * 0.01));
  drag = [ev.clientX, ev.clientY];
  drawArm();
});
canvas.addEventListener('wheel', ev => { ev.preventDefault(); view.zoom *= Math.exp(-ev.deltaY * 0.001); drawArm(); }, {passive: false});
canvas.addEventListener('dblclick', () => { Object.assign(view, home); drawArm(); });
window.addEventListener('resize', drawArm);
function addLegend(line) {
  const entry = document.createElement('button');
  entry.className = 'entry';
  entry.dataset.name = line.name;
  const swatch = document.createElement('span');
  swatch.className = 'swatch'; swatch.style.background = line.colour;
  entry.append(swatch, document.createTextNode(line.text));
  entry.addEventListener('click', () => report.toggle(line.name));
  legend.appendChild(entry);
}
R.arm.lines.forEach(addLegend);
// The time cursor of a plot is a line laid over it, moved without a plotly redraw (a
// relayout of the three plots cost ~0.3 s a frame); placed from the plot's own x axis.
const cursors = plotIds.map(id => {
  const line = document.createElement('div');
  line.className = 'cursor';
  byId(id).appendChild(line);
  return [byId(id), line];
});
function place(gd, line, t) {
  const full = gd._fullLayout, xa = full && full.xaxis;
  if (!xa || !xa._length) return;
  const x = xa._offset + xa.l2p(t);
  line.hidden = !(x >= xa._offset - 0.5 && x <= xa._offset + xa._length + 0.5);
  // moved by a transform on its own layer: the plot under it is not painted again
  line.style.transform = 'translateX(' + x + 'px)';
  line.dataset.x = x;
  line.style.top = full._size.t + 'px';
  line.style.height = full._size.h + 'px';
  line.dataset.t = t;
}
for (const [gd, line] of cursors) gd.on('plotly_afterplot', () => place(gd, line, R.times[report.frame]));
report.show = function (k) {
  k = Math.max(0, Math.min(R.times.length - 1, k | 0));
  report.frame = k;
  slider.value = k;
  const t = R.times[k];
  label.textContent = t.toFixed(3) + ' s';
  drawArm();
  for (const [gd, line] of cursors) place(gd, line, t);
  report.shown++;
};
// A legend click hides or shows that run (or the reference) in every plot, not only in
// the plot clicked: plotly's own toggle is limited to one plot.
report.toggle = function (name) {
  const hide = !report.hidden.has(name);
  if (hide) report.hidden.add(name); else report.hidden.delete(name);
  for (const id of plotIds) {
    const gd = byId(id), idx = [];
    gd.data.forEach((trace, i) => { if (trace.name === name) idx.push(i); });
    if (idx.length) Plotly.restyle(gd, {visible: hide ? 'legendonly' : true}, idx);
  }
  for (const entry of legend.children) entry.classList.toggle('off', report.hidden.has(entry.dataset.name));
  drawArm();
};
for (const id of plotIds) {
  byId(id).on('plotly_legendclick', ev => { report.toggle(ev.data[ev.curveNumber].name); return false; });
  byId(id).on('plotly_legenddoubleclick', () => false);
}
window.rvm1Report = report;
slider.addEventListener('input', () => report.show(+slider.value));
// Playback in simulated time at R.fps frames per simulated second, one frame per screen
// refresh at most: a slow browser skips frames instead of falling behind.
const play = byId('play');
let playing = null;
function stop() { playing = null; play.textContent = '▶ play'; }
function step(now) {
  if (!playing) return;
  const k = playing.from + Math.floor(Math.max(0, now - playing.start) * R.fps / 1000);
  if (k !== report.frame) { report.show(k); playing.frames++; }
  if (k >= R.times.length - 1) {
    report.played = {frames: playing.frames, seconds: (now - playing.start) / 1000};
    stop();
    return;
  }
  requestAnimationFrame(step);
}
play.addEventListener('click', () => {
  if (playing) { stop(); return; }
  if (report.frame >= R.times.length - 1) report.show(0);
  play.textContent = '❚❚ pause';
  playing = {from: report.frame, start: performance.now(), frames: 0};
  requestAnimationFrame(step);
});
report.show(0);
if (typeof rvm1Live === 'function')   // the live page (live.js)
  rvm1Live(R, report, {drawArm, addLegend}).catch(err => { byId('live-status').textContent = String(err); });
}
"""



def write_html_report(results_dir, out=None, fps: float = 25.0, max_points: int = 600,
                      tracks: list[Track] | None = None, summary: dict | None = None) -> Path:
    """Write the browser report of a results folder (atomically: temp file + rename).

    Parameters
    ----------
    results_dir : str or Path
        Folder written by ``rvm1 run`` (``summary.json`` and the run CSVs).
    out : str or Path, optional
        Page file (default ``results_dir/index.html``).
    fps : float
        Arm frames per simulated second.
    max_points : int
        Samples per plotted curve, at most (every ``ceil(K / max_points)``-th sample).
    tracks : list of Track, optional
        The folder's tracks if already read (:func:`rvm1.scenarios.reports.replay.read_tracks`).
    summary : dict, optional
        The folder's ``summary.json`` content if already at hand
        (:func:`rvm1.scenarios.reports.results.summary_document`).

    Raises
    ------
    ReportError
        If plotly is not installed.
    ReplayError
        If the folder is not a readable results folder.
    """
    packed = _packed_plotly_js()
    folder = Path(results_dir)
    tracks = read_tracks(folder) if tracks is None else tracks
    if summary is None:
        summary = read_summary(folder)
    first = tracks[0]
    stride = max(1, math.ceil(len(first.time) / max_points))
    idx = frame_indices(first.time, fps)
    arm, frames = _arm(tracks, idx)
    plots = {
        "fig10": _panels(tracks, "q", range(N_JOINTS), _DEG, "deg", _JOINTS, stride, reference="q_ref"),
        "fig12": _panels(tracks, "e", range(N_JOINTS), _DEG, "deg", [f"e {j}" for j in _JOINTS], stride),
    }
    if all("e_p[1]" in t.table for t in tracks):
        plots["fig13"] = _panels(tracks, "e_p", range(3), _MM, "mm", ("e_x", "e_y", "e_z"), stride)
    payload = {"plots": plots, "arm": arm, "frames": frames, "fps": fps,
               "times": _r(first.time[idx], 6)}
    titles = {"fig10": "Joint angles and reference (cf. paper Fig. 10)",
              "fig12": "Joint errors e = q_ref − q (cf. paper Fig. 12)",
              "fig13": "Tool position error p_ref − p (cf. paper Fig. 13)"}
    title = html.escape(summary.get("title", "rvm1 run"))
    body = "".join(f"<h2>{titles[k]}</h2><div id='{k}' class='plot'></div>" for k in plots)
    data = _inline_json(payload)
    live_section, live_data, live_js = page_parts(live_parts(tracks, summary["runs"]), _inline_json)
    page = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{title}</title><style>{asset('page.css')}</style></head><body>"
        "<p id='unsupported' hidden>This browser cannot unpack the page's plotting library "
        "(it lacks DecompressionStream); open the page in a current browser.</p>"
        f"<h1>{title}</h1><p class='note'>Scenario <code>{html.escape(summary.get('scenario', ''))}"
        "</code>. Zoom by dragging, double-click to reset; click a legend entry to hide or "
        "show that run in every panel. The slider moves the arm and the time cursor.</p>"
        f"{_table(summary['runs'])}{live_section}"
        "<h2>The arm (reference as the grey ghost)</h2>"
        "<div id='controls'><button id='play'>▶ play</button>"
        f"<input id='slider' type='range' min='0' max='{len(idx) - 1}' value='0' step='1'>"
        "<span id='time'></span><div id='arm-legend'></div></div><div id='arm'></div>"
        f"{body}"
        f"<script type='application/json' id='rvm1-data'>{data}</script>"
        f"<script type='application/gzip+base64' id='plotly-gz'>{packed}</script>{live_data}"
        f"<script>{_SCRIPT}{live_js}{asset('loader.js')}</script></body></html>")
    path = Path(out) if out else folder / PAGE_NAME
    write_text_atomic(path, page)
    return path


def write_views(results_dir, fps: float = 25.0, animation: bool = True,
                tracks: list[Track] | None = None, summary: dict | None = None,
                before_page=None) -> dict:
    """The 3D replay GIF (unless ``animation`` is false) and the browser report of a results
    folder, each if it can be made; ``tracks`` are the folder's runs and ``summary`` its
    summary if already at hand (:func:`~rvm1.scenarios.reports.replay.tracks_from_results`,
    :func:`~rvm1.scenarios.reports.results.summary_document`), else they are read from it.
    ``before_page``, if given, is called before the page is written; if it returns false
    the page is left out (the summary it would show is not written).

    Returns ``{"animation": path or None, "page": path or None, "notes": [str]}``; a note
    says why a view was not written (no run with samples, plotly not installed).
    """
    from .replay import ReplayError, write_animation
    folder = Path(results_dir)
    views = {"animation": None, "page": None, "notes": []}
    try:
        tracks = read_tracks(folder) if tracks is None else tracks
        if not tracks:
            raise ReplayError(f"{folder}: no run with samples to replay")
    except ReplayError as exc:
        views["notes"].append(f"no replay: {exc}")
        return views
    if animation:
        views["animation"] = write_animation(tracks, folder / ANIMATION_NAME, fps=fps)
    if before_page is not None and not before_page():
        views["notes"].append(f"no {PAGE_NAME}: the summaries it would show were not written")
        return views
    try:
        views["page"] = write_html_report(folder, fps=fps, tracks=tracks, summary=summary)
    except ReportError as exc:
        views["notes"].append(f"no {PAGE_NAME}: {exc}")
    return views
