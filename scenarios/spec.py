"""One co-simulation run as data: :class:`RunSpec`, its validation, and the scenario errors.

A :class:`RunSpec` is plain, picklable data (plant FMU and parameter set, controller
factory and parameters, the controller's model set, poses, reference, duration, step
...); :func:`check_spec` names the field of the first invalid value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from rvm1.controllers.signals import N
from rvm1.fmu_interface import DEFAULT_H_MAX
from rvm1.number_text import quoted
from rvm1.parameters import JOINT_NAMES

from rvm1.excitation import FourierTrajectory

from .references import REFERENCE_KINDS, Pose

#: Values of the field ``loop``.
LOOP_KINDS = ("auto", "native", "python")

__all__ = ["LOOP_KINDS", "ScenarioError", "SampledLoopError", "RunSpec", "check_spec", "JOINT_NAMES"]



class ScenarioError(ValueError):
    """A scenario or run cannot be set up; the message names the file/field and the fix."""


class SampledLoopError(ScenarioError):
    """The communication step is too long for the controller's velocity gains."""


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
        ``"quintic"``, ``"cartesian"``, ``"step"`` or ``"fourier"``
        (:mod:`rvm1.scenarios.references`).
    fourier : dict or None
        The ``"fourier"`` reference's series (:meth:`rvm1.excitation.FourierTrajectory.to_table`,
        SI), e.g. written by ``rvm1 excite``.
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
    loop : str
        ``"auto"`` (the loop in C, stepping the FMU through its FMI functions, when the
        controller has a C form), ``"native"`` (required: an error otherwise) or
        ``"python"`` (the Python loop over the FMU).
    source : str
        Where the spec came from (scenario file and run), for messages.
    controller_dir : str or None
        Folder searched first for a ``module:factory`` controller's module (the
        scenario file's folder); None: ``sys.path`` only.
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
    fourier: dict | None = None
    loop: str = "auto"
    source: str = ""
    controller_dir: str | None = None

    def replace(self, **changes) -> "RunSpec":
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _positive(spec, name):
    value = getattr(spec, name)
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ScenarioError(f"{name}: expected a finite number > 0, got {quoted(value)}")


#: Most samples (duration / step) of one run: its signals are held in memory.
MAX_SAMPLES = 2_000_000


def check_spec(spec: RunSpec) -> None:
    """Raise :class:`ScenarioError` naming the field of the first invalid value."""
    for name in ("duration", "step", "move_time", "h_max", "divergence_limit", "settle_floor"):
        _positive(spec, name)
    if not (isinstance(spec.start, (int, float)) and math.isfinite(spec.start) and spec.start >= 0):
        raise ScenarioError(f"start: expected a finite number >= 0 [s], got {quoted(spec.start)}")
    if not (0 <= spec.settle_fraction < 1):
        raise ScenarioError(f"settle_fraction: expected a number in [0, 1), got {quoted(spec.settle_fraction)}")
    if spec.step > spec.duration:
        raise ScenarioError(f"step: {spec.step} s is longer than the duration {spec.duration} s")
    n = spec.duration / spec.step
    if n > MAX_SAMPLES:
        raise ScenarioError(f"duration: {spec.duration} s at step {spec.step} s is {n:.3g} samples; "
                            f"a run holds at most {MAX_SAMPLES} (about 1 GB of signals): "
                            "shorten the duration or lengthen the step")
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
                                    f"{quoted(getattr(p, key))}")
    if spec.q0 is not None:
        q0 = np.asarray(spec.q0, dtype=float)
        if q0.shape != (N,) or not np.all(np.isfinite(q0)):
            raise ScenarioError(f"q0: expected 5 finite numbers [rad], got {quoted(spec.q0)}")
    if spec.loop not in LOOP_KINDS:
        raise ScenarioError(f"loop: expected one of {', '.join(map(repr, LOOP_KINDS))}, "
                            f"got {spec.loop!r}")
    if not isinstance(spec.controller_params, dict):
        raise ScenarioError(f"controller_params: expected a table, got {quoted(spec.controller_params)}")
    if spec.reference == "fourier" or spec.fourier is not None:
        if spec.fourier is None:
            raise ScenarioError("fourier: reference \"fourier\" needs a [fourier] table "
                                "(frequency, offset, a, b; see `rvm1 excite`)")
        try:
            FourierTrajectory.from_table(spec.fourier)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
