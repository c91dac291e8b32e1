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
from .parameters import JOINT_NAMES, LINK_NAMES, N_JOINTS, Link, ParameterError, Robot, validate

__all__ = [
    "Variable",
    "VARIABLES",
    "HOME_Q_DEG",
    "BY_NAME",
    "UNITS",
    "DEFAULT_EXPERIMENT",
    "DEFAULT_H_MAX",
    "OUTPUT_GROUPS",
    "TIME_VR",
    "outputs",
    "start_values",
    "robot_from_values",
    "run_settings",
    "vrs",
]

DEFAULT_H_MAX = 1e-4
#: Home pose, the FMUs' default start values q0 [deg]: upper arm, forearm and hand
#: vertical (the "candle"). Every link's CoM is on the vertical through the joints, so
#: gravity torque is zero to rounding (|G| ~ 1e-15 N·m) and an FMU dropped into a tool
#: with tau = 0 stays there (it drifts by ~1e-9 rad in 1 s), where from q = 0 (arm
#: stretched horizontally) it falls by ~60-70 degrees in 0.2 s. Scenarios always set q0.
HOME_Q_DEG = (0.0, 90.0, 0.0, 90.0, 0.0)
#: Reference scenario (docs/scenario.md): 1.5 s with a 0.1 ms communication step.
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
    #: Where an input or parameter lives: paths into the :class:`Robot` (attribute names
    #: and indices; a symmetric tensor entry has two), or into the run settings
    #: (``tau``, ``q0``, ``qd0``, ``h_max``). Both mappings, parameter set -> start values
    #: and back, are derived from these.
    paths: tuple = ()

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


_JOINT = JOINT_NAMES
_AXIS = ("x", "y", "z")
_INERTIA_INDEX = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
#: Inputs and parameters that are not part of a parameter set: the run's settings.
_RUN_SETTINGS = ("tau", "q0", "qd0", "h_max")


def _build():
    rows = []

    def add(name, causality, unit, description, field, *paths, feedthrough=False):
        variability = "fixed" if causality == "parameter" else "continuous"
        rows.append(Variable(name, len(rows), causality, variability, unit, description, field,
                             feedthrough, paths))

    for i in range(N_JOINTS):
        add(f"tau[{i+1}]", "input", "N.m",
            f"Joint torque of {_JOINT[i]}, held constant over each communication step",
            f"tau.{i}", ("tau", i))
    for key, unit, what in (("q", "rad", "angle"), ("qd", "rad/s", "velocity"),
                            ("qdd", "rad/s2", "acceleration (forward dynamics at the current "
                                              "state and input)")):
        for i in range(N_JOINTS):
            # qdd = M(q)^-1 (tau - ...): the one output the torque reaches without a step
            add(f"{key}[{i+1}]", "output", unit, f"Joint {what} of {_JOINT[i]}", f"{key}.{i}",
                feedthrough=key == "qdd")
    for k in range(3):
        add(f"p[{k+1}]", "output", "m", f"Tool point {_AXIS[k]} in the fixed frame F", f"p.{k}")
    for k, what in enumerate(("roll (about x_F)", "pitch (about y_F)", "yaw (about z_F)")):
        add(f"rpy[{k+1}]", "output", "rad", f"Tool orientation, {what}; R = Rz(yaw) Ry(pitch) Rx(roll)",
            f"rpy.{k}")
    for i in range(N_JOINTS):
        add(f"G[{i+1}]", "output", "N.m",
            f"Gravity torque G(q) of {_JOINT[i]} at the current q (for gravity compensation)",
            f"G.{i}")
    for i in range(N_JOINTS):
        add(f"q0[{i+1}]", "parameter", "rad", f"Initial angle of {_JOINT[i]}", f"q0.{i}",
            ("q0", i))
    for i in range(N_JOINTS):
        add(f"qd0[{i+1}]", "parameter", "rad/s", f"Initial velocity of {_JOINT[i]}", f"qd0.{i}",
            ("qd0", i))
    add("a23", "parameter", "m", "Upper arm length a23 (Table I)", "geometry.a23", ("a23",))
    add("a34", "parameter", "m", "Forearm length a34 (Table I)", "geometry.a34", ("a34",))
    add("S5", "parameter", "m", "Wrist roll joint offset S5 along z5 (Table I)", "geometry.S5", ("S5",))
    add("p_z", "parameter", "m", "Tool point distance beyond frame 5 along z5", "geometry.p_z", ("p_z",))
    for k in range(3):
        add(f"g[{k+1}]", "parameter", "m/s2", f"Gravity vector, {_AXIS[k]} component in F",
            f"gravity.{k}", ("gravity", k))
    for i, link in enumerate(LINK_NAMES):
        add(f"m[{i+1}]", "parameter", "kg", f"Mass of link {i+1} ({link})", f"links.{link}.mass",
            ("links", i, "mass"))
    for i, link in enumerate(LINK_NAMES):
        for k in range(3):
            add(f"com[{i+1},{k+1}]", "parameter", "m",
                f"Centre of mass of link {i+1} ({link}), {_AXIS[k]} in the link frame",
                f"links.{link}.com.{k}", ("links", i, "com", k))
    for key, (r, c) in _INERTIA_INDEX.items():
        for i, link in enumerate(LINK_NAMES):
            add(f"I{key}[{i+1}]", "parameter", "kg.m2",
                f"Inertia tensor entry I_{key} of link {i+1} ({link}) about its CoM, link axes",
                f"links.{link}.inertia.{key}", *dict.fromkeys(
                [("links", i, "inertia", (r, c)), ("links", i, "inertia", (c, r))]))
    add("m_payload", "parameter", "kg", "Payload point mass at the tool point", "payload.mass",
        ("payload",))
    for i in range(N_JOINTS):
        add(f"fv[{i+1}]", "parameter", "N.m.s/rad", f"Viscous friction of {_JOINT[i]}",
            f"friction.viscous.{i}", ("viscous", i))
    for i in range(N_JOINTS):
        add(f"fc[{i+1}]", "parameter", "N.m",
            f"Coulomb friction of {_JOINT[i]}, smoothed as fc tanh(qd / v_coulomb)",
            f"friction.coulomb.{i}", ("coulomb", i))
    add("v_coulomb", "parameter", "rad/s", "Velocity scale of the smooth Coulomb friction",
        "friction.coulomb_velocity", ("coulomb_velocity",))
    add("h_max", "parameter", "s",
        "Longest internal RK4 step; each communication step is cut into equal substeps no longer than this",
        "integrator.h_max", ("h_max",))
    return tuple(rows)


VARIABLES = _build()
BY_NAME = {v.name: v for v in VARIABLES}
#: Value reference of the independent variable ``time`` (FMI 3.0 lists it; FMI 2.0 defines
#: time implicitly): the first one after the table.
TIME_VR = len(VARIABLES)
#: Output arrays in table order: ``("q", "qd", "qdd", "p", "rpy", "G")``.
OUTPUT_GROUPS = tuple(dict.fromkeys(v.group for v in VARIABLES if v.causality == "output"))


def vrs(prefix: str) -> list[int]:
    """Value references of an array variable in index order, e.g. ``vrs("tau")``."""
    return [v.vr for v in VARIABLES if v.name.split("[")[0] == prefix]


def _get(obj, path):
    for key in path:
        obj = getattr(obj, key) if isinstance(key, str) and not isinstance(obj, dict) else obj[key]
    return obj


def _put(tree: dict, path, value) -> None:
    for key in path[:-1]:
        tree = tree.setdefault(key, {})
    tree[path[-1]] = value


def _assemble(node):
    """Nested ``{key: ...}`` from :func:`_put` as attributes, lists and arrays.

    String keys stay a dict (keyword arguments); integer keys 0..n-1 become a list, an
    array if its items are numbers; index-tuple keys become an array of that shape.
    """
    if not isinstance(node, dict):
        return node
    keys = list(node)
    if all(isinstance(k, str) for k in keys):
        return {k: _assemble(v) for k, v in node.items()}
    if all(isinstance(k, tuple) for k in keys):
        array = np.zeros(tuple(max(k[d] for k in keys) + 1 for d in range(len(keys[0]))))
        for k, v in node.items():
            array[k] = v
        return array
    items = [_assemble(node[k]) for k in range(len(keys))]
    return np.array(items, dtype=float) if all(isinstance(x, float) for x in items) else items


_SET_VARIABLES = tuple(v for v in VARIABLES if v.paths and v.paths[0][0] not in _RUN_SETTINGS)


def start_values(robot: Robot, q0=None, qd0=None, h_max: float = DEFAULT_H_MAX) -> dict:
    """Start value of every parameter and input for a parameter set (inputs tau = 0).

    ``q0`` defaults to the home pose :data:`HOME_Q_DEG`, ``qd0`` to rest.

    Returns
    -------
    dict
        ``{variable name: float}`` for causality ``parameter`` and ``input``.
    """
    settings = {"tau": np.zeros(5),
                "q0": np.radians(HOME_Q_DEG) if q0 is None else np.asarray(q0, dtype=float),
                "qd0": np.zeros(5) if qd0 is None else np.asarray(qd0, dtype=float),
                "h_max": h_max}
    return {v.name: float(_get(settings if v.paths[0][0] in _RUN_SETTINGS else robot,
                               v.paths[0]))
            for v in VARIABLES if v.causality != "output"}


def run_settings(values: dict) -> dict:
    """The parameters that are run settings: ``{"q0", "qd0": ndarray (5,), "h_max": float}``."""
    tree: dict = {}
    for v in VARIABLES:
        if v.causality == "parameter" and v.paths[0][0] in _RUN_SETTINGS:
            _put(tree, v.paths[0], float(values[v.name]))
    return _assemble(tree)


def robot_from_values(values: dict, name: str = "fmu") -> Robot:
    """Build and validate a :class:`Robot` from parameter values keyed by FMU variable name.

    Raises
    ------
    ParameterError
        Naming the FMU variable(s) of the offending field, e.g.
        ``FMU parameters: [links.hand.mass]: mass must be ... (FMU variable(s): m[5])``.
    """
    tree: dict = {}
    for var in _SET_VARIABLES:
        for path in var.paths:
            _put(tree, path, float(values[var.name]))
    fields = _assemble(tree)
    links = tuple(Link(link, **entries) for link, entries in zip(LINK_NAMES, fields.pop("links")))
    robot = Robot(name=name, links=links, source="FMU parameters", **fields)
    try:
        validate(robot)
    except ParameterError as exc:
        where = getattr(exc, "field", None) or ""
        names = [v.name for v in _SET_VARIABLES
                 if where and (v.field == where or v.field.startswith(where + "."))]
        raise ParameterError(f"{exc} (FMU variable(s): {', '.join(names) or 'see field'})",
                             field=where or None) from None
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
