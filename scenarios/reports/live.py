"""The live part of the browser report: the closed loop in WebAssembly, run in the page.

Where the WebAssembly toolchain is installed (``pip install 'rvm1[web]'``,
:mod:`rvm1.wasm_build`), the page embeds the module (base64) with, for each run it can
repeat, what ``rvm1 run`` set it up with: the controller's C law, gain vector, gravity
source and model, the reference's poses and timing, the plant's parameter values by
value reference (every shipped set and the runs' own, as JSON written here from the
loaded sets: the page never parses TOML). ``live.js`` (package data beside this module)
builds the reference (closed-form inverse kinematics and the quintic, ports of
:mod:`rvm1.kinematics` and :mod:`rvm1.scenarios.references` checked against them by
tests/test_live_page.py), runs the loop and redraws. docs/live_page.md.

A run can be repeated in the page when its plant is rvm1's own model (``fmu = "native"``
or ``"python"``), its reference a quintic and its controller a law with a gain vector
(:data:`rvm1.controllers.c_forms.C_FORMS`).
"""

from __future__ import annotations

import base64
import html

from rvm1.controllers.signals import N
from rvm1.fmu_interface import BY_NAME
from rvm1.native import values_array
from rvm1.parameters import SHIPPED_SETS, load
from rvm1.robot_description import WAIST_COLUMN

from .views import asset

__all__ = ["INSTALL_HINT", "live_parts", "live_runs", "page_parts"]

INSTALL_HINT = "pip install 'rvm1[web]'"
#: Variables the page reads or sets in a parameter-value array (by value reference).
_VR_NAMES = ("a23", "a34", "S5", "p_z", "m_payload", "h_max")


def _vrs() -> dict:
    vr = {name: BY_NAME[name].vr for name in _VR_NAMES}
    vr["q0"] = [BY_NAME[f"q0[{i + 1}]"].vr for i in range(N)]
    vr["qd0"] = [BY_NAME[f"qd0[{i + 1}]"].vr for i in range(N)]
    return vr


def _why_not(spec) -> str:
    """Why the page cannot repeat ``spec``'s run, or ``""``."""
    if spec.fmu not in ("native", "python"):
        return "its plant is an FMU of its own, not rvm1's model"
    if spec.reference != "quintic":
        return f"its reference is {spec.reference!r}, the page makes quintic ones only"
    return ""


def _controller(spec, system, sampled) -> dict | str:
    """The page's controller entry, or why there is none."""
    from rvm1.controllers.c_forms import GRAVITY_SOURCES, c_form, gain_vector   # python-control
    form = c_form(system, sampled.discrete)
    if form is None or not form.law.gains:
        return f"controller {spec.controller!r} has no C law with a gain vector"
    twin = system.native_twin
    gains, start = [], 0
    for name, n, unit in form.law.gains:
        own = name in system.params
        gains.append({"name": name, "unit": unit, "offset": start, "n": n,
                      "editable": own and n == N})
        start += n
    return {"law": form.law.code, "gains": gains,
            "vector": gain_vector(form, system.params, f"controller {system.name!r}").tolist(),
            "integral": int(form.integral), "gravity": GRAVITY_SOURCES[twin.get("gravity", "none")],
            "uses_model": bool(form.inverse_dynamics or twin.get("gravity") == "model")}


def _set_label(robot, sets: dict) -> str:
    """The key of ``robot``'s values in ``sets`` (added there if new)."""
    values = values_array(robot).tolist()
    for key, known in sets.items():
        if known == values:
            return key
    key = robot.name if robot.name not in sets else f"{robot.name} ({len(sets)})"
    sets[key] = values
    return key


def live_runs(tracks) -> tuple[list, dict, list]:
    """The runs the page can repeat, the parameter sets by label and the notes on the others."""
    from rvm1.controllers.c_forms import C_LAWS
    from rvm1.scenarios.loop import _prepare     # the run's setup, as rvm1 run makes it

    sets = {name: values_array(load(name)).tolist() for name in SHIPPED_SETS}
    runs, notes = [], []
    for track in tracks:
        spec = track.spec
        why = "its settings are not at hand (a page rewritten from a folder)" if spec is None else _why_not(spec)
        if not why:
            plant, model, system, sampled, _t, ref, q0 = _prepare(spec)
            ctrl = _controller(spec, system, sampled)
            why = ctrl if isinstance(ctrl, str) else ""
        if why:
            notes.append(f"run {track.name!r}: {why}")
            continue
        ctrl["model_set"] = None if spec.controller_model is None else _set_label(model, sets)
        # lqr's gain is designed from its model set: with the plant's set as its model, the
        # page cannot change the plant without the design rvm1 run would make again
        ctrl["designed_on_plant"] = ctrl["law"] == C_LAWS["STATE_FEEDBACK"].code and ctrl["model_set"] is None
        runs.append({
            "name": track.name, "plant_set": _set_label(plant, sets), "controller": ctrl,
            "q0": None if spec.q0 is None else [float(x) for x in q0],
            "initial": {"position": list(spec.initial.position), "rpy_deg": list(spec.initial.rpy_deg)},
            "final": {"position": list(spec.final.position), "rpy_deg": list(spec.final.rpy_deg)},
            "elbow": spec.elbow, "start": spec.start, "move_time": spec.move_time,
            "duration": spec.duration, "step": spec.step, "h_max": spec.h_max,
            "divergence_limit": spec.divergence_limit, "settle_fraction": spec.settle_fraction,
            "settle_floor": spec.settle_floor})
    return runs, sets, notes


def live_parts(tracks, summary_rows) -> dict:
    """What the page needs to be live, or why it is not.

    Returns
    -------
    dict
        ``{"data": {...} or None, "wasm": base64 text or None, "note": str}``: ``data``
        (JSON for the page: runs, parameter sets, value references, the recorded runs'
        summary rows) and ``wasm`` are None when the page stays static; ``note`` then
        says why and how to get the live page.
    """
    from rvm1.scenarios.native_loop import BLOCK
    from rvm1.wasm_build import WasmBuildError, build_wasm, toolchain

    if toolchain() is None:
        return {"data": None, "wasm": None,
                "note": f"This page is static. For a live one, where gains, parameter set, "
                        f"payload and the move can be changed and run in the page: "
                        f"{INSTALL_HINT}, then rvm1 run again."}
    runs, sets, notes = live_runs(tracks)
    if not runs:
        return {"data": None, "wasm": None,
                "note": "No run of this scenario can be repeated in the page: " + "; ".join(notes)}
    try:
        wasm = base64.b64encode(build_wasm().read_bytes()).decode("ascii")
    except WasmBuildError as exc:
        return {"data": None, "wasm": None, "note": f"The live page could not be made: {exc}"}
    recorded = {r["name"]: {k: r.get(k) for k in _METRICS} for r in summary_rows}
    from rvm1.controllers.c_forms import GRAVITY_SOURCES
    data = {"runs": runs, "sets": sets, "vr": _vrs(), "recorded": recorded, "block": BLOCK,
            "waist_column": WAIST_COLUMN, "gravity_sources": GRAVITY_SOURCES}
    return {"data": data, "wasm": wasm, "note": "; ".join(notes)}


#: The summary metrics the page shows for the recorded and the page's run.
_METRICS = ("rms_joint_error", "max_joint_error", "final_joint_error", "rms_tool_error",
            "max_tool_error", "final_tool_error", "settling_time")


_FORM = """<h2>Run it here</h2><form id='live-form' class='live'>
<label>run <select id='live-run'></select></label>
<label>parameter set <select id='live-set'></select></label>
<label>payload mass [kg] <input id='live-payload' type='number' step='any' min='0' title='payload mass'></label>
<label>end point x, y, z [m] <input id='live-end-0' type='number' step='any' title='end point x'>
<input id='live-end-1' type='number' step='any' title='end point y'>
<input id='live-end-2' type='number' step='any' title='end point z'></label>
<label>move duration [s] <input id='live-move' type='number' step='any' min='0' title='move duration'></label>
<div id='live-gains'></div>
<button id='live-go' type='button'>run</button> <span id='live-status'>loading</span>
<p class='note'>{note}</p></form><table id='live-table'></table>"""


def page_parts(parts: dict, inline_json) -> tuple[str, str, str]:
    """The page's live section, its data elements and its script, from :func:`live_parts`
    (``inline_json`` writes JSON safe inside a script element); the section is only the
    note when the page is static."""
    note = html.escape(parts["note"])
    if parts["data"] is None:
        return f"<p class='note' id='live-note'>{note}</p>", "", ""
    note = ("Runs the closed loop of rvm1 run, compiled to WebAssembly, in this page: "
            "change a gain, the parameter set, the payload or the move and press run. "
            + (f"Not here: {note}" if note else ""))
    data = (f"<script type='application/json' id='rvm1-live-data'>{inline_json(parts['data'])}</script>"
            f"<script type='application/wasm+base64' id='rvm1-wasm'>{parts['wasm']}</script>")
    return _FORM.format(note=note.strip()), data, asset("live.js")
