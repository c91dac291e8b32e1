"""The controllers that have a C form, in one table: the C laws of ``fmu_src/c/control.c``
and the shipped factories (and python-control ``ss`` systems) that run as them.

The fast loop (:mod:`rvm1.scenarios.native_loop`) and the export
(:mod:`rvm1.scenarios.exports.components`) look a controller up here with :func:`c_form`;
the C code includes ``fmu_src/c/rvm1_controllers.h``, generated from this table by
:func:`c_header` (kind codes, input offsets, the gain layout of each law), so Python and
C agree by construction (tests/test_controller_table.py checks the file is current).
Adding a controller with a C twin: a row of :data:`C_FORMS` (and of :data:`C_LAWS` if it
is a new law), its C function in control.c, its tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import control as ct
import numpy as np

from .errors import ControllerError
from .signals import INPUTS, SIGNALS, N

__all__ = ["CLaw", "CForm", "C_LAWS", "C_FORMS", "c_form", "gain_vector", "c_header",
           "HEADER_NAME", "GRAVITY_SOURCES"]


@dataclass(frozen=True)
class CLaw:
    """A controller law of control.h (one struct, one ``Rvm1CtrlKind`` code).

    Attributes
    ----------
    name : str
        ``RVM1_CTRL_<name>`` in C.
    code : int
    gains : tuple of (str, int, str)
        The law's gain vector (what its setter reads, in order): name, entries, unit.
    """

    name: str
    code: int
    gains: tuple = ()

    @property
    def size(self) -> int:
        """Entries of the gain vector."""
        return sum(n for _, n, _ in self.gains)


#: The C laws, by name.
C_LAWS = {law.name: law for law in (
    CLaw("LTI", 0),     # matrices A, B, C, D and index maps, not a gain vector
    CLaw("PID_GRAVITY", 1, (("Kp", N, "N.m/rad"), ("Ki", N, "N.m/(rad.s)"),
                            ("Kd", N, "N.m.s/rad"), ("limit", N, "N.m"))),
    CLaw("COMPUTED_TORQUE", 2, (("Kp", N, "1/s2"), ("Kd", N, "1/s"))),
    CLaw("STATE_FEEDBACK", 3, (("K", 2 * N * N, "N.m/rad, N.m.s/rad (5 x 10, row-major)"),)),
)}

#: Where a law's G(q) comes from (control.h ``Rvm1GravitySource``).
GRAVITY_SOURCES = {"none": 0, "input": 1, "model": 2}


@dataclass(frozen=True)
class CForm:
    """A shipped controller factory with a C form.

    Attributes
    ----------
    factory : str
        The factory's name (``system.native_twin["kind"]``).
    law : CLaw
    defaults : dict
        Gains of the law the factory does not have, ``{name: value}`` (PD: no integral).
    integral : bool
        The PID law's integral term is on.
    inverse_dynamics : bool
        The law evaluates the inverse dynamics of the controller's model set.
    continuous_only : bool
        A discrete-time system of this factory has no C form.
    """

    factory: str
    law: CLaw
    defaults: dict
    integral: bool = False
    inverse_dynamics: bool = False
    continuous_only: bool = False


#: The shipped factories with a C form, by name.
C_FORMS = {form.factory: form for form in (
    CForm("pd_gravity", C_LAWS["PID_GRAVITY"], {"Ki": 0.0, "limit": 0.0}),
    CForm("pid_gravity", C_LAWS["PID_GRAVITY"], {}, integral=True, continuous_only=True),
    CForm("computed_torque", C_LAWS["COMPUTED_TORQUE"], {}, inverse_dynamics=True),
    CForm("lqr", C_LAWS["STATE_FEEDBACK"], {}),
)}


def c_form(system, discrete: bool = False):
    """The C form of a controller: ``C_LAWS["LTI"]`` for a python-control ``ss``, the
    :class:`CForm` of a shipped factory's system, else None.

    Raises
    ------
    ControllerError
        A system marked with a factory kind this table does not know (the message names it).
    """
    if isinstance(system, ct.StateSpace):
        return C_LAWS["LTI"]
    twin = getattr(system, "native_twin", None)
    if twin is None:
        return None
    form = C_FORMS.get(twin["kind"])
    if form is None:
        raise ControllerError(f"controller {system.name!r}: kind {twin['kind']!r} has no C form "
                              f"(known: {', '.join(C_FORMS)})")
    if form.continuous_only and discrete:
        return None
    return form


def gain_vector(form: CForm, params: dict, name: str = "controller") -> np.ndarray:
    """The law's gain vector (:attr:`CLaw.gains` order) from a system's ``params``.

    Raises
    ------
    ControllerError
        A gain of the wrong size (the message names it and the size expected).
    """
    parts = []
    for gain, n, unit in form.law.gains:
        value = params.get(gain, form.defaults.get(gain))
        if value is None:
            raise ControllerError(f"{name}: gain {gain} missing")
        arr = np.asarray(value, dtype=float)
        arr = np.full(n, float(arr)) if arr.ndim == 0 else arr.reshape(-1)
        if arr.size != n:
            raise ControllerError(f"{name}: gain {gain} has {arr.size} entries, expected {n} [{unit}]")
        parts.append(arr)
    return np.ascontiguousarray(np.concatenate(parts))


#: The generated header, among the C sources (package data of ``rvm1.native_c``).
HEADER_NAME = "rvm1_controllers.h"


def c_header() -> str:
    """The text of ``fmu_src/c/rvm1_controllers.h``."""
    lines = ["/* Generated by rvm1.controllers.c_forms.c_header (python -m rvm1.controllers.c_forms);",
             " * do not edit. The controllers' C interface: input offsets, law codes, gain layout. */",
             "#ifndef RVM1_CONTROLLERS_H", "#define RVM1_CONTROLLERS_H", "",
             "/* Offsets of the signal groups in the controller input vector",
             " * (rvm1.controllers.signals.INPUTS): " + ", ".join(SIGNALS) + ". */", "enum {"]
    lines += [f"    RVM1_IN_{g.upper()} = {INPUTS.find(g).start}," for g in SIGNALS]
    lines += [f"    RVM1_CTRL_NU = {len(INPUTS)}", "};", "",
              "/* The laws of control.h. */", "typedef enum {"]
    lines += [f"    RVM1_CTRL_{law.name} = {law.code}," for law in C_LAWS.values()]
    lines[-1] = lines[-1].rstrip(",")
    lines += ["} Rvm1CtrlKind;", "",
              "/* Where a law's G(q) comes from. */", "typedef enum {"]
    lines += [f"    RVM1_GRAVITY_{k.upper()} = {v}," for k, v in GRAVITY_SOURCES.items()]
    lines[-1] = lines[-1].rstrip(",")
    lines += ["} Rvm1GravitySource;", "",
              "/* Each law's gain vector (rvm1_loop_set_gains): offset and size of each gain. */"]
    for law in C_LAWS.values():
        start = 0
        for gain, n, unit in law.gains:
            key = f"RVM1_GAIN_{law.name}_{gain.upper()}"
            lines.append(f"#define {key} {start}  /* {n} entries [{unit}] */")
            start += n
        if law.gains:
            lines.append(f"#define RVM1_GAINS_{law.name} {start}")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    # run from a source checkout (an editable install): rewrite fmu_src/c/rvm1_controllers.h
    path = resources.files("rvm1.native_c") / HEADER_NAME
    with resources.as_file(path) as file:
        file.write_text(c_header())
    print(f"wrote {path}")
