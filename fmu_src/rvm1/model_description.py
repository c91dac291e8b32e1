"""The one modelDescription.xml writer of every FMU (FMI 2.0 and 3.0, pythonfmu and native).

Everything an importer learns about the variables comes from one variable table, the
plant's :data:`rvm1.fmu_interface.VARIABLES` or a component's (reference, controller,
model, closed loop; :mod:`rvm1.component_build`): units, variables with their start values, the
default experiment, and the model structure (an output marked ``feedthrough`` depends on
every input, the others on none; or, for an FMU with model exchange, the dependencies on
states and inputs its builder gives). What differs per FMU - the root attributes (GUID or
instantiation token, description, generating tool), the ModelExchange and CoSimulation
capabilities, the continuous states and the log categories - is given by the builder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .number_text import exact
from .fmu_interface import DEFAULT_EXPERIMENT, UNITS, VARIABLES

__all__ = ["model_description", "unit_definitions", "model_structure"]

# SI base units in the order of the FMI BaseUnit attributes.
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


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
            ET.SubElement(unit, "DisplayUnit", name=display, factor=exact(factor),
                          offset=exact(offset))
    return root


def _dependencies(knowns, ref) -> dict:
    """``dependencies`` (and their kind) on the variables ``knowns``, named by ``ref``."""
    if not knowns:
        return {"dependencies": ""}
    return {"dependencies": " ".join(ref(k) for k in knowns),
            "dependenciesKind": " ".join(["dependent"] * len(knowns))}


def _knowns_rule(variables, dependencies):
    """``var -> [Variable]``: the knowns an output depends on directly. Without
    ``dependencies`` ({output name: [known names]}): every input for a ``feedthrough``
    output, nothing for the others."""
    by_name = {v.name: v for v in variables}
    inputs = [v for v in variables if v.causality == "input"]
    if dependencies is None:
        return lambda var: inputs if var.feedthrough else []
    return lambda var: [by_name[name] for name in dependencies[var.name]]


def model_structure(fmi_version: int, variables=VARIABLES, states=(), dependencies=None) -> ET.Element:
    """``ModelStructure``: every output (and state derivative) and its direct dependencies.

    The outputs are also the initial unknowns (initial="calculated"), listed without a
    dependency list, i.e. each may depend on every input and exact parameter.

    Parameters
    ----------
    states : sequence of (str, str)
        Model exchange: ``(state, derivative)`` names of the continuous states, both outputs
        of the table; the derivatives are listed in the states' order.
    dependencies : dict, optional
        ``{output name: [known names]}`` for every output: the states and inputs each
        depends on (model exchange's knowns). Default: a ``feedthrough`` output depends on
        every input, the others on none (co-simulation's knowns are the inputs).
    """
    root = ET.Element("ModelStructure")
    outs = [v for v in variables if v.causality == "output"]
    by_name = {v.name: v for v in variables}
    derivatives = [by_name[der] for _, der in states]
    knowns = _knowns_rule(variables, dependencies)
    if fmi_version == 2:
        index = {v.name: k + 1 for k, v in enumerate(variables)}   # 1-based ScalarVariable
        ref = lambda k: str(index[k.name])   # noqa: E731
        outputs = ET.SubElement(root, "Outputs")
        for v in outs:
            ET.SubElement(outputs, "Unknown", index=ref(v), **_dependencies(knowns(v), ref))
        if derivatives:
            listing = ET.SubElement(root, "Derivatives")
            for v in derivatives:
                ET.SubElement(listing, "Unknown", index=ref(v), **_dependencies(knowns(v), ref))
        initial = ET.SubElement(root, "InitialUnknowns")
        for v in outs:
            ET.SubElement(initial, "Unknown", index=ref(v))
    else:
        ref = lambda k: str(k.vr)   # noqa: E731
        for v in outs:
            ET.SubElement(root, "Output", valueReference=ref(v), **_dependencies(knowns(v), ref))
        for v in derivatives:
            ET.SubElement(root, "ContinuousStateDerivative", valueReference=ref(v),
                          **_dependencies(knowns(v), ref))
        for v in outs:
            ET.SubElement(root, "InitialUnknown", valueReference=ref(v))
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
        attrs["start"] = exact(values[var.name])
    return attrs


def model_variables(fmi_version: int, values: dict, variables=VARIABLES, states=()) -> ET.Element:
    """``ModelVariables``: the table with the start values ``values`` ({name: float}).

    FMI 3.0 lists the independent variable ``time`` with value reference
    ``len(variables)`` (:data:`rvm1.fmu_interface.TIME_VR` for the plant). ``states``
    (``(state, derivative)`` names, model exchange) gives each derivative its
    ``derivative`` attribute: the state's 1-based index (FMI 2.0) or value reference (3.0).
    """
    root = ET.Element("ModelVariables")
    by_name = {v.name: v for v in variables}
    state_of = {der: by_name[state] for state, der in states}

    def derivative(var) -> dict:
        if var.name not in state_of:
            return {}
        state = state_of[var.name]
        return {"derivative": str(state.vr + 1 if fmi_version == 2 else state.vr)}

    if fmi_version == 2:
        for var in variables:
            sv = ET.SubElement(root, "ScalarVariable", _variable_attributes(var))
            ET.SubElement(sv, "Real", {**_type_attributes(var, values), **derivative(var)})
    else:
        ET.SubElement(root, "Float64", name="time", valueReference=str(len(variables)),
                      causality="independent", variability="continuous", unit="s",
                      description="Simulation time")
        for var in variables:
            ET.SubElement(root, "Float64", {**_variable_attributes(var),
                                            **_type_attributes(var, values), **derivative(var)})
    return root


def model_description(fmi_version: int, values: dict, attributes: dict, cosimulation: dict,
                      log_categories, source_files=(), variables=VARIABLES,
                      default_experiment=None, units=None, model_exchange=None, states=(),
                      dependencies=None) -> bytes:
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
    model_exchange : dict, optional
        Attributes of ``ModelExchange`` (``modelIdentifier`` and the capabilities): the
        FMU offers model exchange too, with the continuous ``states``.
    states, dependencies
        See :func:`model_structure`.

    Returns
    -------
    bytes
        UTF-8 XML with declaration.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    root = ET.Element("fmiModelDescription", {"fmiVersion": f"{fmi_version}.0", **attributes})
    files = list(source_files)
    if files and fmi_version != 2:
        raise ValueError("FMI 3.0 lists source files in sources/buildDescription.xml")
    if bool(model_exchange) != bool(states):
        raise ValueError("model exchange needs its continuous states, and states need model exchange")
    interfaces = ([("ModelExchange", model_exchange)] if model_exchange else []) + [("CoSimulation", cosimulation)]
    for tag, capabilities in interfaces:   # the schema's order: ModelExchange first
        element = ET.SubElement(root, tag, capabilities)
        if files:
            listing = ET.SubElement(element, "SourceFiles")
            for name in files:
                ET.SubElement(listing, "File", name=name)
    root.append(unit_definitions(variables, units))
    categories = ET.SubElement(root, "LogCategories")
    for name, description in log_categories:
        ET.SubElement(categories, "Category", name=name, description=description)
    experiment = DEFAULT_EXPERIMENT if default_experiment is None else default_experiment
    ET.SubElement(root, "DefaultExperiment",
                  {k: exact(experiment[k]) for k in ("startTime", "stopTime", "stepSize")})
    root.append(model_variables(fmi_version, values, variables, states))
    root.append(model_structure(fmi_version, variables, states, dependencies))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
