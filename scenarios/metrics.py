"""The record of a run (:class:`RunResult`) and its metrics (:data:`METRIC_NAMES`).

:func:`metrics` computes them from a recorded run, :func:`metrics_from_arrays` from the
arrays alone (also used to recompute them from a CSV).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rvm1.controllers.signals import N
from rvm1.kinematics import tool_position_closed_form
from rvm1.parameters import Robot
from rvm1.units import SIGNAL_UNITS, readable

from .references import Pose
from .spec import RunSpec

__all__ = ["METRIC_NAMES", "RunResult", "empty_metrics", "tool_reference", "metrics",
           "metrics_from_arrays", "column_block"]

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

    def __repr__(self) -> str:
        # the default repr printed every array (9 kB for a paper run)
        span = f"{self.time[-1] - self.time[0]:.4g} s" if self.time.size else "no samples"
        rms = self.metrics.get("rms_joint_error") if self.metrics else None
        error = ("" if rms is None or not np.isfinite(rms)
                 else f", RMS joint error {rms * 1e3:.4g} mrad")
        message = f", {self.message!r}" if self.status != "ok" and self.message else ""
        return (f"<RunResult {self.name!r}: {self.status}, {self.time.size} samples over "
                f"{span}{error}, {self.loop} loop{message}>")

    def plot(self, signals=("q", "e"), ax=None, degrees: bool = True):
        """Plot the run's joint signals over time, one panel per signal group (as
        python-control's responses plot themselves).

        Parameters
        ----------
        signals : sequence of str
            Signal groups, one panel each: ``"q"`` (joint angles, with the reference
            ``q_ref`` dashed), ``"e"`` (joint errors), ``"qd"``, ``"tau"``, ``"e_p"``
            (tool error) ...: the names of :attr:`signals` without their ``[i]``.
        ax : sequence of matplotlib Axes, optional
            Where to draw, one per group; default a new pyplot figure (shown inline in
            a notebook).
        degrees : bool
            Angles and their rates (``q``, ``qd``, ``e`` ...) in degrees, else radians.

        Returns
        -------
        ndarray of matplotlib Axes
            One per group, sharing the time axis [s].
        """
        groups = [signals] if isinstance(signals, str) else list(signals)
        missing = [g for g in groups if f"{g}[1]" not in self.signals]
        if missing:
            known = sorted({n.split("[")[0] for n in self.signals})
            raise ValueError(f"RunResult.plot: no signal group {missing}; this run has {known}")
        if ax is None:
            import matplotlib.pyplot as plt
            _, ax = plt.subplots(len(groups), 1, sharex=True, squeeze=False,
                                 figsize=(7, 2.2 * len(groups) + 0.8))
            ax = ax[:, 0]
        ax = np.atleast_1d(np.asarray(ax, dtype=object))
        if len(ax) != len(groups):
            raise ValueError(f"RunResult.plot: {len(groups)} signal groups need as many axes, "
                             f"got {len(ax)}")
        for axis, group in zip(ax, groups):
            unit, scale = readable(SIGNAL_UNITS.get(group, "")), 1.0
            if degrees and unit.startswith("rad"):
                unit, scale = "deg" + unit[3:], 180 / math.pi
            count = sum(1 for n in self.signals if n.split("[")[0] == group)
            for i in range(1, count + 1):
                line, = axis.plot(self.time, self.signals[f"{group}[{i}]"] * scale, lw=1.2,
                                  label=f"{group}[{i}]")
                if group == "q" and f"q_ref[{i}]" in self.signals:
                    axis.plot(self.time, self.signals[f"q_ref[{i}]"] * scale, "--", lw=0.8,
                              color=line.get_color())
            axis.set_ylabel(f"{group} [{unit}]" if unit else group)
            axis.grid(True, alpha=0.3)
            axis.legend(fontsize=7, ncol=min(count, 5), loc="best")
        ax[0].set_title(f"{self.name}: {self.status}")
        ax[-1].set_xlabel("time [s]")
        return ax

    def table(self) -> dict:
        """The time series as columns: ``{"time": (K,), "q[1]": (K,), ...}`` (SI units).

        A plain dict of numpy arrays (no pandas needed); :meth:`to_records` gives the
        same as one structured array, :meth:`to_pandas` as a DataFrame.
        """
        return {"time": self.time, **self.signals}

    def to_records(self) -> np.ndarray:
        """The time series as a numpy structured array, one record per sample."""
        columns = self.table()
        out = np.empty(len(self.time), dtype=[(name, float) for name in columns])
        for name, values in columns.items():
            out[name] = values
        return out

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame`` indexed by ``time`` [s].

        Raises
        ------
        ImportError
            pandas is not installed (it is optional: use :meth:`table` instead).
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("RunResult.to_pandas needs pandas (pip install pandas); "
                              "RunResult.table() gives the same columns as numpy arrays") from None
        return pd.DataFrame(self.signals, index=pd.Index(self.time, name="time"))

    def save(self, path) -> Path:
        """Write the whole result to ``path`` (``.npz``: arrays plus JSON metadata).

        Written to a temporary file and renamed, so ``path`` is never half-written.
        :meth:`load` reads it back equal (a ``Robot`` in the spec is stored by its source).
        """
        path = Path(path)
        names = list(self.signals)
        data = (np.column_stack([self.signals[n] for n in names]) if names
                else np.zeros((len(self.time), 0)))
        meta = {"format": "rvm1.RunResult/1", "name": self.name, "status": self.status,
                "message": self.message, "metrics": self.metrics, "timing": self.timing,
                "sampled_loop": self.sampled_loop, "signal_names": names,
                "spec": None if self.spec is None else _spec_json(self.spec)}
        tmp = path.with_name(path.name + ".part")
        with open(tmp, "wb") as fh:
            np.savez(fh, time=self.time, signals=data,
                     meta=np.array(json.dumps(meta, default=_json_default)))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path) -> "RunResult":
        """Read a result written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != "rvm1.RunResult/1":
                raise ValueError(f"{path}: not a RunResult file (format {meta.get('format')!r})")
            data, time_ = z["signals"], z["time"]
        signals = {n: data[:, k].copy() for k, n in enumerate(meta["signal_names"])}
        spec = None if meta["spec"] is None else _spec_from_json(meta["spec"])
        return cls(meta["name"], time_, signals, meta["metrics"], meta["status"],
                   meta["message"], spec, meta["timing"], meta["sampled_loop"])


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot store {type(value).__name__} in a RunResult file")


def _spec_json(spec: RunSpec) -> dict:
    """A RunSpec as JSON-ready data (poses as tables, a Robot by its source)."""
    out = {}
    for f in dataclasses.fields(spec):
        value = getattr(spec, f.name)
        if isinstance(value, Pose):
            value = {"position": list(value.position), "rpy_deg": list(value.rpy_deg)}
        elif isinstance(value, Robot):
            value = value.source if Path(str(value.source)).is_file() else value.name
        out[f.name] = value
    return out


def _spec_from_json(data: dict) -> RunSpec:
    known = {f.name for f in dataclasses.fields(RunSpec)}
    kwargs = {k: v for k, v in data.items() if k in known}
    for key in ("initial", "final"):
        if isinstance(kwargs.get(key), dict):
            kwargs[key] = Pose(tuple(kwargs[key]["position"]), tuple(kwargs[key]["rpy_deg"]))
    if isinstance(kwargs.get("q0"), list):
        kwargs["q0"] = tuple(kwargs["q0"])
    return RunSpec(**kwargs)


def empty_metrics() -> dict:
    """Every metric undefined (NaN; ``diverged`` False)."""
    return {name: (False if name == "diverged" else math.nan) for name in METRIC_NAMES}


def tool_reference(robot: Robot, q_ref) -> np.ndarray:
    """Tool point at each reference sample (eq. 5-7), shape (K, 3) [m]."""
    return tool_position_closed_form(robot, np.asarray(q_ref, dtype=float).reshape(-1, N))


#: The last tool reference of a shared (read-only) joint reference: the runs of a sweep
#: share their joint reference (:mod:`~rvm1.scenarios.references`) and their geometry.
_LAST_TOOL: list = []


def _shared_tool_reference(robot: Robot, q_ref: np.ndarray, samples: int) -> np.ndarray:
    """:func:`tool_reference` of ``q_ref[:samples]``, kept for the next run with the same
    read-only ``q_ref`` and the same tool geometry (the terms of eq. 5-7)."""
    if q_ref.flags.writeable:
        return tool_reference(robot, q_ref[:samples])
    key = (samples, robot.a23, robot.a34, robot.S5, robot.p_z)
    if not (_LAST_TOOL and _LAST_TOOL[0] is q_ref and _LAST_TOOL[1] == key):
        _LAST_TOOL[:] = [q_ref, key, tool_reference(robot, q_ref[:samples])]
    return _LAST_TOOL[2]


def column_block(arrays) -> np.ndarray:
    """Arrays of K rows (shape (K,) or (K, m)) side by side, shape (K, total): a read-only
    view where they are consecutive columns of one array (the recorded signals are, see
    :func:`rvm1.scenarios.loop.run`), else a stacked copy. The view spares a 15 s run's
    metrics and C loop copies of 6-18 MB each."""
    cols = [a if a.ndim == 2 else a[:, None] for a in map(np.asarray, arrays)]
    first = cols[0]
    item = first.itemsize
    offset, same = 0, first.base is not None
    for a in cols:
        same = (same and a.base is first.base and a.dtype == first.dtype
                and a.shape[0] == first.shape[0] and a.strides[0] == first.strides[0]
                and (a.shape[1] == 1 or a.strides[1] == item)
                and a.ctypes.data == first.ctypes.data + offset * item)
        offset += a.shape[1]
    if not same:
        return np.column_stack(cols)
    return np.lib.stride_tricks.as_strided(first, (first.shape[0], offset),
                                           (first.strides[0], item), writeable=False)


def metrics(result: RunResult, robot: Robot, ref, spec: RunSpec) -> dict:
    """The :data:`METRIC_NAMES` of a recorded run; also adds ``p_ref``/``e_p`` signals."""
    sig = result.signals
    E = np.column_stack([sig[f"e[{i + 1}]"] for i in range(N)])
    P = column_block([sig[f"p[{k + 1}]"] for k in range(3)])
    P_ref = _shared_tool_reference(robot, ref.q, len(result.time))
    for k in range(3):
        sig[f"p_ref[{k + 1}]"] = P_ref[:, k].copy()
        sig[f"e_p[{k + 1}]"] = P_ref[:, k] - P[:, k]
    return metrics_from_arrays(result.time, E, P_ref - P,
                               column_block([sig[f"tau[{i + 1}]"] for i in range(N)]),
                               column_block([sig[f"q[{i + 1}]"] for i in range(N)]),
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
