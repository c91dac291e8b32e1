"""The per-step FMI calls of a sampled loop: :class:`RealIO` (from :meth:`FMUHost.real_io`).

Reads of outputs, sets of inputs and ``doStep`` through the FMU's own C functions on
preallocated ctypes arguments, FMI 2.0 and 3.0 alike, and :meth:`RealIO.bind`: the same
calls on rows of a run's tables, with set/doStep/get of a step in one call of the native
library (``fmu_src/c/fmi_exchange.c``) when it is available.
"""

from __future__ import annotations

import ctypes

import numpy as np

from .fmi_status import WARNING

__all__ = ["RealIO", "exchange_struct"]


class RealIO:
    """Per-step calls through the FMU's C functions and preallocated ctypes arrays.

    ``host`` is the :class:`~rvm1.scenarios.host.FMUHost` of an instantiated FMU.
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

    def __init__(self, host, out_vrs, in_vrs):
        self.host = host
        dll = host.fmu.dll
        # the same loaded library, fresh function objects without fmpy's argtypes
        raw = ctypes.CDLL(dll._name, handle=dll._handle)
        self._c = ctypes.c_void_p(host.fmu.component)
        prefix = "fmi2" if host.fmi_version == 2 else "fmi3"
        real = "Real" if host.fmi_version == 2 else "Float64"
        #: the FMU's get, set and doStep functions' names, in the words of its FMI version
        self.function_names = (f"{prefix}Get{real}", f"{prefix}Set{real}", f"{prefix}DoStep")
        self._get, self._set, self._do = (getattr(raw, name) for name in self.function_names)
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
             native: bool = True, copies=()):
        """``read(k)``, ``step(k, t, h)`` and ``step_read(k, t, h)`` on rows of two tables,
        without copies of the rows.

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
        copies : sequence of (int, int)
            ``(dst, src)`` columns of ``out_rows``: after each read into row ``k``,
            ``out_rows[k, dst] = out_rows[k, src]`` (in C with the native call).

        The functions hold references to the tables.
        """
        for name, arr, width in (("out_rows", out_rows, out_start + self._n_out),
                                 ("in_rows", in_rows, self._n_in)):
            if (not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 2
                    or not arr.flags.c_contiguous or arr.shape[1] < width):
                raise ValueError(f"RealIO.bind: {name} must be a C-contiguous float64 table "
                                 f"with at least {width} columns")
        get, get_name, host = self._get, self.function_names[0], self.host
        out_ptr, in_ptr = ctypes.c_void_p(), ctypes.c_void_p()
        get_args = (self._c, self._vr_out, ctypes.c_size_t(self._n_out), out_ptr, *self._get_tail)
        set_args = (self._c, self._vr_in, ctypes.c_size_t(self._n_in), in_ptr, *self._set_tail)
        out_base = out_rows.ctypes.data + out_start * 8
        out_stride, in_base, in_stride = out_rows.strides[0], in_rows.ctypes.data, in_rows.strides[0]
        n_out_rows, n_in_rows = len(out_rows), len(in_rows)
        dst, src = (np.array([pair[i] for pair in copies], dtype=np.intc).reshape(-1)
                    for i in (0, 1))
        if np.any((dst < 0) | (dst >= out_rows.shape[1]) | (src < 0) | (src >= out_rows.shape[1])):
            raise ValueError(f"RealIO.bind: copies {list(copies)} name columns outside the "
                             f"{out_rows.shape[1]} of out_rows")
        set_, do, step_args, t_arg, h_arg = self._set, self._do, self._step_args, self._t, self._h
        set_name, do_name = self.function_names[1:]

        def call(fn, args, name, where=""):
            mark = host.log_mark()
            status = fn(*args)
            if status > WARNING:
                raise host.failure(name, status, mark, where)

        def read(k: int) -> None:
            if not 0 <= k < n_out_rows:
                raise IndexError(f"row {k} outside the output table of {n_out_rows} rows")
            out_ptr.value = out_base + k * out_stride
            call(get, get_args, get_name)
            if dst.size:
                out_rows[k, dst] = out_rows[k, src]

        def step(k: int, t: float, h: float) -> None:
            if not 0 <= k < n_in_rows:
                raise IndexError(f"row {k} outside the input table of {n_in_rows} rows")
            in_ptr.value = in_base + k * in_stride
            call(set_, set_args, set_name, f" at t = {t:.6g} s")
            t_arg.value = t
            h_arg.value = h
            call(do, step_args, do_name, f" at t = {t:.6g} s")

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
            step_row, struct = exchange
            # row numbers are C ints: rows beyond 2**31 (terabytes) would be refused
            rows = _Rows(ctypes.addressof(struct), in_base, in_stride, min(n_in_rows, 2**31 - 1),
                         out_base, out_stride, min(n_out_rows, 2**31 - 1))
            # the C counts columns from the first output column
            copied = [np.ascontiguousarray(c - out_start, dtype=np.intc) for c in (dst, src)]
            rows.n_copies = dst.size
            rows.copy_dst, rows.copy_src = (c.ctypes.data for c in copied)
            rows.keep = struct, out_rows, in_rows, copied     # what its addresses point into
            rows_ptr = ctypes.pointer(rows)
            failed_name = (None, set_name, do_name, get_name)

            def step_read(k: int, t: float, h: float) -> None:
                if k >> 31:     # negative, or beyond the C int (ctypes would truncate it)
                    raise pair_error(k)
                rows.t = t
                rows.h = h
                mark = host.log_mark()
                failed = step_row(rows_ptr, k)
                if failed:
                    if failed < 0:
                        raise pair_error(k)
                    raise host.failure(failed_name[failed], rows.status, mark,
                                       f" at t = {t:.6g} s" if failed < 3 else "")

        read.tables = step.tables = step_read.tables = (out_rows, in_rows)
        return read, step, step_read


class _Rows(ctypes.Structure):
    """``Rvm1Rows`` of fmu_src/c/fmi_exchange.c: the tables of one :meth:`RealIO.bind`."""
    _fields_ = [("exchange", ctypes.c_void_p), ("in_base", ctypes.c_void_p),
                ("in_stride", ctypes.c_ssize_t), ("n_in_rows", ctypes.c_int),
                ("out_base", ctypes.c_void_p), ("out_stride", ctypes.c_ssize_t),
                ("n_out_rows", ctypes.c_int), ("t", ctypes.c_double), ("h", ctypes.c_double),
                ("status", ctypes.c_int), ("n_copies", ctypes.c_int),
                ("copy_dst", ctypes.c_void_p), ("copy_src", ctypes.c_void_p)]


class _Fmi2Exchange(ctypes.Structure):
    """``Rvm1Fmi2Exchange`` of fmu_src/c/fmi_exchange.h."""
    _fields_ = [("instance", ctypes.c_void_p), ("set", ctypes.c_void_p), ("step", ctypes.c_void_p),
                ("get", ctypes.c_void_p), ("vr_in", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("vr_out", ctypes.c_void_p), ("n_out", ctypes.c_size_t), ("status", ctypes.c_int)]


class _Fmi3Exchange(_Fmi2Exchange):
    """``Rvm1Fmi3Exchange``: the FMI 2.0 fields, then doStep's output arguments."""
    _fields_ = [("flags", ctypes.c_bool * 3), ("last_successful_time", ctypes.c_double)]


def exchange_struct(io: RealIO) -> ctypes.Structure:
    """``Rvm1Fmi2Exchange`` / ``Rvm1Fmi3Exchange`` (fmu_src/c/fmi_exchange.h) of ``io``:
    the instance, the FMU's own set/doStep/get functions and the value references, for
    the native library's calls through them. The struct keeps ``io`` alive."""
    struct = _Fmi2Exchange() if io.host.fmi_version == 2 else _Fmi3Exchange()
    address = lambda fn: ctypes.cast(fn, ctypes.c_void_p).value  # noqa: E731
    struct.instance = io._c.value
    struct.set, struct.step, struct.get = address(io._set), address(io._do), address(io._get)
    struct.vr_in, struct.n_in = ctypes.addressof(io._vr_in), io._n_in
    struct.vr_out, struct.n_out = ctypes.addressof(io._vr_out), io._n_out
    struct.keep = io        # the value-reference arrays live as long as the struct
    return struct


def _exchange(io: RealIO):
    """The native library's one-call set/doStep/get on table rows for ``io`` (function of
    (:class:`_Rows` pointer, k), struct), or None without the library (the three calls
    are then made from Python)."""
    from rvm1.native import library
    lib = library()
    if lib is None:
        return None
    raw = ctypes.CDLL(lib._name, handle=lib._handle)
    call = raw.rvm1_fmi2_step_row if io.host.fmi_version == 2 else raw.rvm1_fmi3_step_row
    return call, exchange_struct(io)
