"""The plant FMUs' variable table: one list that both the pythonfmu and the native FMU use.

Every FMU variable (name, value reference, causality, unit, description, start value) is
defined once here. The pythonfmu slave registers them in this order, so value
references are the list index; the native FMU's modelDescription.xml and its C header
are generated from the same list. :func:`start_values` maps a parameter set to the
parameters' start values and :func:`robot_from_values` maps them back; :func:`outputs`
computes the outputs from a state, for the pythonfmu slave and every FMU-free plant
(the native FMU's C ``model_outputs`` is tested against it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dynamics import forward_dynamics, gravity
from .kinematics import rpy_from_rotation, tool_pose
from .parameters import LINK_NAMES, ParameterError, Robot, inertia_tensor, validate, Link

__all__ = [
    "Variable",
    "VARIABLES",
    "BY_NAME",
    "UNITS",
    "DEFAULT_EXPERIMENT",
    "DEFAULT_H_MAX",
    "OUTPUT_GROUPS",
    "TIME_VR",
    "outputs",
    "start_values",
    "robot_from_values",
    "vrs",
]

DEFAULT_H_MAX = 1e-4
#: Reference scenario (MODEL_CARD §6): 1.5 s with a 0.1 ms communication step.
DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 1.5, "stepSize": 1e-4}

#: Unit name -> (SI base-unit exponents, display units {name: (factor, offset)}).
UNITS = {
    "rad": ({"rad": 1}, {"deg": (180 / math.pi, 0.0)}),
    "rad/s": ({"rad": 1, "s": -1}, {"deg/s": (180 / math.pi, 0.0)}),
    "rad/s2": ({"rad": 1, "s": -2}, {"deg/s2": (180 / math.pi, 0.0)}),
    "m": ({"m": 1}, {}),
    "m/s2": ({"m": 1, "s": -2}, {}),
    "kg": ({"kg": 1}, {}),
    "kg.m2": ({"kg": 1, "m": 2}, {}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
    "s": ({"s": 1}, {}),
}
_DISPLAY = {"rad": "deg", "rad/s": "deg/s", "rad/s2": "deg/s2"}


@dataclass(frozen=True)
class Variable:
    """One FMU variable (FMI 2.0 ScalarVariable / FMI 3.0 Float64).

    ``field`` names the parameter-set field a parameter maps to (as in error messages of
    :mod:`rvm1.parameters`), or a state/IO name for inputs and outputs. ``feedthrough``
    marks an output that depends directly on the inputs (in the FMUs' ModelStructure);
    every other output is a function of the state alone.
    """

    name: str
    vr: int
    causality: str           # "input" | "output" | "parameter"
    variability: str         # "continuous" | "fixed"
    unit: str
    description: str
    field: str
    feedthrough: bool = False

    @property
    def group(self) -> str:
        """Array name: ``tau`` for ``tau[1]``, ``com`` for ``com[2,3]``, ``a23`` for ``a23``."""
        return self.name.split("[")[0]

    @property
    def display_unit(self):
        return _DISPLAY.get(self.unit)

    @property
    def initial(self):
        """FMI 2.0 ``initial`` attribute (None: the default for the combination)."""
        return {"output": "calculated", "parameter": "exact", "input": None}[self.causality]


_JOINT = ("waist phi1", "shoulder theta2", "elbow theta3", "wrist pitch theta4",
          "wrist roll theta5")
_AXIS = ("x", "y", "z")


def _build():
    rows = []

    def add(name, causality, unit, description, field, feedthrough=False):
        variability = "fixed" if causality == "parameter" else "continuous"
        rows.append(Variable(name, len(rows), causality, variability, unit, description, field,
                             feedthrough))

    for i in range(5):
        add(f"tau[{i+1}]", "input", "N.m",
            f"Joint torque of {_JOINT[i]}, held constant over each communication step",
            f"tau.{i}")
    for key, unit, what in (("q", "rad", "angle"), ("qd", "rad/s", "velocity"),
                            ("qdd", "rad/s2", "acceleration (forward dynamics at the current "
                                              "state and input)")):
        for i in range(5):
            # qdd = M(q)^-1 (tau - ...): the one output the torque reaches without a step
            add(f"{key}[{i+1}]", "output", unit, f"Joint {what} of {_JOINT[i]}", f"{key}.{i}",
                feedthrough=key == "qdd")
    for k in range(3):
        add(f"p[{k+1}]", "output", "m", f"Tool point {_AXIS[k]} in the fixed frame F", f"p.{k}")
    for k, what in enumerate(("roll (about x_F)", "pitch (about y_F)", "yaw (about z_F)")):
        add(f"rpy[{k+1}]", "output", "rad", f"Tool orientation, {what}; R = Rz(yaw) Ry(pitch) Rx(roll)",
            f"rpy.{k}")
    for i in range(5):
        add(f"G[{i+1}]", "output", "N.m",
            f"Gravity torque G(q) of {_JOINT[i]} at the current q (for gravity compensation)",
            f"G.{i}")
    for i in range(5):
        add(f"q0[{i+1}]", "parameter", "rad", f"Initial angle of {_JOINT[i]}", f"q0.{i}")
    for i in range(5):
        add(f"qd0[{i+1}]", "parameter", "rad/s", f"Initial velocity of {_JOINT[i]}", f"qd0.{i}")
    add("a23", "parameter", "m", "Upper arm length a23 (Table I)", "geometry.a23")
    add("a34", "parameter", "m", "Forearm length a34 (Table I)", "geometry.a34")
    add("S5", "parameter", "m", "Wrist roll joint offset S5 along z5 (Table I)", "geometry.S5")
    add("p_z", "parameter", "m", "Tool point distance beyond frame 5 along z5", "geometry.p_z")
    for k in range(3):
        add(f"g[{k+1}]", "parameter", "m/s2", f"Gravity vector, {_AXIS[k]} component in F",
            f"gravity.{k}")
    for i, link in enumerate(LINK_NAMES):
        add(f"m[{i+1}]", "parameter", "kg", f"Mass of link {i+1} ({link})", f"links.{link}.mass")
    for i, link in enumerate(LINK_NAMES):
        for k in range(3):
            add(f"com[{i+1},{k+1}]", "parameter", "m",
                f"Centre of mass of link {i+1} ({link}), {_AXIS[k]} in the link frame",
                f"links.{link}.com.{k}")
    for key in ("xx", "yy", "zz", "xy", "xz", "yz"):
        for i, link in enumerate(LINK_NAMES):
            add(f"I{key}[{i+1}]", "parameter", "kg.m2",
                f"Inertia tensor entry I_{key} of link {i+1} ({link}) about its CoM, link axes",
                f"links.{link}.inertia.{key}")
    add("m_payload", "parameter", "kg", "Payload point mass at the tool point", "payload.mass")
    for i in range(5):
        add(f"fv[{i+1}]", "parameter", "N.m.s/rad", f"Viscous friction of {_JOINT[i]}",
            f"friction.viscous.{i}")
    for i in range(5):
        add(f"fc[{i+1}]", "parameter", "N.m",
            f"Coulomb friction of {_JOINT[i]}, smoothed as fc tanh(qd / v_coulomb)",
            f"friction.coulomb.{i}")
    add("v_coulomb", "parameter", "rad/s", "Velocity scale of the smooth Coulomb friction",
        "friction.coulomb_velocity")
    add("h_max", "parameter", "s",
        "Longest internal RK4 step; each communication step is cut into equal substeps no longer than this",
        "integrator.h_max")
    return tuple(rows)


VARIABLES = _build()
BY_NAME = {v.name: v for v in VARIABLES}
#: Value reference of the independent variable ``time`` (FMI 3.0 lists it; FMI 2.0 defines
#: time implicitly): the first one after the table.
TIME_VR = len(VARIABLES)
#: Output arrays in table order: ``("q", "qd", "qdd", "p", "rpy", "G")``.
OUTPUT_GROUPS = tuple(dict.fromkeys(v.group for v in VARIABLES if v.causality == "output"))
_INERTIA_INDEX = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def vrs(prefix: str) -> list[int]:
    """Value references of an array variable in index order, e.g. ``vrs("tau")``."""
    return [v.vr for v in VARIABLES if v.name.split("[")[0] == prefix]


def start_values(robot: Robot, q0=None, qd0=None, h_max: float = DEFAULT_H_MAX) -> dict:
    """Start value of every parameter and input for a parameter set.

    Returns
    -------
    dict
        ``{variable name: float}`` for causality ``parameter`` and ``input``.
    """
    q0 = np.zeros(5) if q0 is None else np.asarray(q0, dtype=float)
    qd0 = np.zeros(5) if qd0 is None else np.asarray(qd0, dtype=float)
    links = {link.name: link for link in robot.links}
    values = {}
    for var in VARIABLES:
        parts = var.field.split(".")
        head = parts[0]
        if var.causality == "output":
            continue
        if head == "tau":
            value = 0.0
        elif head == "q0":
            value = q0[int(parts[1])]
        elif head == "qd0":
            value = qd0[int(parts[1])]
        elif head == "geometry":
            value = getattr(robot, parts[1])
        elif head == "gravity":
            value = robot.gravity[int(parts[1])]
        elif head == "links":
            link = links[parts[1]]
            if parts[2] == "mass":
                value = link.mass
            elif parts[2] == "com":
                value = link.com[int(parts[3])]
            else:
                value = link.inertia[_INERTIA_INDEX[parts[3]]]
        elif head == "payload":
            value = robot.payload
        elif head == "friction":
            value = (robot.coulomb_velocity if parts[1] == "coulomb_velocity"
                     else getattr(robot, parts[1])[int(parts[2])])
        elif head == "integrator":
            value = h_max
        else:  # pragma: no cover - the table and this mapping are written together
            raise KeyError(var.field)
        values[var.name] = float(value)
    return values


def robot_from_values(values: dict, name: str = "fmu") -> Robot:
    """Build and validate a :class:`Robot` from parameter values keyed by FMU variable name.

    Raises
    ------
    ParameterError
        Naming the FMU variable(s) of the offending field, e.g.
        ``FMU parameters: [links.hand.mass] (m[5]): mass must be ...``.
    """
    def get(name_):
        return float(values[name_])

    links = []
    for i, link in enumerate(LINK_NAMES):
        entries = [get(f"I{key}[{i+1}]") for key in ("xx", "yy", "zz", "xy", "xz", "yz")]
        links.append(Link(link, get(f"m[{i+1}]"),
                          np.array([get(f"com[{i+1},{k+1}]") for k in range(3)]),
                          inertia_tensor(*entries)))
    robot = Robot(
        name=name, a23=get("a23"), a34=get("a34"), S5=get("S5"), p_z=get("p_z"),
        links=tuple(links), gravity=np.array([get(f"g[{k+1}]") for k in range(3)]),
        viscous=np.array([get(f"fv[{i+1}]") for i in range(5)]),
        coulomb=np.array([get(f"fc[{i+1}]") for i in range(5)]),
        coulomb_velocity=get("v_coulomb"), payload=get("m_payload"), source="FMU parameters",
    )
    try:
        validate(robot)
    except ParameterError as exc:
        message = str(exc)
        names = [v.name for v in VARIABLES if v.causality == "parameter"
                 and ("[" + v.field.rsplit(".", 1)[0] + "]" in message
                      or "[" + v.field + "]" in message)]
        raise ParameterError(f"{message} (FMU variable(s): {', '.join(names) or 'see field'})") from None
    return robot


def outputs(robot: Robot, q, qd, tau, groups=OUTPUT_GROUPS) -> dict:
    """The plant FMUs' outputs at a state and input, from the model package.

    Parameters
    ----------
    robot : Robot
        Parameter set.
    q, qd : array_like, shape (5,)
        Joint angles [rad] and velocities [rad/s].
    tau : array_like, shape (5,)
        Joint torques [N.m] (only ``qdd`` depends on them).
    groups : iterable of str, optional
        Which outputs to compute, a subset of :data:`OUTPUT_GROUPS` (default all).

    Returns
    -------
    dict of str to ndarray
        ``q``, ``qd`` (5,) as given; ``qdd`` (5,) [rad/s2] forward dynamics; ``p`` (3,) [m]
        tool point in F; ``rpy`` (3,) [rad] tool roll-pitch-yaw; ``G`` (5,) [N.m] gravity
        torque. A non-finite state gives non-finite values, without a warning.
    """
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    groups = tuple(groups)
    unknown = set(groups) - set(OUTPUT_GROUPS)
    if unknown:
        raise ValueError(f"unknown output(s) {', '.join(sorted(unknown))}; expected some of "
                         f"{', '.join(OUTPUT_GROUPS)}")
    out = {}
    with np.errstate(all="ignore"):
        if "q" in groups:
            out["q"] = q
        if "qd" in groups:
            out["qd"] = qd
        if "qdd" in groups:
            out["qdd"] = forward_dynamics(robot, q, qd, np.asarray(tau, dtype=float))
        if "p" in groups or "rpy" in groups:
            pose = tool_pose(robot, q)
            out["p"], out["rpy"] = pose[:3, 3], rpy_from_rotation(pose[:3, :3])
        if "G" in groups:
            out["G"] = gravity(robot, q)
    return {k: out[k] for k in OUTPUT_GROUPS if k in groups}
