"""The plants a run closes its loop on: the plant FMU (:class:`FMUPlant`) and the model.

Both have one interface, reusable across runs: ``reset(parameters, q0, qd0)`` (FMU start
values), ``read(row)`` (the outputs of :data:`~rvm1.controllers.signals.PLANT_OUTPUTS`
into a row), ``step(t, h, tau)``, ``close()`` (or ``with``), and ``bind`` (the same calls
on rows of a run's tables, the runner's hot path). :class:`ModelPlant`
integrates the model package directly (``rvm1.integrate.advance``), the FMU-free
reference of the same loop. :func:`fmu_path` finds (or builds) an FMU by kind.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rvm1 import artifacts
from rvm1.controllers.signals import PLANT_OUTPUTS, N
from rvm1.fmu_interface import BY_NAME, DEFAULT_H_MAX, VARIABLES, outputs, start_values
from rvm1.integrate import advance
from rvm1.parameters import Robot

from .host import FMUError, FMUHost
from .spec import ScenarioError

__all__ = ["FMU_KINDS", "FMUPlant", "ModelPlant", "fmu_path", "same_parameters"]

#: FMU kinds a spec may name instead of a path.
FMU_KINDS = artifacts.FMU_KINDS


def fmu_path(kind: str, build: bool = True) -> Path:
    """The FMU file of ``kind`` (``python``, ``native``: FMI 2.0) or a path; built if missing
    or built from other sources than the installed ones (:func:`rvm1.artifacts.is_current`).

    Only the default (``cad``) variant is needed: a run sets every parameter's start value.
    """
    if kind not in FMU_KINDS:
        path = Path(kind)
        if not path.is_file():
            raise ScenarioError(f"fmu: {kind!r} is neither one of {', '.join(FMU_KINDS)} nor an "
                                "existing FMU file")
        return path
    path = artifacts.build_dir() / artifacts.fmu_filename(kind)
    digest = artifacts.sources_digest() if build else None
    if not build or artifacts.is_current(path, digest):
        return path
    try:
        if kind == "python":
            from rvm1.fmu_build import build_python_fmu
            built = build_python_fmu(params="cad", out_dir=path.parent)
        else:
            from rvm1.native_build import build_native_fmu
            built = build_native_fmu(params="cad", out_dir=path.parent, fmi_version=2)
    except ImportError as exc:
        raise ScenarioError(f"fmu: {path} does not exist and the {kind} FMU builder is not "
                            f"available ({exc}); run `make fmu`") from None
    artifacts.mark_current(built, digest)
    return Path(built)


def same_parameters(a: Robot, b: Robot) -> bool:
    """Whether two parameter sets give the same plant (all FMU parameter values equal)."""
    return start_values(a) == start_values(b)


#: The torque inputs, by name.
TAU_NAMES = tuple(f"tau[{i + 1}]" for i in range(N))


def _interface_mismatch(md) -> list:
    """Names of the plant interface's variables the modelDescription ``md`` lacks or
    declares with another causality."""
    have = {v.name: v.causality for v in md.modelVariables}
    want = {name: "input" for name in TAU_NAMES}
    want.update({name: "output" for name in PLANT_OUTPUTS.names})
    want.update({v.name: "parameter" for v in VARIABLES if v.causality == "parameter"})
    return [name for name, causality in want.items() if have.get(name) != causality]


class FMUPlant:
    """One instantiated plant FMU (FMI 2.0 or 3.0 co-simulation), reusable across runs.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file: any FMU with the plant's interface, by name (the inputs
        ``tau[1..5]``, the outputs of :data:`~rvm1.controllers.signals.PLANT_OUTPUTS`,
        the parameters of :mod:`rvm1.fmu_interface`); its own value references are used.
    instance_name : str
        Also names the logger of the FMU's messages, ``rvm1.fmu.<instance_name>``.

    Notes
    -----
    The hot path goes through :meth:`rvm1.scenarios.host.FMUHost.real_io` (the FMU's C
    functions, preallocated ctypes arrays, no per-step allocation): :meth:`read` fills a
    row with the outputs of :data:`~rvm1.controllers.signals.PLANT_OUTPUTS`, :meth:`step`
    sets ``tau`` and calls doStep; a failed call raises
    :class:`~rvm1.scenarios.host.FMUError` (a ``RuntimeError``) quoting the FMU's log.
    """

    kind = "fmu"

    def __init__(self, fmu_path, instance_name: str = "rvm1"):
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise ScenarioError(f"fmu: no such file {self.path}")
        try:
            # pythonfmu forwards the FMU's messages only while loggingOn is true (README,
            # "Faults and limits"); its slave logs warnings and errors only, so on is cheap
            # (None: FMUHost decides from the modelDescription it reads, read once)
            self.host = FMUHost(self.path, instance_name, logging_on=None)
        except FMUError as exc:
            raise ScenarioError(str(exc)) from None
        wrong = _interface_mismatch(self.host.md)
        if wrong:
            self.host.close()
            raise ScenarioError(f"fmu: {self.path} does not have the rvm1 plant's interface "
                                f"(missing or of another causality: {', '.join(wrong[:5])}"
                                f"{' ...' if len(wrong) > 5 else ''})")
        self._io = self.host.real_io(PLANT_OUTPUTS.names, TAU_NAMES)
        self.read, self.step = self._io.read, self._io.step

    def reset(self, parameters: dict | None = None, q0=None, qd0=None,
              start_time: float = 0.0) -> None:
        """Reset (after the first use), set start values, initialise.

        Parameters
        ----------
        parameters : dict, optional
            ``{FMU variable name: value}``, e.g. ``fmu_interface.start_values(robot)``.
        q0, qd0 : array_like, shape (5,), optional
            Initial joint angles [rad] / velocities [rad/s] (override ``parameters``).
        start_time : float
            Time of the first communication point [s].
        """
        values = dict(parameters or {})
        for key, vec in (("q0", q0), ("qd0", qd0)):
            if vec is not None:
                values.update({f"{key}[{i + 1}]": float(x) for i, x in enumerate(vec)})
        unknown = [k for k in values if k not in BY_NAME or BY_NAME[k].causality == "output"]
        if unknown:
            raise ScenarioError(f"FMUPlant.reset: not a parameter or input of the plant FMU: "
                                f"{', '.join(unknown)}")
        self.host.reset()
        self.host.initialize(values, start_time)

    def bind(self, names, out_rows, out_start: int, in_rows, copies=()):
        """Per-step calls on tables: ``read(k)``, ``step(k, t, h)`` and ``step_read(k, t, h)``
        (``step`` then ``read(k + 1)``, one native call: the runner's hot path).

        Parameters
        ----------
        names : sequence of str
            Plant outputs (names of :data:`~rvm1.controllers.signals.PLANT_OUTPUTS`)
            ``read(k)`` writes into ``out_rows[k, out_start:out_start + len(names)]``.
        out_rows : ndarray, shape (n, m), C-contiguous float64
        out_start : int
        in_rows : ndarray, shape (n, 5), C-contiguous float64
            ``step(k, t, h)`` sets ``tau`` to ``in_rows[k]`` [N·m] and steps from ``t`` over ``h`` [s].
        copies : sequence of (int, int)
            ``(dst, src)`` columns: after each read into row ``k``,
            ``out_rows[k, dst] = out_rows[k, src]``.
        """
        io = self.host.real_io(list(names), TAU_NAMES)
        return io.bind(out_rows, out_start, in_rows, copies=copies)

    def close(self) -> None:
        """Terminate and free the instance; remove the unpacked FMU."""
        self.host.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ModelPlant:
    """The same plant without an FMU: ``rvm1.integrate.advance`` on a :class:`Robot`.

    Same interface as :class:`FMUPlant`; ``reset(parameters=...)`` rebuilds the robot from
    FMU start values (``fmu_interface.robot_from_values``), so a run is identical.
    """

    kind = "model"
    _SLICES = {g: PLANT_OUTPUTS.find(g) for g in PLANT_OUTPUTS.groups}
    _NO_TAU = np.zeros(N)     # no output read here depends on the torque (only qdd does)

    def __init__(self, robot: Robot | None = None):
        self.robot = robot
        self.h_max = DEFAULT_H_MAX

    def reset(self, parameters: dict | None = None, q0=None, qd0=None,
              start_time: float = 0.0) -> None:
        from rvm1.fmu_interface import robot_from_values
        if self.robot is None and not parameters:
            raise ScenarioError("ModelPlant.reset: no robot given and no parameters to build one")
        values = start_values(self.robot) if self.robot is not None else {}
        values.update(parameters or {})
        self.robot = robot_from_values(values, name="model")
        self.h_max = values["h_max"]
        self.q = np.array([values[f"q0[{i + 1}]"] for i in range(N)]) if q0 is None else np.array(q0, float)
        self.qd = np.array([values[f"qd0[{i + 1}]"] for i in range(N)]) if qd0 is None else np.array(qd0, float)

    def read(self, row) -> None:
        """The FMU's outputs at the current state (``fmu_interface.outputs``) into ``row``."""
        values = outputs(self.robot, self.q, self.qd, self._NO_TAU, self._SLICES)
        for group, where in self._SLICES.items():
            row[where] = values[group]

    def step(self, t: float, h: float, tau) -> None:
        self.q, self.qd = advance(self.robot, self.q, self.qd, tau, h, self.h_max)

    def bind(self, names, out_rows, out_start: int, in_rows, copies=()):
        """``read(k)``, ``step(k, t, h)``, ``step_read(k, t, h)`` on tables, as :meth:`FMUPlant.bind`."""
        cols = [PLANT_OUTPUTS.index(name) for name in names]
        where = slice(out_start, out_start + len(cols))
        row = np.empty(len(PLANT_OUTPUTS))
        dst, src = ([pair[i] for pair in copies] for i in (0, 1))

        def read(k):
            self.read(row)
            out_rows[k, where] = row[cols]
            if dst:
                out_rows[k, dst] = out_rows[k, src]

        def step(k, t, h):
            self.step(t, h, in_rows[k])

        def step_read(k, t, h):
            step(k, t, h)
            read(k + 1)
        return read, step, step_read

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
