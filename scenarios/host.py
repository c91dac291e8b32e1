"""One FMI co-simulation host for FMI 2.0 and 3.0 (via fmpy), used by every importer here.

:class:`FMUHost` opens an FMU (file or unpacked folder), instantiates it and speaks the
calls the runner, the sweeps, the benchmarks and the tests need, the same for both FMI
versions: get/set reals by name or value reference, initialisation, ``doStep``, reset,
FMU state get/set, terminate and free (``with`` closes it).

* Status codes are the named constants :data:`OK` .. :data:`FATAL`; a call that returns
  more than :data:`WARNING` raises :class:`FMUError`, which quotes the messages the FMU
  logged during that call.
* The FMU's log goes to Python :mod:`logging`, logger ``rvm1.fmu.<instance name>``
  (status OK -> INFO, WARNING/DISCARD -> WARNING, ERROR -> ERROR, FATAL -> CRITICAL),
  and the latest messages stay in :attr:`FMUHost.log`.
* :meth:`FMUHost.real_io` gives the hot path of a sampled loop: preallocated ctypes
  arrays and the FMU's own C functions, no per-step allocation.
"""

from __future__ import annotations

import ctypes
import logging
import shutil
from collections import deque
from pathlib import Path

import numpy as np

__all__ = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "STATUS_NAMES", "FMUError",
           "FMUHost", "RealIO"]

#: FMI status codes (identical in FMI 2.0 and 3.0).
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
STATUS_NAMES = {OK: "OK", WARNING: "WARNING", DISCARD: "DISCARD", ERROR: "ERROR", FATAL: "FATAL"}
_LEVELS = {OK: logging.INFO, WARNING: logging.WARNING, DISCARD: logging.WARNING,
           ERROR: logging.ERROR, FATAL: logging.CRITICAL}
_KEEP = 200
# A library does not print: without a handler configured by the application the FMU's
# messages reach only FMUHost.log and the FMUError texts.
logging.getLogger("rvm1.fmu").addHandler(logging.NullHandler())


def _status_name(status: int) -> str:
    return STATUS_NAMES.get(status, f"status {status}")


class FMUError(RuntimeError):
    """An FMU cannot be opened, or a call returned DISCARD, ERROR or FATAL.

    Attributes
    ----------
    function : str
        The FMI function (``fmi2DoStep`` ...) or ``""`` when opening failed.
    status : int or None
    messages : list of str
        What the FMU logged during the failed call.
    """

    def __init__(self, text: str, function: str = "", status: int | None = None,
                 messages: tuple = ()):
        self.function, self.status, self.messages = function, status, list(messages)
        if self.messages:
            text += ": " + "; ".join(self.messages)
        super().__init__(text)


class FMUHost:
    """One instance of a co-simulation FMU, FMI 2.0 or 3.0.

    Parameters
    ----------
    fmu : str or Path
        A ``.fmu`` file (unpacked into a temporary folder removed by :meth:`close`) or an
        unpacked FMU folder.
    instance_name : str
        Instance name; also names the logger ``rvm1.fmu.<instance_name>``.
    logging_on : bool
        The FMU's ``loggingOn`` flag (debug logging; errors are logged regardless).

    Attributes
    ----------
    md : fmpy ModelDescription
    fmi_version : int
        2 or 3.
    vr : dict[str, int]
        Value reference of every variable by name.
    log : deque of (status, message, category)
        The latest messages of the FMU.
    logger : logging.Logger

    Raises
    ------
    FMUError
        Not a readable co-simulation FMU, or instantiation failed.
    """

    def __init__(self, fmu, instance_name: str = "rvm1", logging_on: bool = False):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import defaultCallbacks
        from fmpy.fmi3 import FMU3Slave

        self.path = Path(fmu)
        self.instance_name = instance_name
        self.logger = logging.getLogger(f"rvm1.fmu.{instance_name}")
        self.log = deque(maxlen=_KEEP)
        self._logged = 0
        self._unzip = None
        self._closed = self._initialized = False
        if not self.path.exists():
            raise FMUError(f"fmu: no such file {self.path}")
        try:
            md = read_model_description(str(self.path))
        except Exception as exc:  # noqa: BLE001 - fmpy raises assorted errors for bad files
            raise FMUError(f"fmu: {self.path} is not a readable FMU: {exc}") from None
        if md.coSimulation is None or md.fmiVersion[:1] not in ("2", "3"):
            raise FMUError(f"fmu: {self.path} is not an FMI 2.0 or 3.0 co-simulation FMU "
                           f"(fmiVersion {md.fmiVersion})")
        self.md = md
        self.fmi_version = int(md.fmiVersion[0])
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        folder = self.path
        if self.path.is_file():
            folder = self._unzip = Path(extract(str(self.path)))
        kwargs = dict(unzipDirectory=str(folder), instanceName=instance_name,
                      modelIdentifier=md.coSimulation.modelIdentifier)
        try:
            if self.fmi_version == 2:
                self.fmu = FMU2Slave(guid=md.guid, **kwargs)
                self._callbacks = fmi2CallbackFunctions()
                self._callbacks.logger = fmi2CallbackLoggerTYPE(
                    lambda env, name, status, category, message:
                    self._record(status, category, message))
                self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
                self._callbacks.freeMemory = defaultCallbacks.freeMemory
                self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
            else:
                self.fmu = FMU3Slave(guid=md.instantiationToken, **kwargs)
                self.fmu.instantiate(loggingOn=logging_on, logMessage=(
                    lambda env, status, category, message:
                    self._record(status, category, message)))
        except Exception as exc:  # noqa: BLE001 - fmpy raises a bare Exception here
            self._remove_unzip()
            raise FMUError(f"fmu: {self.path} could not be instantiated: {exc}",
                           messages=self._messages_since(0)) from None
        self._fresh = True

    # ------------------------------------------------------------------ log

    def _record(self, status, category, message):
        text = message.decode("utf-8", "replace") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        self.log.append((int(status), text, cat))
        self._logged += 1
        self.logger.log(_LEVELS.get(int(status), logging.ERROR), "%s%s",
                        f"[{cat}] " if cat else "", text)

    def _messages_since(self, mark: int) -> list:
        n = min(self._logged - mark, len(self.log))
        return [m for _, m, _ in list(self.log)[len(self.log) - n:]] if n > 0 else []

    def log_text(self) -> str:
        """The kept log messages, one a line."""
        return "\n".join(m for _, m, _ in self.log)

    def failure(self, function: str, status: int, mark: int, where: str = "") -> FMUError:
        """The :class:`FMUError` of a call that returned ``status`` (log messages since ``mark``)."""
        return FMUError(f"{function} returned {_status_name(status)}{where}", function, status,
                        self._messages_since(mark))

    def _call(self, function: str, *args, **kwargs):
        """Call an fmpy method, turning its exception into an :class:`FMUError`."""
        from fmpy.fmi1 import FMICallException
        mark = self._logged
        try:
            return getattr(self.fmu, function)(*args, **kwargs)
        except FMICallException as exc:
            raise self.failure(exc.function, exc.status, mark) from None

    # ------------------------------------------------------------------ values

    def refs(self, names_or_vrs) -> list:
        """Value references of names or value references (a mixed list is fine)."""
        try:
            return [self.vr[r] if isinstance(r, str) else int(r) for r in names_or_vrs]
        except KeyError as exc:
            raise FMUError(f"fmu: {self.path.name} has no variable {exc.args[0]!r}") from None

    def get_real(self, refs) -> np.ndarray:
        """Values of real (Float64) variables by name or value reference."""
        get = "getReal" if self.fmi_version == 2 else "getFloat64"
        return np.array(self._call(get, self.refs(refs)), dtype=float)

    def set_real(self, refs, values) -> None:
        """Set real (Float64) variables by name or value reference."""
        set_ = "setReal" if self.fmi_version == 2 else "setFloat64"
        self._call(set_, self.refs(refs), [float(v) for v in values])

    def set_values(self, values: dict) -> None:
        """Set reals from ``{name or value reference: value}``."""
        if values:
            self.set_real(list(values), list(values.values()))

    # ------------------------------------------------------------------ life cycle

    def enter_initialization(self, start_time: float = 0.0) -> None:
        """(FMI 2: ``setupExperiment``) and ``enterInitializationMode`` at ``start_time``."""
        if self.fmi_version == 2:
            self._call("setupExperiment", startTime=start_time)
            self._call("enterInitializationMode")
        else:
            self._call("enterInitializationMode", startTime=start_time)
        self._fresh = False
        self._initialized = True

    def exit_initialization(self) -> None:
        self._call("exitInitializationMode")

    def initialize(self, values: dict | None = None, start_time: float = 0.0) -> None:
        """Set start ``values`` (``{name or vr: value}``), enter and exit initialisation."""
        self.set_values(values or {})
        self.enter_initialization(start_time)
        self.exit_initialization()

    def do_step(self, t: float, h: float) -> None:
        """One communication step from ``t`` over ``h`` [s]."""
        self._call("doStep", currentCommunicationPoint=t, communicationStepSize=h)

    def reset(self) -> None:
        """Back to the instantiated state (a fresh instance needs no reset)."""
        if not self._fresh:
            self._call("reset")
        self._fresh = True
        self._initialized = False

    def get_state(self):
        """The FMU's state (``fmi2GetFMUstate`` / ``fmi3GetFMUState``)."""
        return self._call("getFMUstate" if self.fmi_version == 2 else "getFMUState")

    def set_state(self, state) -> None:
        self._call("setFMUstate" if self.fmi_version == 2 else "setFMUState", state)

    def free_state(self, state) -> None:
        self._call("freeFMUstate" if self.fmi_version == 2 else "freeFMUState", state)

    def terminate(self) -> None:
        if self._initialized:
            self._initialized = False
            self._call("terminate")

    def close(self) -> None:
        """Terminate (if initialised) and free the instance; remove the unpacked FMU."""
        if self._closed:
            return
        self._closed = True
        try:
            self.terminate()
        except FMUError as exc:
            # an instance in the error state may refuse to terminate; free it all the same
            self.logger.warning("terminate before freeing failed: %s", exc)
        try:
            self.fmu.freeInstance()
        finally:
            self._remove_unzip()

    def _remove_unzip(self):
        if self._unzip is not None:
            shutil.rmtree(self._unzip, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ hot path

    def real_io(self, outputs, inputs) -> "RealIO":
        """Preallocated per-step access: read ``outputs``, write ``inputs`` and step."""
        return RealIO(self, self.refs(outputs), self.refs(inputs))


class RealIO:
    """Per-step calls through the FMU's C functions and preallocated ctypes arrays.

    ``read(row)`` copies the outputs into ``row``; ``step(t, h, values)`` sets the inputs
    and calls doStep. Both raise :class:`FMUError` on a status above WARNING.
    :meth:`bind` gives the same two calls on rows of the caller's tables, with no copy.

    Notes
    -----
    The functions are called without ctypes ``argtypes`` on arguments that are already
    ctypes objects (the buffers' pointers are updated in place): fmpy's declared
    prototypes convert every argument on every call, which costs about half a
    microsecond a call, as much as a getReal of the plant's outputs itself.
    """

    def __init__(self, host: FMUHost, out_vrs, in_vrs):
        self.host = host
        dll = host.fmu.dll
        # the same loaded library, fresh function objects without fmpy's argtypes
        raw = ctypes.CDLL(dll._name, handle=dll._handle)
        self._c = ctypes.c_void_p(host.fmu.component)
        prefix = "fmi2" if host.fmi_version == 2 else "fmi3"
        real = "Real" if host.fmi_version == 2 else "Float64"
        self._names = (f"{prefix}Get{real}", f"{prefix}Set{real}", f"{prefix}DoStep")
        self._get, self._set, self._do = (getattr(raw, name) for name in self._names)
        Vr, Real = ctypes.c_uint, ctypes.c_double
        self._n_out, self._n_in = len(out_vrs), len(in_vrs)
        self._vr_out = (Vr * self._n_out)(*out_vrs)
        self._vr_in = (Vr * self._n_in)(*in_vrs)
        self._buf_out = (Real * self._n_out)()
        self._buf_in = (Real * self._n_in)()
        self._out = np.ctypeslib.as_array(self._buf_out)
        self._in = np.ctypeslib.as_array(self._buf_in)
        self._t, self._h = ctypes.c_double(), ctypes.c_double()
        if host.fmi_version == 3:
            self._flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]
            self._step_args = (self._c, self._t, self._h, ctypes.c_bool(True),
                               *(ctypes.pointer(f) for f in self._flags))
            self._get_tail, self._set_tail = (ctypes.c_size_t(self._n_out),), (ctypes.c_size_t(self._n_in),)
        else:
            self._step_args = (self._c, self._t, self._h, ctypes.c_int(1))
            self._get_tail = self._set_tail = ()
        # read() and step() are bind() on one-row tables over the ctypes buffers
        self._read_0, self._step_0, _ = self.bind(self._out.reshape(1, -1), 0,
                                                  self._in.reshape(1, -1), native=False)

    def read(self, row) -> None:
        """Copy the outputs into ``row`` (shape (n_outputs,))."""
        self._read_0(0)
        row[:] = self._out

    def step(self, t: float, h: float, values) -> None:
        """Set the inputs to ``values`` and step from ``t`` over ``h`` [s]."""
        self._in[:] = values
        self._step_0(0, t, h)

    def bind(self, out_rows: np.ndarray, out_start: int, in_rows: np.ndarray,
             native: bool = True):
        """``read(k)``, ``step(k, t, h)`` and ``step_read(k, t, h)`` on rows of two tables,
        without copies.

        Parameters
        ----------
        out_rows : ndarray, shape (n, m), C-contiguous float64
            ``read(k)`` writes the outputs into ``out_rows[k, out_start:out_start + n_outputs]``.
        out_start : int
        in_rows : ndarray, shape (n, n_inputs), C-contiguous float64
            ``step(k, t, h)`` sets the inputs to ``in_rows[k]`` and steps from ``t`` over ``h`` [s].
        native : bool
            ``step_read(k, t, h)``, which is ``step(k, t, h)`` then ``read(k + 1)``, makes
            the three FMI calls in one call of the native library
            (``fmu_src/c/fmi_exchange.c``) when it is available; False: always from Python.

        The functions hold references to the tables.
        """
        for name, arr, width in (("out_rows", out_rows, out_start + self._n_out),
                                 ("in_rows", in_rows, self._n_in)):
            if (not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 2
                    or not arr.flags.c_contiguous or arr.shape[1] < width):
                raise ValueError(f"RealIO.bind: {name} must be a C-contiguous float64 table "
                                 f"with at least {width} columns")
        get, get_name, host = self._get, self._names[0], self.host
        out_ptr, in_ptr = ctypes.c_void_p(), ctypes.c_void_p()
        get_args = (self._c, self._vr_out, ctypes.c_size_t(self._n_out), out_ptr, *self._get_tail)
        set_args = (self._c, self._vr_in, ctypes.c_size_t(self._n_in), in_ptr, *self._set_tail)
        out_base = out_rows.ctypes.data + out_start * 8
        out_stride, in_base, in_stride = out_rows.strides[0], in_rows.ctypes.data, in_rows.strides[0]
        n_out_rows, n_in_rows = len(out_rows), len(in_rows)

        def read(k: int) -> None:
            if not 0 <= k < n_out_rows:
                raise IndexError(f"row {k} outside the output table of {n_out_rows} rows")
            out_ptr.value = out_base + k * out_stride
            mark = host._logged
            status = get(*get_args)
            if status > WARNING:
                raise host.failure(get_name, status, mark)

        set_, do, step_args, t_arg, h_arg = self._set, self._do, self._step_args, self._t, self._h
        set_name, do_name = self._names[1:]

        def step(k: int, t: float, h: float) -> None:
            if not 0 <= k < n_in_rows:
                raise IndexError(f"row {k} outside the input table of {n_in_rows} rows")
            in_ptr.value = in_base + k * in_stride
            mark = host._logged
            status = set_(*set_args)
            if status > WARNING:
                raise host.failure(set_name, status, mark, f" at t = {t:.6g} s")
            t_arg.value = t
            h_arg.value = h
            status = do(*step_args)
            if status > WARNING:
                raise host.failure(do_name, status, mark, f" at t = {t:.6g} s")

        def pair_error(k):
            return IndexError(f"rows {k}, {k + 1} outside the input table of {n_in_rows} "
                              f"rows or the output table of {n_out_rows}")

        exchange = _exchange(self) if native else None
        if exchange is None:
            def step_read(k: int, t: float, h: float) -> None:
                if not (0 <= k < n_in_rows and k + 1 < n_out_rows):
                    raise pair_error(k)
                step(k, t, h)
                read(k + 1)
        else:
            call, struct = exchange
            status = ctypes.c_int()
            args = (ctypes.pointer(struct), in_ptr, t_arg, h_arg, out_ptr, ctypes.pointer(status))
            failed_name = (None, set_name, do_name, get_name)

            def step_read(k: int, t: float, h: float) -> None:
                if not (0 <= k < n_in_rows and k + 1 < n_out_rows):
                    raise pair_error(k)
                in_ptr.value = in_base + k * in_stride
                out_ptr.value = out_base + (k + 1) * out_stride
                t_arg.value = t
                h_arg.value = h
                mark = host._logged
                failed = call(*args)
                if failed:
                    raise host.failure(failed_name[failed], status.value, mark,
                                       f" at t = {t:.6g} s" if failed < 3 else "")

        read.tables = step.tables = step_read.tables = (out_rows, in_rows)
        return read, step, step_read


class _Fmi2Exchange(ctypes.Structure):
    """``Rvm1Fmi2Exchange`` of fmu_src/c/fmi_exchange.c."""
    _fields_ = [("instance", ctypes.c_void_p), ("set", ctypes.c_void_p), ("step", ctypes.c_void_p),
                ("get", ctypes.c_void_p), ("vr_in", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("vr_out", ctypes.c_void_p), ("n_out", ctypes.c_size_t)]


class _Fmi3Exchange(_Fmi2Exchange):
    """``Rvm1Fmi3Exchange``: the FMI 2.0 fields, then doStep's output arguments."""
    _fields_ = [("flags", ctypes.c_bool * 3), ("last_successful_time", ctypes.c_double)]


def _exchange(io: RealIO):
    """The native library's one-call set/doStep/get for ``io`` (function, struct), or None
    without the library (the three calls are then made from Python)."""
    from rvm1.native import library
    lib = library()
    if lib is None:
        return None
    raw = ctypes.CDLL(lib._name, handle=lib._handle)
    if io.host.fmi_version == 2:
        struct, call = _Fmi2Exchange(), raw.rvm1_fmi2_set_step_get
    else:
        struct, call = _Fmi3Exchange(), raw.rvm1_fmi3_set_step_get
    address = lambda fn: ctypes.cast(fn, ctypes.c_void_p).value  # noqa: E731
    struct.instance = io._c.value
    struct.set, struct.step, struct.get = address(io._set), address(io._do), address(io._get)
    struct.vr_in, struct.n_in = ctypes.addressof(io._vr_in), io._n_in
    struct.vr_out, struct.n_out = ctypes.addressof(io._vr_out), io._n_out
    struct.keep = io        # the value-reference arrays live as long as the struct
    return call, struct
