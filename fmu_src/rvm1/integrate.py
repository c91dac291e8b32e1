"""Fixed-step RK4 integration of the plant with the torque held over each step.

This is the integrator of both plant FMUs (the native one implements the same scheme in
C) and of model-only reference runs, so an FMU run and a direct run agree to rounding.
"""

from __future__ import annotations

import math

import numpy as np

from .dynamics import forward_dynamics
from .number_text import exact
from .parameters import Robot

__all__ = ["MAX_SUBSTEPS", "substeps", "rk4_step", "advance"]

#: Longest step, in RK4 substeps, that is integrated; longer ones are refused rather than
#: left to run for hours (the native FMU's ``RVM1_MAX_SUBSTEPS`` is the same limit).
MAX_SUBSTEPS = 1_000_000


def substeps(h: float, h_max: float) -> int:
    """Number of equal RK4 substeps for a step ``h`` no longer than ``h_max`` each.

    A relative slack of 1e-9 keeps ``h == h_max`` (up to rounding) at one substep.

    Raises
    ------
    ValueError
        If ``h`` or ``h_max`` is not a finite number > 0, or the step needs more than
        :data:`MAX_SUBSTEPS` substeps.
    """
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"step size must be a finite number > 0 s, got {h}")
    if not (h_max > 0 and math.isfinite(h_max)):
        raise ValueError(f"h_max must be a finite number > 0 s, got {h_max}")
    n = h / h_max * (1 - 1e-9)
    if not n <= MAX_SUBSTEPS:
        raise ValueError(f"step size {exact(h)} s needs {n:.3g} RK4 substeps of h_max = {exact(h_max)} s "
                         f"(limit {MAX_SUBSTEPS}); use shorter steps or a larger h_max")
    return max(1, math.ceil(n))


def rk4_step(robot: Robot, q, qd, tau, h: float):
    """One classical RK4 step of length ``h`` [s] with torque ``tau`` [N·m] held.

    Returns ``(q, qd)`` at ``t + h``, each shape (5,).
    """
    def f(qv, qdv):
        return qdv, forward_dynamics(robot, qv, qdv, tau)

    k1q, k1v = f(q, qd)
    k2q, k2v = f(q + 0.5 * h * k1q, qd + 0.5 * h * k1v)
    k3q, k3v = f(q + 0.5 * h * k2q, qd + 0.5 * h * k2v)
    k4q, k4v = f(q + h * k3q, qd + h * k3v)
    q_new = q + (h / 6.0) * (k1q + 2 * k2q + 2 * k3q + k4q)
    qd_new = qd + (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q_new, qd_new


def advance(robot: Robot, q, qd, tau, h: float, h_max: float):
    """Advance the state over one communication step ``h`` in RK4 substeps <= ``h_max``."""
    n = substeps(h, h_max)
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    tau = np.asarray(tau, dtype=float)
    dt = h / n
    for _ in range(n):
        q, qd = rk4_step(robot, q, qd, tau, dt)
    return q, qd
