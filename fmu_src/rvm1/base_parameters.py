"""Base parameters: the combinations of the 60 standard parameters that torques determine.

Many columns of the regressor :func:`rvm1.regressor.regressor` are zero (link 1 only turns
about the vertical axis, so its mass and first moments never act) or linear combinations
of others (``YY2`` acts like ``ZZ1 - XX2``; ``m3`` like ``a23 mx2`` plus ``a23² ZZ2`` ...).
Only ``pi_base = K pi`` can be identified, ``tau = Y_base pi_base`` with ``Y_base`` a
column selection of Y.

How the set is found, numerically and for this arm's geometry (gravity enters the
columns, so the set holds for the gravity direction of the robot passed in):

1. stack Y over random states (angles uniform over a turn, velocities and
   accelerations of a few rad/s) and normalise each column;
2. the rank r from a QR decomposition *with column pivoting* (robust);
3. the base columns by a QR *without* pivoting in the order of
   :data:`rvm1.regressor.PARAMETER_NAMES` (link 1 first, per link ``m mx my mz XX XY YY
   XZ YZ ZZ``, then friction): a column is kept when it adds to the span of the earlier
   ones. Proximal parameters are kept and distal ones regrouped into them, the classical
   regrouping (``ZZ1 + YY2 ...``) that reads well; the count must equal r;
4. ``K = [I, beta]`` (in the parameter order), ``beta`` the exact least-squares
   coefficients of the dropped columns on the kept ones.

:meth:`BaseParameters.formulas` writes each base parameter as a sum, with coefficients
recognised as signed products of the lengths a23, a34, S5 (or ``2·S5``, ``a23² + a34²``)
where they are.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .parameters import Robot
from .regressor import N_PARAMS, PARAMETER_NAMES, regressor

__all__ = ["BaseParameters", "base_parameters"]

_RANK_TOL = 1e-9          # relative, on normalised columns
_COEF_ZERO = 1e-10        # regrouping coefficients below this are rounding


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters of a geometry.

    Attributes
    ----------
    index : ndarray of int, shape (r,)
        Columns of Y kept (indices into :data:`rvm1.regressor.PARAMETER_NAMES`).
    K : ndarray, shape (r, 60)
        Regrouping matrix, ``pi_base = K pi``.
    names : tuple of str
        Name of each base parameter: the name of its kept standard parameter.
    unidentifiable : tuple of str
        Standard parameters that only enter through the base ones (dropped columns).
    lengths : dict
        The geometry used for readable coefficients, ``{"a23": ..., ...}`` [m].
    """

    index: np.ndarray
    K: np.ndarray
    names: tuple
    unidentifiable: tuple
    lengths: dict

    @property
    def n_base(self) -> int:
        """Number of base parameters r."""
        return len(self.index)

    def reduce(self, Y) -> np.ndarray:
        """The base regressor: the kept columns of Y, shape (..., 5, r)."""
        return np.asarray(Y)[..., self.index]

    def formulas(self, digits: int = 6) -> list:
        """One readable line per base parameter, e.g. ``b3 = XX2 - YY2 + ...``."""
        lines = []
        for k, row in enumerate(self.K):
            terms = []
            for j in np.flatnonzero(row):
                coef = row[j]
                sym = _symbol(coef, self.lengths)
                name = PARAMETER_NAMES[j]
                if sym == "1":
                    term = f"+ {name}"
                elif sym == "-1":
                    term = f"- {name}"
                elif sym is not None:
                    sign = "-" if sym.startswith("-") else "+"
                    term = f"{sign} {sym.lstrip('-')}·{name} ({abs(coef):.{digits}g})"
                else:
                    term = f"{'-' if coef < 0 else '+'} {abs(coef):.{digits}g}·{name}"
                terms.append(term)
            text = " ".join(terms)
            lines.append(f"b{k + 1} = {text[2:] if text.startswith('+ ') else text}")
        return lines


def _symbol(coef, lengths):
    """``coef`` as a signed product of up to two lengths (``"a23²"``, ``"-a23·a34"``), twice a
    length or a sum of two squares, or None."""
    candidates = {"1": 1.0}
    names = [k for k, v in lengths.items() if v > 0]
    for a in names:
        candidates[a] = lengths[a]
        candidates[f"2·{a}"] = 2 * lengths[a]
    for a, b in itertools.combinations_with_replacement(names, 2):
        candidates[f"{a}²" if a == b else f"{a}·{b}"] = lengths[a] * lengths[b]
        if a != b:
            candidates[f"({a}² + {b}²)"] = lengths[a] ** 2 + lengths[b] ** 2
    for sym, value in candidates.items():
        for sign in (1, -1):
            if abs(coef - sign * value) <= 1e-9 * abs(value):
                return sym if sign > 0 else f"-{sym}"
    return None


def base_parameters(robot: Robot, n_states: int = 200, seed: int = 1) -> BaseParameters:
    """The base parameters of ``robot``'s geometry and gravity (see the module doc).

    Parameters
    ----------
    robot : Robot
        Geometry and gravity; the inertial values do not matter.
    n_states : int
        Random states stacked (5 equations each).
    seed : int
        Seed of the random states (the set is the same for any generic states).
    """
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n_states, 5))
    qd = rng.uniform(-3, 3, (n_states, 5))
    qdd = rng.uniform(-5, 5, (n_states, 5))
    W = regressor(robot, q, qd, qdd, coulomb_velocity=0.05).reshape(-1, N_PARAMS)
    norms = np.linalg.norm(W, axis=0)
    live = norms > _RANK_TOL * norms.max()
    Wn = np.where(live, W / np.where(live, norms, 1.0), 0.0)
    R_piv = scipy.linalg.qr(Wn, mode="r", pivoting=True)[0]
    diag = np.abs(np.diag(R_piv))
    rank = int(np.sum(diag > _RANK_TOL * diag[0]))
    R = scipy.linalg.qr(Wn, mode="r")[0]
    kept = np.flatnonzero(np.abs(np.diag(R)) > _RANK_TOL)
    if len(kept) != rank:
        raise RuntimeError(f"base parameters: ordered QR keeps {len(kept)} columns but the "
                           f"pivoted QR finds rank {rank}; the random states are degenerate")
    dropped = np.setdiff1d(np.arange(N_PARAMS), kept)
    beta = np.linalg.lstsq(W[:, kept], W[:, dropped], rcond=None)[0]
    scale = np.abs(beta).max() if beta.size else 1.0
    beta[np.abs(beta) < _COEF_ZERO * max(scale, 1.0)] = 0.0
    K = np.zeros((rank, N_PARAMS))
    K[np.arange(rank), kept] = 1.0
    K[:, dropped] = beta
    return BaseParameters(index=kept, K=K, names=tuple(PARAMETER_NAMES[i] for i in kept),
                          unidentifiable=tuple(PARAMETER_NAMES[i] for i in dropped),
                          lengths={"a23": robot.a23, "a34": robot.a34, "S5": robot.S5})
