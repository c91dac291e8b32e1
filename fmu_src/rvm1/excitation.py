"""Excitation trajectories for identification: finite Fourier series, optimised.

Joint j follows (Swevers et al. 1997), base angular frequency ``w = 2 pi f``:

    qd_j(t)  = sum_l  a_jl cos(l w t) + b_jl sin(l w t)                  l = 1..H
    q_j(t)   = offset_j + sum_l (a_jl sin(l w t) - b_jl cos(l w t)) / (l w)

periodic with period 1/f, so a record of whole periods has no leakage and the data
can be averaged over periods. The first harmonic's coefficients are fixed by the others
so that the arm starts (and, being periodic, ends) at rest: ``qd(0) = sum_l a_jl = 0``,
``qdd(0) = w sum_l l b_jl = 0``.

:func:`optimise` chooses the coefficients (``scipy.optimize.minimize``, SLSQP) to minimise
the logarithm of the condition number of the column-normalised stacked base regressor
over one period, subject to the user's joint limits on position, velocity and
acceleration on the same grid (the trajectory is linear in the coefficients, so the
limits are linear constraints); the result is checked on a 10x finer grid and scaled
about the offsets if the grid missed a peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base_parameters import base_parameters
from .parameters import N_JOINTS, Robot
from .regressor import regressor

__all__ = ["FourierTrajectory", "Limits", "optimise", "condition_number"]

N = N_JOINTS


@dataclass(frozen=True)
class FourierTrajectory:
    """A finite Fourier series per joint (module doc).

    Attributes
    ----------
    frequency : float
        Base frequency f [Hz].
    offset : ndarray, shape (5,)
        [rad].
    a, b : ndarray, shape (5, H)
        Velocity coefficients [rad/s].
    """

    frequency: float
    offset: np.ndarray
    a: np.ndarray
    b: np.ndarray

    @property
    def period(self) -> float:
        """1 / f [s]."""
        return 1.0 / self.frequency

    def evaluate(self, t):
        """q [rad], qd [rad/s], qdd [rad/s²] at times t (K,), each shape (K, 5)."""
        t = np.asarray(t, dtype=float)
        w = 2 * np.pi * self.frequency
        lw = w * np.arange(1, self.a.shape[1] + 1)
        s, c = np.sin(np.outer(t, lw)), np.cos(np.outer(t, lw))      # (K, H)
        q = self.offset + (s / lw) @ self.a.T - (c / lw) @ self.b.T
        qd = c @ self.a.T + s @ self.b.T
        qdd = (-s * lw) @ self.a.T + (c * lw) @ self.b.T
        return q, qd, qdd

    def to_table(self) -> dict:
        """The scenario-file table (``[fourier]``): SI values, lists of numbers."""
        return {"frequency": float(self.frequency), "offset": self.offset.tolist(),
                "a": self.a.tolist(), "b": self.b.tolist()}

    @classmethod
    def from_table(cls, table, where: str = "fourier") -> "FourierTrajectory":
        """Read :meth:`to_table`'s layout; ValueError names the key and what was expected."""
        if not isinstance(table, dict):
            raise ValueError(f"{where}: expected a table with frequency [Hz], offset (5) [rad], "
                             f"a and b (5 lists of H numbers) [rad/s], got {table!r}")
        unknown = sorted(set(table) - {"frequency", "offset", "a", "b"})
        missing = [k for k in ("frequency", "offset", "a", "b") if k not in table]
        if unknown or missing:
            raise ValueError(f"{where}: " + "; ".join(
                ([f"unknown key(s) {', '.join(unknown)}"] if unknown else [])
                + ([f"missing key(s) {', '.join(missing)}"] if missing else []))
                + " (expected frequency, offset, a, b)")
        f = table["frequency"]
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not np.isfinite(f) or f <= 0:
            raise ValueError(f"{where}.frequency: expected a number > 0 [Hz], got {f!r}")
        arrays = {}
        for key, shape in (("offset", (N,)), ("a", None), ("b", None)):
            try:
                arr = np.array(table[key], dtype=float)
            except (TypeError, ValueError):
                arr = None
            ok = arr is not None and np.all(np.isfinite(arr)) and (
                arr.shape == shape if shape else (arr.ndim == 2 and arr.shape[0] == N
                                                  and arr.shape[1] >= 1))
            if not ok:
                want = "5 numbers [rad]" if shape else "5 lists of H >= 1 numbers [rad/s]"
                raise ValueError(f"{where}.{key}: expected {want}, got {table[key]!r}")
            arrays[key] = arr
        if arrays["a"].shape != arrays["b"].shape:
            raise ValueError(f"{where}: a and b must have the same shape, got "
                             f"{arrays['a'].shape} and {arrays['b'].shape}")
        return cls(float(f), arrays["offset"], arrays["a"], arrays["b"])


@dataclass(frozen=True)
class Limits:
    """Joint limits of an excitation: centre and half range [rad], |qd| and |qdd| bounds.

    All arrays shape (5,): ``centre`` [rad], ``half_range`` [rad], ``qd_max`` [rad/s],
    ``qdd_max`` [rad/s²].
    """

    centre: np.ndarray
    half_range: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray

    def violation(self, q, qd, qdd) -> float:
        """Largest excess over the limits, as a fraction of each limit (<= 0: inside)."""
        return float(max(np.max(np.abs(q - self.centre) / self.half_range),
                         np.max(np.abs(qd) / self.qd_max),
                         np.max(np.abs(qdd) / self.qdd_max)) - 1.0)


def _basis(frequency, harmonics, t):
    """Maps of the free coefficients (harmonics 2..H of a and b per joint) to q - offset,
    qd, qdd at t: three arrays (K, 2(H-1)); the first harmonic takes the rest-at-0 terms."""
    w = 2 * np.pi * frequency
    lw = w * np.arange(1, harmonics + 1)
    s, c = np.sin(np.outer(t, lw)), np.cos(np.outer(t, lw))
    # a_1 = -sum_{l>=2} a_l ; b_1 = -sum_{l>=2} l b_l
    l = np.arange(2, harmonics + 1)
    Qa = s[:, 1:] / lw[1:] - np.outer(s[:, 0] / lw[0], np.ones(harmonics - 1))
    Qb = -c[:, 1:] / lw[1:] + np.outer(c[:, 0] / lw[0], l)
    Va = c[:, 1:] - c[:, [0]]
    Vb = s[:, 1:] - np.outer(s[:, 0], l)
    Aa = -s[:, 1:] * lw[1:] + np.outer(s[:, 0] * lw[0], np.ones(harmonics - 1))
    Ab = c[:, 1:] * lw[1:] - np.outer(c[:, 0] * lw[0], l)
    return np.hstack([Qa, Qb]), np.hstack([Va, Vb]), np.hstack([Aa, Ab])


def _trajectory(x, frequency, harmonics, offset):
    """FourierTrajectory of the free coefficients x (5, 2(H-1))."""
    x = np.asarray(x).reshape(N, 2 * (harmonics - 1))
    a_free, b_free = x[:, :harmonics - 1], x[:, harmonics - 1:]
    l = np.arange(2, harmonics + 1)
    a = np.column_stack([-a_free.sum(axis=1), a_free])
    b = np.column_stack([-(b_free * l).sum(axis=1), b_free])
    return FourierTrajectory(frequency, np.asarray(offset, dtype=float), a, b)


def condition_number(robot: Robot, traj: FourierTrajectory, samples: int = 200,
                     base=None) -> float:
    """Condition number of the column-normalised base regressor over one period."""
    base = base or base_parameters(robot)
    t = np.linspace(0, traj.period, samples, endpoint=False)
    W = base.reduce(regressor(robot, *traj.evaluate(t))).reshape(-1, base.n_base)
    norms = np.linalg.norm(W, axis=0)
    if np.any(norms == 0):
        return np.inf
    Wn = W / norms
    ev = np.linalg.eigvalsh(Wn.T @ Wn)          # squared singular values; cheaper than an SVD
    return float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else np.inf


def optimise(robot: Robot, limits: Limits, frequency: float = 0.1, harmonics: int = 5,
             samples: int = 120, seed: int = 0, maxiter: int = 150):
    """An excitation trajectory within ``limits`` with a small regressor condition number.

    Parameters
    ----------
    robot : Robot
        Geometry, gravity and Coulomb velocity scale (the regressor).
    limits : Limits
    frequency : float
        Base frequency [Hz]; the period is 1 / frequency.
    harmonics : int
        H >= 2 harmonics per joint.
    samples : int
        Grid points per period for the objective and the constraints.
    seed : int
        Seed of the random feasible start.

    Returns
    -------
    traj : FourierTrajectory
    cond : float
        Condition number of the result (:func:`condition_number`).
    """
    if harmonics < 2:
        raise ValueError(f"harmonics: expected >= 2, got {harmonics}")
    base = base_parameters(robot)
    t = np.linspace(0, 1 / frequency, samples, endpoint=False)
    Bq, Bv, Ba = _basis(frequency, harmonics, t)
    nfree = 2 * (harmonics - 1)
    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=(N, nfree))

    def peaks(x):
        x = x.reshape(N, nfree)
        return np.max(np.abs(np.hstack([(Bq @ x.T) / limits.half_range, (Bv @ x.T) / limits.qd_max,
                                        (Ba @ x.T) / limits.qdd_max])))

    x0 = (0.7 * x0 / peaks(x0)).ravel()

    def objective(x):
        traj = _trajectory(x, frequency, harmonics, limits.centre)
        return np.log(condition_number(robot, traj, samples, base))

    def constraint(x):      # >= 0: each sample inside each limit, both signs
        x = x.reshape(N, nfree)
        g = np.hstack([(Bq @ x.T) / limits.half_range, (Bv @ x.T) / limits.qd_max,
                       (Ba @ x.T) / limits.qdd_max]).ravel()
        return np.concatenate([1 - g, 1 + g])

    # the constraint is linear in x: its Jacobian once
    eye = np.eye(N * nfree)
    jac = np.array([constraint(e) - constraint(np.zeros(N * nfree)) for e in eye]).T
    from scipy.optimize import minimize   # here: a scenario reading a trajectory needs no scipy
    sol = minimize(objective, x0, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": constraint, "jac": lambda x: jac}],
                   options={"maxiter": maxiter, "ftol": 1e-6})
    x = sol.x if np.isfinite(sol.fun) else x0
    traj = _trajectory(x, frequency, harmonics, limits.centre)
    fine = np.linspace(0, traj.period, 10 * samples, endpoint=False)
    excess = limits.violation(*traj.evaluate(fine))
    if excess > 0:      # a peak between grid points: shrink about the offsets
        x = x / (1 + excess) * (1 - 1e-3)
        traj = _trajectory(x, frequency, harmonics, limits.centre)
    return traj, condition_number(robot, traj, samples, base)
