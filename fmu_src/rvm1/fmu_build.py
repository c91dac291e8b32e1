"""Build the pythonfmu plant FMU (FMI 2.0 co-simulation) and the ``rvm1 build`` command.

The slave is ``fmu_src/rvm1_slave/rvm1_plant_slave.py`` behind the entry script
``RVM1Plant.py`` (package data of ``rvm1.slave``); the FMU's resources hold both, a copy
of this ``rvm1`` package, ``rvm1_start.json`` (the parameter set's start values) and
``documentation/externalDependencies.txt``, so the FMU runs from any folder of a host
whose Python has numpy. pythonfmu writes neither
units nor dependencies; :func:`finish_model_description` rewrites its modelDescription
with the one writer, :mod:`rvm1.model_description`, after the build.
"""

from __future__ import annotations

import hashlib
from importlib import resources
import json
import shutil
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from . import __version__
from .artifacts import MODEL_NAME, build_dir, fmu_stem
from .fmu_interface import VARIABLES, start_values
from .model_description import model_description
from .parameters import ParameterError, load

__all__ = ["build_python_fmu", "finish_model_description", "register", "SLAVE_SCRIPT",
           "MODEL_IDENTIFIER"]

#: The model package copied into the FMU: this package's own folder.
PACKAGE_DIR = Path(__file__).resolve().parent
#: The entry script pythonfmu runs per instance and the slave module it imports (package
#: data of ``rvm1.slave``).
SLAVE_SCRIPT = resources.files("rvm1.slave") / "RVM1Plant.py"
SLAVE_MODULE = resources.files("rvm1.slave") / "rvm1_plant_slave.py"
#: Subpackages an installed rvm1 holds that the plant does not need inside the FMU.
_NOT_IN_FMU = ("controllers", "scenarios", "native_c", "slave")
MODEL_IDENTIFIER = MODEL_NAME
START_FILE = "rvm1_start.json"
#: documentation/externalDependencies.txt (FMI 2.0 section 2.3): what the host must provide.
EXTERNAL_DEPENDENCIES = """\
RVM1Plant (pythonfmu FMU) runs Python code inside the importing process.

Required on the host:
- A CPython 3 interpreter, shared library libpython3.x (pythonfmu's binary loads the
  one the host process already has, or the one found on the library path).
- numpy importable by that interpreter.

Shipped inside the FMU (resources/): the slave (RVM1Plant.py, rvm1_plant_slave.py), the
pythonfmu Python package, a copy of the rvm1 model package, rvm1_start.json.
Binaries: pythonfmu 0.7.0's export library for linux64 and win64.

Known limits of the pythonfmu 0.7.0 runtime (see the rvm1 README, "Faults and limits"):
the GUID passed to fmi2Instantiate is not checked, and only messages logged while
loggingOn is true reach the logger callback. The native FMU (RVM1Plant_native_fmi2.fmu)
has no external dependency beyond libc and libm.
"""

#: CoSimulation capabilities of the pythonfmu FMU (written by pythonfmu's builder).
CAPABILITIES = {
    "needsExecutionTool": "true",      # it runs in the host's Python interpreter
    "canHandleVariableCommunicationStepSize": "true",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
}


def finish_model_description(xml: bytes, values: dict) -> bytes:
    """pythonfmu's modelDescription.xml rewritten by :func:`rvm1.model_description.model_description`.

    pythonfmu's root attributes (GUID, tool, author ...), CoSimulation capabilities and log
    categories describe its binary and are kept; the rest (units, variables with
    descriptions and exact start values, default experiment, model structure) is written
    from the variable table.

    Parameters
    ----------
    xml : bytes
        modelDescription.xml as written by pythonfmu.
    values : dict
        ``{name: float}`` start values of the inputs and parameters.

    Raises
    ------
    ValueError
        If the variables pythonfmu wrote are not the table (names, order, causality).
    """
    root = ET.fromstring(xml)
    variables = root.find("ModelVariables").findall("ScalarVariable")
    got = [(sv.get("name"), int(sv.get("valueReference")), sv.get("causality")) for sv in variables]
    want = [(v.name, v.vr, v.causality) for v in VARIABLES]
    if got != want:
        raise ValueError("pythonfmu's ModelVariables differ from rvm1.fmu_interface.VARIABLES")
    attributes = {k: v for k, v in root.attrib.items() if k != "fmiVersion"}
    categories = [(c.get("name"), c.get("description")) for c in root.iter("Category")]
    return model_description(2, values, attributes, root.find("CoSimulation").attrib, categories)


def _rewrite_model_description(fmu: Path, values: dict) -> None:
    with zipfile.ZipFile(fmu) as zin:
        entries = [(info, zin.read(info)) for info in zin.infolist()]
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            if info.filename == "modelDescription.xml":
                data = finish_model_description(data, values)
            zout.writestr(info.filename, data)
    tmp.replace(fmu)


def build_python_fmu(params: str | Path = "cad", out_dir: str | Path | None = None,
                     name: str | None = None) -> Path:
    """Build the pythonfmu plant FMU whose start values are a parameter set.

    Parameters
    ----------
    params : str or Path
        Shipped set name (``cad``, ``solid``) or a parameter TOML file.
    out_dir : str or Path, optional
        Output folder (created if missing); default :func:`rvm1.artifacts.build_dir`.
    name : str, optional
        FMU file stem; default :func:`rvm1.artifacts.fmu_stem` (``RVM1Plant``,
        ``RVM1Plant_solid``).

    Returns
    -------
    Path
        The written ``.fmu`` file.

    Raises
    ------
    ParameterError
        If the parameter set is missing or invalid.
    """
    from pythonfmu import FmuBuilder

    robot = load(params)
    values = start_values(robot)
    out_dir = build_dir() if out_dir is None else Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / f"{name or fmu_stem('python', 2, robot.name)}.fmu"
    digest = hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()
    start = {"parameter_set": robot.name, "source": str(robot.source),
             "rvm1_version": __version__,
             # same set => same GUID; another set => another GUID (the start values differ)
             "guid": str(uuid.uuid5(uuid.NAMESPACE_URL, f"rvm1:{MODEL_IDENTIFIER}:{digest}")),
             "values": values}
    slaves = [Path(SLAVE_SCRIPT.name).stem, Path(SLAVE_MODULE.name).stem]
    saved_path = list(sys.path)
    saved_modules = {name: sys.modules.get(name) for name in slaves}
    with tempfile.TemporaryDirectory(prefix="rvm1_fmu_") as tmp, \
            resources.as_file(SLAVE_SCRIPT) as script, resources.as_file(SLAVE_MODULE) as module:
        tmp = Path(tmp)
        start_file = tmp / START_FILE
        start_file.write_text(json.dumps(start, indent=1))
        package = tmp / "rvm1"
        shutil.copytree(PACKAGE_DIR, package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", *_NOT_IN_FMU))
        documentation = tmp / "documentation"
        documentation.mkdir()
        (documentation / "externalDependencies.txt").write_text(EXTERNAL_DEPENDENCIES)
        try:
            FmuBuilder.build_FMU(script, dest=dest, project_files=[module, package, start_file],
                                 documentation_folder=documentation, **CAPABILITIES)
        finally:
            # pythonfmu leaves the slave's folder on sys.path and its modules imported; an
            # FMU instantiated later in this process must import the copies in its resources.
            sys.path[:] = saved_path
            for name, saved in saved_modules.items():
                if saved is None:
                    sys.modules.pop(name, None)
    _rewrite_model_description(dest, values)
    return dest


# --------------------------------------------------------------------------- command line


def _cmd_build(args) -> int:
    """Build every requested kind for every ``--params`` set; 2 for a bad set, 1 if a build fails."""
    from .verbs import EXIT_FAILED, UsageError
    kinds = {"python": ["python"], "native": ["native"], "all": ["python", "native"]}[args.kind]
    try:
        for params in args.params:
            load(params)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None
    try:
        for params in args.params:
            for kind in kinds:
                if kind == "python":
                    print(build_python_fmu(params=params, out_dir=args.out))
                else:
                    from .native_build import build_native_fmu
                    for version in (2, 3):
                        print(build_native_fmu(params=params, out_dir=args.out,
                                               fmi_version=version))
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot write there ({exc.strerror or exc})") from None
    except RuntimeError as exc:
        print(f"rvm1 build: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def register(sub) -> None:
    """The ``rvm1 build`` command (by default what ``make fmu`` builds)."""
    from .verbs import add_verb
    from .parameters import SHIPPED_SETS
    p = add_verb(sub, "build")
    p.add_argument("--params", nargs="+", default=list(SHIPPED_SETS), metavar="SET",
                   help="parameter set(s): shipped names (cad, solid) or TOML files "
                   f"(default: every shipped set, {' '.join(SHIPPED_SETS)})")
    p.add_argument("--out", default=None,
                   help="output folder (default: the project's build/, see rvm1.artifacts)")
    p.add_argument("--kind", choices=["python", "native", "all"], default="all",
                   help="pythonfmu FMU (FMI 2.0), native C FMUs (FMI 2.0 and 3.0), or all "
                   "(default all, as `make fmu`)")
    p.set_defaults(func=_cmd_build)
