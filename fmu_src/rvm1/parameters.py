"""Parameter sets of the RV-M1: geometry, link inertias, optional friction and payload.

A parameter set is plain data (a frozen :class:`Robot`), read from a TOML file in which
every number carries its provenance (``paper``, ``manual``, ``reconstructed``,
``assumed``, ``user`` for a user's own values, or ``identified`` for values estimated from
joint data by ``rvm1 identify``, with their uncertainty in the note). The shipped sets are ``cad`` (the
paper's SolidWorks values, Table II) and ``solid`` (uniform boxes, paper eq. 41); see
``docs/model.md`` for where each value comes from.

All quantities are SI: metres, kilograms, kg·m², seconds, radians.

Over 400 lines on purpose: the reader, the validation and the writer are one file format
(the key tables and the reader's error places), so a change to the format stays in one file.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ._toml import parse_toml, read_toml
from .number_text import exact, quoted
from .suggest import did_you_mean

__all__ = [
    "LINK_NAMES",
    "PROVENANCES",
    "SHIPPED_SETS",
    "ParameterError",
    "Robot",
    "Link",
    "load",
    "loads",
    "validate",
    "to_toml",
    "centroidal_inertia_from_cad",
    "inertia_tensor",
]

#: Links by index (1..5) and role; the paper's Spanish names are in docs/model.md.
LINK_NAMES = ("waist", "upper_arm", "forearm", "wrist", "hand")
PROVENANCES = ("paper", "manual", "reconstructed", "assumed", "user", "identified")
SHIPPED_SETS = ("cad", "solid")
_GEOMETRY_KEYS = ("a23", "a34", "S5", "p_z")
_INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")
#: Joints by index (1..5): the symbol of docs/model.md's frames and the joint's role. Every
#: joint count and joint label in rvm1 comes from here.
JOINTS = (("phi1", "waist"), ("theta2", "shoulder"), ("theta3", "elbow"),
          ("theta4", "wrist pitch"), ("theta5", "wrist roll"))
N_JOINTS = len(JOINTS)
#: Labels for messages and files (ASCII): "phi1 (waist)" ...
JOINT_NAMES = tuple(f"{symbol} ({role})" for symbol, role in JOINTS)
#: Labels for figures and pages: "φ1 waist" ...
JOINT_LABELS = tuple(f"{symbol.replace('phi', 'φ').replace('theta', 'θ')} {role}"
                     for symbol, role in JOINTS)


class ParameterError(ValueError):
    """A parameter file or value is invalid; the message names file, section and field.

    ``field`` is that place as data (e.g. ``links.hand.mass``), or None.
    """

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


def inertia_tensor(xx, yy, zz, xy, xz, yz) -> np.ndarray:
    """Symmetric 3x3 tensor from its six entries (the entries are tensor entries, eq. 42)."""
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float)


@dataclass(frozen=True)
class Link:
    """One rigid link.

    Attributes
    ----------
    name : str
        Role name, one of :data:`LINK_NAMES`.
    mass : float
        Mass [kg].
    com : ndarray, shape (3,)
        Centre of mass in the link's own frame [m] (docs/model.md, centres of mass).
    inertia : ndarray, shape (3, 3)
        Inertia tensor about the CoM, in the link frame axes [kg·m²].
    provenance : mapping
        Provenance tag per value: ``mass``, ``com``, ``inertia.xx`` ... ``inertia.yz``.
    """

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    provenance: Mapping[str, str] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class Robot:
    """A complete RV-M1 parameter set (the model is data; algorithms are free functions).

    Attributes
    ----------
    name : str
        Set name (``cad``, ``solid`` or the user's).
    a23, a34 : float
        Upper arm and forearm lengths [m] (Table I).
    S5 : float
        Joint offset of the wrist roll along z5 [m] (Table I).
    p_z : float
        Tool point beyond frame 5 along z5 [m] (eq. 5-7).
    links : tuple of Link, length 5
        Links 1..5.
    gravity : ndarray, shape (3,)
        Gravity vector in the fixed frame [m/s²] (eq. 21).
    viscous : ndarray, shape (5,)
        Viscous joint friction [N·m·s/rad]; zero by default.
    coulomb : ndarray, shape (5,)
        Coulomb joint friction [N·m]; zero by default.
    coulomb_velocity : float
        Velocity scale of the smooth Coulomb term tau_c * tanh(qd / v) [rad/s].
    payload : float
        Point mass at the tool point, carried by link 5 [kg]; zero by default.
    source : str
        Where the set was read from (file path or ``<string>``).
    provenance : mapping
        Provenance of the non-link values.
    """

    name: str
    a23: float
    a34: float
    S5: float
    p_z: float
    links: tuple
    gravity: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_velocity: float
    payload: float
    source: str = "<string>"
    description: str = ""
    provenance: Mapping[str, str] = field(default_factory=dict, compare=False)

    @property
    def masses(self) -> np.ndarray:
        """Link masses [kg], shape (5,)."""
        return np.array([link.mass for link in self.links])

    @functools.cached_property
    def has_friction(self) -> bool:
        """Whether any friction coefficient is non-zero."""
        return bool(np.any(self.viscous) or np.any(self.coulomb))

    @functools.cached_property
    def _effective(self):
        """Link masses, CoMs and centroidal tensors with the payload merged into link 5."""
        mass = self.masses.copy()
        com = np.array([link.com for link in self.links], dtype=float)
        inertia = np.array([link.inertia for link in self.links], dtype=float)
        if self.payload > 0:
            tip = np.array([0.0, 0.0, self.p_z])        # tool point in frame 5
            total = mass[4] + self.payload
            merged = (mass[4] * com[4] + self.payload * tip) / total

            def shift(m, d):   # parallel-axis term for a mass m offset by d
                return m * (d @ d * np.eye(3) - np.outer(d, d))
            inertia[4] = inertia[4] + shift(mass[4], com[4] - merged) + shift(self.payload, tip - merged)
            mass[4], com[4] = total, merged
        return mass, com, inertia

    @property
    def mass_eff(self) -> np.ndarray:
        """Link masses with the payload merged into the hand [kg], shape (5,)."""
        return self._effective[0]

    @property
    def com_eff(self) -> np.ndarray:
        """CoMs in the link frames with the payload merged [m], shape (5, 3)."""
        return self._effective[1]

    @property
    def inertia_eff(self) -> np.ndarray:
        """Centroidal link-frame tensors with the payload merged [kg·m²], shape (5, 3, 3)."""
        return self._effective[2]

    def replace(self, **changes) -> "Robot":
        """A copy with some fields changed (validated again)."""
        robot = dataclasses.replace(self, **changes)
        validate(robot)
        return robot

    def with_link(self, index: int, **changes) -> "Robot":
        """A copy with fields of link ``index`` (1..5) changed (validated again)."""
        links = list(self.links)
        links[index - 1] = dataclasses.replace(links[index - 1], **changes)
        return self.replace(links=tuple(links))


# --------------------------------------------------------------------------- loading

def _shipped_path(name: str):
    return resources.files("rvm1").joinpath("data", f"{name}.toml")


def load(name_or_path: str | Path) -> Robot:
    """Load a parameter set by shipped name (``"cad"``, ``"solid"``) or from a TOML file.

    Raises
    ------
    ParameterError
        If the file is missing or any value is invalid; the message names the file,
        the section (link) and the field.
    """
    text_name = str(name_or_path)
    if text_name in SHIPPED_SETS:
        ref = _shipped_path(text_name)
        source = f"{text_name} ({ref})"
        return _from_document(read_toml(ref, ParameterError, source=source), source)
    path = Path(name_or_path)
    return _from_document(read_toml(path, ParameterError, "parameter file (shipped sets: "
                                    f"{', '.join(SHIPPED_SETS)})"), str(path))


def loads(text: str, source: str = "<string>") -> Robot:
    """Parse a parameter set from TOML text; ``source`` names it in error messages."""
    return _from_document(parse_toml(text, source, ParameterError), source)


class _Reader:
    """Reads ``{value = ..., provenance = ...}`` entries and names the place of any error."""

    def __init__(self, source: str):
        self.source = source
        self.provenance: dict[str, str] = {}

    def fail(self, where: str, message: str):
        raise ParameterError(f"{self.source}: [{where}]: {message}", field=where)

    def keys(self, table: Any, where: str, required: tuple, optional: tuple = ()):
        if not isinstance(table, dict):
            self.fail(where, f"expected a table, got {type(table).__name__}")
        allowed = required + optional
        unknown = [k for k in table if k not in allowed]
        if unknown:
            # An unknown key first: a typo of a required key would else read as "missing".
            hints = "".join(did_you_mean(k, allowed) for k in unknown[:1])
            self.fail(where, f"unknown key(s) {', '.join(unknown)}{hints}; expected "
                      f"{', '.join(allowed)}")
        missing = [k for k in required if k not in table]
        if missing:
            self.fail(where, f"missing key(s) {', '.join(missing)}")

    def entry(self, table: dict, key: str, where: str, shape: int | None = None,
              tag: str | None = None):
        """Value of ``table[key]``: a number (shape None) or a list of ``shape`` numbers."""
        place = f"{where}.{key}" if where else key
        item = table[key]
        if not isinstance(item, dict):
            example = item if isinstance(item, (int, float, list)) else (
                "[x, y, z]" if shape else "NUMBER")
            self.fail(place, f"expected a value with its provenance, e.g. {key} = {{ value = "
                      f"{example!r}, provenance = \"user\" }} (provenance one of "
                      f"{', '.join(PROVENANCES)}), got {type(item).__name__} {item!r}")
        self.keys(item, place, ("value", "provenance"), ("note",))
        prov = item["provenance"]
        if prov not in PROVENANCES:
            self.fail(place, f"provenance {prov!r} is not one of {', '.join(PROVENANCES)}")
        value = item["value"]
        if shape is None:
            value = self.number(value, place)
        else:
            if not isinstance(value, list) or len(value) != shape:
                self.fail(place, f"expected a list of {shape} numbers, got {value!r}")
            value = np.array([self.number(v, place) for v in value])
        self.provenance[tag or place] = prov
        return value

    def number(self, value, place: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(place, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(place, f"expected a finite number, got {value!r}")
        return value


def _from_document(doc: dict, source: str) -> Robot:
    r = _Reader(source)
    r.keys(doc, "top level", ("name", "geometry", "gravity", "links"),
           ("description", "friction", "payload"))
    if not isinstance(doc["name"], str) or not doc["name"]:
        r.fail("top level", "name must be a non-empty string")
    description = doc.get("description", "")

    geo = doc["geometry"]
    r.keys(geo, "geometry", _GEOMETRY_KEYS)
    geometry = {k: r.entry(geo, k, "geometry") for k in _GEOMETRY_KEYS}

    r.keys(doc["gravity"], "gravity", ("value", "provenance"), ("note",))
    gravity = r.entry(doc, "gravity", "", shape=3)

    links_doc = doc["links"]
    r.keys(links_doc, "links", LINK_NAMES)
    links = []
    for name in LINK_NAMES:
        where = f"links.{name}"
        table = links_doc[name]
        r.keys(table, where, ("mass", "com", "inertia"))
        before = dict(r.provenance)
        mass = r.entry(table, "mass", where)
        com = r.entry(table, "com", where, shape=3)
        inertia_table = table["inertia"]
        r.keys(inertia_table, f"{where}.inertia", _INERTIA_KEYS)
        entries = [r.entry(inertia_table, k, f"{where}.inertia") for k in _INERTIA_KEYS]
        link_prov = {k[len(where) + 1:]: v for k, v in r.provenance.items() if k not in before}
        links.append(Link(name, mass, com, inertia_tensor(*entries), link_prov))

    zeros = np.zeros(N_JOINTS)
    viscous, coulomb, coulomb_velocity = zeros, zeros, 0.01
    if "friction" in doc:
        fr = doc["friction"]
        r.keys(fr, "friction", (), ("viscous", "coulomb", "coulomb_velocity"))
        if "viscous" in fr:
            viscous = r.entry(fr, "viscous", "friction", shape=N_JOINTS)
        if "coulomb" in fr:
            coulomb = r.entry(fr, "coulomb", "friction", shape=N_JOINTS)
        if "coulomb_velocity" in fr:
            coulomb_velocity = r.entry(fr, "coulomb_velocity", "friction")
    payload = 0.0
    if "payload" in doc:
        r.keys(doc["payload"], "payload", ("mass",))
        payload = r.entry(doc["payload"], "mass", "payload")

    robot = Robot(
        name=doc["name"], links=tuple(links), gravity=gravity, viscous=viscous,
        coulomb=coulomb, coulomb_velocity=coulomb_velocity, payload=payload,
        source=source, description=description,
        provenance={k: v for k, v in r.provenance.items() if not k.startswith("links.")},
        **geometry,
    )
    validate(robot)
    return robot


# ------------------------------------------------------------------------ validation

def _check_inertia(tensor: np.ndarray, place: str, fail) -> None:
    if not np.allclose(tensor, tensor.T, rtol=0, atol=1e-15 + 1e-12 * np.abs(tensor).max()):
        fail(place, "inertia tensor is not symmetric")
    principal = np.linalg.eigvalsh(0.5 * (tensor + tensor.T))
    if principal[0] <= 0:
        fail(place, f"inertia tensor is not positive definite (principal moments {quoted(principal, 6)})")
    # A rigid body's principal moments obey I_a <= I_b + I_c (equality: a flat lamina).
    slack = 1e-12 * principal.sum()
    if principal[2] > principal[0] + principal[1] + slack:
        fail(place, "inertia tensor breaks the triangle inequality: principal moments "
                    f"{quoted(principal, 6)} have {principal[2]:.6g} > {principal[0]:.6g} + {principal[1]:.6g}")


def validate(robot: Robot) -> None:
    """Check physical validity; raise :class:`ParameterError` naming source, link and field."""
    def fail(where, message):
        raise ParameterError(f"{robot.source}: [{where}]: {message}", field=where)

    for key in _GEOMETRY_KEYS:
        value = getattr(robot, key)
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            fail(f"geometry.{key}", f"expected a finite number, got {quoted(value)}")
        if value < 0:
            fail(f"geometry.{key}", f"length must be >= 0 m, got {value}")
    if robot.a23 + robot.a34 <= 0:
        fail("geometry", "a23 + a34 must be > 0")
    if len(robot.links) != N_JOINTS:
        fail("links", f"expected {N_JOINTS} links, got {len(robot.links)}")
    for link in robot.links:
        where = f"links.{link.name}"
        if not math.isfinite(link.mass) or link.mass <= 0:
            fail(f"{where}.mass", f"mass must be a finite number > 0 kg, got {link.mass}")
        if np.shape(link.com) != (3,) or not np.all(np.isfinite(link.com)):
            fail(f"{where}.com", f"expected 3 finite numbers, got {quoted(link.com)}")
        if np.shape(link.inertia) != (3, 3) or not np.all(np.isfinite(link.inertia)):
            fail(f"{where}.inertia", "expected a finite 3x3 tensor")
        _check_inertia(np.asarray(link.inertia), f"{where}.inertia", fail)
    for key, where, shape in (("gravity", "gravity", (3,)), ("viscous", "friction.viscous", (N_JOINTS,)),
                              ("coulomb", "friction.coulomb", (N_JOINTS,))):
        value = np.asarray(getattr(robot, key))
        if value.shape != shape or not np.all(np.isfinite(value)):
            fail(where, f"expected {shape[0]} finite numbers, got {quoted(value)}")
    for key in ("viscous", "coulomb"):
        if np.any(getattr(robot, key) < 0):
            fail(f"friction.{key}", "friction coefficients must be >= 0")
    if not math.isfinite(robot.coulomb_velocity) or robot.coulomb_velocity <= 0:
        fail("friction.coulomb_velocity", f"must be > 0 rad/s, got {robot.coulomb_velocity}")
    if not math.isfinite(robot.payload) or robot.payload < 0:
        fail("payload.mass", f"must be a finite number >= 0 kg, got {robot.payload}")


# --------------------------------------------------------------------------- writing

def to_toml(robot: Robot, notes: Mapping[str, str] | None = None) -> str:
    """Write a set back as TOML text that :func:`loads` reads to an equal set.

    ``notes`` maps value keys (``"links.waist.mass"``, ``"links.hand.inertia.xx"``,
    ``"friction.viscous"``) to the text of their ``note`` field.
    """
    notes = notes or {}

    def n(key):
        return f", note = {json.dumps(notes[key], ensure_ascii=False)}" if key in notes else ""

    # a JSON string is a valid TOML basic string, whatever quotes or backslashes it holds
    lines = [f"name = {json.dumps(robot.name, ensure_ascii=False)}"]
    if robot.description:
        lines.append(f"description = {json.dumps(robot.description, ensure_ascii=False)}")

    def prov(key, default="user"):
        return robot.provenance.get(key, default)

    lines += ["", "[geometry]"]
    for key in _GEOMETRY_KEYS:
        lines.append(f'{key} = {{ value = {exact(getattr(robot, key))}, '
                     f'provenance = "{prov("geometry." + key)}" }}')
    lines += ["", "[gravity]", f"value = [{', '.join(map(exact, robot.gravity))}]",
              f'provenance = "{prov("gravity")}"']
    for link in robot.links:
        lp = link.provenance
        lines += ["", f"[links.{link.name}]",
                  f'mass = {{ value = {exact(link.mass)}, provenance = "{lp.get("mass", "user")}"'
                  f'{n(f"links.{link.name}.mass")} }}',
                  f"com = {{ value = [{', '.join(map(exact, link.com))}], "
                  f'provenance = "{lp.get("com", "user")}"{n(f"links.{link.name}.com")} }}',
                  "", f"[links.{link.name}.inertia]"]
        idx = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
        for key in _INERTIA_KEYS:
            lines.append(f"{key} = {{ value = {exact(link.inertia[idx[key]])}, "
                         f'provenance = "{lp.get("inertia." + key, "user")}"'
                         f'{n(f"links.{link.name}.inertia.{key}")} }}')
    lines += ["", "[friction]",
              f"viscous = {{ value = [{', '.join(map(exact, robot.viscous))}], "
              f'provenance = "{prov("friction.viscous", "assumed")}"{n("friction.viscous")} }}',
              f"coulomb = {{ value = [{', '.join(map(exact, robot.coulomb))}], "
              f'provenance = "{prov("friction.coulomb", "assumed")}"{n("friction.coulomb")} }}',
              f"coulomb_velocity = {{ value = {exact(robot.coulomb_velocity)}, "
              f'provenance = "{prov("friction.coulomb_velocity", "assumed")}" }}',
              "", "[payload]",
              f'mass = {{ value = {exact(robot.payload)}, provenance = "{prov("payload.mass", "assumed")}" }}',
              ""]
    return "\n".join(lines)


# ----------------------------------------------------------------- CAD conversion

def centroidal_inertia_from_cad(mass: float, inertia_at_point, point, com,
                                rotation=np.eye(3), origin=np.zeros(3),
                                products="tensor"):
    """Convert a CAD mass-properties report to the link's centroidal, link-frame tensor.

    The report gives a tensor taken at ``point`` with axes of its own coordinate system
    (the report frame ``C``). Parallel-axis theorem: ``I_G = I_P - m (|d|² E - d dᵀ)``
    with ``d = com - point`` (all in ``C``); then a rotation to the link frame:
    ``I_L = R I_G Rᵀ``.

    Parameters
    ----------
    mass : float
        Link mass [kg].
    inertia_at_point : array_like, shape (3, 3)
        Tensor about ``point``, in the axes of ``C`` [kg·m²].
    point : array_like, shape (3,)
        Point the tensor is taken at, in ``C`` [m].
    com : array_like, shape (3,)
        Centre of mass, in ``C`` [m].
    rotation : array_like, shape (3, 3)
        Rotation from ``C`` axes to link-frame axes (``v_L = R v_C``).
    origin : array_like, shape (3,)
        Origin of ``C`` in the link frame [m].
    products : {"tensor", "integral"}
        ``"tensor"``: off-diagonal entries are tensor entries (``-∫xy dm``), as docs/model.md
        reads Table II; ``"integral"``: they are products of inertia ``∫xy dm``, as some
        CAD tools print them, and are negated.

    Returns
    -------
    com_link : ndarray, shape (3,)
        Centre of mass in the link frame [m].
    inertia_link : ndarray, shape (3, 3)
        Centroidal tensor in the link frame [kg·m²].
    """
    tensor = np.array(inertia_at_point, dtype=float)
    if tensor.shape != (3, 3):
        raise ParameterError(f"inertia_at_point: expected a 3x3 tensor, got shape {tensor.shape}")
    if products == "integral":
        tensor = np.diag(np.diag(tensor)) - (tensor - np.diag(np.diag(tensor)))
    elif products != "tensor":
        raise ParameterError(f"products: expected 'tensor' or 'integral', got {products!r}")
    rot = np.asarray(rotation, dtype=float)
    if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) \
            or np.linalg.det(rot) < 0:
        raise ParameterError("rotation: expected a proper 3x3 rotation matrix")
    if not (math.isfinite(mass) and mass > 0):
        raise ParameterError(f"mass: expected a finite number > 0 kg, got {mass}")
    d = np.asarray(com, dtype=float) - np.asarray(point, dtype=float)
    centroidal = tensor - mass * (d @ d * np.eye(3) - np.outer(d, d))
    inertia_link = rot @ centroidal @ rot.T
    com_link = rot @ np.asarray(com, dtype=float) + np.asarray(origin, dtype=float)
    return com_link, 0.5 * (inertia_link + inertia_link.T)
