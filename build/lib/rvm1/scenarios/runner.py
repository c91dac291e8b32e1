"""Co-simulation of a python-control controller with the plant FMU (fmpy, FMI 2.0).

Public API (used by the CLI and by the sweeps):

* :class:`RunSpec` - one run, a picklable dataclass (plant FMU and parameter set,
  controller factory and parameters, the controller's model set, poses, reference,
  duration, step ...).
* :class:`FMUPlant` - one instantiated plant FMU, reusable across runs:
  ``FMUPlant(path)``, ``.reset(parameters, q0, qd0)``, ``.close()`` (or ``with``).
  :class:`ModelPlant` has the same interface and integrates the model package directly
  (``rvm1.integrate.advance``), the FMU-free reference of the same loop.
* :func:`run` - ``run(spec, plant=None, progress=False) -> RunResult``.
* :data:`METRIC_NAMES` - the keys of ``RunResult.metrics``.

A communication step at sample ``k`` (``t_k = start_time + k h``): read the plant outputs
(q, qd, p, rpy, G at ``t_k``), evaluate the controller output ``tau_k``, set it, step the
plant over ``[t_k, t_k + h]`` with ``tau_k`` held, advance the controller state. Samples
``k = 0 .. n`` are recorded (``n = round(duration / h)``), the last one without a step.

Before the loop the sampled loop is checked (MODEL_CARD §6): with the torque held over
``h``, joint ``j`` needs ``h < 2 M_jj / K_v,j``, M the plant's mass matrix at the initial
configuration and ``K_v = -d tau / d qd`` from the controller's linearisation (``Kd``
for the PD family). A step that fails it is refused with the numbers.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rvm1 import dynamics
from rvm1.controllers import ControllerError, LAYOUT, Sampled, make_controller, velocity_gain
from rvm1.fmu_interface import BY_NAME, DEFAULT_H_MAX, VARIABLES, start_values, vrs
from rvm1.integrate import advance
from rvm1.kinematics import UnreachableError, frames, rpy_from_rotation, tool_position_closed_form
from rvm1.parameters import ParameterError, Robot, load

from .references import REFERENCE_KINDS, Pose, reference

__all__ = [
    "ScenarioError",
    "SampledLoopError",
    "Pose",
    "RunSpec",
    "RunResult",
    "FMUPlant",
    "ModelPlant",
    "METRIC_NAMES",
    "FMU_KINDS",
    "run",
    "check_spec",
    "check_sampled_loop",
    "fmu_path",
    "build_dir",
    "same_parameters",
]

N = 5
_JOINT = ("phi1 (waist)", "theta2 (shoulder)", "theta3 (elbow)", "theta4 (wrist pitch)",
          "theta5 (wrist roll)")

#: Metrics of a run (``RunResult.metrics`` keys). Joint errors e = q_ref - q [rad], tool
#: error = |p_ref - p| with p_ref the tool point at q_ref [m], settling time [s] after
#: the start of the motion (NaN: not settled within the run), peak |tau| [N·m].
METRIC_NAMES = (
    ("rms_joint_error", "max_joint_error")
    + tuple(f"rms_joint_error[{i + 1}]" for i in range(N))
    + tuple(f"max_joint_error[{i + 1}]" for i in range(N))
    + ("final_joint_error", "rms_tool_error", "max_tool_error", "final_tool_error",
       "settling_time")
    + tuple(f"peak_torque[{i + 1}]" for i in range(N))
    + ("diverged",)
)

#: FMU kinds a spec may name instead of a path.
FMU_KINDS = ("python", "native")
_FMU_FILES = {"python": "RVM1Plant.fmu", "native": "RVM1Plant_native_fmi2.fmu"}

#: Plant outputs read every step, in this order (21 values).
_OUTPUT_GROUPS = ("q", "qd", "p", "rpy", "G")
_OUT_NAMES = tuple(f"{g}[{i + 1}]" for g in _OUTPUT_GROUPS for i in range(3 if g in ("p", "rpy") else N))
_SLICE = {"q": slice(0, 5), "qd": slice(5, 10), "p": slice(10, 13), "rpy": slice(13, 16),
          "G": slice(16, 21)}


class ScenarioError(ValueError):
    """A scenario or run cannot be set up; the message names the file/field and the fix."""


class SampledLoopError(ScenarioError):
    """The communication step is too long for the controller's velocity gains."""


# --------------------------------------------------------------------------- spec

@dataclass
class RunSpec:
    """One co-simulation run (picklable; every field plain data).

    Attributes
    ----------
    name : str
        Run label (figures, CSV file names, summary rows).
    plant_params : str or Robot
        Plant parameter set: shipped name (``cad``, ``solid``), TOML path, or a
        :class:`~rvm1.parameters.Robot` (e.g. a perturbed one in a sweep). Its values
        are set as the FMU's parameter start values, so one FMU serves every set.
    controller : str
        Shipped factory (``pd_gravity``, ``pid_gravity``, ``computed_torque``, ``lqr``)
        or ``package.module:factory``.
    controller_params : dict
        Keyword parameters of the factory (gains as lists of 5 numbers).
    controller_model : str or None
        Parameter set the controller's model uses (gravity compensation, inverse
        dynamics); None: the plant's set.
    fmu : str
        ``"python"`` (pythonfmu FMU), ``"native"`` (C FMU, FMI 2.0) or a path to an FMU.
    initial, final : Pose
        Tool poses: position [m], roll-pitch-yaw [deg]. The plant starts at rest at the
        initial pose (IK, branch ``elbow``) unless ``q0`` is given.
    reference : str
        ``"quintic"``, ``"cartesian"`` or ``"step"`` (:mod:`rvm1.scenarios.references`).
    move_time : float
        Duration of the motion [s] (quintic / cartesian).
    start : float
        Time the motion starts [s] (held before).
    duration : float
        Simulated time [s].
    step : float
        Communication step h [s].
    elbow : str
        IK branch, ``"up"`` or ``"down"``.
    h_max : float
        Longest internal RK4 step of the plant [s].
    q0 : tuple or None
        Plant initial joint angles [rad] (default: the initial pose's IK).
    settle_fraction, settle_floor : float
        Settling band of joint j: ``max(settle_fraction |dq_j|, settle_floor)`` [rad]
        about the final reference, dq the joint's total move.
    divergence_limit : float
        A joint error beyond this [rad] (or a non-finite value) stops the run as diverged.
    check_step : bool
        Refuse a step that fails the sampled-loop estimate (False: run anyway, e.g. to
        watch the divergence; the run still stops when it diverges).
    source : str
        Where the spec came from (scenario file and run), for messages.
    """

    name: str = "run"
    plant_params: str = "cad"
    controller: str = "pd_gravity"
    controller_params: dict = field(default_factory=dict)
    controller_model: str | None = None
    fmu: str = "native"
    initial: Pose = field(default_factory=lambda: Pose((0.250, 0.0, 0.050), (180.0, 0.0, 0.0)))
    final: Pose = field(default_factory=lambda: Pose((0.150, 0.250, -0.050), (180.0, 0.0, 45.0)))
    reference: str = "quintic"
    move_time: float = 1.0
    start: float = 0.0
    duration: float = 1.5
    step: float = 1e-4
    elbow: str = "up"
    h_max: float = DEFAULT_H_MAX
    q0: tuple | None = None
    settle_fraction: float = 0.02
    settle_floor: float = 1e-3
    divergence_limit: float = math.pi
    check_step: bool = True
    source: str = ""

    def replace(self, **changes) -> "RunSpec":
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _positive(spec, name):
    value = getattr(spec, name)
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ScenarioError(f"{name}: expected a finite number > 0, got {value!r}")


def check_spec(spec: RunSpec) -> None:
    """Raise :class:`ScenarioError` naming the field of the first invalid value."""
    for name in ("duration", "step", "move_time", "h_max", "divergence_limit", "settle_floor"):
        _positive(spec, name)
    if not (isinstance(spec.start, (int, float)) and math.isfinite(spec.start) and spec.start >= 0):
        raise ScenarioError(f"start: expected a finite number >= 0 [s], got {spec.start!r}")
    if not (0 <= spec.settle_fraction < 1):
        raise ScenarioError(f"settle_fraction: expected a number in [0, 1), got {spec.settle_fraction!r}")
    if spec.step > spec.duration:
        raise ScenarioError(f"step: {spec.step} s is longer than the duration {spec.duration} s")
    n = spec.duration / spec.step
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ScenarioError(f"duration: {spec.duration} s is not a whole number of steps of "
                            f"{spec.step} s")
    if spec.reference not in REFERENCE_KINDS:
        raise ScenarioError(f"reference: expected one of {', '.join(REFERENCE_KINDS)}, "
                            f"got {spec.reference!r}")
    if spec.elbow not in ("up", "down"):
        raise ScenarioError(f"elbow: expected 'up' or 'down', got {spec.elbow!r}")
    for which in ("initial", "final"):
        p = getattr(spec, which)
        if not isinstance(p, Pose):
            raise ScenarioError(f"{which}: expected a Pose, got {type(p).__name__}")
        for key, n_ in (("position", 3), ("rpy_deg", 3)):
            v = np.asarray(getattr(p, key), dtype=float)
            if v.shape != (n_,) or not np.all(np.isfinite(v)):
                raise ScenarioError(f"{which}.{key}: expected {n_} finite numbers, got "
                                    f"{getattr(p, key)!r}")
    if spec.q0 is not None:
        q0 = np.asarray(spec.q0, dtype=float)
        if q0.shape != (N,) or not np.all(np.isfinite(q0)):
            raise ScenarioError(f"q0: expected 5 finite numbers [rad], got {spec.q0!r}")
    if not isinstance(spec.controller_params, dict):
        raise ScenarioError(f"controller_params: expected a table, got {spec.controller_params!r}")


# --------------------------------------------------------------------------- FMU files

def build_dir() -> Path:
    """Folder of the built FMUs: ``$RVM1_BUILD_DIR``, else the project's ``build/``."""
    env = os.environ.get("RVM1_BUILD_DIR")
    if env:
        return Path(env)
    import rvm1
    repo = Path(rvm1.__file__).resolve().parents[2]
    return repo / "build" if (repo / "build").is_dir() else Path.cwd() / "build"


def fmu_path(kind: str, build: bool = True) -> Path:
    """The FMU file of ``kind`` (``python``, ``native``) or a path; built if missing.

    Only the default (``cad``) variant is needed: a run sets every parameter's start value.
    """
    if kind not in FMU_KINDS:
        path = Path(kind)
        if not path.is_file():
            raise ScenarioError(f"fmu: {kind!r} is neither one of {', '.join(FMU_KINDS)} nor an "
                                "existing FMU file")
        return path
    path = build_dir() / _FMU_FILES[kind]
    if path.is_file() or not build:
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
    return Path(built)


# --------------------------------------------------------------------------- plants

class FMUPlant:
    """One instantiated plant FMU (FMI 2.0 co-simulation via fmpy), reusable across runs.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file; its variables must be those of :mod:`rvm1.fmu_interface`.
    instance_name : str

    Notes
    -----
    The hot path calls the FMU's C functions through preallocated ctypes arrays (no
    per-step allocation): :meth:`read` fills a row with the outputs q, qd, p, rpy, G
    (21 values), :meth:`step` sets ``tau`` and calls ``fmi2DoStep``.
    """

    def __init__(self, fmu_path, instance_name: str = "rvm1"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise ScenarioError(f"fmu: no such file {self.path}")
        try:
            md = read_model_description(str(self.path))
        except Exception as exc:  # noqa: BLE001 - fmpy raises assorted errors for bad files
            raise ScenarioError(f"fmu: {self.path} is not a readable FMU: {exc}") from None
        if md.coSimulation is None or not md.fmiVersion.startswith("2"):
            raise ScenarioError(f"fmu: {self.path} is not an FMI 2.0 co-simulation FMU "
                                f"(fmiVersion {md.fmiVersion})")
        table = {v.name: v.valueReference for v in md.modelVariables}
        wrong = [v.name for v in VARIABLES if table.get(v.name) != v.vr]
        if wrong:
            raise ScenarioError(f"fmu: {self.path} does not have the rvm1 plant's variables "
                                f"(missing or other value reference: {', '.join(wrong[:5])} ...)")
        self._unzip = extract(str(self.path))
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip,
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=instance_name)
        self._fmu.instantiate()
        self._fresh = True
        self._closed = False
        dll = self._fmu.dll
        self._c = self._fmu.component
        self._get, self._set, self._do = dll.fmi2GetReal, dll.fmi2SetReal, dll.fmi2DoStep
        Vr, Real = ctypes.c_uint, ctypes.c_double
        self._vr_tau = (Vr * N)(*vrs("tau"))
        self._vr_out = (Vr * len(_OUT_NAMES))(*[BY_NAME[n].vr for n in _OUT_NAMES])
        self._buf_tau = (Real * N)()
        self._buf_out = (Real * len(_OUT_NAMES))()
        self._tau = np.ctypeslib.as_array(self._buf_tau)
        self._out = np.ctypeslib.as_array(self._buf_out)
        self.kind = "fmu"

    def reset(self, parameters: dict | None = None, q0=None, qd0=None,
              start_time: float = 0.0) -> None:
        """``fmi2Reset`` (after the first use), set start values, initialise.

        Parameters
        ----------
        parameters : dict, optional
            ``{FMU variable name: value}``, e.g. ``fmu_interface.start_values(robot)``.
        q0, qd0 : array_like, shape (5,), optional
            Initial joint angles [rad] / velocities [rad/s] (override ``parameters``).
        start_time : float
            Time of the first communication point [s].
        """
        fmu = self._fmu
        if not self._fresh:
            fmu.reset()
        self._fresh = False
        values = dict(parameters or {})
        for key, vec in (("q0", q0), ("qd0", qd0)):
            if vec is not None:
                values.update({f"{key}[{i + 1}]": float(x) for i, x in enumerate(vec)})
        unknown = [k for k in values if k not in BY_NAME or BY_NAME[k].causality == "output"]
        if unknown:
            raise ScenarioError(f"FMUPlant.reset: not a parameter or input of the plant FMU: "
                                f"{', '.join(unknown)}")
        if values:
            fmu.setReal([BY_NAME[k].vr for k in values], list(values.values()))
        fmu.setupExperiment(startTime=start_time)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

    def read(self, row) -> None:
        """Copy the outputs q, qd, p, rpy, G (21 values, see ``_OUT_NAMES``) into ``row``."""
        if self._get(self._c, self._vr_out, len(_OUT_NAMES), self._buf_out) > 1:
            raise RuntimeError("fmi2GetReal failed")
        row[:] = self._out

    def step(self, t: float, h: float, tau) -> None:
        """Set ``tau`` [N·m] and step the FMU from ``t`` over ``h`` [s]."""
        self._tau[:] = tau
        if self._set(self._c, self._vr_tau, N, self._buf_tau) > 1:
            raise RuntimeError(f"fmi2SetReal(tau) failed at t = {t:.6g} s")
        if self._do(self._c, t, h, 1) > 1:
            raise RuntimeError(f"fmi2DoStep failed at t = {t:.6g} s")

    def close(self) -> None:
        """Terminate and free the instance; remove the unpacked FMU."""
        if self._closed:
            return
        self._closed = True
        try:
            if not self._fresh:
                self._fmu.terminate()
            self._fmu.freeInstance()
        finally:
            shutil.rmtree(self._unzip, ignore_errors=True)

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
        fr = frames(self.robot, self.q)
        row[0:5], row[5:10] = self.q, self.qd
        row[10:13] = fr.tool[:3, 3]
        row[13:16] = rpy_from_rotation(fr.tool[:3, :3])
        row[16:21] = dynamics.gravity(self.robot, self.q)

    def step(self, t: float, h: float, tau) -> None:
        self.q, self.qd = advance(self.robot, self.q, self.qd, tau, h, self.h_max)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------- result

@dataclass
class RunResult:
    """Outcome of :func:`run`.

    Attributes
    ----------
    name : str
    time : ndarray, shape (K,)
        Sample times [s] (K = n + 1, fewer if the run stopped early).
    signals : dict[str, ndarray (K,)]
        ``q_ref[i] qd_ref[i] qdd_ref[i] q[i] qd[i] e[i] tau[i]`` (i = 1..5),
        ``p_ref[k] p[k] e_p[k] rpy[k]`` (k = 1..3), ``G[i]`` (plant gravity output).
    metrics : dict[str, float | bool | str]
        Keys :data:`METRIC_NAMES` (NaN where undefined).
    status : str
        ``"ok"``, ``"diverged"`` (stopped, see message) or ``"error"`` (not run or failed).
    message : str
    spec : RunSpec
    timing : dict[str, float]
        Wall time [s]: ``setup``, ``fmu`` (set/step/get), ``controller``, ``runner``
        (the rest of the loop), ``metrics``, ``total``.
    sampled_loop : dict
        The step check: ``h``, ``limit`` (per joint, s), ``M_diag``, ``velocity_gain``.
    """

    name: str
    time: np.ndarray
    signals: dict
    metrics: dict
    status: str
    message: str = ""
    spec: RunSpec | None = None
    timing: dict = field(default_factory=dict)
    sampled_loop: dict = field(default_factory=dict)


def _empty_metrics():
    return {name: (False if name == "diverged" else math.nan) for name in METRIC_NAMES}


# --------------------------------------------------------------------------- checks

def same_parameters(a: Robot, b: Robot) -> bool:
    """Whether two parameter sets give the same plant (all FMU parameter values equal)."""
    return start_values(a) == start_values(b)


def check_sampled_loop(plant_robot: Robot, system, u0, h: float, q0, strict: bool = True) -> dict:
    """The sampled-loop estimate ``h < 2 M_jj / K_v,j`` (MODEL_CARD §6).

    Parameters
    ----------
    plant_robot : Robot
    system : python-control controller system
    u0 : ndarray, shape (30,)
        Controller input (:data:`rvm1.controllers.LAYOUT`) at the operating point.
    h : float
        Communication step [s].
    q0 : ndarray, shape (5,)
        Initial configuration [rad] (M is evaluated there).

    Returns
    -------
    dict
        ``h``, ``M_diag`` (5,), ``velocity_gain`` (5,), ``limit`` (5,) [s] (inf: no
        velocity gain), ``ok``.

    Raises
    ------
    SampledLoopError
        If ``strict`` and ``h`` is not below every joint's limit; the message gives
        each violation.
    """
    M = np.diag(dynamics.mass_matrix(plant_robot, q0))
    kv = np.diag(velocity_gain(system, u0))
    with np.errstate(divide="ignore"):
        limit = np.where(kv > 0, 2 * M / np.where(kv > 0, kv, 1.0), np.inf)
    info = {"h": h, "M_diag": M.tolist(), "velocity_gain": kv.tolist(), "limit": limit.tolist(),
            "ok": bool(np.all(h < limit))}
    if strict and not info["ok"]:
        bad = [f"joint {j + 1} {_JOINT[j]}: 2 M{j + 1}{j + 1}/Kv{j + 1} = 2 x {M[j]:.4g} kg·m² / "
               f"{kv[j]:.4g} N·m·s/rad = {limit[j] * 1e3:.4g} ms" for j in range(N) if h >= limit[j]]
        raise SampledLoopError(
            f"communication step {h * 1e3:.4g} ms is too long for the controller's velocity "
            f"gains (the torque is held over each step; the loop diverges for h >= 2 M_jj/Kv_j, "
            f"M of plant set {plant_robot.name!r} at the initial configuration): "
            + "; ".join(bad) + f". Use a step below {limit.min() * 1e3:.4g} ms or lower Kd.")
    return info


# --------------------------------------------------------------------------- run

class _Progress:
    """A one-line progress bar on stderr, shown once a run has taken over a second."""

    def __init__(self, label, total, enabled):
        self.label, self.total, self.enabled = label, total, enabled
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.shown = False

    def update(self, k):
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.t0 < 1.0 or now - self.last < 0.2:
            return
        self.last, self.shown = now, True
        frac = k / self.total
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label[:30]:30s} [{bar:30s}] {100 * frac:5.1f}% "
                         f"{now - self.t0:6.1f} s")
        sys.stderr.flush()

    def done(self):
        if self.shown:
            sys.stderr.write(f"\r{self.label[:30]:30s} [{'#' * 30}] 100.0% "
                             f"{time.perf_counter() - self.t0:6.1f} s\n")
            sys.stderr.flush()


def _load(name, what):
    if isinstance(name, Robot):
        return name
    try:
        return load(name)
    except ParameterError as exc:
        raise ScenarioError(f"{what}: {exc}") from None


def _prepare(spec: RunSpec):
    check_spec(spec)
    plant_robot = _load(spec.plant_params, "plant_params")
    model = plant_robot if spec.controller_model is None else _load(spec.controller_model,
                                                                     "controller_model")
    use_g = same_parameters(plant_robot, model)
    try:
        system = make_controller(spec.controller, model, spec.controller_params,
                                 gravity_input=use_g)
        sampled = Sampled(system, spec.step, spec.controller)
    except ControllerError as exc:
        raise ScenarioError(f"controller: {exc}") from None
    n = int(round(spec.duration / spec.step))
    t = spec.step * np.arange(n + 1)
    try:
        ref = reference(plant_robot, spec.reference, spec.initial, spec.final, t, spec.start,
                        spec.move_time, spec.elbow)
    except UnreachableError as exc:
        raise ScenarioError(f"reference: {exc}") from None
    q0 = ref.q_initial if spec.q0 is None else np.asarray(spec.q0, dtype=float)
    return plant_robot, model, system, sampled, t, ref, q0


def run(spec: RunSpec, plant: FMUPlant | ModelPlant | None = None,
        progress: bool = False) -> RunResult:
    """Co-simulate one run.

    Parameters
    ----------
    spec : RunSpec
    plant : FMUPlant or ModelPlant, optional
        A plant to reuse (it is reset with the spec's parameter set); default: open the
        spec's FMU for this run and close it afterwards.
    progress : bool
        Show a progress bar on stderr for runs longer than a second.

    Returns
    -------
    RunResult
        Never raises for a bad spec, a refused step or a failed run: ``status`` is
        ``"error"`` (or ``"diverged"``) and ``message`` says why.
    """
    t_start = time.perf_counter()
    result = RunResult(spec.name, np.zeros(0), {}, _empty_metrics(), "error", spec=spec)
    try:
        plant_robot, model, system, sampled, t, ref, q0 = _prepare(spec)
        u0 = np.zeros(len(LAYOUT))
        u0[0:5] = u0[10:15] = q0
        u0[25:30] = dynamics.gravity(plant_robot, q0)
        result.sampled_loop = check_sampled_loop(plant_robot, system, u0, spec.step, q0,
                                                 strict=spec.check_step)
        own = plant is None
        if own:
            plant = FMUPlant(fmu_path(spec.fmu))
    except (ScenarioError, ParameterError, ControllerError) as exc:
        result.message = str(exc)
        result.timing = {"total": time.perf_counter() - t_start}
        return result
    try:
        plant.reset(start_values(plant_robot, q0=q0, qd0=np.zeros(N), h_max=spec.h_max))
        _loop(spec, plant, sampled, t, ref, result, progress, t_start)
    except Exception as exc:  # noqa: BLE001 - a user's controller may raise anything
        result.status, result.message = "error", f"{type(exc).__name__}: {exc}"
    finally:
        if own:
            plant.close()
    if result.time.size:
        t_m = time.perf_counter()
        result.metrics = metrics(result, plant_robot, ref, spec)
        result.timing["metrics"] = time.perf_counter() - t_m
    result.timing["total"] = time.perf_counter() - t_start
    return result


def _loop(spec, plant, sampled, t, ref, result, progress, t_start):
    h = spec.step
    n = len(t) - 1
    Y = np.full((n + 1, len(_OUT_NAMES)), np.nan)
    TAU = np.full((n + 1, N), np.nan)
    QQ = np.ascontiguousarray(np.hstack([ref.q, ref.qd]))
    QDD = ref.qdd
    u = np.zeros(len(LAYOUT))
    names = sampled.system.input_labels
    use_g = any(s.startswith("G[") for s in names)
    use_qdd = any(s.startswith("qdd_ref[") for s in names)
    read, step_plant = plant.read, plant.step
    output, update = sampled.output, sampled.update
    limit = spec.divergence_limit
    bar = _Progress(spec.name, n, progress)
    clock = time.perf_counter
    t_fmu = t_ctrl = 0.0
    block = 64
    stop = None
    failure = ""
    loop_start = clock()
    result.timing["setup"] = loop_start - t_start
    for k in range(n + 1):
        tk = t[k]
        c0 = clock()
        row = Y[k]
        read(row)
        c1 = clock()
        u[0:10] = QQ[k]
        u[10:20] = row[0:10]
        if use_qdd:
            u[20:25] = QDD[k]
        if use_g:
            u[25:30] = row[16:21]
        c2 = clock()
        tau = output(tk, u)
        c3 = clock()
        TAU[k] = tau
        t_fmu += c1 - c0
        t_ctrl += c3 - c2
        if k == n:
            break
        c4 = clock()
        try:
            step_plant(tk, h, tau)
        except RuntimeError as exc:
            # a blown-up state can make the FMU fail: report it as divergence if it is one
            stop = _divergence(Y, TAU, ref.q, 0, k + 1, limit)
            if stop is None:
                raise
            failure = f" (then the FMU failed: {exc})"
            break
        c5 = clock()
        update(tk, u)
        c6 = clock()
        t_fmu += c5 - c4
        t_ctrl += c6 - c5
        if k % block == block - 1:
            stop = _divergence(Y, TAU, ref.q, k - block + 1, k + 1, limit)
            if stop is not None:
                break
            bar.update(k)
    if stop is None:
        stop = _divergence(Y, TAU, ref.q, (n // block) * block, min(k + 1, n + 1), limit)
    bar.done()
    loop_time = clock() - loop_start
    result.timing.update(fmu=t_fmu, controller=t_ctrl, runner=loop_time - t_fmu - t_ctrl)
    end = n + 1
    if stop is not None:
        k_bad, joint, value = stop
        end = k_bad
        what = (f"joint {joint + 1} {_JOINT[joint]} error {value:.4g} rad exceeds the limit "
                f"{limit:.4g} rad" if math.isfinite(value) else
                f"a non-finite value of joint {joint + 1} {_JOINT[joint]}")
        result.status = "diverged"
        why = ("the sampled-loop estimate passed, so the cause is beyond the linear check: "
               "try a shorter step or lower gains" if result.sampled_loop.get("ok", True) else
               "the step fails the sampled-loop estimate, h < "
               f"{min(result.sampled_loop['limit']):.4g} s, and check_step was off")
        result.message = f"diverged at t = {t[k_bad]:.6g} s: {what} (step {h:g} s; {why})" + failure
    else:
        result.status, result.message = "ok", ""
    result.time = t[:end].copy()
    result.signals = _signals(Y[:end], TAU[:end], ref, end)


def _divergence(Y, TAU, q_ref, lo, hi, limit):
    """First (sample, joint, |error|) in samples [lo, hi) beyond ``limit`` or non-finite."""
    if hi <= lo:
        return None
    err = np.abs(q_ref[lo:hi] - Y[lo:hi, 0:5])
    bad = ~(err <= limit) | ~np.isfinite(TAU[lo:hi]) | ~np.isfinite(Y[lo:hi, 5:10])
    if not bad.any():
        return None
    k, j = np.argwhere(bad)[0]
    return lo + int(k), int(j), float(err[k, j])


def _signals(Y, TAU, ref, end):
    sig = {}
    for key, arr in (("q_ref", ref.q), ("qd_ref", ref.qd), ("qdd_ref", ref.qdd)):
        for i in range(N):
            sig[f"{key}[{i + 1}]"] = arr[:end, i].copy()
    for j, name in enumerate(_OUT_NAMES):
        sig[name] = Y[:, j].copy()
    for i in range(N):
        sig[f"e[{i + 1}]"] = sig[f"q_ref[{i + 1}]"] - sig[f"q[{i + 1}]"]
    for i in range(N):
        sig[f"tau[{i + 1}]"] = TAU[:, i].copy()
    return sig


def tool_reference(robot: Robot, q_ref) -> np.ndarray:
    """Tool point at each reference sample (eq. 5-7), shape (K, 3) [m]."""
    cache = {}
    out = np.empty((len(q_ref), 3))
    for k, q in enumerate(q_ref):
        key = q.tobytes()
        if key not in cache:
            cache[key] = tool_position_closed_form(robot, q)
        out[k] = cache[key]
    return out


def metrics(result: RunResult, robot: Robot, ref, spec: RunSpec) -> dict:
    """The :data:`METRIC_NAMES` of a recorded run; also adds ``p_ref``/``e_p`` signals."""
    sig = result.signals
    E = np.column_stack([sig[f"e[{i + 1}]"] for i in range(N)])
    P = np.column_stack([sig[f"p[{k + 1}]"] for k in range(3)])
    P_ref = tool_reference(robot, ref.q[:len(result.time)])
    for k in range(3):
        sig[f"p_ref[{k + 1}]"] = P_ref[:, k]
        sig[f"e_p[{k + 1}]"] = P_ref[:, k] - P[:, k]
    return metrics_from_arrays(result.time, E, P_ref - P,
                               np.column_stack([sig[f"tau[{i + 1}]"] for i in range(N)]),
                               np.column_stack([sig[f"q[{i + 1}]"] for i in range(N)]),
                               ref.q_final, ref.q_final - ref.q_initial, spec,
                               result.status == "diverged")


def metrics_from_arrays(time_, E, EP, TAU, Q, q_final, dq, spec: RunSpec, diverged: bool) -> dict:
    """Metrics from the recorded arrays (also used to recompute them from a CSV).

    Parameters
    ----------
    time_ : (K,) [s]; E : (K, 5) joint errors [rad]; EP : (K, 3) tool errors [m];
    TAU : (K, 5) [N·m]; Q : (K, 5) [rad]; q_final, dq : (5,) final reference and move [rad]
    """
    m = _empty_metrics()
    m["diverged"] = bool(diverged)
    abs_e = np.abs(E)
    m["rms_joint_error"] = float(np.sqrt(np.mean(E ** 2)))
    m["max_joint_error"] = float(abs_e.max())
    for i in range(N):
        m[f"rms_joint_error[{i + 1}]"] = float(np.sqrt(np.mean(E[:, i] ** 2)))
        m[f"max_joint_error[{i + 1}]"] = float(abs_e[:, i].max())
        m[f"peak_torque[{i + 1}]"] = float(np.abs(TAU[:, i]).max())
    m["final_joint_error"] = float(abs_e[-1].max())
    dist = np.linalg.norm(EP, axis=1)
    m["rms_tool_error"] = float(np.sqrt(np.mean(dist ** 2)))
    m["max_tool_error"] = float(dist.max())
    m["final_tool_error"] = float(dist[-1])
    band = np.maximum(spec.settle_fraction * np.abs(dq), spec.settle_floor)
    outside = np.any(np.abs(Q - q_final) > band, axis=1)
    if not diverged and not outside[-1]:
        last_out = np.flatnonzero(outside)
        t_settle = time_[last_out[-1] + 1] if last_out.size else time_[0]
        m["settling_time"] = float(max(0.0, t_settle - spec.start))
    return m
