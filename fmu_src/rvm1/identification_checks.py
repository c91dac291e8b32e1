"""Checks that catch a wrongly recorded file before anything is fitted.

A least-squares fit accepts any numbers: torques in the wrong unit, with the wrong sign or
in the wrong column fit about as "well" as correct ones and give a wrong set. Each check
below compares the recording with something it must agree with, and refuses with the
reason and the remedy:

* **angles in degrees**: a joint's angles span more than :data:`MAX_ANGLE_SPAN` rad (no
  joint of the arm turns that far), or recorded velocities are ``180/pi`` times the
  derivative of the angles (or its inverse);
* **velocities that are not the angles' derivative** (another scale or sign);
* **torques against the prior's prediction** along the same motion (the prior set's
  inverse dynamics; its inertias may be off by a factor of a few, not by 100, and not in
  sign): per joint the correlation ``rho_jj`` between measured and predicted torque and the
  least-squares scale ``s_j`` (measured ~ ``s_j`` x predicted). Refused: two joints whose
  torques each match the other joint's prediction clearly better (in ``|rho|``) than their
  own (swapped columns), a correlation below ``-MIN_CORRELATION`` (negated torque), a
  scale outside ``[1/MAX_SCALE, MAX_SCALE]`` (N·mm, motor side before the gear, ...).

Joints whose predicted torque is too small to judge (below :data:`MIN_PREDICTED` of the
largest joint's) are left out of the torque checks. ``rvm1 identify --skip-checks``
bypasses the checks for an arm known to differ that much from the prior.
"""

from __future__ import annotations

import numpy as np

from .identification_data import DataError, Filtered, JointData
from .parameters import N_JOINTS

__all__ = ["check_recording", "MAX_ANGLE_SPAN", "MAX_SCALE"]

N = N_JOINTS
#: Largest span of one joint's angles [rad]; the RV-M1's widest joint (waist) turns 300 deg.
MAX_ANGLE_SPAN = 2 * np.pi
#: Largest factor between measured torques and the prior's prediction.
MAX_SCALE = 10.0
#: Velocity over angle-derivative scale accepted as "the same unit".
VELOCITY_SCALE_TOL = 0.2
#: Swapped columns: each torque matches the other's prediction by this much more correlation.
SWAP_MARGIN = 0.3
#: A correlation this negative with the prior's prediction is a negated torque.
MIN_CORRELATION = 0.5
#: Joints predicted to move less torque than this share of the largest are not judged.
MIN_PREDICTED = 0.02

_REMEDY = " (rvm1 identify --skip-checks to fit anyway)"


def _corr(a, b):
    a, b = a - a.mean(), b - b.mean()
    den = np.sqrt((a @ a) * (b @ b))
    return float(a @ b / den) if den > 0 else 0.0


def check_angles(data: JointData, f: Filtered) -> None:
    """Refuse angles that look like degrees, and velocities that are not d(angle)/dt."""
    src = data.source
    span = np.ptp(data.q, axis=0)
    for j in np.flatnonzero(span > MAX_ANGLE_SPAN):
        raise DataError(
            f"{src}: joint {j + 1}'s angles span {span[j]:.4g}, more than {MAX_ANGLE_SPAN:.4g} "
            "rad (a full turn); are they in degrees? Label the column `q{0} [deg]` (or "
            "`q[{0}] [deg]`) to have them converted, or convert to rad".format(j + 1))
    if data.qd is None:
        return
    # f.qd is the filtered recorded velocity; compare it with the angles' own derivative
    dq = np.gradient(f.q, f.t, axis=0)
    for j in range(N):
        den = float(f.qd[:, j] @ f.qd[:, j])
        if den == 0 or float(dq[:, j] @ dq[:, j]) == 0:
            continue
        scale = float(dq[:, j] @ f.qd[:, j]) / den        # dq/dt ~ scale * qd
        if abs(scale - 1) <= VELOCITY_SCALE_TOL:
            continue
        hint = ""
        if abs(scale * 180 / np.pi - 1) <= VELOCITY_SCALE_TOL:
            hint = "; the velocities look like deg/s with angles in rad (label `qd{} [deg/s]`)"
        elif abs(scale * np.pi / 180 - 1) <= VELOCITY_SCALE_TOL:
            hint = "; the angles look like degrees with velocities in rad/s (label `q{} [deg]`)"
        raise DataError(f"{src}: joint {j + 1}'s recorded velocity is not the derivative of "
                        f"its angle: d(q{j + 1})/dt = {scale:.4g} x qd{j + 1}"
                        + hint.format(j + 1) + _REMEDY)


def check_torques(data: JointData, tau_prior: np.ndarray, tau: np.ndarray,
                  prior_name: str) -> None:
    """Refuse torques that disagree with the prior's prediction in sign, scale or column.

    Parameters
    ----------
    tau_prior, tau : ndarray, shape (K, 5)
        Predicted (prior set, along the filtered motion) and measured (filtered) torques
        [N·m].
    """
    src = data.source
    rms_pred = np.sqrt(np.mean(tau_prior ** 2, axis=0))
    judged = rms_pred > MIN_PREDICTED * rms_pred.max()
    C = np.array([[_corr(tau[:, j], tau_prior[:, k]) for k in range(N)] for j in range(N)])
    for j in range(N):
        for k in range(j + 1, N):
            if (judged[j] and judged[k] and abs(C[j, k]) > abs(C[j, j]) + SWAP_MARGIN
                    and abs(C[k, j]) > abs(C[k, k]) + SWAP_MARGIN):
                raise DataError(
                    f"{src}: torque columns {j + 1} and {k + 1} look swapped: tau{j + 1} "
                    f"correlates {C[j, k]:.2f} with the {prior_name} set's prediction for joint "
                    f"{k + 1} and {C[j, j]:.2f} with its own, tau{k + 1} {C[k, j]:.2f} and "
                    f"{C[k, k]:.2f}; check the column order" + _REMEDY)
    for j in np.flatnonzero(judged):
        if C[j, j] < -MIN_CORRELATION:
            raise DataError(
                f"{src}: joint {j + 1}'s torque looks negated: it correlates {C[j, j]:.2f} with "
                f"the {prior_name} set's prediction along the same motion; check the sign "
                "convention (positive torque drives the angle up)" + _REMEDY)
    for j in np.flatnonzero(judged):
        scale = float(tau[:, j] @ tau_prior[:, j]) / float(tau_prior[:, j] @ tau_prior[:, j])
        if not 1 / MAX_SCALE <= scale <= MAX_SCALE:
            raise DataError(
                f"{src}: joint {j + 1}'s torque is {scale:.3g} x the {prior_name} set's "
                f"prediction (accepted: 1/{MAX_SCALE:g} to {MAX_SCALE:g}); wrong unit (N·mm, "
                "kN·m?) or motor-side torque before the gear? Expected N·m at the joint"
                + _REMEDY)


def check_recording(data: JointData, f: Filtered, tau_prior: np.ndarray,
                    prior_name: str) -> None:
    """All checks of the module doc; raises :class:`DataError` naming the first failure."""
    check_angles(data, f)
    check_torques(data, tau_prior, f.tau, prior_name)
