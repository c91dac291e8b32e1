"""The one modelDescription.xml writer of every FMU (FMI 2.0 and 3.0, pythonfmu and native).

Everything an importer learns about the variables comes from one variable table, the
plant's :data:`rvm1.fmu_interface.VARIABLES` or a component's (reference, controller,
model, closed loop; :mod:`rvm1.component_build`): units, variables with their start values, the
default experiment, and the model structure (an output marked ``feedthrough`` depends on
every input, the others on none). What differs per FMU - the root attributes (GUID or
instantiation token, description, generating tool), the CoSimulation capabilities and
the log categories - is given by the builder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .fmu_interface import DEFAULT_EXPERIMENT, UNITS, VARIABLES

__all__ = ["model_description", "unit_definitions", "model_structure"]

# SI base units in the order of the FMI BaseUnit attributes.
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _format(x: float) -> str:
    """Shortest text that reads back as the same double."""
    return repr(float(x))


def unit_definitions(variables=VARIABLES, units=None) -> ET.Element:
    """``UnitDefinitions`` for every unit of the variable table (with DisplayUnits).

    ``units`` (default :data:`rvm1.fmu_interface.UNITS`) defines them, in the same form.
    """
    root = ET.Element("UnitDefinitions")
    used = {v.unit for v in variables} | {"s"}   # "s": FMI 3.0's independent variable time
    for name, (exponents, displays) in (UNITS if units is None else units).items():
        if name not in used:
            continue
        unit = ET.SubElement(root, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(exponents[k]) for k in _BASE_UNITS if k in exponents})
        for display, (factor, offset) in displays.items():
            ET.SubElement(unit, "DisplayUnit", name=display, factor=_format(factor),
                          offset=_format(offset))
    return root


def _dependencies(var, ref, inputs) -> dict:
    """``dependencies`` (and their kind) of an output, the inputs named by ``ref``."""
    if not var.feedthrough or not inputs:
        return {"dependencies": ""}
    return {"dependencies": " ".join(ref(i) for i in inputs),
            "dependenciesKind": " ".join(["dependent"] * len(inputs))}


def model_structure(fmi_version: int, variables=VARIABLES) -> ET.Element:
    """``ModelStructure``: every output and its direct dependencies on the inputs.

    The outputs are also the initial unknowns (initial="calculated"), listed without a
    dependency list, i.e. each may depend on every input and exact parameter.
    """
    root = ET.Element("ModelStructure")
    inputs = [v for v in variables if v.causality == "input"]
    outs = [v for v in variables if v.causality == "output"]
    if fmi_version == 2:
        index = {v.name: k + 1 for k, v in enumerate(variables)}   # 1-based ScalarVariable
        outputs = ET.SubElement(root, "Outputs")
        initial = ET.SubElement(root, "InitialUnknowns")
        for v in outs:
            ET.SubElement(outputs, "Unknown", index=str(index[v.name]),
                          **_dependencies(v, lambda i: str(index[i.name]), inputs))
            ET.SubElement(initial, "Unknown", index=str(index[v.name]))
    else:
        for v in outs:
            ET.SubElement(root, "Output", valueReference=str(v.vr),
                          **_dependencies(v, lambda i: str(i.vr), inputs))
        for v in outs:
            ET.SubElement(root, "InitialUnknown", valueReference=str(v.vr))
    return root


def _variable_attributes(var) -> dict:
    attrs = {"name": var.name, "valueReference": str(var.vr), "description": var.description,
             "causality": var.causality, "variability": var.variability}
    if var.initial:
        attrs["initial"] = var.initial
    return attrs


def _type_attributes(var, values: dict) -> dict:
    attrs = {"unit": var.unit} if var.unit else {}   # no unit: e.g. a state-space matrix entry
    if var.display_unit:
        attrs["displayUnit"] = var.display_unit
    if var.causality != "output":
        attrs["start"] = _format(values[var.name])
    return attrs


def model_variables(fmi_version: int, values: dict, variables=VARIABLES) -> ET.Element:
    """``ModelVariables``: the table with the start values ``values`` ({name: float}).

    FMI 3.0 lists the independent variable ``time`` with value reference
    ``len(variables)`` (:data:`rvm1.fmu_interface.TIME_VR` for the plant).
    """
    root = ET.Element("ModelVariables")
    if fmi_version == 2:
        for var in variables:
            sv = ET.SubElement(root, "ScalarVariable", _variable_attributes(var))
            ET.SubElement(sv, "Real", _type_attributes(var, values))
    else:
        ET.SubElement(root, "Float64", name="time", valueReference=str(len(variables)),
                      causality="independent", variability="continuous", unit="s",
                      description="Simulation time")
        for var in variables:
            ET.SubElement(root, "Float64", {**_variable_attributes(var),
                                            **_type_attributes(var, values)})
    return root


def model_description(fmi_version: int, values: dict, attributes: dict, cosimulation: dict,
                      log_categories, source_files=(), variables=VARIABLES,
                      default_experiment=None, units=None) -> bytes:
    """modelDescription.xml of an FMU (the plant's by default).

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
    variables : sequence of rvm1.fmu_interface.Variable
        The variable table, value reference = index (default the plant's).
    default_experiment : dict, optional
        ``startTime``, ``stopTime``, ``stepSize`` [s]; default the plant's
        :data:`rvm1.fmu_interface.DEFAULT_EXPERIMENT`.
    units : dict, optional
        Unit definitions (default :data:`rvm1.fmu_interface.UNITS`).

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
    root.append(unit_definitions(variables, units))
    categories = ET.SubElement(root, "LogCategories")
    for name, description in log_categories:
        ET.SubElement(categories, "Category", name=name, description=description)
    experiment = DEFAULT_EXPERIMENT if default_experiment is None else default_experiment
    ET.SubElement(root, "DefaultExperiment",
                  {k: _format(experiment[k]) for k in ("startTime", "stopTime", "stepSize")})
    root.append(model_variables(fmi_version, values, variables))
    root.append(model_structure(fmi_version, variables))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
