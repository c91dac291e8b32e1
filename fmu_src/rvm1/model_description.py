"""The one modelDescription.xml writer of the plant FMUs (FMI 2.0 and 3.0, pythonfmu and native).

Everything an importer learns about the variables comes from
:data:`rvm1.fmu_interface.VARIABLES`: units, variables with their start values, the
default experiment, and the model structure (an output marked ``feedthrough`` depends on
every input, the others on none). What differs per FMU - the root attributes (GUID or
instantiation token, description, generating tool), the CoSimulation capabilities and
the log categories - is given by the builder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .fmu_interface import DEFAULT_EXPERIMENT, TIME_VR, UNITS, VARIABLES

__all__ = ["model_description", "unit_definitions", "model_structure"]

# SI base units in the order of the FMI BaseUnit attributes.
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_INPUTS = [v for v in VARIABLES if v.causality == "input"]
_OUTPUTS = [v for v in VARIABLES if v.causality == "output"]


def _format(x: float) -> str:
    """Shortest text that reads back as the same double."""
    return repr(float(x))


def unit_definitions() -> ET.Element:
    """``UnitDefinitions`` for every unit of the variable table (with DisplayUnits)."""
    root = ET.Element("UnitDefinitions")
    used = {v.unit for v in VARIABLES}
    for name, (exponents, displays) in UNITS.items():
        if name not in used:
            continue
        unit = ET.SubElement(root, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(exponents[k]) for k in _BASE_UNITS if k in exponents})
        for display, (factor, offset) in displays.items():
            ET.SubElement(unit, "DisplayUnit", name=display, factor=_format(factor),
                          offset=_format(offset))
    return root


def _dependencies(var, ref) -> dict:
    """``dependencies`` (and their kind) of an output, the inputs named by ``ref``."""
    if not var.feedthrough:
        return {"dependencies": ""}
    return {"dependencies": " ".join(ref(i) for i in _INPUTS),
            "dependenciesKind": " ".join(["dependent"] * len(_INPUTS))}


def model_structure(fmi_version: int) -> ET.Element:
    """``ModelStructure``: every output and its direct dependencies on the inputs.

    The outputs are also the initial unknowns (initial="calculated"), listed without a
    dependency list, i.e. each may depend on every input and exact parameter.
    """
    root = ET.Element("ModelStructure")
    if fmi_version == 2:
        index = {v.name: k + 1 for k, v in enumerate(VARIABLES)}   # 1-based ScalarVariable
        outputs = ET.SubElement(root, "Outputs")
        initial = ET.SubElement(root, "InitialUnknowns")
        for v in _OUTPUTS:
            ET.SubElement(outputs, "Unknown", index=str(index[v.name]),
                          **_dependencies(v, lambda i: str(index[i.name])))
            ET.SubElement(initial, "Unknown", index=str(index[v.name]))
    else:
        for v in _OUTPUTS:
            ET.SubElement(root, "Output", valueReference=str(v.vr),
                          **_dependencies(v, lambda i: str(i.vr)))
        for v in _OUTPUTS:
            ET.SubElement(root, "InitialUnknown", valueReference=str(v.vr))
    return root


def _variable_attributes(var) -> dict:
    attrs = {"name": var.name, "valueReference": str(var.vr), "description": var.description,
             "causality": var.causality, "variability": var.variability}
    if var.initial:
        attrs["initial"] = var.initial
    return attrs


def _type_attributes(var, values: dict) -> dict:
    attrs = {"unit": var.unit}
    if var.display_unit:
        attrs["displayUnit"] = var.display_unit
    if var.causality != "output":
        attrs["start"] = _format(values[var.name])
    return attrs


def model_variables(fmi_version: int, values: dict) -> ET.Element:
    """``ModelVariables``: the table with the start values ``values`` ({name: float})."""
    root = ET.Element("ModelVariables")
    if fmi_version == 2:
        for var in VARIABLES:
            sv = ET.SubElement(root, "ScalarVariable", _variable_attributes(var))
            ET.SubElement(sv, "Real", _type_attributes(var, values))
    else:
        ET.SubElement(root, "Float64", name="time", valueReference=str(TIME_VR),
                      causality="independent", variability="continuous", unit="s",
                      description="Simulation time")
        for var in VARIABLES:
            ET.SubElement(root, "Float64", {**_variable_attributes(var),
                                            **_type_attributes(var, values)})
    return root


def model_description(fmi_version: int, values: dict, attributes: dict, cosimulation: dict,
                      log_categories, source_files=()) -> bytes:
    """modelDescription.xml of a plant FMU.

    Parameters
    ----------
    fmi_version : {2, 3}
        FMI version.
    values : dict
        ``{name: float}`` start values of the inputs and parameters.
    attributes : dict
        Root attributes besides ``fmiVersion`` (``modelName``, ``guid`` or
        ``instantiationToken``, ``description``, ``generationTool``, ...).
    cosimulation : dict
        Attributes of ``CoSimulation`` (``modelIdentifier`` and the capabilities).
    log_categories : iterable of (str, str)
        ``(name, description)`` of each log category.
    source_files : iterable of str
        FMI 2.0 only: the C files listed under ``CoSimulation/SourceFiles``.

    Returns
    -------
    bytes
        UTF-8 XML with declaration.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    root = ET.Element("fmiModelDescription", {"fmiVersion": f"{fmi_version}.0", **attributes})
    cs = ET.SubElement(root, "CoSimulation", cosimulation)
    files = list(source_files)
    if files:
        if fmi_version != 2:
            raise ValueError("FMI 3.0 lists source files in sources/buildDescription.xml")
        listing = ET.SubElement(cs, "SourceFiles")
        for name in files:
            ET.SubElement(listing, "File", name=name)
    root.append(unit_definitions())
    categories = ET.SubElement(root, "LogCategories")
    for name, description in log_categories:
        ET.SubElement(categories, "Category", name=name, description=description)
    ET.SubElement(root, "DefaultExperiment",
                  {k: _format(DEFAULT_EXPERIMENT[k]) for k in ("startTime", "stopTime", "stepSize")})
    root.append(model_variables(fmi_version, values))
    root.append(model_structure(fmi_version))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
