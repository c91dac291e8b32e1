"""Build the native (C) plant FMU, FMI 2.0 or 3.0, co-simulation and model exchange, no Python inside.

The FMU's interface is the one variable table :data:`rvm1.fmu_interface.VARIABLES`; this
module generates from it, for one parameter set,

* ``rvm1_variables.h``: value references, names, causalities, start values and the
  outputs computed only when read, for the C sources in ``fmu_src/c`` (``model*.c`` the
  model, ``fmu_core.c``, ``fmu_state.c``, ``fmu_me.c`` the FMI-independent instance logic,
  ``fmi2_glue.c`` / ``fmi3_glue.c`` the entry points; :data:`C_SOURCES`);
* ``fmu_variables.h``, the core's view of the plant: that table, ``model.h`` and the
  continuous states of model exchange;
* ``modelDescription.xml`` through the one writer :mod:`rvm1.model_description` (and
  ``sources/buildDescription.xml`` for FMI 3.0);
* a reference result ``documentation/reference_fall.csv``: the default-experiment step of
  0.1 ms with ``tau = 0`` from ``q0 = qd0 = 0`` over :data:`REFERENCE_DURATION`, computed
  with the Python model :func:`rvm1.integrate.advance`;

and compiles the binary with the system C compiler (``cc``, C99, libm only). The FMI
headers are taken from fmpy (``fmpy/c-code``); they are not copied into the FMU, since an
importing tool that compiles ``sources/`` provides its own.

About 450 lines on purpose: the headers, the modelDescription, the documentation and the
archive of one FMU are generated together from the one variable table, and the source
lists here are the ones every other C build (components, the native library, the
WebAssembly page) takes; the compile step is :mod:`rvm1.c_compile`.
"""

from __future__ import annotations

import hashlib
import html
import os
import platform
import re
import shutil
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from importlib import resources
from pathlib import Path

import numpy as np

from .number_text import exact
from .atomic import atomic_write
from .artifacts import MODEL_NAME, build_dir, fmu_stem, sources_digest
from .build_cache import cached, key
from .c_compile import CFLAGS, NativeBuildError, compile_binary, fmi_header_dir
from .fmu_interface import BY_NAME, DEFAULT_EXPERIMENT, DEFAULT_H_MAX, VARIABLES, start_values
from .model_description import model_description
from .integrate import advance
from .parameters import Robot, load

__all__ = [
    "CFLAGS",
    "CORE_SOURCES",
    "C_SOURCES",
    "LAZY_OUTPUTS",
    "MODEL_SOURCES",
    "REFERENCE_DURATION",
    "NativeBuildError",
    "build_native_fmu",
    "c_source_dir",
    "fmi_header_dir",
    "generate_header",
    "native_model_description",
    "reference_run",
]

#: The arm's C files: FMU hooks, parameters, dynamics (also in the component FMUs and the
#: native library, rvm1.component_build and rvm1.native).
MODEL_SOURCES = ("model.c", "model_params.c", "model_dynamics.c")
#: The FMI-independent core: instance, FMU states, model exchange (every native FMU).
CORE_SOURCES = ("fmu_core.c", "fmu_state.c", "fmu_me.c")
#: C files of the plant FMU per FMI version: the one list, shipped in sources/ and
#: compiled as listed (model_deriv.c: the plant's directional derivatives).
C_SOURCES = {v: MODEL_SOURCES + ("model_deriv.c",) + CORE_SOURCES + (f"fmi{v}_glue.c",) for v in (2, 3)}
_HEADERS = ("model.h", "fmu_core.h")
#: The plant's outputs computed only when read (model_lazy_outputs, fmu_core.h): those the
#: inputs reach directly, qdd (a forward dynamics), so that setting the torque before a
#: step costs nothing and a bad torque leaves the other outputs readable.
LAZY_OUTPUTS = tuple(v.name for v in VARIABLES if v.feedthrough)
_PLATFORM_DIR = {2: "linux64", 3: "x86_64-linux"}
#: Length of the reference run shipped in documentation/ [s].
REFERENCE_DURATION = 0.2
_CAUSALITY_CODE = {"input": 0, "output": 1, "parameter": 2}
_LOG_CATEGORIES = (
    ("logStatusError", "Errors (always reported)"),
    ("logStatusWarning", "Warnings (always reported)"),
    ("logCalls", "Every FMI call, when debug logging is on"),
)


def c_source_dir():
    """The C sources: package data of ``rvm1.native_c`` (``fmu_src/c`` in the source tree).

    Returns
    -------
    importlib.resources.abc.Traversable
    """
    return resources.files("rvm1.native_c")


def _token(values: dict, variables=VARIABLES, extra: str = "") -> str:
    """GUID / instantiation token: a hash of the variable table, the start values and
    ``extra`` (a component's built-in tables)."""
    text = repr([(v.name, v.vr, v.causality, v.unit, values.get(v.name)) for v in variables])
    text += extra
    digest = hashlib.sha256(text.encode()).hexdigest()
    return "{" + str(uuid.UUID(digest[:32])) + "}"


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _array_groups(variables=VARIABLES):
    """``{prefix: [(index tuple, vr), ...]}`` from names like ``tau[1]`` or ``com[2,3]``
    (a structured name's dots become underscores: ``model.m[1]`` -> ``model_m``)."""
    groups: dict[str, list] = {}
    for var in variables:
        match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_.]*)(?:\[([0-9,]+)\])?", var.name)
        if match is None:
            raise NativeBuildError(f"variable name {var.name!r} has no C spelling")
        prefix, index = match.groups()
        prefix = prefix.replace(".", "_")
        idx = tuple(int(i) - 1 for i in index.split(",")) if index else ()
        groups.setdefault(prefix, []).append((idx, var.vr))
    return groups


def generate_header(values: dict, token: str, set_name: str, variables=VARIABLES,
                    guard: str = "RVM1_VARIABLES_H", source: str = "rvm1.fmu_interface.VARIABLES",
                    extra_lines=(), lazy=LAZY_OUTPUTS) -> str:
    """Text of ``rvm1_variables.h`` for the start values ``values`` (see :func:`start_values`).

    With ``variables`` (a component's table), the same for another FMU: ``guard`` is the
    include guard, ``extra_lines`` C lines placed before its end, ``lazy`` the names of the
    outputs its ``model_lazy_outputs`` computes (``RVM1_LAZY``).
    """
    n = len(variables)
    unknown = sorted(set(lazy) - {v.name for v in variables if v.causality == "output"})
    if unknown:
        raise NativeBuildError(f"lazy outputs {', '.join(unknown)} are not outputs of the table")
    lines = [
        f"/* Generated by rvm1.native_build from {source}; do not edit.",
        f" * Parameter set: {set_name}. Value reference = index in the table. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define RVM1_N_VARIABLES {n}",
        "/* the independent variable (FMI 3.0 lists it; FMI 2.0 defines time implicitly) */",
        f"#define RVM1_VR_TIME {n}u",
        f"#define RVM1_TOKEN {_c_string(token)}",
        f"#define RVM1_PARAMETER_SET {_c_string(set_name)}",
        *(f"#define RVM1_{c.upper()} {code}" for c, code in _CAUSALITY_CODE.items()),
        "",
        "static const char *const RVM1_NAMES[RVM1_N_VARIABLES] = {",
        *(f"    {_c_string(v.name)}," for v in variables),
        "};",
        "static const unsigned char RVM1_CAUSALITY[RVM1_N_VARIABLES] = {",
        *(f"    {_CAUSALITY_CODE[v.causality]}, /* {v.name} */" for v in variables),
        "};",
        "/* start values of inputs and parameters; outputs are computed */",
        "static const double RVM1_START[RVM1_N_VARIABLES] = {",
        *(f"    {exact(values.get(v.name, 0.0))}, /* {v.name} */" for v in variables),
        "};",
        "/* 1: an output computed only when one of them is read (model_lazy_outputs) */",
        "static const unsigned char RVM1_LAZY[RVM1_N_VARIABLES] = {",
        *(f"    {int(v.name in lazy)}, /* {v.name} */" for v in variables),
        "};",
        "",
        "/* value references by variable */",
    ]
    for prefix, items in _array_groups(variables).items():
        dims = len(items[0][0])
        if any(len(idx) != dims for idx, _ in items):
            raise NativeBuildError(f"variable {prefix}: mixed array ranks")
        if dims == 0:
            lines.append(f"#define VR_{prefix} {items[0][1]}u")
            continue
        shape = tuple(max(idx[d] for idx, _ in items) + 1 for d in range(dims))
        table = np.full(shape, -1, dtype=int)
        for idx, vr in items:
            table[idx] = vr
        if (table < 0).any():
            raise NativeBuildError(f"variable {prefix}: array has gaps")
        if dims == 1:
            body = "{" + ", ".join(map(str, table)) + "}"
        else:
            body = "{" + ", ".join("{" + ", ".join(map(str, row)) + "}" for row in table) + "}"
        dims_text = "".join(f"[{s}]" for s in shape)
        lines.append(f"static const unsigned int VR_{prefix}{dims_text} = {body};")
    lines += ["", *extra_lines, "#endif", ""]
    return "\n".join(lines)


_DESCRIPTION = ("Mitsubishi Movemaster RV-M1 5-axis arm plant (Lagrange-Euler dynamics), native C; "
                "co-simulation (RK4 with torque held over each communication step) and model "
                "exchange (states q, qd) with exact directional derivatives; parameter set {set}")
#: Capabilities shared by both interfaces, per FMI version.
_COMMON_CAPABILITIES = {
    2: dict(needsExecutionTool="false", canBeInstantiatedOnlyOncePerProcess="false",
            canNotUseMemoryManagementFunctions="true", canGetAndSetFMUstate="true",
            canSerializeFMUstate="true", providesDirectionalDerivative="true"),
    3: dict(needsExecutionTool="false", canBeInstantiatedOnlyOncePerProcess="false",
            canGetAndSetFMUState="true", canSerializeFMUState="true",
            providesDirectionalDerivatives="true", providesAdjointDerivatives="true"),
}
#: CoSimulation capabilities per FMI version (besides modelIdentifier).
_CAPABILITIES = {
    2: dict(_COMMON_CAPABILITIES[2], canHandleVariableCommunicationStepSize="true",
            canInterpolateInputs="false", maxOutputDerivativeOrder="0",
            canRunAsynchronuously="false"),
    3: dict(_COMMON_CAPABILITIES[3], canHandleVariableCommunicationStepSize="true",
            maxOutputDerivativeOrder="0", providesIntermediateUpdate="false",
            canReturnEarlyAfterIntermediateUpdate="false", hasEventMode="false"),
}
#: ModelExchange capabilities per FMI version: no events, so no completed integrator step
#: is needed.
_ME_CAPABILITIES = {
    2: dict(_COMMON_CAPABILITIES[2], completedIntegratorStepNotNeeded="true"),
    3: dict(_COMMON_CAPABILITIES[3], needsCompletedIntegratorStep="false",
            providesEvaluateDiscreteStates="false"),
}
_JOINTS = range(1, 6)
#: Model exchange's continuous states (state, derivative): der(q) = qd, der(qd) = qdd.
STATES = tuple((f"q[{i}]", f"qd[{i}]") for i in _JOINTS) + tuple((f"qd[{i}]", f"qdd[{i}]") for i in _JOINTS)


def state_dependencies() -> dict:
    """``{output: [states and inputs]}``: what each output of the plant depends on directly.

    q[i] and qd[i] are the states themselves; the tool pose p, rpy and the gravity torque
    G are functions of q; qdd (the forward dynamics) depends on every state and input.
    """
    q = [f"q[{i}]" for i in _JOINTS]
    qd = [f"qd[{i}]" for i in _JOINTS]
    tau = [f"tau[{i}]" for i in _JOINTS]
    deps = {}
    for var in VARIABLES:
        if var.causality != "output":
            continue
        if var.group in ("q", "qd"):
            deps[var.name] = [var.name]
        elif var.group == "qdd":
            deps[var.name] = q + qd + tau
        else:
            deps[var.name] = q
    return deps


def plant_fmu_variables() -> str:
    """Text of the plant's ``fmu_variables.h`` (fmu_core.h's include): its table, the model
    hooks of ``model.h`` and, for model exchange, the states of :data:`STATES` and the inputs
    by value reference."""
    def vrs(names):
        return "{" + ", ".join(str(BY_NAME[n].vr) for n in names) + "}"
    inputs = [v.name for v in VARIABLES if v.causality == "input"]
    return "\n".join([
        "/* Generated by rvm1.native_build: the plant's table and model hooks; the plant",
        " * offers model exchange and directional derivatives (fmu_core.h). */",
        "#ifndef RVM1_FMU_VARIABLES_H", "#define RVM1_FMU_VARIABLES_H",
        '#include "model.h"', '#include "rvm1_variables.h"', "",
        "#define RVM1_MODEL_EXCHANGE 1",
        f"#define FMU_NX {len(STATES)}", f"#define FMU_NU {len(inputs)}",
        "/* the continuous states, their derivatives (outputs) and the inputs */",
        f"static const unsigned int FMU_STATE_VR[FMU_NX] = {vrs(s for s, _ in STATES)};",
        f"static const unsigned int FMU_DERIVATIVE_VR[FMU_NX] = {vrs(d for _, d in STATES)};",
        f"static const unsigned int FMU_INPUT_VR[FMU_NU] = {vrs(inputs)};",
        "", "#endif", ""])


def native_model_description(fmi_version: int, values: dict, token: str, model_identifier: str,
                             set_name: str) -> bytes:
    """modelDescription.xml (FMI 2.0 or 3.0) of the native FMU, by the one writer."""
    if fmi_version not in (2, 3):
        raise NativeBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    attributes = {"modelName": MODEL_NAME,
                  ("guid" if fmi_version == 2 else "instantiationToken"): token,
                  "description": _DESCRIPTION.format(set=set_name),
                  "generationTool": "rvm1.native_build", "variableNamingConvention": "structured"}
    if fmi_version == 2:
        attributes["numberOfEventIndicators"] = "0"
    return model_description(fmi_version, values, attributes,
                             {"modelIdentifier": model_identifier, **_CAPABILITIES[fmi_version]},
                             _LOG_CATEGORIES, C_SOURCES[2] if fmi_version == 2 else (),
                             model_exchange={"modelIdentifier": model_identifier,
                                             **_ME_CAPABILITIES[fmi_version]},
                             states=STATES, dependencies=state_dependencies())


def _build_description(model_identifier: str, sources=C_SOURCES[3]) -> bytes:
    """FMI 3.0 ``sources/buildDescription.xml``: the C files and libm."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier)
    files = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in sources:
        ET.SubElement(files, "SourceFile", name=name)
    ET.SubElement(config, "Library", name="m")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def reference_run(robot, duration: float = REFERENCE_DURATION, every: int = 10):
    """The shipped reference: tau = 0 from q = qd = 0 at the default step and h_max.

    Returns
    -------
    ndarray, shape (k, 11)
        Rows ``(t [s], q[1..5] [rad], qd[1..5] [rad/s])`` every ``every`` steps.
    """
    h = DEFAULT_EXPERIMENT["stepSize"]
    n = int(round(duration / h))
    q, qd, tau = np.zeros(5), np.zeros(5), np.zeros(5)
    rows = [np.concatenate([[0.0], q, qd])]
    for k in range(1, n + 1):
        q, qd = advance(robot, q, qd, tau, h, DEFAULT_H_MAX)
        if k % every == 0:
            rows.append(np.concatenate([[k * h], q, qd]))
    return np.array(rows)


def _reference_csv(robot) -> str:
    """:func:`reference_run` as CSV text, kept in the build cache (:mod:`rvm1.build_cache`)
    by parameter values and model sources: the FMI 2.0 and 3.0 builds of a set, and later
    builds, ship the same run without integrating it again."""
    def text() -> bytes:
        data = reference_run(robot)
        header = ",".join(["time"] + [f"q[{i}]" for i in range(1, 6)] + [f"qd[{i}]" for i in range(1, 6)])
        rows = (",".join(exact(x) for x in row) for row in data)
        return (header + "\n" + "\n".join(rows) + "\n").encode()

    name = key("reference fall", sources_digest(), repr(sorted(start_values(robot).items())),
               REFERENCE_DURATION, DEFAULT_EXPERIMENT["stepSize"], DEFAULT_H_MAX) + ".csv"
    return cached(name, text).decode()


_DOC_HTML = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{name}</title></head><body>
<h1>{name}: RV-M1 plant, native C, FMI {version} co-simulation and model exchange</h1>
<p>Parameter set <code>{set}</code>. Inputs: joint torques tau[1..5] [N.m], held over each
communication step. Outputs: q, qd, qdd, tool position p, roll-pitch-yaw rpy, gravity torque G.
Each communication step h is integrated with classical RK4 in n = max(1, ceil(h/h_max (1 - 1e-9)))
equal substeps (parameter h_max, default {h_max} s); steps needing more than 10^6 substeps are refused.</p>
<p>Model exchange: continuous states q[1..5] [rad], qd[1..5] [rad/s] (derivatives qd, qdd), no
events and no event indicators. Directional derivatives (FMI 3.0: also adjoint) of every output
with respect to the states q, qd and the inputs tau, in both interfaces, are exact (forward-mode
dual numbers, not finite differences).</p>
<p>Faults: a non-finite torque or a step size that is not a finite number &gt; 0 makes doStep
return an error (logged, state unchanged); a step whose state would turn non-finite returns an error,
keeps the state at the start of the step and puts the instance in the Error state (recover with
set FMU state or reset). Invalid parameters make exitInitializationMode fail with a message naming
the variable.</p>
<p><code>reference_fall.csv</code>: tau = 0 from q0 = qd0 = 0 (set q0[i] = 0 and qd0[i] = 0: the
default start values are {start}), step {step} s, h_max {h_max} s, over
{duration} s, computed with the Python model (<code>rvm1.integrate.advance</code>); columns time [s],
q[1..5] [rad], qd[1..5] [rad/s], every 10 steps.</p>
<p>Building from <code>sources/</code>: compile {sources} as C99 with the FMI {version} headers on the
include path and link libm.</p>
</body></html>
"""


def _identifier(name: str) -> str:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise NativeBuildError(f"name {name!r}: the FMU name is its modelIdentifier and must be a C "
                               "identifier (letters, digits, underscores)")
    return name


def build_native_fmu(params="cad", out_dir=None, fmi_version: int = 2, name: str | None = None,
                     start: dict | None = None) -> Path:
    """Build the native plant FMU for a parameter set.

    Parameters
    ----------
    params : str, path or Robot
        Shipped set name (``"cad"``, ``"solid"``), a parameter TOML file or a loaded set.
    out_dir : str or path, optional
        Output folder (created if missing); default :func:`rvm1.artifacts.build_dir`.
    fmi_version : {2, 3}
        FMI version of the FMU.
    name : str, optional
        FMU file stem and modelIdentifier; default :func:`rvm1.artifacts.fmu_stem`
        (``RVM1Plant_native_fmi<version>``, ``_<set name>`` appended for sets but ``cad``).
    start : dict, optional
        Run settings as the start values (``q0``, ``qd0`` [rad, rad/s], ``h_max`` [s], the
        keywords of :func:`rvm1.fmu_interface.start_values`): a run's own plant, whose
        defaults are that run's, for tools that apply no parameter binding (docs/export.md).

    Returns
    -------
    pathlib.Path
        The ``.fmu`` file.

    Raises
    ------
    NativeBuildError
        Unsupported platform or FMI version, missing compiler or headers, compile errors.
    rvm1.parameters.ParameterError
        Invalid parameter set.
    """
    if fmi_version not in (2, 3):
        raise NativeBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise NativeBuildError(f"the native FMU is built for Linux x86-64 only, not "
                               f"{platform.system()} {platform.machine()} (compile sources/ yourself)")
    robot = params if isinstance(params, Robot) else load(params)
    set_name = robot.name
    if name is None:
        name = fmu_stem("native", fmi_version, set_name)
    model_identifier = _identifier(name)
    values = start_values(robot, **(start or {}))
    token = _token(values)
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise NativeBuildError(f"C compiler {compiler!r} not found (set CC)")
    src = c_source_dir()
    out_dir = build_dir() if out_dir is None else Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{name}.fmu"

    with tempfile.TemporaryDirectory(prefix="rvm1_native_") as tmp:
        tmp = Path(tmp)
        sources = tmp / "sources"
        sources.mkdir()
        for f in C_SOURCES[fmi_version] + _HEADERS:
            (sources / f).write_bytes((src / f).read_bytes())
        (sources / "rvm1_variables.h").write_text(generate_header(values, token, set_name))
        (sources / "fmu_variables.h").write_text(plant_fmu_variables())
        if fmi_version == 3:
            (sources / "buildDescription.xml").write_bytes(_build_description(model_identifier))
        binary = compile_binary(compiler, sources, C_SOURCES[fmi_version],
                                tmp / f"{model_identifier}.so", "the native FMU")
        doc = _DOC_HTML.format(name=html.escape(name), version=f"{fmi_version}.0",
                               set=html.escape(set_name), h_max=DEFAULT_H_MAX,
                               step=DEFAULT_EXPERIMENT["stepSize"], duration=REFERENCE_DURATION,
                               sources=", ".join(C_SOURCES[fmi_version]),
                               start="a run's (rvm1 export)" if start else
                               "the home pose, upright, where the arm stays at rest")
        tmp_fmu = tmp / fmu_path.name
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml",
                       native_model_description(fmi_version, values, token, model_identifier,
                                                set_name))
            z.write(binary, f"binaries/{_PLATFORM_DIR[fmi_version]}/{model_identifier}.so")
            for f in sorted(sources.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.writestr("documentation/index.html" if fmi_version == 3 else "documentation/_main.html", doc)
            z.writestr("documentation/reference_fall.csv", _reference_csv(robot))
        # the temporary folder may be on another file system: copied, then renamed in place
        with open(tmp_fmu, "rb") as src, atomic_write(fmu_path, "wb") as dst:
            shutil.copyfileobj(src, dst)
    return fmu_path
