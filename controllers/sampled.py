"""A controller system run at a fixed communication step, with low per-step overhead.

The runner's input vector has a fixed layout (:data:`rvm1.controllers.signals.INPUTS`,
names :data:`LAYOUT`): the groups of :data:`~rvm1.controllers.signals.SIGNALS` in order.
:class:`Sampled` maps that vector to the controller's own input order once, and then calls

* for ``ct.ss``: precomputed matrices (continuous systems discretised with a zero-order
  hold over the step, ``ct.c2d(..., "zoh")``),
* for ``ct.nlsys``: the raw ``updfcn``/``outfcn`` (continuous states are integrated
  over the step by one classical RK4 step with the inputs held, as the plant holds the
  torque).

A discrete-time controller must have the communication step as its sampling time.
"""

from __future__ import annotations

import control as ct
import numpy as np

from .errors import ControllerError
from .signals import INPUTS, LAYOUT, SIGNALS, TAU

__all__ = ["LAYOUT", "Sampled", "velocity_gain"]


def _order(system):
    """Index of each controller input in :data:`LAYOUT` and of each tau in the outputs."""
    perm = np.array([INPUTS.index(s) for s in system.input_labels], dtype=np.intp)
    out = np.array([list(system.output_labels).index(t) for t in TAU], dtype=np.intp)
    return perm, out


def _is_discrete(system):
    return system.dt is True or (system.dt is not None and system.dt > 0)


class Sampled:
    """``system`` driven at step ``h`` [s]: ``output(t, u)`` then ``update(t, u)``.

    ``u`` is the runner's input vector (:data:`LAYOUT`, shape (30,)). ``output`` returns
    the torque ``tau[1..5]`` (shape (5,)) at ``t``; ``update`` advances the controller
    state from ``t`` to ``t + h`` with ``u`` held. ``own_output(t, uc)`` and
    ``own_update(t, uc)`` do the same on the controller's own input vector ``uc``
    (``system.input_labels`` order, ``uc = u[input_index]``), the runner's hot path.

    Raises
    ------
    ControllerError
        A discrete-time system whose sampling time is not ``h``.
    """

    def __init__(self, system, h: float, name: str = "controller"):
        self.system = system
        self.h = float(h)
        perm, out = _order(system)
        #: position of each controller input in the layout, of each tau in the outputs
        self.input_index, self.output_index = perm, out
        n_in = len(perm)
        # A prefix of the layout is a view; anything else needs a gather per step.
        self._take = (slice(0, n_in) if np.array_equal(perm, np.arange(n_in)) else perm)
        reorder = None if np.array_equal(out, np.arange(len(TAU))) else out
        discrete = _is_discrete(system)
        if discrete and system.dt is not True and abs(system.dt - h) > 1e-9 * h:
            raise ControllerError(
                f"controller {name!r} is discrete-time with sampling time {system.dt} s, but "
                f"the communication step is {h} s; they must match")
        self.discrete = discrete
        self.nstates = system.nstates
        self._x0 = np.zeros(system.nstates)
        if isinstance(system, ct.StateSpace):
            lin = system if (discrete or system.nstates == 0) else ct.c2d(system, h, "zoh")
            #: the discrete matrices (A, B, C, D) the loop evaluates
            self.matrices = tuple(np.asarray(m, dtype=float) for m in (lin.A, lin.B, lin.C, lin.D))
            self.own_output, self.own_update = _ss_functions(self, *self.matrices, reorder)
        else:
            self.own_output, self.own_update = _nl_functions(self, system, discrete, reorder)
        self.reset()

    def reset(self, x0=None):
        """Set the controller state (default zeros, shape (nstates,))."""
        self.x = self._x0.copy() if x0 is None else np.array(x0, dtype=float).reshape(self.nstates)

    def output(self, t, u):
        """The torque [N·m], shape (5,), at ``t`` for the layout vector ``u``."""
        return self.own_output(t, u[self._take])

    def update(self, t, u):
        """Advance the state over one step with the layout vector ``u`` held."""
        self.own_update(t, u[self._take])


# The evaluation functions are closures over one Sampled and its matrices or functions:
# a step costs a few small numpy operations, so attribute look-ups and a reorder test per
# call would be a visible share of it.

def _ss_functions(sampled, A, B, C, D, reorder):
    """``own_output``, ``own_update`` of a discrete state space ``x+ = A x + B u, y = C x + D u``."""
    if sampled.nstates == 0:
        Du = _product(D)

        def output(t, uc):
            return Du(uc)

        def update(t, uc):
            pass
    else:
        Ax, Bu, Cx, Du = (_product(M) for M in (A, B, C, D))

        def output(t, uc):
            return Cx(sampled.x) + Du(uc)

        def update(t, uc):
            sampled.x = Ax(sampled.x) + Bu(uc)
    return _reordered(output, reorder), update


def _product(M):
    """``v -> M @ v``: for a C- or F-ordered ``M`` by ``M.dot``, the same BLAS call (the
    same bits) at a third of the overhead on these sizes; otherwise ``@`` itself (for
    reversed strides the two round differently)."""
    return M.dot if M.flags.c_contiguous or M.flags.f_contiguous else M.__matmul__


def _nl_functions(sampled, system, discrete, reorder):
    """``own_output``, ``own_update`` of an nlsys: its raw ``outfcn``/``updfcn`` with its
    ``params``; continuous states by one classical RK4 step with the inputs held."""
    f, g, p, h = system.updfcn, system.outfcn, system.params, sampled.h
    asarray, f64 = np.asarray, np.dtype(float)

    def output(t, uc):
        return asarray(g(t, sampled.x, uc, p), dtype=f64)

    if system.nstates == 0:
        def update(t, uc):
            pass
    elif discrete:
        def update(t, uc):
            sampled.x = asarray(f(t, sampled.x, uc, p), dtype=f64)
    else:
        # x + h/2 k1 ... x + h/6 (k1 + 2 k2 + 2 k3 + k4), with the step factors as arrays
        # and 2 k as k + k: the same roundings (doubling is exact), and numpy takes half
        # again as long for a Python scalar times an array as for two arrays
        half = h / 2
        hh, hv, h6 = (np.full(system.nstates, c) for c in (half, h, h / 6))

        def update(t, uc):
            x = sampled.x
            k1 = asarray(f(t, x, uc, p), dtype=f64)
            k2 = asarray(f(t + half, x + hh * k1, uc, p), dtype=f64)
            k3 = asarray(f(t + half, x + hh * k2, uc, p), dtype=f64)
            k4 = asarray(f(t + h, x + hv * k3, uc, p), dtype=f64)
            sampled.x = x + h6 * (k1 + (k2 + k2) + (k3 + k3) + k4)
    return _reordered(output, reorder), update


def _reordered(output, reorder):
    """``output`` with its result in ``tau[1..5]`` order (``reorder``: None if it already is)."""
    if reorder is None:
        return output

    def tau(t, uc):
        return output(t, uc)[reorder]
    return tau


def velocity_gain(system, u, x=None) -> np.ndarray:
    """Equivalent velocity gain ``-d tau / d qd`` of a controller at an operating point.

    From the controller's linearisation at state ``x`` (default zeros) and input ``u``
    (the runner's :data:`LAYOUT` vector): the direct feed-through from ``qd[i]`` to
    ``tau[i]``. For the PD family this is ``Kd``. Returns the (5, 5) matrix
    ``-d tau[i] / d qd[j]`` [N·m·s/rad]; the sampled-loop check uses its diagonal.
    """
    perm, out = _order(system)
    x = np.zeros(system.nstates) if x is None else np.asarray(x, dtype=float)
    if isinstance(system, ct.StateSpace):
        D = np.asarray(system.D, dtype=float)
    else:
        D = np.asarray(ct.linearize(system, x, np.asarray(u, dtype=float)[perm]).D, dtype=float)
    gain = np.zeros((len(TAU), len(TAU)))
    for col, layout_index in enumerate(perm):
        name = LAYOUT[layout_index]
        if name in SIGNALS["qd"]:
            gain[:, SIGNALS["qd"].index(name)] = -D[out, col]
    return gain
