"""The record of a run (:class:`RunResult`) and its metrics (:data:`METRIC_NAMES`).

:func:`metrics` computes them from a recorded run, :func:`metrics_from_arrays` from the
arrays alone (also used to recompute them from a CSV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rvm1.controllers.signals import N
from rvm1.kinematics import tool_position_closed_form
from rvm1.parameters import Robot

from .spec import RunSpec

__all__ = ["METRIC_NAMES", "RunResult", "empty_metrics", "tool_reference", "metrics",
           "metrics_from_arrays"]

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


@dataclass
class RunResult:
    """Outcome of :func:`rvm1.scenarios.loop.run`.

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
        (the rest of the loop) or ``native_loop`` (the loop in C), ``metrics``,
        ``total``; ``loop_cpu``: CPU time of the loop [s] (process time).
    sampled_loop : dict
        The step check: ``h``, ``limit`` (per joint, s), ``M_diag``, ``velocity_gain``.
    loop : str
        ``"native"`` (closed loop in C, timing ``native_loop``) or ``"python"``.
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
    loop: str = "python"


def empty_metrics() -> dict:
    """Every metric undefined (NaN; ``diverged`` False)."""
    return {name: (False if name == "diverged" else math.nan) for name in METRIC_NAMES}


def tool_reference(robot: Robot, q_ref) -> np.ndarray:
    """Tool point at each reference sample (eq. 5-7), shape (K, 3) [m]."""
    return tool_position_closed_form(robot, np.asarray(q_ref, dtype=float).reshape(-1, N))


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
    m = empty_metrics()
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
