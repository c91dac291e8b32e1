"""Native model terms: G(q), M(q) and inverse dynamics of any parameter set, in C.

The library is compiled from the FMU's own C sources (the model's, ``control.c``, the
exported API ``native_api.c`` and the Python loop's FMI helper ``fmi_exchange.c``; see
``fmu_src/c/README.md``) by the system compiler into
the build folder (:func:`rvm1.artifacts.build_dir`), once per version of the sources, and
loaded with ctypes. The Python model (:mod:`rvm1.dynamics`) stays the reference; the tests
compare the two.

Without a C compiler (or if the build fails) :func:`library` returns None after one
logged warning, and :func:`model_terms` falls back to the Python model.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from . import dynamics
from .artifacts import build_dir
from .fmu_interface import BY_NAME, VARIABLES, start_values
from .atomic import atomic_write
from .c_compile import CFLAGS, NativeBuildError, compile_binary
from .native_build import MODEL_SOURCES, c_source_dir, generate_header
from .parameters import Robot, load

__all__ = ["NativeError", "NativeModel", "library", "library_path", "model_terms", "values_array"]

log = logging.getLogger(__name__)

#: C files of the native library (the closed loop, the model terms, and the one-call
#: set/doStep/get of the Python loop, ``fmi_exchange.c``).
LIB_SOURCES = MODEL_SOURCES + ("control.c", "loop.c", "native_api.c", "fmi_exchange.c")
_HEADERS = ("model.h", "rvm1_controllers.h", "control.h", "loop.h", "fmi_exchange.h")
_dp = ctypes.POINTER(ctypes.c_double)
_MSG = 1024


class NativeError(RuntimeError):
    """The native library cannot be built or refused its input; the message says why."""


def values_array(robot: Robot, **start) -> np.ndarray:
    """The FMU variable table of ``robot`` as an array by value reference.

    ``start`` goes to :func:`rvm1.fmu_interface.start_values` (``q0``, ``qd0``, ``h_max``);
    inputs and outputs are zero.
    """
    values = np.zeros(len(VARIABLES))
    for name, value in start_values(robot, **start).items():
        values[BY_NAME[name].vr] = value
    return values


def source_digest(extra=(), flags=CFLAGS) -> str:
    """Digest of what a build of the library's sources (and ``extra``) with ``flags`` reads."""
    src = c_source_dir()
    h = hashlib.sha256(repr(tuple(flags)).encode())
    for name in LIB_SOURCES + _HEADERS + tuple(extra):
        h.update((src / name).read_bytes())
    h.update(repr([(v.name, v.vr, v.causality) for v in VARIABLES]).encode())
    return h.hexdigest()[:16]


def write_library_sources(folder: Path, extra=()) -> None:
    """The library's C files and headers, the ``extra`` ones of ``fmu_src/c`` and the
    generated ``rvm1_variables.h`` (value references only: the parameter values come at
    run time, so one build serves every set) into ``folder``."""
    src = c_source_dir()
    for name in LIB_SOURCES + _HEADERS + tuple(extra):
        (folder / name).write_bytes((src / name).read_bytes())
    (folder / "rvm1_variables.h").write_text(
        generate_header(start_values(load("cad")), "{native-library}", "any"))


def library_path(out_dir=None) -> Path:
    """Where the library of the current sources is (or would be) built."""
    out_dir = build_dir() if out_dir is None else Path(out_dir)
    return out_dir / f"librvm1_native_{source_digest()}.so"


def build_library(out_dir=None) -> Path:
    """Compile the native library (if not built yet) and return its path.

    The header of value references is generated from :data:`VARIABLES`
    (:func:`write_library_sources`); the compile step is every C build's
    (:func:`rvm1.c_compile.compile_binary`, with :data:`CFLAGS`). Written whole under its
    name (:mod:`rvm1.atomic`), so concurrent builds (sweep workers) never see a partial file.

    Raises
    ------
    NativeError
        No C compiler, or compilation failed (with the compiler's output).
    """
    path = library_path(out_dir)
    if path.is_file():
        return path
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise NativeError(f"C compiler {compiler!r} not found (set CC)")
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rvm1_lib_") as tmp:
        tmp = Path(tmp)
        write_library_sources(tmp)
        try:
            binary = compile_binary(compiler, tmp, LIB_SOURCES, tmp / path.name,
                                    "the native library", CFLAGS)
        except NativeBuildError as exc:
            raise NativeError(str(exc)) from None
        with atomic_write(path, "wb") as fh:
            fh.write(binary.read_bytes())
    return path


#: C types of the exported functions' arguments and results (anything with a * is a pointer).
_C_TYPES = {"void": None, "int": ctypes.c_int, "long": ctypes.c_long, "double": ctypes.c_double,
            "size_t": ctypes.c_size_t}
_EXPORTED = re.compile(r"RVM1_API\s+(\w+\s*\**)\s*(rvm1_\w+)\s*\(([^)]*)\)")


def _ctype(declaration: str, where: str):
    """The ctypes type of one C declaration (``const double *q``, ``long n``, ``size_t``)."""
    if "*" in declaration:
        return ctypes.c_char_p if declaration.split("*")[0].split()[-1] == "char" else ctypes.c_void_p
    words = [w for w in declaration.replace("const ", " ").split() if w]
    if not words or words[0] not in _C_TYPES:
        raise NativeError(f"{where}: C type {declaration!r} has no ctypes equivalent here")
    return _C_TYPES[words[0]]


def prototypes(source: str) -> dict:
    """``{name: (argtypes, restype)}`` of the ``RVM1_API`` functions defined in C ``source``:
    the ctypes prototypes come from the C definitions, not from a second copy of them."""
    out = {}
    for ret, name, args in _EXPORTED.findall(source):
        params = [a.strip() for a in args.split(",")]
        params = [] if params in ([""], ["void"]) else params
        out[name] = ([_ctype(a, name) for a in params], _ctype(ret, name))
    return out


def _declare(lib):
    for name, (args, res) in prototypes((c_source_dir() / "native_api.c").read_text()).items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    if lib.rvm1_n_variables() != len(VARIABLES):
        raise NativeError(f"native library has {lib.rvm1_n_variables()} variables, the table "
                          f"{len(VARIABLES)}")
    return lib


_LIBRARY: dict = {}


def library(required: bool = False):
    """The loaded native library (built on first use), or None if it cannot be built.

    Parameters
    ----------
    required : bool
        Raise :class:`NativeError` instead of returning None.
    """
    if "lib" not in _LIBRARY:
        try:
            _LIBRARY["lib"] = _declare(ctypes.CDLL(str(build_library())))
            _LIBRARY["error"] = None
        except (NativeError, OSError) as exc:
            _LIBRARY["lib"], _LIBRARY["error"] = None, str(exc)
            log.warning("native model library unavailable, using the Python model: %s", exc)
    if required and _LIBRARY["lib"] is None:
        raise NativeError(f"native library unavailable: {_LIBRARY['error']}")
    return _LIBRARY["lib"]


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


def _one_sample(x) -> bool:
    """Whether ``x`` is one sample as an array (the fast path; anything else is checked)."""
    return type(x) is np.ndarray and x.shape == (5,)


def _samples(x, what) -> np.ndarray:
    arr = np.ascontiguousarray(x, dtype=float)
    if arr.shape[-1:] != (5,):
        raise ValueError(f"{what}: expected shape (5,) or (n, 5), got {arr.shape}")
    return arr


class NativeModel:
    """The C model terms of one parameter set.

    Parameters
    ----------
    robot : Robot
        The parameter set (payload and friction included).
    values : ndarray, optional
        The FMU variable table to take the parameters from instead
        (:func:`values_array` of ``robot`` by default); the C checks validate it.

    Raises
    ------
    NativeError
        The library is unavailable, or the C checks refuse the parameters.

    Notes
    -----
    Every method takes one sample (shape (5,)) or many (shape (n, 5)) and returns the same
    leading shape. One sample of G costs about a microsecond (a ctypes call on
    preallocated buffers), against tens for :mod:`rvm1.dynamics`, and about half that
    through :meth:`gravity_kernel` (no result copy: a controller's per-step form); those
    buffers make an instance and its kernels unsafe to share between threads (make one
    per thread).
    """

    def __init__(self, robot: Robot, values=None):
        self.robot = robot
        self.lib = library(required=True)
        self._params = ctypes.create_string_buffer(self.lib.rvm1_params_size())
        msg = ctypes.create_string_buffer(_MSG)
        values = values_array(robot) if values is None else np.ascontiguousarray(values, dtype=float)
        if values.shape != (len(VARIABLES),):
            raise ValueError(f"values: expected {len(VARIABLES)} numbers (the FMU variable "
                             f"table), got shape {values.shape}")
        if self.lib.rvm1_params_init(self._params, _ptr(values), msg, _MSG) != 0:
            raise NativeError(f"parameter set {robot.name!r}: {msg.value.decode()}")
        self.params_ptr = ctypes.addressof(self._params)
        # One sample (a controller's call every step): preallocated buffers, read through
        # one struct pointer by C entries called without argtypes (argument conversion and
        # ndarray.ctypes cost microseconds, more than the C work).
        self._one = np.zeros((4, 5))            # q, qd, qdd, out
        self._q1, self._qd1, self._qdd1, self._out1 = self._one
        self._state1 = self._one[:2].reshape(-1)    # (q, qd): a view
        address = [_ptr(self._one) + 40 * i for i in range(4)]
        self._sample = _OneSample(self.params_ptr, *address)
        # a kernel outlives its instance: the struct it points to keeps what it addresses
        self._sample.keep = (self._params, self._one)
        raw = ctypes.CDLL(self.lib._name, handle=self.lib._handle)
        self._gravity_1 = raw.rvm1_gravity_one
        self._inverse_1 = raw.rvm1_inverse_dynamics_one
        self._sample_ptr = ctypes.pointer(self._sample)
        self._gravity_one = self.gravity_kernel()

    def gravity_kernel(self):
        """``G(q)`` of one sample, the per-step form: a function ``q -> G`` [N·m].

        ``q`` has shape (5,); the result is this instance's output buffer, valid until
        its next call of a kernel or one-sample method (copy it to keep it).
        """
        q_buf, out, fn, arg = self._q1, self._out1, self._gravity_1, self._sample_ptr

        def gravity(q):
            q_buf[...] = q
            fn(arg)
            return out
        return gravity

    def inverse_dynamics_kernel(self):
        """Inverse dynamics of one sample, the per-step form: ``(state, qdd) -> tau`` [N·m].

        ``state`` is ``(q, qd)`` stacked, shape (10,) [rad, rad/s] (a controller's input
        vector holds them adjacent), ``qdd`` shape (5,) [rad/s²]; the result is as
        :meth:`gravity_kernel`'s, this instance's buffer.
        """
        state_buf, qdd_buf, out = self._state1, self._qdd1, self._out1
        fn, arg = self._inverse_1, self._sample_ptr

        def inverse_dynamics(state, qdd):
            state_buf[...] = state
            qdd_buf[...] = qdd
            fn(arg)
            return out
        return inverse_dynamics

    def gravity(self, q) -> np.ndarray:
        """G(q) [N·m], shape (5,) or (n, 5)."""
        if _one_sample(q):
            return self._gravity_one(q).copy()
        q = _samples(q, "q")
        out = np.empty_like(q)
        self.lib.rvm1_gravity(self.params_ptr, q.size // 5, _ptr(q), _ptr(out))
        return out

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) [kg·m²], shape (5, 5) or (n, 5, 5)."""
        q = _samples(q, "q")
        out = np.empty(q.shape + (5,))
        self.lib.rvm1_mass_matrix(self.params_ptr, q.size // 5, _ptr(q), _ptr(out))
        return out

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """tau = M qdd + C qd + G + friction [N·m], shape (5,) or (n, 5)."""
        if _one_sample(q) and _one_sample(qd) and _one_sample(qdd):
            self._q1[...], self._qd1[...], self._qdd1[...] = q, qd, qdd
            self._inverse_1(self._sample_ptr)
            return self._out1.copy()
        q, qd, qdd = _samples(q, "q"), _samples(qd, "qd"), _samples(qdd, "qdd")
        if not q.shape == qd.shape == qdd.shape:
            raise ValueError(f"q, qd, qdd: shapes differ ({q.shape}, {qd.shape}, {qdd.shape})")
        out = np.empty_like(q)
        self.lib.rvm1_inverse_dynamics(self.params_ptr, q.size // 5, _ptr(q), _ptr(qd),
                                       _ptr(qdd), _ptr(out))
        return out


class _OneSample(ctypes.Structure):
    """``Rvm1OneSample`` of fmu_src/c/native_api.c: the parameters and the buffers' addresses."""
    _fields_ = [("p", ctypes.c_void_p), ("q", ctypes.c_void_p), ("qd", ctypes.c_void_p),
                ("qdd", ctypes.c_void_p), ("out", ctypes.c_void_p)]


class _PythonTerms:
    """:mod:`rvm1.dynamics` behind the :class:`NativeModel` methods (one sample)."""

    def __init__(self, robot):
        self.robot = robot

    def gravity(self, q):
        return dynamics.gravity(self.robot, q)

    def mass_matrix(self, q):
        return dynamics.mass_matrix(self.robot, q)

    def inverse_dynamics(self, q, qd, qdd):
        return dynamics.inverse_dynamics(self.robot, q, qd, qdd)

    def gravity_kernel(self):
        return self.gravity

    def inverse_dynamics_kernel(self):
        return lambda state, qdd: self.inverse_dynamics(state[:5], state[5:], qdd)


def model_terms(robot: Robot):
    """A :class:`NativeModel` of ``robot``, or the Python model if the library is unavailable."""
    if library() is None:
        return _PythonTerms(robot)
    return NativeModel(robot)
