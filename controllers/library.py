"""The shipped joint controllers and the plant as a python-control system.

Every controller is a python-control I/O system (``ct.nlsys`` or ``ct.ss``) whose inputs
are named from :data:`SIGNALS` and whose outputs are ``tau[1]`` .. ``tau[5]`` [N·m]:

* ``q_ref[i]``, ``qd_ref[i]`` - reference angle [rad] and velocity [rad/s],
* ``q[i]``, ``qd[i]``          - measured angle [rad] and velocity [rad/s],
* ``qdd_ref[i]`` (optional)    - reference acceleration [rad/s²] (feed-forward),
* ``G[i]`` (optional)          - the plant FMU's gravity torque output [N·m]; the scenario
  runner connects it only when the controller's parameter set equals the plant's.

A factory is called as ``factory(model=robot, **params)`` with gains as lists of 5
numbers (and ``dt=step`` [s] if it has a ``dt`` parameter) and returns such a system; a
scenario names a shipped factory (:data:`FACTORIES`) or ``module:function``
(:mod:`rvm1.controllers.lookup`).
"""

from __future__ import annotations

import control as ct
import numpy as np

from rvm1 import dynamics
from rvm1.native import model_terms
from rvm1.number_text import quoted
from rvm1.parameters import Robot

from .errors import ControllerError
from .plant import PLANT_SYSTEM_OUTPUTS, plant_system
from .signals import (N, REQUIRED_INPUTS, SIGNALS, TAU, Layout, controller_inputs,
                      signal_names)

__all__ = [
    "ControllerError",
    "N",
    "SIGNALS",
    "REQUIRED_INPUTS",
    "TAU",
    "PAPER_KP",
    "PAPER_KD",
    "FACTORIES",
    "PLANT_SYSTEM_OUTPUTS",
    "plant_system",
    "pd_gravity",
    "pid_gravity",
    "computed_torque",
    "lqr",
]

#: Paper gains (eq. 44-46, docs/model.md erratum 7).
PAPER_KP = (18.0, 56.0, 20.0, 40.0, 6.0)    # N·m/rad
PAPER_KD = (2.0, 8.0, 5.0, 2.0, 1.0)        # N·m·s/rad

_GRAVITY_MODES = ("model", "input", "none")


def _vector(value, name, unit, n=N, positive=False):
    """``value`` as a float array of ``n`` finite numbers (a scalar is repeated)."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ControllerError(f"parameter {name}: expected {n} numbers [{unit}], "
                              f"got {quoted(value)}") from None
    if arr.size == 1:
        arr = np.full(n, arr[0])
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise ControllerError(f"parameter {name}: expected {n} finite numbers [{unit}], "
                              f"got {quoted(value)}")
    if positive and np.any(arr < 0):
        raise ControllerError(f"parameter {name}: expected numbers >= 0 [{unit}], got {quoted(value)}")
    return arr


def _model(model):
    if not isinstance(model, Robot):
        raise ControllerError(f"model: expected an rvm1 Robot (parameter set), got "
                              f"{type(model).__name__}")
    return model


def _with_twin(system, kind: str, model: Robot, gravity: str):
    """Mark ``system`` as having a native twin in ``fmu_src/c/control.c``.

    The runner's native closed loop (:mod:`rvm1.scenarios.native_loop`) reads
    ``system.native_twin`` (kind, the model set, the gravity source) and the gains from
    ``system.params``; a system without the mark keeps the Python loop.
    """
    system.native_twin = {"kind": kind, "model": model, "gravity": gravity}
    return system


def _inputs(gravity, extra=()) -> Layout:
    """The controller's input layout: the common groups, ``extra``, ``G`` if read."""
    if gravity not in _GRAVITY_MODES:
        raise ControllerError(f"parameter gravity: expected one of {_GRAVITY_MODES}, "
                              f"got {gravity!r}")
    return controller_inputs(REQUIRED_INPUTS + tuple(extra)
                             + (("G",) if gravity == "input" else ()))


def _gravity_term(model, gravity, inputs: Layout):
    """A function ``u -> G`` for the chosen gravity source (``model``: the native model
    terms, :func:`rvm1.native.model_terms`, so another set's G costs about what the plant's
    G output does)."""
    if gravity == "model":
        # the kernel returns its own buffer: fine here, every law adds it into a new array
        q, gravity_of = inputs.find("q"), model_terms(model).gravity_kernel()
        return lambda u: gravity_of(u[q])
    if gravity == "input":
        g = inputs.find("G")
        return lambda u: u[g]
    zero = np.zeros(N)
    return lambda u: zero


def _error_slices(inputs: Layout):
    """Slices of (q_ref, qd_ref) and (q, qd) in ``inputs``: one subtraction gives (e, edot).

    The shipped laws run every communication step, and each numpy operation on a
    5-vector costs about a third of a microsecond, so they use as few as give the same
    floating-point result.
    """
    return inputs.find("q_ref", "qd_ref"), inputs.find("q", "qd")


def _pd_gains(Kp, Kd, units):
    """``Kp``, ``Kd`` (the ``params`` entries) as views of one array, and a function
    ``p -> (Kp, Kd)`` stacked, shape (10,): the law's gains on ``(e, edot)``, one product.

    The law's ``p`` is ``params`` itself unless a caller overrides entries (python-control
    merges them into a new dict): then the stacked gains are built from ``p``. The views
    keep the stacked array current when a gain is changed in place.
    """
    both = np.concatenate([_vector(Kp, "Kp", units[0]), _vector(Kd, "Kd", units[1])])
    kp, kd = both[:N], both[N:]

    def gains(p):
        if p["Kp"] is kp and p["Kd"] is kd:
            return both
        return np.concatenate([np.broadcast_to(p["Kp"], (N,)), np.broadcast_to(p["Kd"], (N,))])
    return kp, kd, gains


# --------------------------------------------------------------------------- controllers

def pd_gravity(model: Robot, Kp=PAPER_KP, Kd=PAPER_KD, gravity: str = "model",
               name: str = "pd_gravity") -> ct.NonlinearIOSystem:
    """PD control with gravity compensation (paper eq. 44-46).

    ``tau = Kp e + Kd edot + G(q)`` with ``e = q_ref - q``, ``edot = qd_ref - qd``.

    Parameters
    ----------
    model : Robot
        Parameter set whose G(q) is compensated.
    Kp : 5 numbers [N·m/rad]; Kd : 5 numbers [N·m·s/rad]
        Diagonal gains; the paper's by default (docs/scenario.md).
    gravity : {"model", "input", "none"}
        ``G`` from ``rvm1.dynamics.gravity(model, q)``, from inputs ``G[i]`` (the plant
        FMU's output, valid when the plant's set is ``model``) or not compensated.
    """
    model = _model(model)
    kp, kd, gains = _pd_gains(Kp, Kd, ("N·m/rad", "N·m·s/rad"))
    params = {"Kp": kp, "Kd": kd}
    inputs = _inputs(gravity)
    g = _gravity_term(model, gravity, inputs)
    refs, meas = _error_slices(inputs)

    def out(t, x, u, p):
        w = gains(p) * (u[refs] - u[meas])      # (Kp e, Kd edot)
        return w[:N] + w[N:] + g(u)

    return _with_twin(ct.nlsys(None, out, inputs=list(inputs.names), outputs=TAU, params=params,
                               name=name), "pd_gravity", model, gravity)


def pid_gravity(model: Robot, Kp=PAPER_KP, Ki=PAPER_KP, Kd=PAPER_KD,
                integral_limit=2.0, gravity: str = "model",
                name: str = "pid_gravity") -> ct.NonlinearIOSystem:
    """PID control with gravity compensation and anti-windup.

    ``tau = Kp e + sat(Ki z) + Kd edot + G(q)``, ``dz/dt = e`` (states ``z[i]`` [rad·s]).
    Anti-windup: the integral torque ``Ki z`` is clamped to ``±integral_limit`` and ``z``
    stops integrating while clamped and the error would push it further out.

    Parameters
    ----------
    Kp, Kd : as :func:`pd_gravity`
    Ki : 5 numbers [N·m/(rad·s)]
        Integral gains (default ``Kp`` numerically: integral time 1 s; joint j needs
        ``Kd_j Kp_j > M_jj Ki_j``).
    integral_limit : number or 5 numbers [N·m]
        Largest torque the integral term may contribute.
    gravity : see :func:`pd_gravity`
    """
    model = _model(model)
    kp, kd, gains = _pd_gains(Kp, Kd, ("N·m/rad", "N·m·s/rad"))
    params = {"Kp": kp, "Ki": _vector(Ki, "Ki", "N·m/(rad·s)"), "Kd": kd,
              "limit": _vector(integral_limit, "integral_limit", "N·m", positive=True)}
    inputs = _inputs(gravity)
    g = _gravity_term(model, gravity, inputs)
    q_ref, q = inputs.find("q_ref"), inputs.find("q")
    refs, meas = _error_slices(inputs)

    zero = np.zeros(N)      # compared with an array: numpy is slower with a scalar 0

    def upd(t, x, u, p):
        e = u[q_ref] - u[q]
        ki = p["Ki"]
        clamped = abs(ki * x) >= p["limit"]
        if np.count_nonzero(clamped):       # the rest only for a clamped joint (RK4: 4 calls a step)
            e[clamped & (e * x * ki > zero)] = 0.0
        return e

    def out(t, x, u, p):
        # np.clip's result for limit >= 0, at half its cost (it is called every step)
        integral = np.minimum(np.maximum(p["Ki"] * x, -p["limit"]), p["limit"])
        w = gains(p) * (u[refs] - u[meas])      # (Kp e, Kd edot)
        return w[:N] + integral + w[N:] + g(u)

    return _with_twin(ct.nlsys(upd, out, inputs=list(inputs.names), outputs=TAU,
                               states=signal_names("z"), params=params, name=name),
                      "pid_gravity", model, gravity)


def computed_torque(model: Robot, Kp=(400.0,) * N, Kd=(40.0,) * N,
                    name: str = "computed_torque") -> ct.NonlinearIOSystem:
    """Computed-torque (inverse-dynamics) control with a PD outer loop.

    ``tau = M(q) v + C(q, qd) qd + G(q) + friction(qd)``, ``v = qdd_ref + Kp e + Kd edot``
    (the model's inverse dynamics, native: :func:`rvm1.native.model_terms`). With the
    exact model the error obeys ``e'' + Kd e' + Kp e = 0`` per joint.

    Parameters
    ----------
    model : Robot
        The controller's model of the arm.
    Kp : 5 numbers [1/s²]; Kd : 5 numbers [1/s]
        Outer-loop gains (default: natural frequency 20 rad/s, critically damped).
    """
    model = _model(model)
    kp, kd, gains = _pd_gains(Kp, Kd, ("1/s²", "1/s"))
    params = {"Kp": kp, "Kd": kd}
    inputs = _inputs("none", extra=("qdd_ref",))
    qdd_ref = inputs.find("qdd_ref")
    refs, state = _error_slices(inputs)         # state: (q, qd)
    inverse = model_terms(model).inverse_dynamics_kernel()

    def out(t, x, u, p):
        w = gains(p) * (u[refs] - u[state])     # (Kp e, Kd edot)
        # a copy: the kernel's buffer is overwritten by the next call
        return inverse(u[state], u[qdd_ref] + w[:N] + w[N:]).copy()

    return _with_twin(ct.nlsys(None, out, inputs=list(inputs.names), outputs=TAU, params=params,
                               name=name), "computed_torque", model, "none")


def lqr(model: Robot, q_op=(0.0,) * N, q_weight=(1e3,) * N, qd_weight=(1e-3,) * N,
        r_weight=(1e-2,) * N, gravity: str = "model", name: str = "lqr") -> ct.NonlinearIOSystem:
    """State-feedback LQR about an operating point, with gravity compensation.

    Design: the plant (:func:`plant_system` of ``model``) is linearised with
    ``ct.linearize`` at ``x = (q_op, 0)``, ``tau = G(q_op)``, and ``ct.lqr`` gives ``K``
    (5 x 10) for ``Q = diag(q_weight, qd_weight)``, ``R = diag(r_weight)``. Law:
    ``tau = G(q) + K (x_ref - x)``; ``G(q)`` replaces the constant operating-point torque
    ``G(q_op)`` so that the arm holds any reference, not only ``q_op``.

    Parameters
    ----------
    q_op : 5 numbers [rad]
        Operating point of the linearisation.
    q_weight : 5 numbers [1/rad²]; qd_weight : 5 numbers [s²/rad²]; r_weight : 5 numbers [1/(N·m)²]
        Diagonals of Q and R.
    gravity : see :func:`pd_gravity`
    """
    model = _model(model)
    q_op = _vector(q_op, "q_op", "rad")
    Q = np.diag(np.concatenate([_vector(q_weight, "q_weight", "1/rad²", positive=True),
                                _vector(qd_weight, "qd_weight", "s²/rad²", positive=True)]))
    R = np.diag(_vector(r_weight, "r_weight", "1/(N·m)²", positive=True))
    if np.any(np.diag(R) <= 0):
        raise ControllerError("parameter r_weight: expected numbers > 0 [1/(N·m)²]")
    linear = ct.linearize(plant_system(model, outputs=("q", "qd")),
                          np.concatenate([q_op, np.zeros(N)]),
                          dynamics.gravity(model, q_op))
    try:
        K, _, _ = ct.lqr(linear.A, linear.B, Q, R)
    except Exception as exc:  # noqa: BLE001 - slycot/scipy raise assorted types
        raise ControllerError(f"lqr design failed for Q = diag({quoted(np.diag(Q))}), R = diag({quoted(np.diag(R))}): {exc}") from None
    params = {"K": np.asarray(K)}
    inputs = _inputs(gravity)
    g = _gravity_term(model, gravity, inputs)
    q_ref, qd_ref, q, qd = (inputs.find(k) for k in REQUIRED_INPUTS)

    def out(t, x, u, p):
        K_ = p["K"]
        return K_[:, :N] @ (u[q_ref] - u[q]) + K_[:, N:] @ (u[qd_ref] - u[qd]) + g(u)

    return _with_twin(ct.nlsys(None, out, inputs=list(inputs.names), outputs=TAU, params=params,
                               name=name), "lqr", model, gravity)


#: Shipped factories by scenario name.
FACTORIES = {"pd_gravity": pd_gravity, "pid_gravity": pid_gravity,
             "computed_torque": computed_torque, "lqr": lqr}
