"""Build a native component FMU (reference, controller, model, closed loop) from its variable table.

A component is data (:class:`Component`): one variable table (:class:`rvm1.fmu_interface.Variable`
rows, value reference = index), the start values, the ``CMP_*`` switches of
``fmu_src/c/component.h`` and the C tables the component reads (reference samples,
value-reference maps). From it this module writes, like the plant's
:mod:`rvm1.native_build`,

* ``fmu_variables.h``: the component's table for ``fmu_core.c`` (by
  :func:`rvm1.native_build.generate_header`) and the hooks of ``component.c``;
* ``component_config.h``: the tables, read by ``component.c`` only;
* ``rvm1_variables.h``: the plant's table, which ``model.c`` (the arm's equations, also
  used for G and inverse dynamics) is written against;
* ``modelDescription.xml`` by the one writer :mod:`rvm1.model_description`;

and compiles the FMU (FMI 2.0 or 3.0 co-simulation, ``sources/`` inside).
"""

from __future__ import annotations

import hashlib
import html
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .fmu_interface import UNITS, VARIABLES, Variable
from .c_compile import NativeBuildError, compile_binary
from .native_build import (CORE_SOURCES, LAZY_OUTPUTS, MODEL_SOURCES, _CAPABILITIES, _LOG_CATEGORIES,
                           _PLATFORM_DIR, _build_description, _identifier, _token, c_source_dir,
                           generate_header)
from .model_description import model_description
from .number_text import exact

__all__ = ["Component", "COMPONENT_SOURCES", "build_component_fmu", "plant_map", "table"]

#: C files compiled per FMI version: the arm's and the core's (rvm1.native_build) and the
#: component hooks with the controllers and the loop step they take.
COMPONENT_SOURCES = {v: MODEL_SOURCES + ("control.c", "loop.c", "component.c") + CORE_SOURCES
                     + (f"fmi{v}_glue.c",) for v in (2, 3)}
_HEADERS = ("model.h", "rvm1_controllers.h", "control.h", "loop.h", "component.h", "fmu_core.h")
#: The plant's units and those of controller gains.
COMPONENT_UNITS = {
    **UNITS,
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, {}),
    "N.m/(rad.s)": ({"kg": 1, "m": 2, "s": -3, "rad": -1}, {}),
    "1/s": ({"s": -1}, {}),
    "1/s2": ({"s": -2}, {}),
}
_HOOKS = """
/* component.c's hooks behind fmu_core's names (not inside component.c itself); model.h
 * maps those names to prefixed ones first, hence the #undef */
#include "component.h"
#ifndef RVM1_COMPONENT_IMPL
#undef model_setup
#undef model_outputs
#undef model_lazy_outputs
#undef model_step
#define ModelData ComponentData
#define model_setup component_setup
#define model_outputs component_outputs
#define model_lazy_outputs component_lazy_outputs
#define model_step component_step
#endif
"""


def table(rows) -> tuple:
    """Variables from ``(name, causality, unit, description[, feedthrough])`` rows, vr = index."""
    out = []
    for k, row in enumerate(rows):
        name, causality, unit, description, *rest = row
        out.append(Variable(name, k, causality, "fixed" if causality == "parameter" else "continuous",
                            unit, description, name, bool(rest and rest[0])))
    return tuple(out)


def plant_map(variables, prefix: str = "", causalities=("parameter",)) -> np.ndarray:
    """For each plant variable (:data:`VARIABLES` order), the value reference of
    ``prefix + name`` in ``variables`` if it has one of ``causalities``, else -1."""
    index = {v.name: v.vr for v in variables if v.causality in causalities}
    return np.array([index.get(prefix + v.name, -1) for v in VARIABLES], dtype=int)


@dataclass
class Component:
    """A component FMU as data.

    Attributes
    ----------
    name : str
        modelIdentifier and file stem (a C identifier).
    model_name, description : str
        modelDescription ``modelName`` and ``description``.
    variables : tuple of Variable
        The FMU's variables; value reference = index.
    values : dict
        Start values of the inputs and parameters ``{name: float}``.
    config : dict
        ``CMP_*`` macros of component.h (numbers).
    tables : dict
        ``{C name: (C type, array)}`` written to component_config.h.
    plant_values : dict
        Start values of the plant table (:func:`rvm1.fmu_interface.start_values`): the
        entries a component does not set (``CMP_PLANT_START``).
    default_experiment : dict
        ``startTime``, ``stopTime``, ``stepSize`` [s].
    documentation : str
        HTML body of the documentation page.
    """

    name: str
    model_name: str
    description: str
    variables: tuple
    values: dict
    config: dict
    tables: dict
    plant_values: dict
    default_experiment: dict
    documentation: str = ""
    set_name: str = field(default="")


def _c_array(name: str, ctype: str, array) -> str:
    a = np.asarray(array)
    if a.size == 0:
        a = np.zeros((1,) * max(a.ndim, 1), dtype=a.dtype)   # C has no empty arrays
    fmt = exact if ctype == "double" else (lambda x: str(int(x)))
    dims = "".join(f"[{n}]" for n in a.shape)
    if a.ndim == 1:
        body = "{" + ", ".join(fmt(x) for x in a) + "}"
    else:
        body = "{\n" + ",\n".join("{" + ", ".join(fmt(x) for x in row) + "}" for row in a) + "}"
    return f"static const {ctype} {name}{dims} = {body};"


def _config_header(c: Component) -> str:
    start = np.array([c.plant_values.get(v.name, 0.0) for v in VARIABLES])
    lines = ["/* Generated by rvm1.component_build; do not edit. Tables read by component.c. */",
             "#ifndef RVM1_COMPONENT_CONFIG_H", "#define RVM1_COMPONENT_CONFIG_H", "",
             _c_array("CMP_PLANT_START", "double", start)]
    lines += [_c_array(name, ctype, arr) for name, (ctype, arr) in c.tables.items()]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _fmu_variables(c: Component, token: str) -> str:
    macros = [f"#define {k} {exact(v) if isinstance(v, float) else int(v)}"
              for k, v in {"CMP_PLANT_N": len(VARIABLES), **c.config}.items()]
    # the arm's lazy outputs (qdd), where the component has the arm and they are its outputs
    outputs = {v.name for v in c.variables if v.causality == "output"}
    lazy = [n for n in LAZY_OUTPUTS if n in outputs] if c.config.get("CMP_PLANT") else []
    return generate_header(c.values, token, c.set_name, variables=c.variables,
                           guard="RVM1_FMU_VARIABLES_H", source=f"the {c.name} component's table",
                           extra_lines=["/* component switches and sizes (component.h) */", *macros,
                                        _HOOKS], lazy=lazy)


def _digest(c: Component) -> str:
    h = hashlib.sha256()
    for name, (ctype, arr) in sorted(c.tables.items()):
        h.update(name.encode() + ctype.encode() + np.ascontiguousarray(arr).tobytes())
    h.update(repr(sorted(c.config.items())).encode())
    return h.hexdigest()


def build_component_fmu(c: Component, out_dir, fmi_version: int = 2) -> Path:
    """Compile a component FMU into ``out_dir`` (``<name>.fmu``, written atomically).

    Raises
    ------
    NativeBuildError
        Bad name or FMI version, missing compiler or headers, compile errors.
    """
    if fmi_version not in (2, 3):
        raise NativeBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    model_identifier = _identifier(c.name)
    token = _token(c.values, c.variables, _digest(c))
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise NativeBuildError(f"C compiler {compiler!r} not found (set CC)")
    src = c_source_dir()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{c.name}.fmu"
    sources_list = COMPONENT_SOURCES[fmi_version]
    with tempfile.TemporaryDirectory(prefix="rvm1_component_") as tmp:
        tmp = Path(tmp)
        sources = tmp / "sources"
        sources.mkdir()
        for f in sources_list + _HEADERS:
            (sources / f).write_bytes((src / f).read_bytes())
        (sources / "rvm1_variables.h").write_text(
            generate_header(c.plant_values, _token(c.plant_values), c.set_name))
        (sources / "fmu_variables.h").write_text(_fmu_variables(c, token))
        (sources / "component_config.h").write_text(_config_header(c))
        if fmi_version == 3:
            (sources / "buildDescription.xml").write_bytes(_build_description(model_identifier,
                                                                              sources_list))
        binary = compile_binary(compiler, sources, sources_list, tmp / f"{model_identifier}.so",
                                f"the component FMU {c.name}")
        attributes = {"modelName": c.model_name,
                      ("guid" if fmi_version == 2 else "instantiationToken"): token,
                      "description": c.description, "generationTool": "rvm1.component_build",
                      "variableNamingConvention": "structured"}
        if fmi_version == 2:
            attributes["numberOfEventIndicators"] = "0"
        md = model_description(fmi_version, c.values, attributes,
                               {"modelIdentifier": model_identifier, **_CAPABILITIES[fmi_version]},
                               _LOG_CATEGORIES, sources_list if fmi_version == 2 else (),
                               variables=c.variables, default_experiment=c.default_experiment,
                               units=COMPONENT_UNITS)
        doc = (f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(c.name)}'
               f"</title></head><body>\n<h1>{html.escape(c.name)}: {html.escape(c.description)}</h1>\n"
               f"{c.documentation}\n<p>Building from <code>sources/</code>: compile "
               f"{', '.join(sources_list)} as C99 with the FMI {fmi_version}.0 headers on the "
               "include path and link libm.</p>\n</body></html>\n")
        tmp_fmu = tmp / fmu_path.name
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(binary, f"binaries/{_PLATFORM_DIR[fmi_version]}/{model_identifier}.so")
            for f in sorted(sources.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.writestr("documentation/index.html" if fmi_version == 3 else "documentation/_main.html", doc)
        # a hidden temporary that a kill leaves removed, or renamed into place whole
        with open(tmp_fmu, "rb") as src, atomic_write(fmu_path, "wb") as dst:
            shutil.copyfileobj(src, dst)
    return fmu_path
