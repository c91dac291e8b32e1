"""Units: files spell them as the FMU's modelDescription does; people see the same unit."""

import pytest
from fmpy import read_model_description

from rvm1.fmu_interface import UNITS, VARIABLES
from rvm1.units import SIGNAL_UNITS, readable, signal_unit


def test_every_recorded_unit_is_one_the_fmus_define():
    assert set(SIGNAL_UNITS.values()) <= set(UNITS)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_recorded_signals_carry_the_plant_fmus_own_units(plant_fmus, fmi_version):
    md = read_model_description(plant_fmus("native", "cad", fmi_version))
    declared = {v.name: v.unit for v in md.modelVariables}
    recorded = [v.name for v in VARIABLES if v.causality in ("input", "output")]
    assert recorded and all(signal_unit(n) == declared[n] for n in recorded if signal_unit(n))
    assert {"q[1]", "qd[5]", "tau[2]", "G[3]"} <= {n for n in recorded if signal_unit(n)}


@pytest.mark.parametrize("unit, text", [("N.m", "N·m"), ("N.m.s/rad", "N·m·s/rad"),
                                        ("rad/s2", "rad/s²"), ("kg.m2", "kg·m²"),
                                        ("m/s2", "m/s²"), ("rad", "rad"), ("", "")])
def test_readable_units_use_a_dot_operator_and_superscripts(unit, text):
    assert readable(unit) == text
