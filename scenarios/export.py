"""``rvm1 export``: every run of a scenario as standard FMI / SSP artifacts (docs/export.md).

Per run, in ``<out>/<run name>/``:

* ``RVM1Loop_<run>_fmi2.fmu``, ``RVM1Loop_<run>_fmi3.fmu`` - the closed loop (reference,
  controller, plant) as one native FMU without inputs, for any single-FMU tool;
* ``<run>.ssp`` - SSP 1.0: the reference, controller (and, for a controller compensating
  another parameter set's G, a model FMU) and the native plant FMU, FMI 2.0, with the
  plant's parameter values in ``resources/parameters.ssv``;
* ``components/`` - the SSP's component FMUs, also usable one by one.

A controller that cannot be exported stops that run's export with :class:`ExportError`
naming it and saying what can be exported.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from rvm1.component_build import build_component_fmu
from rvm1.controllers.signals import SIGNALS, TAU, N
from rvm1.fmu_interface import BY_NAME, start_values
from rvm1.native_build import NativeBuildError, build_native_fmu

from .export_components import (ExportError, closed_loop_component, controller_component,
                                controller_law, model_component, reference_component)
from .spec import ScenarioError
from .ssp import write_ssp

__all__ = ["ExportError", "export_run", "export_scenario", "run_stem"]


#: Longest run stem [characters]: the FMU file names (``RVM1Controller_<stem>.fmu``) stay
#: below the 255-byte limit of a file name with room to spare.
STEM_MAX = 64


def run_stem(name: str) -> str:
    """A run name as a C identifier part (the FMUs' modelIdentifiers) and folder name.

    Characters other than ASCII letters, digits and ``_`` become ``_``. A name that had
    non-ASCII letters, or that would be longer than :data:`STEM_MAX`, gets a digest of the
    whole name appended (cut to fit), so such names stay visible and distinct; two ASCII
    names that differ only in replaced characters (``"a b"``, ``"a_b"``) give the same stem
    and :func:`export_scenario` refuses the second.
    """
    stem = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if stem and name.isascii() and len(stem) <= STEM_MAX:
        return stem
    digest = hashlib.sha256(name.encode("utf-8")).hexdigest()[:10]
    return f"{stem[:STEM_MAX - len(digest) - 1]}_{digest}"


def _prepare(spec):
    """The runner's own setup (same reference and controller) and its sampled-loop check."""
    from rvm1 import dynamics
    from rvm1.controllers.signals import INPUTS

    from .loop import _prepare as prepare, check_sampled_loop
    prepared = plant_robot, _, system, _, _, _, q0 = prepare(spec)
    if spec.check_step:
        u0 = np.zeros(len(INPUTS))
        u0[INPUTS.find("q_ref")] = u0[INPUTS.find("q")] = q0
        u0[INPUTS.find("G")] = dynamics.gravity(plant_robot, q0)
        check_sampled_loop(plant_robot, system, u0, spec.step, q0)
    return prepared


def _ssp_layout(law, has_model: bool):
    """Components' connectors and the ordered connections of the SSP."""
    ref_out = [s for s in law.inputs if s.split("[")[0] in ("q_ref", "qd_ref", "qdd_ref")]
    plant_out = SIGNALS["q"] + SIGNALS["qd"] + SIGNALS["G"] + [f"p[{k}]" for k in (1, 2, 3)] \
        + [f"rpy[{k}]" for k in (1, 2, 3)]
    links = [("reference", s, "controller", s) for s in ref_out]
    links += [("plant", s, "controller", s) for s in law.inputs if s.split("[")[0] in ("q", "qd")]
    if has_model:
        links += [("plant", s, "model", s) for s in SIGNALS["q"] + SIGNALS["qd"]]
        links += [("model", s, "controller", s) for s in SIGNALS["G"] if s in law.inputs]
    else:
        links += [("plant", s, "controller", s) for s in SIGNALS["G"] if s in law.inputs]
    links += [("controller", t, "plant", t) for t in TAU]
    unit = lambda s: BY_NAME[s].unit if s in BY_NAME else ""   # noqa: E731
    connectors = {
        "reference": {s: ("output", unit(s.replace("_ref", ""))) for s in ref_out},
        "controller": {**{s: ("input", unit(s.replace("_ref", ""))) for s in law.inputs},
                       **{t: ("output", "N.m") for t in TAU}},
        "plant": {**{t: ("input", "N.m") for t in TAU}, **{s: ("output", unit(s)) for s in plant_out}},
    }
    if has_model:
        connectors["model"] = {**{s: ("input", unit(s)) for s in SIGNALS["q"] + SIGNALS["qd"]},
                               **{s: ("output", "N.m") for s in SIGNALS["G"]}}
    return connectors, links


def export_run(spec, out_dir, fmi_versions=(2, 3)) -> dict:
    """Export one run (see the module docstring).

    Returns
    -------
    dict
        ``closed_loop`` ({FMI version: path}), ``ssp`` (path), ``components`` ({name: path}).

    Raises
    ------
    ExportError
        The run's controller (or reference) cannot be exported.
    rvm1.scenarios.spec.ScenarioError
        The run itself is invalid (as ``rvm1 run`` would say).
    """
    plant_robot, _, _, sampled, t, ref, q0 = _prepare(spec)
    stem = run_stem(spec.name)
    out_dir = Path(out_dir)
    comp_dir = out_dir / "components"
    comp_dir.mkdir(parents=True, exist_ok=True)
    law = controller_law(sampled)
    closed = {}
    for version in fmi_versions:
        c = closed_loop_component(f"RVM1Loop_{stem}_fmi{version}", law, ref, plant_robot, q0,
                                  spec.h_max, spec.step, spec.duration)
        closed[version] = build_component_fmu(c, out_dir, version)

    ssp_law = controller_law(sampled, g_port=True)
    has_model = ssp_law.kind == 0 and ssp_law.model is not None
    set_name = plant_robot.name
    components = {
        "reference": build_component_fmu(
            reference_component(f"RVM1Reference_{stem}", ref, spec.step, spec.duration, set_name),
            comp_dir, 2),
        "controller": build_component_fmu(
            controller_component(f"RVM1Controller_{stem}", ssp_law, spec.step, spec.duration,
                                 set_name), comp_dir, 2),
    }
    if has_model:
        components["model"] = build_component_fmu(
            model_component(f"RVM1Model_{run_stem(ssp_law.model.name)}", ssp_law.model, spec.step,
                            spec.duration), comp_dir, 2)
    # The run's own plant: its defaults are this run's start values and parameter set, for
    # tools that apply no parameter binding (fmpy's simulate_ssp); the SSP binds them too.
    settings = {"q0": q0, "qd0": np.zeros(N), "h_max": spec.h_max}
    components["plant"] = build_native_fmu(plant_robot, comp_dir, 2, f"RVM1Plant_{stem}", settings)
    connectors, links = _ssp_layout(ssp_law, has_model)
    plant_values = start_values(plant_robot, **settings)
    bound = {}
    for name, value in plant_values.items():
        if BY_NAME[name].causality == "parameter":
            bound[name] = value
            connectors["plant"][name] = ("parameter", BY_NAME[name].unit)
    ssp = write_ssp(out_dir / f"{stem}.ssp", stem,
                    {k: (components[k], connectors[k]) for k in connectors}, links,
                    {"plant": bound}, 0.0, spec.duration)
    return {"closed_loop": closed, "ssp": ssp, "components": components, "step": spec.step,
            "duration": spec.duration}


def export_scenario(path, out_dir, fmi_versions=(2, 3), progress=None) -> dict:
    """Export every run of a scenario file into ``out_dir/<run>/``; writes ``manifest.json``.

    Returns
    -------
    dict
        ``{run name: export_run(...) or {"error": message}}`` (a run that cannot be set up
        or exported is recorded with its message; the others are still exported).
    """
    from .config import load_scenario
    scenario = load_scenario(path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done = {}
    for spec in scenario.runs:
        try:
            done[spec.name] = export_run(spec, out_dir / run_stem(spec.name), fmi_versions)
        except ScenarioError as exc:     # ExportError, or a run rvm1 run would refuse too
            done[spec.name] = {"error": str(exc)}
        if progress is not None:
            progress(spec.name, done[spec.name])
        manifest = {name: ({"error": r["error"]} if "error" in r else
                           {"closed_loop": {f"fmi{v}": str(p.relative_to(out_dir)) for v, p in
                                            r["closed_loop"].items()},
                            "ssp": str(r["ssp"].relative_to(out_dir)), "step": r["step"],
                            "duration": r["duration"]})
                    for name, r in done.items()}
        part = out_dir / "manifest.json.part"
        part.write_text(json.dumps({"scenario": str(path), "runs": manifest}, indent=2))
        os.replace(part, out_dir / "manifest.json")
    return done
