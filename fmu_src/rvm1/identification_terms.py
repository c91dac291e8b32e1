"""Optional model terms of a geared arm beside the link parameters: rotor inertia, offsets.

==========================  =========  ==================================================
term (``rvm1 identify``)    unit       torque it adds at joint j
==========================  =========  ==================================================
rotor inertia ``Ia_j``      kg·m²      ``Ia_j qdd_j``: the motor rotor's inertia times the
(``--rotor-inertia J..``)              gear ratio squared, seen at the joint
torque offset ``tau0_j``    N·m        ``tau0_j``: a torque sensor's or current offset, a
(``--torque-offset J..``)              constant cable or spring torque
==========================  =========  ==================================================

The rotor term leaves out the rotor's gyroscopic coupling with the links (of order one
over the gear ratio), as the field usually does; it is Pinocchio's ``armature``, which
``tests/test_identification_terms.py`` uses as an oracle. Each term adds a column to the
base regressor; a term whose column lies in the span of the others cannot be told apart
from them and is refused with the base parameters it is part of: on this arm the waist's and
the shoulder's rotor inertias act exactly like ``ZZ1`` and ``ZZ2`` (each only multiplies
its own joint's acceleration in its own joint's torque), so they are identified inside
``b1`` and ``b8``; the elbow's and the wrist's are separable.

rvm1's parameter format and plant models carry neither term, so the values identified are
written to the report and to the parameter file's identification record, not into the set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base_parameters import BaseParameters
from .identification_data import DataError
from .parameters import N_JOINTS, Robot
from .regressor import regressor

__all__ = ["Terms", "check_identifiable"]

N = N_JOINTS
#: A term's column is refused when less than this share of it lies outside the others' span.
_INDEPENDENT = 1e-8


@dataclass(frozen=True)
class Terms:
    """The optional terms to identify: joint numbers 1..5 of each kind (empty: none)."""

    rotor: tuple = ()
    offset: tuple = ()

    def __post_init__(self):
        for kind in ("rotor", "offset"):
            joints = tuple(getattr(self, kind))
            if any(j not in range(1, N + 1) for j in joints) or len(set(joints)) != len(joints):
                raise ValueError(f"{kind}: expected distinct joint numbers 1 to {N}, got {joints}")
            object.__setattr__(self, kind, tuple(sorted(joints)))

    def __len__(self) -> int:
        return len(self.rotor) + len(self.offset)

    @property
    def names(self) -> tuple:
        """``Ia2``, ``tau0_1`` ... in column order."""
        return tuple(f"Ia{j}" for j in self.rotor) + tuple(f"tau0_{j}" for j in self.offset)

    @property
    def units(self) -> tuple:
        return ("kg·m²",) * len(self.rotor) + ("N·m",) * len(self.offset)

    @property
    def descriptions(self) -> tuple:
        return (tuple(f"rotor inertia at joint {j}" for j in self.rotor)
                + tuple(f"torque offset of joint {j}" for j in self.offset))

    def columns(self, qdd) -> np.ndarray:
        """Regressor columns of the terms, shape (K, 5, len(self)), for accelerations (K, 5)."""
        qdd = np.asarray(qdd, dtype=float)
        E = np.zeros((len(qdd), N, len(self)))
        for c, j in enumerate(self.rotor):
            E[:, j - 1, c] = qdd[:, j - 1]
        for c, j in enumerate(self.offset, start=len(self.rotor)):
            E[:, j - 1, c] = 1.0
        return E


def check_identifiable(terms: Terms, robot: Robot, base: BaseParameters, n_states: int = 200,
                       seed: int = 2) -> None:
    """Refuse terms the torques cannot tell apart from the base parameters or each other.

    Over random states (as :func:`rvm1.base_parameters.base_parameters`), each term's
    column, normalised, must keep :data:`_INDEPENDENT` of its norm outside the span of the
    base columns and the other terms' columns. Raises :class:`DataError` naming the term
    and the base parameters its column is made of.
    """
    if not len(terms):
        return
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n_states, N))
    qd = rng.uniform(-3, 3, (n_states, N))
    qdd = rng.uniform(-5, 5, (n_states, N))
    W = base.reduce(regressor(robot, q, qd, qdd, coulomb_velocity=0.05)).reshape(-1, base.n_base)
    E = terms.columns(qdd).reshape(-1, len(terms))
    for c, name in enumerate(terms.names):
        others = np.hstack([W, np.delete(E, c, axis=1)])
        e = E[:, c] / np.linalg.norm(E[:, c])
        coef = np.linalg.lstsq(others, e, rcond=None)[0]
        if np.linalg.norm(e - others @ coef) > _INDEPENDENT:
            continue
        coef_b = coef[:base.n_base] * np.linalg.norm(E[:, c])
        parts = [f"b{k + 1} = {base.names[k]}" for k in np.flatnonzero(
            np.abs(coef_b) > 1e-6 * np.abs(coef_b).max())] if np.any(coef_b) else []
        parts += [terms.names[k if k < c else k + 1] for k in np.flatnonzero(
            np.abs(coef[base.n_base:]) > 1e-6)]
        raise DataError(
            f"{terms.descriptions[c]} ({name}) is not identifiable: its torque is that of "
            f"{', '.join(parts)} (no motion tells them apart); it is identified as part of "
            f"{'them' if len(parts) > 1 else 'it'}. Leave joint {name.split('_')[-1][-1]} "
            f"out of --{'rotor-inertia' if name.startswith('Ia') else 'torque-offset'}")
