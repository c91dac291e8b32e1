"""pythonfmu slave of the RV-M1 plant (FMI 2.0 co-simulation).

This file is the FMU's Python entry point: :func:`rvm1.fmu_build.build_python_fmu` packs it
with the ``rvm1`` model package and a start-value file (``rvm1_start.json``) into the
FMU's resources, so the FMU does not depend on the folder it is run from. The variables
are exactly :data:`rvm1.fmu_interface.VARIABLES`, registered in table order (value
reference = table index); the plant is advanced with :func:`rvm1.integrate.advance`.

pythonfmu 0.7.0 turns any Python exception escaping a slave method into ``fmi2Fatal``
and releases its references to the slave object, its class and its log queue; it then
releases them again in ``fmi2FreeInstance``. Recoverable faults (bad torque, bad step,
non-finite state) are therefore answered with ``fmi2Discard`` from :meth:`do_step`
(the state is left unchanged and an error message is logged); unrecoverable ones
(invalid parameters, calls in the wrong mode) raise through :func:`_fmi_entry`, which
first adds the one reference per object that pythonfmu over-releases, so the host can
free the instance without a crash.
"""

import ctypes
import functools
import json
import math
import os
import uuid

import numpy as np

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Real

import rvm1
from rvm1.fmu_interface import (DEFAULT_EXPERIMENT, VARIABLES, outputs, robot_from_values,
                                 run_settings)
from rvm1.integrate import advance

START_FILE = "rvm1_start.json"
_PARAMETERS = tuple(v for v in VARIABLES if v.causality == "parameter")
_OUTPUTS = [v for v in VARIABLES if v.causality == "output"]
#: Outputs that follow the input torque, and those that follow the state only: computed
#: (and invalidated) separately, so reading q does not cost a forward-dynamics solve.
_FEEDTHROUGH = tuple(dict.fromkeys(v.group for v in _OUTPUTS if v.feedthrough))
_STATE_ONLY = tuple(dict.fromkeys(v.group for v in _OUTPUTS if not v.feedthrough))
_N = 5


def _fmi_entry(method):
    """Log an exception from an FMI entry point and make pythonfmu's clean-up safe.

    pythonfmu 0.7.0 answers an escaping exception with ``Py_XDECREF`` of the slave
    instance, its class and its log queue, and does so again when the instance is freed.
    One extra reference on each keeps every object alive until that second release.
    """
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except Exception as exc:
            self.log(f"{self.instance_name}: {exc}", Fmi2Status.error)
            for obj in (self, type(self), self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise
    return wrapper


class RVM1Plant(Fmi2Slave):
    """RV-M1 5-axis arm: joint torques in; joint angles, rates, accelerations, tool pose
    and gravity torques out. Start values come from the packed parameter set."""

    author = "rvm1 project"
    description = ("Mitsubishi Movemaster RV-M1 5-axis arm, rigid-body dynamics "
                   "(Barraza et al. 2016, corrected), RK4 with the torque held per step")
    version = rvm1.__version__
    default_experiment = DefaultExperiment(DEFAULT_EXPERIMENT["startTime"],
                                           DEFAULT_EXPERIMENT["stopTime"],
                                           DEFAULT_EXPERIMENT["stepSize"])

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, START_FILE), encoding="utf-8") as fh:
            start = json.load(fh)
        self.guid = uuid.UUID(start["guid"])
        self.parameter_set = start["parameter_set"]
        if rvm1.__version__ != start["rvm1_version"]:
            # the host process imported another rvm1 before this FMU: that one is used
            self.log(f"{self.instance_name}: FMU built with rvm1 {start['rvm1_version']} runs "
                     f"with rvm1 {rvm1.__version__} from {rvm1.__file__}", Fmi2Status.warning)
        self._values = {v.name: float(start["values"][v.name]) for v in _PARAMETERS}
        self._tau = np.array([float(start["values"][f"tau[{i+1}]"]) for i in range(_N)])
        self._mode = "instantiated"           # -> initialization -> step -> terminated
        self._t = 0.0
        self._robot = None                    # built from _values when needed
        self._q = self._qd = None
        self._cache = {}                      # outputs at the current state and input
        for var in VARIABLES:
            self.register_variable(self._variable(var))

    # ------------------------------------------------------------------ registration
    def _variable(self, var):
        causality = Fmi2Causality[var.causality]
        variability = Fmi2Variability[var.variability]
        initial = Fmi2Initial[var.initial] if var.initial else None
        head, _, index = var.field.partition(".")
        if var.causality == "input":
            i = int(index)
            getter = lambda: self._tau[i]
            setter = lambda value: self._set_tau(i, value)
        elif var.causality == "output":
            i = int(index)
            getter = lambda: self._output(head)[i]
            setter = None
        else:
            getter = lambda: self._values[var.name]
            setter = lambda value: self._set_parameter(var.name, value)
        return Real(var.name, causality=causality, variability=variability, initial=initial,
                    description=var.description, getter=getter, setter=setter)

    # ------------------------------------------------------------------ variable access
    def _set_tau(self, i, value):
        self._tau[i] = value                  # checked at doStep: the input may be mid-update
        for group in _FEEDTHROUGH:
            self._cache.pop(group, None)

    def _set_parameter(self, name, value):
        if self._mode == "step":
            raise ValueError(f"parameter {name} has variability 'fixed': it can be set only "
                             "before or during initialization mode")
        self._values[name] = float(value)
        self._robot = None

    def _ready(self):
        """Build the robot and the initial state from the parameters (once per change)."""
        if self._robot is not None:
            return
        robot = robot_from_values(self._values)
        settings = run_settings(self._values)
        for key in ("q0", "qd0"):
            bad = [f"{key}[{i+1}]" for i, x in enumerate(settings[key]) if not math.isfinite(x)]
            if bad:
                raise ValueError(f"FMU parameter(s) {', '.join(bad)}: expected finite numbers")
        h_max = settings["h_max"]
        if not (math.isfinite(h_max) and h_max > 0):
            raise ValueError(f"FMU parameter h_max: expected a finite number > 0 s, got {h_max}")
        self._robot = robot
        self._q, self._qd = settings["q0"], settings["qd0"]
        self._cache = {}

    def _output(self, key):
        if self._mode != "step":
            self._ready()                     # initial unknowns follow the parameters
        cache = self._cache
        if key not in cache:
            groups = _FEEDTHROUGH if key in _FEEDTHROUGH else _STATE_ONLY
            cache.update(outputs(self._robot, self._q, self._qd, self._tau, groups))
        return cache[key]

    get_real = _fmi_entry(Fmi2Slave.get_real)

    @_fmi_entry
    def set_real(self, vrs, values):
        for vr in vrs:
            if not (0 <= vr < len(VARIABLES)):
                raise ValueError(f"no variable with value reference {vr}")
            if VARIABLES[vr].causality == "output":
                raise ValueError(f"{VARIABLES[vr].name} is an output; it cannot be set")
        Fmi2Slave.set_real(self, vrs, values)

    # ------------------------------------------------------------------ FMI life cycle
    @_fmi_entry
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t = float(start_time)

    @_fmi_entry
    def enter_initialization_mode(self):
        self._mode = "initialization"

    @_fmi_entry
    def exit_initialization_mode(self):
        self._ready()
        self._mode = "step"

    @_fmi_entry
    def terminate(self):
        self._mode = "terminated"

    def _refuse(self, message):
        self.log(f"{self.instance_name}: doStep refused at t = {self._t!r} s: {message}; "
                 "state unchanged", Fmi2Status.error)
        return False

    @_fmi_entry
    def do_step(self, current_time, step_size):
        if self._mode != "step":
            return self._refuse(f"doStep is allowed only after exitInitializationMode and before "
                                f"terminate (mode: {self._mode})")
        if not (math.isfinite(step_size) and step_size > 0):
            return self._refuse(f"communication step size must be a finite number > 0 s, "
                                f"got {step_size!r}")
        if abs(current_time - self._t) > 1e-9 * max(1.0, abs(self._t)) + 1e-6 * step_size:
            return self._refuse(f"currentCommunicationPoint {current_time!r} s does not "
                                f"match the FMU's time")
        bad = [f"tau[{i+1}] = {float(x)!r}" for i, x in enumerate(self._tau) if not math.isfinite(x)]
        if bad:
            return self._refuse(f"non-finite input {', '.join(bad)}")
        with np.errstate(all="ignore"):
            q, qd = advance(self._robot, self._q, self._qd, self._tau, step_size,
                            self._values["h_max"])
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            return self._refuse(f"the state became non-finite during the step "
                                f"(q = {q.tolist()}, qd = {qd.tolist()}); torques "
                                f"{self._tau.tolist()} N.m are too large for step {step_size!r} s")
        self._q, self._qd = q, qd
        self._t = current_time + step_size
        self._cache = {}
        return True

    # ------------------------------------------------------------------ FMU state
    @_fmi_entry
    def _get_fmu_state(self):
        """The whole internal state as plain JSON-able data (also serialisable)."""
        return {
            "mode": self._mode, "t": self._t, "tau": self._tau.tolist(),
            "values": dict(self._values),
            "q": None if self._q is None else self._q.tolist(),
            "qd": None if self._qd is None else self._qd.tolist(),
        }

    @_fmi_entry
    def _set_fmu_state(self, state):
        self._mode = state["mode"]
        self._t = float(state["t"])
        self._tau = np.array(state["tau"], dtype=float)
        self._values = {k: float(v) for k, v in state["values"].items()}
        self._robot = None
        if state["q"] is not None:
            self._ready()
            self._q = np.array(state["q"], dtype=float)
            self._qd = np.array(state["qd"], dtype=float)
        self._cache = {}
