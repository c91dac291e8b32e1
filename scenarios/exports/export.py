"""``rvm1 export``: every run of a scenario as standard FMI / SSP artifacts (docs/export.md).

Per run, in ``<out>/<stem>/`` (:func:`run_stem`):

* ``RVM1Loop_<run>_fmi2.fmu``, ``RVM1Loop_<run>_fmi3.fmu`` - the closed loop (reference,
  controller, plant) as one native FMU without inputs, for any single-FMU tool;
* ``<run>.ssp`` - SSP 1.0: the reference, controller (and, for a controller compensating
  another parameter set's G, a model FMU) and the run's own native plant FMU (its defaults
  the run's start values), FMI 2.0, with the plant's values also bound on the plant
  component (``resources/plant.ssv``), so that libcosim, ecos and fmpy start it alike;
* ``<run>_loop.ssp`` - SSP 1.0 with the FMI 2.0 closed-loop FMU as its one component: no
  connections, so any master, Jacobi ones included, reproduces ``rvm1 run``;
* ``components/`` - the SSP's component FMUs, also usable one by one.

A controller that cannot be exported stops that run's export with :class:`ExportError`
naming it and saying what can be exported.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import shutil
from pathlib import Path

import numpy as np

from rvm1.atomic import write_text_atomic
from rvm1.component_build import build_component_fmu
from rvm1.controllers.signals import SIGNALS, TAU, N
from rvm1.fmu_interface import BY_NAME, start_values
from rvm1.native_build import build_native_fmu

from ..durable import lock_folder
from .components import (ExportError, closed_loop_component, controller_component,
                                controller_law, model_component, reference_component)
from ..spec import ScenarioError
from .ssp import write_ssp

__all__ = ["ExportError", "MARKER", "STEM_MAX", "export_run", "export_scenario", "run_stem"]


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

    from ..loop import _prepare as prepare, check_sampled_loop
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
    result = {"closed_loop": closed, "ssp": ssp, "components": components, "step": spec.step,
              "duration": spec.duration}
    if 2 in closed:
        # the exact arrangement for a Jacobi master: one component, no connections
        outputs = {s: ("output", "rad" if s.startswith(("q", "e")) else "N.m")
                   for g in ("q", "q_ref", "e", "tau") for s in (f"{g}[{i + 1}]" for i in range(N))}
        result["ssp_loop"] = write_ssp(out_dir / f"{stem}_loop.ssp", f"{stem}_loop",
                                       {"loop": (closed[2], outputs)}, [], {}, 0.0, spec.duration)
    return result


#: Marks a folder as a run's export (``rvm1 export`` replaces or removes only such folders).
MARKER = ".rvm1-export"
#: Suffix of the folder a run is exported into before it replaces ``<out>/<stem>``; one
#: left by a killed export is removed by the next export into the same folder.
_BUILDING = ".rvm1-export-building"


def _hidden_folder(out_dir: Path, stem: str) -> Path:
    """A new hidden folder in ``out_dir`` (mode as a plain mkdir gives, not mkdtemp's 0700:
    it becomes the run's folder)."""
    while True:
        folder = out_dir / f".{stem}.{secrets.token_hex(4)}{_BUILDING}"
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            continue


def _relocated(result: dict, old: Path, new: Path) -> dict:
    move = lambda p: new / Path(p).relative_to(old)   # noqa: E731
    moved = {**result, "closed_loop": {v: move(p) for v, p in result["closed_loop"].items()},
             "ssp": move(result["ssp"]), "components": {k: move(p) for k, p in
                                                         result["components"].items()}}
    if "ssp_loop" in result:
        moved["ssp_loop"] = move(result["ssp_loop"])
    return moved


def _listed(out_dir: Path) -> set:
    """Run folders the manifest of an earlier export in ``out_dir`` lists (exports made
    before the marker existed carry none)."""
    try:
        runs = json.loads((out_dir / "manifest.json").read_text(encoding="utf-8"))["runs"]
        return {Path(r["ssp"]).parts[0] for r in runs.values() if isinstance(r, dict) and "ssp" in r}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError):
        return set()


def _owned(folder: Path, listed=frozenset()) -> bool:
    return (folder / MARKER).is_file() or folder.name in listed


def _replace_folder(new: Path, final: Path) -> None:
    """``new`` in place of ``final`` (an earlier export of the run, or nothing)."""
    if final.exists():
        old = _hidden_folder(final.parent, final.name)
        os.replace(final, old / final.name)
        os.replace(new, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(new, final)


def _stems(runs) -> dict:
    """``{run name: stem or error message}``: a stem already taken by an earlier run is refused."""
    taken, out = {}, {}
    for spec in runs:
        stem = run_stem(spec.name)
        if stem in taken:
            out[spec.name] = ExportError(
                f"run {spec.name!r}: its file names ({stem}) are those of run {taken[stem]!r} "
                "(characters other than ASCII letters, digits and _ become _); rename one of them")
        else:
            taken[stem] = spec.name
            out[spec.name] = stem
    return out


def export_scenario(path, out_dir, fmi_versions=(2, 3), progress=None) -> dict:
    """Export every run of a scenario file into ``out_dir/<stem>/``; writes ``manifest.json``.

    Each run is built in a hidden folder of ``out_dir`` and then replaces that run's earlier
    export, so a kill or a full disk leaves the earlier export or the new one, never a torn
    file. Folders of an earlier export (marked by :data:`MARKER`) whose run is no longer in
    the file or can no longer be exported are removed; other folders are left alone, and a
    run whose folder exists without the marker is refused. ``out_dir`` belongs to this
    process while it exports (another exporter or ``rvm1 run`` there is refused).

    Returns
    -------
    dict
        ``{run name: export_run(...) or {"error": message}}`` (a run that cannot be set up
        or exported is recorded with its message; the others are still exported).
    """
    from ..config import load_scenario
    scenario = load_scenario(path)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:               # under a file, /proc, a read-only folder
        raise ScenarioError(f"--out {out_dir}: cannot make the folder "
                            f"({exc.strerror or exc})") from None
    try:
        # one exporter per folder: the leftovers removed next could be another's work
        lock_folder(out_dir)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    for stale in out_dir.glob(f".*{_BUILDING}"):     # left by a killed export
        shutil.rmtree(stale, ignore_errors=True)
    for stale in out_dir.glob(".manifest.json.*.tmp"):   # rvm1.atomic's, of a killed export
        stale.unlink(missing_ok=True)
    stems = _stems(scenario.runs)
    listed = _listed(out_dir)
    done = {}
    for spec in scenario.runs:
        stem = stems[spec.name]
        final = out_dir / stem if isinstance(stem, str) else None
        try:
            if not isinstance(stem, str):
                raise stem
            if final.exists() and not _owned(final, listed):
                raise ExportError(f"run {spec.name!r}: {final} exists and is not an earlier export "
                                  f"(no {MARKER} in it); remove it or export into another --out")
            building = _hidden_folder(out_dir, stem)
            try:
                result = export_run(spec, building, fmi_versions)
                (building / MARKER).write_text(spec.name + "\n", encoding="utf-8")
                _replace_folder(building, final)
            finally:
                shutil.rmtree(building, ignore_errors=True)
            done[spec.name] = _relocated(result, building, final)
        except ScenarioError as exc:     # ExportError, or a run rvm1 run would refuse too
            done[spec.name] = {"error": str(exc)}
            if final is not None and _owned(final, listed):
                shutil.rmtree(final)     # an earlier export of a run that no longer exports
        if progress is not None:
            progress(spec.name, done[spec.name])
        _write_manifest(out_dir, path, done)
    current = {out_dir / s for s in stems.values() if isinstance(s, str)}
    for folder in out_dir.iterdir():
        if folder.is_dir() and folder not in current and _owned(folder, listed):
            shutil.rmtree(folder)         # a run no longer in the scenario file
    return done


def _write_manifest(out_dir: Path, scenario, done: dict) -> None:
    manifest = {name: ({"error": r["error"]} if "error" in r else
                       {"closed_loop": {f"fmi{v}": str(p.relative_to(out_dir)) for v, p in
                                        r["closed_loop"].items()},
                        "ssp": str(r["ssp"].relative_to(out_dir)), "step": r["step"],
                        "duration": r["duration"],
                        **({"ssp_loop": str(r["ssp_loop"].relative_to(out_dir))}
                           if "ssp_loop" in r else {})})
                for name, r in done.items()}
    write_text_atomic(out_dir / "manifest.json",
                      json.dumps({"scenario": str(scenario), "runs": manifest}, indent=2,
                                 ensure_ascii=False))
