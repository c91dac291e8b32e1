"""The native closed loop: plant, controller and reference stepped in C, blocks of steps per call.

For a controller that is a python-control ``ss`` (discretised as
:class:`~rvm1.controllers.Sampled` does) or a shipped controller with a native twin in
``fmu_src/c/control.c`` (``pd_gravity``, ``pid_gravity``, ``computed_torque``, ``lqr``; marked
``system.native_twin`` by their factories), the loop of :mod:`rvm1.scenarios.loop` runs
in ``rvm1_loop_run`` (``fmu_src/c/native_api.c``): the plant is the native FMU's model
core (``model_outputs`` / ``model_step``, the same RK4 substeps), the reference comes
sampled on the grid, and the same signals are recorded. The divergence check runs on the
same blocks of samples, so both loops stop at the same sample.
"""

from __future__ import annotations

import ctypes

import control as ct
import numpy as np

from rvm1.controllers.signals import PLANT_OUTPUTS, N
from rvm1.fmu_interface import vrs
from rvm1.native import NativeError, NativeModel, library, values_array

__all__ = ["CHUNK", "NativeLoop", "native_twin", "plant_values"]

_GRAVITY = {"none": 0, "input": 1, "model": 2}
_MSG = 1024
#: Samples per C call (a multiple of the divergence block of 64): the progress bar's grain.
CHUNK = 64 * 1024
_OUT_VR = np.array([v for g in PLANT_OUTPUTS.groups for v in vrs(g)], dtype=np.uint32)
_Q_COL = np.arange(PLANT_OUTPUTS.find("q").start, PLANT_OUTPUTS.find("q").stop, dtype=np.intc)
_QD_COL = np.arange(PLANT_OUTPUTS.find("qd").start, PLANT_OUTPUTS.find("qd").stop, dtype=np.intc)


def native_twin(sampled) -> str:
    """Why ``sampled``'s controller cannot run natively, or ``""`` if it can."""
    system = sampled.system
    if isinstance(system, ct.StateSpace):
        return ""
    twin = getattr(system, "native_twin", None)
    if twin is None:
        return (f"controller {system.name!r} is neither a python-control ss nor a shipped "
                "controller with a native twin (pd_gravity, pid_gravity, computed_torque, lqr)")
    if twin["kind"] == "pid_gravity" and sampled.discrete:
        return f"controller {system.name!r}: a discrete-time pid_gravity has no native twin"
    return ""


def _gains(params, keys):
    return np.ascontiguousarray(np.concatenate([np.asarray(params[k], dtype=float).reshape(N)
                                                for k in keys]))


class NativeLoop:
    """One run's native closed loop (plant start values, controller, reference).

    Parameters
    ----------
    plant_values : ndarray
        The plant FMU's variable table by value reference
        (:func:`rvm1.native.values_array`).
    sampled : Sampled
        The controller, for which :func:`native_twin` returned ``""``.
    ref : Reference
        Reference on the grid (``q``, ``qd``, ``qdd``: (n+1, 5)).
    h : float
        Communication step [s].

    Raises
    ------
    NativeError
        Library unavailable, or the plant's parameters refused (message from the C checks).
    """

    def __init__(self, plant_values, sampled, ref, h: float):
        self.lib = lib = library(required=True)
        self.h = float(h)
        self.n = len(ref.q) - 1
        self._ref = np.ascontiguousarray(np.hstack([ref.q, ref.qd, ref.qdd]), dtype=float)
        self._loop = ctypes.create_string_buffer(lib.rvm1_loop_size())
        self._msg = ctypes.create_string_buffer(_MSG)
        self._keep = []  # arrays and models the C struct points to
        values = np.ascontiguousarray(plant_values, dtype=float)
        if lib.rvm1_loop_init(self._loop, values.ctypes.data, self._msg, _MSG) != 0:
            raise NativeError(f"plant: invalid parameter: {self._msg.value.decode()}")
        self._set_controller(sampled)
        self.Y = np.full((self.n + 1, len(PLANT_OUTPUTS)), np.nan)
        self.TAU = np.full((self.n + 1, N), np.nan)
        self._stop = np.zeros(2, dtype=np.int_)
        self._err = np.zeros(1)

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
        if isinstance(system, ct.StateSpace):
            perm, out = sampled.input_index, sampled.output_index
            A, B, C, D = sampled.matrices
            nx = sampled.nstates
            self.x = np.ascontiguousarray(sampled.x, dtype=float).copy() if nx else np.zeros(1)
            lib.rvm1_loop_set_lti(self._loop, nx, len(perm), C.shape[0] if nx else D.shape[0],
                                  self._hold(A), self._hold(B), self._hold(C), self._hold(D),
                                  self._hold(perm, np.intc), self._hold(out, np.intc),
                                  self._hold(self.x), self._hold(np.zeros(max(nx, 1))))
            return
        twin, p = system.native_twin, system.params
        if twin["kind"] == "computed_torque":
            lib.rvm1_loop_set_ct(self._loop, self._hold(_gains(p, ("Kp", "Kd"))),
                                 self._model_ptr(twin["model"]))
            return
        model = self._model_ptr(twin["model"]) if twin["gravity"] == "model" else None
        if twin["kind"] == "lqr":
            K = np.asarray(p["K"], dtype=float)
            if K.shape != (N, 2 * N):
                raise NativeError(f"controller {system.name!r}: gain K has shape {K.shape}, "
                                  f"expected ({N}, {2 * N})")
            lib.rvm1_loop_set_sf(self._loop, self._hold(K), _GRAVITY[twin["gravity"]], model)
            return
        integral = twin["kind"] == "pid_gravity"
        gains = (_gains(p, ("Kp", "Ki", "Kd", "limit")) if integral else
                 _gains({**p, "Ki": np.zeros(N), "limit": np.zeros(N)}, ("Kp", "Ki", "Kd", "limit")))
        lib.rvm1_loop_set_pid(self._loop, self._hold(gains), int(integral),
                              _GRAVITY[twin["gravity"]], model, self.h)

    def run(self, k_begin: int, k_end: int, limit: float) -> tuple:
        """Samples ``k_begin .. k_end - 1`` into :attr:`Y` and :attr:`TAU`.

        Returns
        -------
        tuple
            ``(code, stop, message)``: code 0 (done), 1 (diverged at ``stop = (sample,
            joint, |error|)``), 2 (diverged, then the plant failed: message), -1 (the
            plant step failed: message).
        """
        rc = self.lib.rvm1_loop_run(
            self._loop, self._ref.ctypes.data, self.n, k_begin, k_end, self.h, limit,
            _OUT_VR.ctypes.data, len(_OUT_VR), _Q_COL.ctypes.data, _QD_COL.ctypes.data,
            self.Y.ctypes.data, self.TAU.ctypes.data, self._stop.ctypes.data,
            self._err.ctypes.data, self._msg, _MSG)
        stop = (int(self._stop[0]), int(self._stop[1]), float(self._err[0])) if rc in (1, 2) else None
        return rc, stop, self._msg.value.decode() if rc in (2, -1) else ""


def plant_values(robot, q0, h_max: float) -> np.ndarray:
    """The variable table the runner sets on the plant FMU, by value reference."""
    return values_array(robot, q0=q0, qd0=np.zeros(N), h_max=h_max)
