"""Build the pythonfmu plant FMU (FMI 2.0 co-simulation) and the ``rvm1 build`` command.

The slave is ``fmu_src/rvm1_slave/RVM1Plant.py`` (package data of ``rvm1.slave``); the FMU's resources hold it, a copy of
this ``rvm1`` package and ``rvm1_start.json`` (the parameter set's start values), so the
FMU runs from any folder of a host whose Python has numpy. pythonfmu writes neither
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
#: The slave script, package data of ``rvm1.slave``.
SLAVE_SCRIPT = resources.files("rvm1.slave") / "RVM1Plant.py"
#: Subpackages an installed rvm1 holds that the plant does not need inside the FMU.
_NOT_IN_FMU = ("controllers", "scenarios", "native_c", "slave")
MODEL_IDENTIFIER = MODEL_NAME
START_FILE = "rvm1_start.json"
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
    slave = Path(SLAVE_SCRIPT.name).stem
    saved_path, saved_module = list(sys.path), sys.modules.get(slave)
    with tempfile.TemporaryDirectory(prefix="rvm1_fmu_") as tmp, \
            resources.as_file(SLAVE_SCRIPT) as script:
        tmp = Path(tmp)
        start_file = tmp / START_FILE
        start_file.write_text(json.dumps(start, indent=1))
        package = tmp / "rvm1"
        shutil.copytree(PACKAGE_DIR, package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", *_NOT_IN_FMU))
        try:
            FmuBuilder.build_FMU(script, dest=dest, project_files=[package, start_file],
                                 **CAPABILITIES)
        finally:
            # pythonfmu leaves the slave's folder on sys.path and its module imported; an
            # FMU instantiated later in this process must import the copy in its resources.
            sys.path[:] = saved_path
            if saved_module is None:
                sys.modules.pop(slave, None)
    _rewrite_model_description(dest, values)
    return dest


# --------------------------------------------------------------------------- command line


def _cmd_build(args) -> int:
    kinds = {"python": ["python"], "native": ["native"], "all": ["python", "native"]}[args.kind]
    try:
        for kind in kinds:
            if kind == "python":
                print(build_python_fmu(params=args.params, out_dir=args.out))
            else:
                from .native_build import build_native_fmu
                for version in (2, 3):
                    print(build_native_fmu(params=args.params, out_dir=args.out,
                                           fmi_version=version))
    except ParameterError as exc:
        raise SystemExit(f"rvm1 build: {exc}") from None
    return 0


def register(sub) -> None:
    """The ``rvm1 build`` command."""
    p = sub.add_parser("build", help="build the plant FMU(s) for a parameter set")
    p.add_argument("--params", default="cad",
                   help="parameter set: a shipped name (cad, solid) or a TOML file (default cad)")
    p.add_argument("--out", default=None,
                   help="output folder (default: the project's build/, see rvm1.artifacts)")
    p.add_argument("--kind", choices=["python", "native", "all"], default="python",
                   help="pythonfmu FMU, native C FMUs (FMI 2.0 and 3.0), or all (default python)")
    p.set_defaults(func=_cmd_build)
