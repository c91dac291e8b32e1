"""Units of the recorded signals: one spelling in files, the same unit shown to people.

Files (modelDescriptions, CSV headers, the npz's ``__units__``) spell a unit as FMI tools
and Modelica do: ASCII, ``.`` for a product and a trailing digit for a power (``N.m``,
``rad/s2``, ``kg.m2``); :data:`rvm1.fmu_interface.UNITS` defines these names for FMI.
Labels, messages and tables show the same unit with ``·`` and superscripts (:func:`readable`:
``N·m``, ``rad/s²``). Readers of people's files accept the other usual spellings
(:mod:`rvm1.identification_read`).
"""

from __future__ import annotations

import re

__all__ = ["SIGNAL_UNITS", "readable", "signal_unit"]

#: SI unit of each signal group of a run (``q[1]`` is in group ``q``), as files spell it.
SIGNAL_UNITS = {"time": "s", "q_ref": "rad", "qd_ref": "rad/s", "qdd_ref": "rad/s2",
                "q": "rad", "qd": "rad/s", "e": "rad", "tau": "N.m", "G": "N.m",
                "p_ref": "m", "p": "m", "e_p": "m", "rpy": "rad"}

_POWER = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def signal_unit(name: str) -> str:
    """Unit of a recorded signal as files spell it, ``"tau[1]"`` -> ``"N.m"``; ``""`` if none."""
    return SIGNAL_UNITS.get(name.split("[", 1)[0], "")


def readable(unit: str) -> str:
    """A file's unit as people read it: ``"N.m.s/rad"`` -> ``"N·m·s/rad"``, ``"s2"`` -> ``"s²"``."""
    unit = re.sub(r"(?<=[A-Za-z])(-?\d+)", lambda m: m.group(1).translate(_POWER), unit)
    return unit.replace(".", "·")
