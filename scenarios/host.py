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
* :meth:`FMUHost.real_io` gives the hot path of a sampled loop
  (:mod:`rvm1.scenarios.fmi_rows`): preallocated ctypes arrays and the FMU's own C
  functions, no per-step allocation.
"""

from __future__ import annotations

import logging
import shutil
from collections import deque
from pathlib import Path

import numpy as np

from .fmi_rows import RealIO
from .fmi_status import DISCARD, ERROR, FATAL, OK, STATUS_NAMES, WARNING

__all__ = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "STATUS_NAMES", "FMUError",
           "FMUHost"]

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

    def log_mark(self) -> int:
        """A mark of the log's position: :meth:`failure` quotes the messages after it."""
        return self._logged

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

    def real_io(self, outputs, inputs):
        """Preallocated per-step access: read ``outputs``, write ``inputs`` and step
        (:class:`rvm1.scenarios.fmi_rows.RealIO`)."""
        return RealIO(self, self.refs(outputs), self.refs(inputs))
