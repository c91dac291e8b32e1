"""Joint data for identification: the CSV format, its checks, and filtered derivatives.

CSV columns (a header row; SI units; any order; extra columns are ignored):

==========================  ================================================
``t``                       sample time [s], uniform sampling
``q1`` .. ``q5``            joint angles [rad] (waist, shoulder, elbow, wrist pitch, roll)
``qd1`` .. ``qd5``          joint velocities [rad/s] (optional: else from q)
``tau1`` .. ``tau5``        joint torques [N·m] (motor torque at the joint, after gearing)
==========================  ================================================

Derivatives are taken with a Savitzky-Golay filter (``scipy.signal.savgol_filter``, a
local polynomial fit of ``polyorder`` over ``window`` samples): qd and qdd from q, or
qdd from qd when velocities are recorded. The torques are passed through the same
smoothing filter ("parallel filtering"), so the filter's lag and gain act alike on both
sides of ``tau = Y pi`` and the torque noise is reduced in the same band. The first and
last half-windows are dropped (the filter is not centred there).

``torque_hold=True`` is for a torque *command* held constant from ``t_k`` to ``t_k+1``
(a zero-order hold, as in the project's co-simulation): the acceleration a centred
filter sees at ``t_k`` is the mean of the accelerations just before and after ``t_k``,
which the mean of the two held torques ``(tau_{k-1} + tau_k) / 2`` produces.
"""

from __future__ import annotations

import csv
import difflib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

__all__ = ["DataError", "JointData", "Filtered", "read_csv", "check", "filtered", "COLUMNS"]

N = 5
#: Required and optional columns.
COLUMNS = {"t": True, **{f"q{i}": True for i in range(1, 6)},
           **{f"qd{i}": False for i in range(1, 6)}, **{f"tau{i}": True for i in range(1, 6)}}
#: Relative deviation of any sample interval from the median that counts as non-uniform.
SAMPLING_TOL = 1e-3


class DataError(ValueError):
    """Data that cannot identify a parameter set; the message names the problem."""


@dataclass
class JointData:
    """Sampled joint data: t (K,) [s]; q, tau (K, 5); qd (K, 5) or None; source text."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    qd: np.ndarray | None = None
    source: str = "<data>"

    @property
    def dt(self) -> float:
        """Median sample interval [s]."""
        return float(np.median(np.diff(self.t)))


def read_csv(path) -> JointData:
    """Read a joint-data CSV (module doc) and :func:`check` it; raises :class:`DataError`."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such data file")
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise DataError(f"{path}: empty file (expected a header row t, q1..q5, tau1..tau5)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c, required in COLUMNS.items() if required and c not in header]
    if missing:
        hints = []
        for c in missing:
            close = difflib.get_close_matches(c, [h for h in header if h not in COLUMNS], n=1)
            hints.append(f"{c} (found {close[0]!r}?)" if close else c)
        raise DataError(f"{path}: missing column(s) {', '.join(hints)}; expected t, q1..q5, "
                        f"tau1..tau5 and optionally qd1..qd5 (SI units); header is {header}")
    dup = sorted({h for h in header if header.count(h) > 1 and h in COLUMNS})
    if dup:
        raise DataError(f"{path}: column(s) {', '.join(dup)} appear more than once")
    col = {h: k for k, h in enumerate(header)}
    values = {}
    for name in COLUMNS:
        if name not in col:
            continue
        out = np.empty(len(rows) - 1)
        for r, row in enumerate(rows[1:]):
            try:
                out[r] = float(row[col[name]])
            except (IndexError, ValueError):
                cell = row[col[name]] if col[name] < len(row) else "<missing>"
                raise DataError(f"{path}: row {r + 2}, column {name}: expected a number, "
                                f"got {cell!r}") from None
        values[name] = out
    has_qd = [f"qd{i}" in values for i in range(1, 6)]
    if any(has_qd) and not all(has_qd):
        raise DataError(f"{path}: velocity columns must be all of qd1..qd5 or none; missing "
                        + ", ".join(f"qd{i + 1}" for i in range(N) if not has_qd[i]))
    data = JointData(
        t=values["t"], q=np.column_stack([values[f"q{i}"] for i in range(1, 6)]),
        tau=np.column_stack([values[f"tau{i}"] for i in range(1, 6)]),
        qd=np.column_stack([values[f"qd{i}"] for i in range(1, 6)]) if all(has_qd) else None,
        source=str(path))
    check(data)
    return data


def check(data: JointData, min_samples: int = 50) -> None:
    """Refuse non-finite values and non-uniform or non-increasing time; name the place."""
    src = data.source
    if len(data.t) < min_samples:
        raise DataError(f"{src}: too short: {len(data.t)} samples, need at least {min_samples}")
    arrays = {"t": data.t[:, None], "q": data.q, "tau": data.tau}
    if data.qd is not None:
        arrays["qd"] = data.qd
    for name, arr in arrays.items():
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            r, j = bad[0]
            column = name if name == "t" else f"{name}{j + 1}"
            raise DataError(f"{src}: non-finite value {float(arr[r, j])!r} in column {column} at "
                            f"data row {r + 1} (t = {float(data.t[r])!r}); {len(bad)} non-finite value(s) "
                            f"in {name}")
    dt = np.diff(data.t)
    if np.any(dt <= 0):
        r = int(np.flatnonzero(dt <= 0)[0])
        raise DataError(f"{src}: time is not increasing at data rows {r + 1}-{r + 2} "
                        f"(t = {data.t[r]!r}, {data.t[r + 1]!r})")
    med = float(np.median(dt))
    dev = np.abs(dt - med) / med
    if np.any(dev > SAMPLING_TOL):
        r = int(np.argmax(dev > SAMPLING_TOL))
        raise DataError(
            f"{src}: non-uniform sampling: interval {dt[r]:.6g} s at data rows {r + 1}-{r + 2} "
            f"differs from the median {med:.6g} s by {100 * dev[r]:.3g} % ({int(np.sum(dev > SAMPLING_TOL))} "
            f"interval(s) beyond {100 * SAMPLING_TOL:g} %); resample to a uniform grid first")


@dataclass
class Filtered:
    """Filtered samples ready for the regressor: t (K,); q, qd, qdd, tau (K, 5)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


def filtered(data: JointData, window: float = 0.05, polyorder: int = 4,
             torque_hold: bool = False) -> Filtered:
    """Savitzky-Golay smoothing and derivatives (module doc).

    Parameters
    ----------
    data : JointData
    window : float
        Filter window [s]; rounded to an odd number of samples (at least polyorder + 2).
    polyorder : int
        Degree of the local polynomial.
    torque_hold : bool
        Torques are commands held over each sample interval (module doc).
    """
    dt = data.dt
    n = max(int(round(window / dt)), polyorder + 2)
    if n % 2 == 0:
        n += 1
    if 2 * n > len(data.t):
        raise DataError(f"{data.source}: too short: {len(data.t)} samples for a filter window of "
                        f"{n} samples ({n * dt:.4g} s); record longer or pass a shorter window")

    def sg(x, deriv=0):
        return savgol_filter(x, n, polyorder, deriv=deriv, delta=dt, axis=0, mode="interp")

    tau = data.tau
    if torque_hold:
        tau = tau.copy()
        tau[1:] = 0.5 * (data.tau[1:] + data.tau[:-1])
    if data.qd is None:
        q, qd, qdd = sg(data.q), sg(data.q, 1), sg(data.q, 2)
    else:
        q, qd, qdd = sg(data.q), sg(data.qd), sg(data.qd, 1)
    keep = slice(n // 2 + 1, len(data.t) - n // 2)
    return Filtered(data.t[keep], q[keep], qd[keep], qdd[keep], sg(tau)[keep])
