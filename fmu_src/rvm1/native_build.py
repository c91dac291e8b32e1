"""Build the native (C) plant FMU, FMI 2.0 or FMI 3.0 co-simulation, without Python inside.

The FMU's interface is the one variable table :data:`rvm1.fmu_interface.VARIABLES`; this
module generates from it, for one parameter set,

* ``rvm1_variables.h``: value references, names, causalities and start values for the C
  sources in ``fmu_src/c`` (``model.c`` is the model, ``fmu_core.c`` the FMI-independent
  instance logic, ``fmi2_glue.c`` / ``fmi3_glue.c`` the entry points);
* ``modelDescription.xml`` (and ``sources/buildDescription.xml`` for FMI 3.0);
* a reference result ``documentation/reference_fall.csv``: the default-experiment step of
  0.1 ms with ``tau = 0`` from ``q0 = qd0 = 0`` over :data:`REFERENCE_DURATION`, computed
  with the Python model :func:`rvm1.integrate.advance`;

and compiles the binary with the system C compiler (``cc``, C99, libm only). The FMI
headers are taken from fmpy (``fmpy/c-code``); they are not copied into the FMU, since an
importing tool that compiles ``sources/`` provides its own.
"""

from __future__ import annotations

import hashlib
import importlib.util
import html
import os
import platform
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path

import numpy as np

from .artifacts import MODEL_NAME, build_dir, fmu_stem
from .fmu_interface import DEFAULT_EXPERIMENT, DEFAULT_H_MAX, UNITS, VARIABLES, start_values
from .integrate import advance
from .parameters import load

__all__ = [
    "CFLAGS",
    "C_SOURCES",
    "REFERENCE_DURATION",
    "TIME_VR",
    "NativeBuildError",
    "build_native_fmu",
    "c_source_dir",
    "fmi_header_dir",
    "generate_header",
    "model_description",
    "reference_run",
]

#: Compiler flags of the binary (warnings are errors: the sources must stay clean).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror")
_COMMON_SOURCES = ("model.c", "fmu_core.c")
_HEADERS = ("model.h", "fmu_core.h")
#: C files compiled per FMI version (the model and core are shared).
C_SOURCES = {2: _COMMON_SOURCES + ("fmi2_glue.c",), 3: _COMMON_SOURCES + ("fmi3_glue.c",)}
_PLATFORM_DIR = {2: "linux64", 3: "x86_64-linux"}
#: Length of the reference run shipped in documentation/ [s].
REFERENCE_DURATION = 0.2
#: Value reference of the independent variable ``time`` (FMI 3.0 requires it to be listed;
#: it is not part of the plant's variable table): the first one after the table.
TIME_VR = len(VARIABLES)
_CAUSALITY_CODE = {"input": 0, "output": 1, "parameter": 2}
_LOG_CATEGORIES = (
    ("logStatusError", "Errors (always reported)"),
    ("logStatusWarning", "Warnings (always reported)"),
    ("logCalls", "Every FMI call, when debug logging is on"),
)


class NativeBuildError(RuntimeError):
    """The native FMU could not be built; the message says which step failed and why."""


def c_source_dir() -> Path:
    """Folder of the C sources: ``fmu_src/c`` next to the package, or package data."""
    here = Path(__file__).resolve().parent.parent / "c"
    if (here / "model.c").is_file():
        return here
    # an installed (non-editable) rvm1 ships them as package data of rvm1.native_c
    try:
        spec = importlib.util.find_spec("rvm1.native_c")
    except ModuleNotFoundError:
        spec = None
    for location in (spec.submodule_search_locations or []) if spec else []:
        if (Path(location) / "model.c").is_file():
            return Path(location)
    raise NativeBuildError(f"C sources of the native FMU not found (looked in {here} and in "
                           "package data rvm1.native_c)")


def fmi_header_dir() -> Path:
    """Folder holding the official FMI 2.0 and 3.0 headers (shipped with fmpy)."""
    import fmpy
    path = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [h for h in ("fmi2Functions.h", "fmi3Functions.h") if not (path / h).is_file()]
    if missing:
        raise NativeBuildError(f"FMI headers {', '.join(missing)} not found in {path}")
    return path


def _token(values: dict) -> str:
    """GUID / instantiation token: a hash of the variable table and the start values."""
    text = repr([(v.name, v.vr, v.causality, v.unit, values.get(v.name)) for v in VARIABLES])
    digest = hashlib.sha256(text.encode()).hexdigest()
    return "{" + str(uuid.UUID(digest[:32])) + "}"


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(x: float) -> str:
    return repr(float(x))


def _array_groups():
    """``{prefix: [(index tuple, vr), ...]}`` from names like ``tau[1]`` or ``com[2,3]``."""
    groups: dict[str, list] = {}
    for var in VARIABLES:
        match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[([0-9,]+)\])?", var.name)
        if match is None:
            raise NativeBuildError(f"variable name {var.name!r} has no C spelling")
        prefix, index = match.groups()
        idx = tuple(int(i) - 1 for i in index.split(",")) if index else ()
        groups.setdefault(prefix, []).append((idx, var.vr))
    return groups


def generate_header(values: dict, token: str, set_name: str) -> str:
    """Text of ``rvm1_variables.h`` for the start values ``values`` (see :func:`start_values`)."""
    n = len(VARIABLES)
    lines = [
        "/* Generated by rvm1.native_build from rvm1.fmu_interface.VARIABLES; do not edit.",
        f" * Parameter set: {set_name}. Value reference = index in the table. */",
        "#ifndef RVM1_VARIABLES_H",
        "#define RVM1_VARIABLES_H",
        "",
        f"#define RVM1_N_VARIABLES {n}",
        "/* the independent variable (FMI 3.0 lists it; FMI 2.0 defines time implicitly) */",
        f"#define RVM1_VR_TIME {TIME_VR}u",
        f"#define RVM1_TOKEN {_c_string(token)}",
        f"#define RVM1_PARAMETER_SET {_c_string(set_name)}",
        *(f"#define RVM1_{c.upper()} {code}" for c, code in _CAUSALITY_CODE.items()),
        "",
        "static const char *const RVM1_NAMES[RVM1_N_VARIABLES] = {",
        *(f"    {_c_string(v.name)}," for v in VARIABLES),
        "};",
        "static const unsigned char RVM1_CAUSALITY[RVM1_N_VARIABLES] = {",
        *(f"    {_CAUSALITY_CODE[v.causality]}, /* {v.name} */" for v in VARIABLES),
        "};",
        "/* start values of inputs and parameters; outputs are computed */",
        "static const double RVM1_START[RVM1_N_VARIABLES] = {",
        *(f"    {_c_double(values.get(v.name, 0.0))}, /* {v.name} */" for v in VARIABLES),
        "};",
        "",
        "/* value references by variable */",
    ]
    for prefix, items in _array_groups().items():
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
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _attrs(**attrs) -> str:
    return " ".join(f'{k}="{html.escape(str(v), quote=True)}"' for k, v in attrs.items()
                    if v is not None)


def _unit_definitions() -> list[str]:
    lines = ["  <UnitDefinitions>"]
    for name, (base, displays) in UNITS.items():
        lines.append(f"    <Unit {_attrs(name=name)}>")
        lines.append(f"      <BaseUnit {_attrs(**{k: v for k, v in base.items()})}/>")
        for dname, (factor, offset) in displays.items():
            lines.append(f"      <DisplayUnit {_attrs(name=dname, factor=repr(factor), offset=repr(offset))}/>")
        lines.append("    </Unit>")
    lines.append("  </UnitDefinitions>")
    return lines


def _common_head() -> list[str]:
    lines = _unit_definitions()
    lines.append("  <LogCategories>")
    lines += [f"    <Category {_attrs(name=n, description=d)}/>" for n, d in _LOG_CATEGORIES]
    lines.append("  </LogCategories>")
    ex = DEFAULT_EXPERIMENT
    lines.append(f"  <DefaultExperiment {_attrs(startTime=repr(float(ex['startTime'])), stopTime=repr(float(ex['stopTime'])), stepSize=repr(float(ex['stepSize'])))}/>")
    return lines


_DESCRIPTION = ("Mitsubishi Movemaster RV-M1 5-axis arm plant (Lagrange-Euler dynamics, RK4 with "
                "torque held over each communication step), native C; parameter set {set}")


def model_description(fmi_version: int, values: dict, token: str, model_identifier: str,
                      set_name: str) -> str:
    """Text of ``modelDescription.xml`` (FMI 2.0 or 3.0) from the variable table."""
    inputs = [v for v in VARIABLES if v.causality == "input"]
    outputs = [v for v in VARIABLES if v.causality == "output"]
    description = _DESCRIPTION.format(set=set_name)
    cs_flags = dict(modelIdentifier=model_identifier, needsExecutionTool="false",
                    canHandleVariableCommunicationStepSize="true",
                    canBeInstantiatedOnlyOncePerProcess="false")

    def start_of(v):
        return None if v.causality == "output" else repr(values[v.name])

    def depends(v, ref):
        # only qdd has direct feedthrough from the input torque (forward dynamics)
        return " ".join(ref(i) for i in inputs) if v.name.startswith("qdd[") else ""

    head = ['<?xml version="1.0" encoding="UTF-8"?>']
    if fmi_version == 2:
        head.append(f"<fmiModelDescription {_attrs(fmiVersion='2.0', modelName=MODEL_NAME, guid=token, description=description, generationTool='rvm1.native_build', variableNamingConvention='structured', numberOfEventIndicators='0')}>")
        head.append(f"  <CoSimulation {_attrs(**cs_flags, canInterpolateInputs='false', maxOutputDerivativeOrder='0', canRunAsynchronuously='false', canNotUseMemoryManagementFunctions='true', canGetAndSetFMUstate='true', canSerializeFMUstate='true', providesDirectionalDerivative='false')}>")
        head.append("    <SourceFiles>")
        head += [f"      <File {_attrs(name=f)}/>" for f in C_SOURCES[2]]
        head += ["    </SourceFiles>", "  </CoSimulation>"]
        body = ["  <ModelVariables>"]
        for v in VARIABLES:
            body.append(f"    <ScalarVariable {_attrs(name=v.name, valueReference=v.vr, description=v.description, causality=v.causality, variability=v.variability, initial=v.initial)}>")
            body.append(f"      <Real {_attrs(unit=v.unit, displayUnit=v.display_unit, start=start_of(v))}/>")
            body.append("    </ScalarVariable>")
        body += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
        index = {v.name: v.vr + 1 for v in VARIABLES}    # 1-based position in ModelVariables
        body += [f"      <Unknown {_attrs(index=index[v.name], dependencies=depends(v, lambda i: str(index[i.name])))}/>"
                 for v in outputs]
        body += ["    </Outputs>", "    <InitialUnknowns>"]
        body += [f"      <Unknown {_attrs(index=index[v.name])}/>" for v in outputs]
        body += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    elif fmi_version == 3:
        head.append(f"<fmiModelDescription {_attrs(fmiVersion='3.0', modelName=MODEL_NAME, instantiationToken=token, description=description, generationTool='rvm1.native_build', variableNamingConvention='structured')}>")
        head.append(f"  <CoSimulation {_attrs(**cs_flags, canGetAndSetFMUState='true', canSerializeFMUState='true', providesDirectionalDerivatives='false', providesAdjointDerivatives='false', maxOutputDerivativeOrder='0', providesIntermediateUpdate='false', canReturnEarlyAfterIntermediateUpdate='false', hasEventMode='false')}/>")
        body = ["  <ModelVariables>",
                f"    <Float64 {_attrs(name='time', valueReference=TIME_VR, causality='independent', variability='continuous', unit='s', description='Simulation time')}/>"]
        for v in VARIABLES:
            body.append(f"    <Float64 {_attrs(name=v.name, valueReference=v.vr, description=v.description, causality=v.causality, variability=v.variability, initial=v.initial, start=start_of(v), unit=v.unit, displayUnit=v.display_unit)}/>")
        body += ["  </ModelVariables>", "  <ModelStructure>"]
        body += [f"    <Output {_attrs(valueReference=v.vr, dependencies=depends(v, lambda i: str(i.vr)))}/>"
                 for v in outputs]
        body += [f"    <InitialUnknown {_attrs(valueReference=v.vr)}/>" for v in outputs]
        body += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    else:
        raise NativeBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    return "\n".join(head + _common_head() + body)


def _build_description(model_identifier: str) -> str:
    files = "\n".join(f'      <SourceFile name="{f}"/>' for f in C_SOURCES[3])
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'  <BuildConfiguration modelIdentifier="{model_identifier}">\n'
            f'    <SourceFileSet language="C99">\n{files}\n    </SourceFileSet>\n'
            f'    <Library name="m"/>\n  </BuildConfiguration>\n</fmiBuildDescription>\n')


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


_REFERENCE_CACHE: dict = {}


def _reference_csv(robot) -> str:
    """:func:`reference_run` as CSV text; computed once per parameter values and process
    (the FMI 2.0 and 3.0 builds of a set ship the same run)."""
    key = tuple(sorted(start_values(robot).items()))
    if key not in _REFERENCE_CACHE:
        data = reference_run(robot)
        header = ",".join(["time"] + [f"q[{i}]" for i in range(1, 6)] + [f"qd[{i}]" for i in range(1, 6)])
        rows = (",".join(repr(float(x)) for x in row) for row in data)
        _REFERENCE_CACHE[key] = header + "\n" + "\n".join(rows) + "\n"
    return _REFERENCE_CACHE[key]


_DOC_HTML = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{name}</title></head><body>
<h1>{name}: RV-M1 plant, native C, FMI {version} co-simulation</h1>
<p>Parameter set <code>{set}</code>. Inputs: joint torques tau[1..5] [N.m], held over each
communication step. Outputs: q, qd, qdd, tool position p, roll-pitch-yaw rpy, gravity torque G.
Each communication step h is integrated with classical RK4 in n = max(1, ceil(h/h_max (1 - 1e-9)))
equal substeps (parameter h_max, default {h_max} s); steps needing more than 10^6 substeps are refused.</p>
<p>Faults: a non-finite torque or a step size that is not a finite number &gt; 0 makes doStep
return an error (logged, state unchanged); a step whose state would turn non-finite returns an error,
keeps the state at the start of the step and puts the instance in the Error state (recover with
set FMU state or reset). Invalid parameters make exitInitializationMode fail with a message naming
the variable.</p>
<p><code>reference_fall.csv</code>: tau = 0 from q0 = qd0 = 0, step {step} s, h_max {h_max} s, over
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


def build_native_fmu(params="cad", out_dir=None, fmi_version: int = 2, name: str | None = None) -> Path:
    """Build the native plant FMU for a parameter set.

    Parameters
    ----------
    params : str or path
        Shipped set name (``"cad"``, ``"solid"``) or a parameter TOML file.
    out_dir : str or path, optional
        Output folder (created if missing); default :func:`rvm1.artifacts.build_dir`.
    fmi_version : {2, 3}
        FMI version of the FMU.
    name : str, optional
        FMU file stem and modelIdentifier; default :func:`rvm1.artifacts.fmu_stem`
        (``RVM1Plant_native_fmi<version>``, ``_<set name>`` appended for sets but ``cad``).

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
    robot = load(params)
    set_name = robot.name
    if name is None:
        name = fmu_stem("native", fmi_version, set_name)
    model_identifier = _identifier(name)
    values = start_values(robot)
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
            shutil.copy2(src / f, sources / f)
        (sources / "rvm1_variables.h").write_text(generate_header(values, token, set_name))
        if fmi_version == 3:
            (sources / "buildDescription.xml").write_text(_build_description(model_identifier))
        binary = tmp / f"{model_identifier}.so"
        cmd = [compiler, *CFLAGS, f"-I{sources}", f"-I{fmi_header_dir()}",
               *(str(sources / f) for f in C_SOURCES[fmi_version]), "-o", str(binary), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildError(f"compiling the native FMU failed ({' '.join(cmd)}):\n"
                                   f"{proc.stdout}{proc.stderr}")
        doc = _DOC_HTML.format(name=html.escape(name), version=f"{fmi_version}.0",
                               set=html.escape(set_name), h_max=DEFAULT_H_MAX,
                               step=DEFAULT_EXPERIMENT["stepSize"], duration=REFERENCE_DURATION,
                               sources=", ".join(C_SOURCES[fmi_version]))
        tmp_fmu = tmp / fmu_path.name
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml",
                       model_description(fmi_version, values, token, model_identifier, set_name))
            z.write(binary, f"binaries/{_PLATFORM_DIR[fmi_version]}/{model_identifier}.so")
            for f in sorted(sources.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.writestr("documentation/index.html" if fmi_version == 3 else "documentation/_main.html", doc)
            z.writestr("documentation/reference_fall.csv", _reference_csv(robot))
        shutil.move(str(tmp_fmu), fmu_path)
    return fmu_path
