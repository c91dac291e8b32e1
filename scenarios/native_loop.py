"""The fast closed loop: the controller and the reference in C, the plant FMU stepped through
its own FMI functions, blocks of steps per call.

For a controller that is a python-control ``ss`` (discretised as
:class:`~rvm1.controllers.Sampled` does) or a shipped controller with a C form in
``fmu_src/c/control.c`` (``pd_gravity``, ``pid_gravity``, ``computed_torque``, ``lqr``; marked
``system.native_twin`` by their factories), the loop of :mod:`rvm1.scenarios.loop` runs
in ``rvm1_loop_run`` (``fmu_src/c/native_api.c``, the sampled loop of ``loop.h``): the
plant is the run's FMU instance, its getReal/setReal/doStep (or the FMI 3.0 ones) called
through the function pointers fmpy loaded from the FMU's binary, with the value
references of its modelDescription. So the FMU a user names is the FMU that runs. The
reference comes sampled on the grid; the same signals are recorded, and the divergence
check runs on the same blocks of samples, so both loops stop at the same sample.
"""

from __future__ import annotations

import ctypes

import numpy as np

from rvm1.controllers import ControllerError
from rvm1.controllers.c_forms import C_FORMS, C_LAWS, GRAVITY_SOURCES, c_form, gain_vector
from rvm1.controllers.signals import PLANT_OUTPUTS, N
from rvm1.native import NativeError, NativeModel, library

from .fmi_rows import exchange_struct
from .metrics import column_block
from .plants import TAU_NAMES

__all__ = ["BLOCK", "CHUNK", "NativeLoop", "native_twin"]

_MSG = 1024
#: Samples per divergence check, in both loops: the runs stop at the same sample.
BLOCK = 64
#: Samples per C call (a multiple of BLOCK): the progress bar's grain.
CHUNK = BLOCK * 1024
_COL = {g: PLANT_OUTPUTS.find(g).start for g in ("q", "qd", "G")}
# rvm1_loop_run's plant codes (fmu_src/c/fmi_exchange.h: RVM1_FMI_SET, _DO_STEP, _GET)
_FAILED_CALL = {1: 1, 2: 2, 3: 0}


def native_twin(sampled) -> str:
    """Why ``sampled``'s controller cannot run natively, or ``""`` if it can.

    Raises
    ------
    ControllerError
        A system marked with a controller kind that has no C form (named in the message).
    """
    system = sampled.system
    if c_form(system, sampled.discrete) is not None:
        return ""
    if getattr(system, "native_twin", None) is not None:
        return f"controller {system.name!r}: a discrete-time {system.native_twin['kind']} has no C form"
    return (f"controller {system.name!r} is neither a python-control ss nor a shipped "
            f"controller with a C form ({', '.join(C_FORMS)})")


class NativeLoop:
    """One run's fast closed loop (plant FMU instance, controller, reference).

    Parameters
    ----------
    plant : FMUPlant
        The plant, reset and initialised for the run; its FMU must have the inputs
        ``tau[1..5]`` and the outputs of :data:`~rvm1.controllers.signals.PLANT_OUTPUTS`.
    sampled : Sampled
        The controller, for which :func:`native_twin` returned ``""``.
    ref : Reference
        Reference on the grid (``q``, ``qd``, ``qdd``: (n+1, 5)).
    h : float
        Communication step [s].

    Raises
    ------
    NativeError
        Library unavailable, or a controller the C loop cannot run.
    """

    def __init__(self, plant, sampled, ref, h: float):
        self.lib = lib = library(required=True)
        self.host = plant.host
        self.h = float(h)
        self.n = len(ref.q) - 1
        # the shared quintic reference is one such block already (no copy)
        self._ref = np.ascontiguousarray(column_block([ref.q, ref.qd, ref.qdd]), dtype=float)
        self._loop = ctypes.create_string_buffer(lib.rvm1_loop_size())
        self._msg = ctypes.create_string_buffer(_MSG)
        self._keep = []  # arrays and models the C struct points to
        self._io = self.host.real_io(PLANT_OUTPUTS.names, TAU_NAMES)
        self._exchange = exchange_struct(self._io)
        if lib.rvm1_loop_set_plant(self._loop, self.host.fmi_version,
                                   ctypes.addressof(self._exchange), _COL["q"], _COL["qd"],
                                   _COL["G"]) != 0:
            raise NativeError(f"plant: FMI version {self.host.fmi_version} has no C loop plant")
        self._set_controller(sampled)
        self.Y = np.full((self.n + 1, len(PLANT_OUTPUTS)), np.nan)
        self.TAU = np.full((self.n + 1, N), np.nan)
        self._stop = np.zeros(3, dtype=np.int_)
        self._err = np.zeros(1)
        self._plant_rc = ctypes.c_int()

    def _hold(self, arr, dtype=float):
        arr = np.ascontiguousarray(arr, dtype=dtype)
        self._keep.append(arr)
        return arr.ctypes.data

    def _model_ptr(self, model):
        native = NativeModel(model)
        self._keep.append(native)
        return native.params_ptr

    def _set_controller(self, sampled):
        lib, system = self.lib, sampled.system
        form = c_form(system, sampled.discrete)
        if form is C_LAWS["LTI"]:
            perm, out = sampled.input_index, sampled.output_index
            A, B, C, D = sampled.matrices
            nx = sampled.nstates
            self.x = np.ascontiguousarray(sampled.x, dtype=float).copy() if nx else np.zeros(1)
            lib.rvm1_loop_set_lti(self._loop, nx, len(perm), C.shape[0] if nx else D.shape[0],
                                  self._hold(A), self._hold(B), self._hold(C), self._hold(D),
                                  self._hold(perm, np.intc), self._hold(out, np.intc),
                                  self._hold(self.x), self._hold(np.zeros(max(nx, 1))))
            return
        twin = system.native_twin
        try:
            gains = gain_vector(form, system.params, f"controller {system.name!r}")
        except ControllerError as exc:
            raise NativeError(str(exc)) from None
        uses_model = form.inverse_dynamics or twin.get("gravity") == "model"
        model = self._model_ptr(twin["model"]) if uses_model else None
        rc = lib.rvm1_loop_set_gains(self._loop, form.law.code, self._hold(gains), gains.size,
                                     int(form.integral), GRAVITY_SOURCES[twin.get("gravity", "none")],
                                     model, self.h)
        if rc != 0:
            raise NativeError(f"controller {system.name!r}: the native library refused law "
                              f"{form.law.name} ({'unknown law' if rc == -1 else 'gain vector size'})")

    def run(self, k_begin: int, k_end: int, limit: float) -> tuple:
        """Samples ``k_begin .. k_end - 1`` into :attr:`Y` and :attr:`TAU`.

        Returns
        -------
        tuple
            ``(code, stop, failure)``: code 0 (done), 1 (diverged at ``stop = (sample,
            joint, |error|)``), 2 (diverged, then the plant failed), -1 (the plant failed:
            ``stop = (samples recorded,)``, the samples before the failed call). ``failure`` is the plant's
            :class:`~rvm1.scenarios.host.FMUError` (codes 2 and -1), quoting the FMU's log,
            as the Python loop raises it.

        Raises
        ------
        NativeError
            Bad arguments or a controller the C loop refuses (its message).
        """
        mark = self.host.log_mark()
        rc = self.lib.rvm1_loop_run(
            self._loop, self._ref.ctypes.data, self.n, k_begin, k_end, BLOCK, self.h, limit,
            len(PLANT_OUTPUTS), self.Y.ctypes.data, self.TAU.ctypes.data,
            self._stop.ctypes.data, self._err.ctypes.data, ctypes.byref(self._plant_rc),
            self._msg, _MSG)
        if rc == -2:
            raise NativeError(self._msg.value.decode())
        if rc in (1, 2):
            stop = (int(self._stop[0]), int(self._stop[1]), float(self._err[0]))
        else:
            stop = (int(self._stop[2]),) if rc == -1 else None
        return rc, stop, self._failure(mark) if rc in (2, -1) else None

    def _failure(self, mark):
        """The FMUError of the plant call that failed (the Python loop's words)."""
        code = self._plant_rc.value
        name = self._io.function_names[_FAILED_CALL[code]]
        # a get fails reading the next sample, after the step of the one before
        where = "" if code == 3 else f" at t = {(int(self._stop[2]) - 1) * self.h:.6g} s"
        return self.host.failure(name, self._exchange.status, mark, where)
