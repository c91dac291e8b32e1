"""The native plant FMU as a linear system, from its exact directional derivatives.

The native plant FMU (:mod:`rvm1.native_build`) offers FMI model exchange with the states
x = (q, qd) and the directional derivatives of its outputs with respect to the states and
the inputs tau (``fmi2GetDirectionalDerivative`` / ``fmi3GetDirectionalDerivative``,
exact: forward-mode dual numbers in the C model, docs/export.md). :class:`ModelExchange`
opens one model-exchange instance through fmpy; :func:`linearize` reads from it, at an
operating point, the matrices of

    d(dx)/dt = A dx + B du,   dy = C dx + D du

with A = d(qd, qdd)/d(q, qd), B = d(qd, qdd)/d tau, C and D the same for the outputs y,
one seed column per state and input and no finite differences. The result is a
python-control :class:`control.StateSpace` named like :func:`rvm1.plant_system`'s
signals, so it can replace ``control.linearize(rvm1.plant_system(robot), x0, u0)``
in a design (docs/examples/lqr_from_fmu.py designs an LQR from it).

An FMU runs in the calling process: a fault in a foreign FMU may end it (the tests run
this module in a subprocess).
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = ["ModelExchange", "linearize", "LinearizeError"]

#: Output groups of :func:`linearize` (those of :func:`rvm1.plant_system`).
OUTPUT_GROUPS = ("q", "qd", "p", "rpy", "G")
_GROUP_SIZE = {"q": 5, "qd": 5, "qdd": 5, "tau": 5, "p": 3, "rpy": 3, "G": 5}


class LinearizeError(ValueError):
    """Bad FMU, operating point or output selection; the message names what was expected."""


def _names(group: str) -> list:
    return [f"{group}[{i}]" for i in range(1, _GROUP_SIZE[group] + 1)]


def _doubles(values) -> ctypes.Array:
    values = [float(v) for v in values]
    return (ctypes.c_double * len(values))(*values)


def _provides_derivatives(path, fmi3: bool) -> bool:
    """The ModelExchange element's providesDirectionalDerivative(s) (fmpy does not read
    FMI 3.0's)."""
    import xml.etree.ElementTree as ET
    import zipfile
    with zipfile.ZipFile(path) as z:
        element = ET.fromstring(z.read("modelDescription.xml")).find("ModelExchange")
    name = "providesDirectionalDerivatives" if fmi3 else "providesDirectionalDerivative"
    return element is not None and element.get(name) in ("true", "1")


class ModelExchange:
    """One initialized model-exchange instance of a plant FMU (FMI 2.0 or 3.0), in
    Continuous-Time Mode.

    Parameters
    ----------
    path : str or path
        The ``.fmu`` (it must declare ModelExchange and directional derivatives).
    start_values : dict, optional
        ``{variable name: value}`` set before initialization (parameters, q0, ...).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path, start_values=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Model
        from fmpy.fmi3 import FMU3Model
        md = read_model_description(str(path))
        if md.modelExchange is None:
            raise LinearizeError(f"{path}: the FMU does not offer model exchange")
        self.fmi3 = md.fmiVersion.startswith("3")
        if not _provides_derivatives(path, self.fmi3):
            raise LinearizeError(f"{path}: the FMU does not provide directional derivatives")
        self.description = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        missing = [n for n in _names("q") + _names("qd") + _names("tau") if n not in self.vr]
        if missing:
            raise LinearizeError(f"{path}: not an RV-M1 plant FMU (no variable {missing[0]})")
        unknown = [n for n in (start_values or {}) if n not in self.vr]
        if unknown:
            raise LinearizeError(f"start_values: {unknown[0]!r} is not a variable of {path}")
        self.nx = md.numberOfContinuousStates
        if self.nx != 10:
            raise LinearizeError(f"{path}: expected 10 continuous states (q, qd), the FMU has {self.nx}")
        self.knowns = [self.vr[n] for n in _names("q") + _names("qd") + _names("tau")]
        self._unzip = extract(str(path))
        cls = FMU3Model if self.fmi3 else FMU2Model
        guid = md.instantiationToken if self.fmi3 else md.guid
        self.fmu = None
        try:
            self.fmu = cls(guid=guid, unzipDirectory=self._unzip,
                           modelIdentifier=md.modelExchange.modelIdentifier, instanceName="rvm1_linearize")
            self.fmu.instantiate()
            self._set_real, self._get_real = ((self.fmu.setFloat64, self.fmu.getFloat64) if self.fmi3
                                              else (self.fmu.setReal, self.fmu.getReal))
            start = dict(start_values or {})
            if self.fmi3:
                self.fmu.enterInitializationMode(startTime=0.0)
            else:
                self.fmu.setupExperiment(startTime=0.0)
            if start:
                self._set_real([self.vr[n] for n in start], [float(v) for v in start.values()])
            if not self.fmi3:
                self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
            if self.fmi3:
                self.fmu.updateDiscreteStates()
            else:
                self.fmu.newDiscreteStates()
            self.fmu.enterContinuousTimeMode()
        except BaseException:
            self.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Terminate and free the instance, remove the extracted FMU."""
        import shutil
        fmu, self.fmu = getattr(self, "fmu", None), None
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:   # not initialized, or refused: the instance is freed all the same
                pass
            fmu.freeInstance()
        shutil.rmtree(self._unzip, ignore_errors=True)

    def set_point(self, x, tau):
        """Set the states x = (q [rad], qd [rad/s]), shape (10,), and the inputs tau [N·m]."""
        x = np.asarray(x, dtype=float).reshape(-1)
        tau = np.asarray(tau, dtype=float).reshape(-1)
        if x.shape != (10,) or tau.shape != (5,):
            raise LinearizeError(f"operating point: expected x of shape (10,) and tau of shape (5,), "
                                 f"got {x.shape} and {tau.shape}")
        self.fmu.setContinuousStates(_doubles(x), 10)
        self._set_real(self.knowns[10:], list(tau))

    def derivatives(self) -> np.ndarray:
        """dx/dt = (qd [rad/s], qdd [rad/s²]) at the current point, shape (10,)."""
        dx = (ctypes.c_double * 10)()
        (self.fmu.getContinuousStateDerivatives if self.fmi3 else self.fmu.getDerivatives)(dx, 10)
        return np.array(dx)

    def values(self, names) -> np.ndarray:
        """The variables ``names`` at the current point."""
        return np.array(self._get_real([self.vr[n] for n in names]))

    def jacobian(self, names) -> np.ndarray:
        """d(names)/d(q, qd, tau) at the current point, shape (len(names), 15): one
        directional derivative per column (seed = unit vector of a state or input)."""
        unknowns = [self.vr[n] for n in names]
        cols = []
        for k in range(len(self.knowns)):
            seed = [0.0] * len(self.knowns)
            seed[k] = 1.0
            cols.append(self.fmu.getDirectionalDerivative(unknowns, self.knowns, seed))
        return np.array(cols).T


def linearize(path, x0, u0=None, outputs=OUTPUT_GROUPS, start_values=None):
    """The plant FMU linearised at (x0, u0), from its directional derivatives.

    Parameters
    ----------
    path : str or path
        Native plant FMU (FMI 2.0 or 3.0) with model exchange.
    x0 : array_like, shape (10,)
        Operating state (q [rad], qd [rad/s]).
    u0 : array_like, shape (5,), optional
        Operating torque [N·m] (default 0).
    outputs : sequence of str
        Output groups in order, from ``q``, ``qd``, ``p``, ``rpy``, ``G``.
    start_values : dict, optional
        FMU parameters (e.g. ``rvm1.fmu_interface.start_values(robot)``); default the
        FMU's own (its parameter set).

    Returns
    -------
    control.StateSpace
        States ``q[i]``, ``qd[i]``, inputs ``tau[i]``, outputs named as in
        :func:`rvm1.plant_system`; A [1/s, 1/s²...] as the FMU's units give them.
    """
    import control as ct
    groups = tuple(outputs)
    bad = [g for g in groups if g not in OUTPUT_GROUPS]
    if bad or not groups:
        raise LinearizeError(f"outputs: expected some of {', '.join(OUTPUT_GROUPS)}, got {list(outputs)!r}")
    u0 = np.zeros(5) if u0 is None else u0
    labels = [n for g in groups for n in _names(g)]
    with ModelExchange(path, start_values) as me:
        me.set_point(x0, u0)
        f = me.jacobian(_names("qd") + _names("qdd"))
        h = me.jacobian(labels)
    states = _names("q") + _names("qd")
    return ct.ss(f[:, :10], f[:, 10:], h[:, :10], h[:, 10:], states=states,
                 inputs=_names("tau"), outputs=labels, name="rvm1_fmu_linear")
