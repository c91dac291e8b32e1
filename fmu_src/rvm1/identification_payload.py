"""The payload of a known arm: its mass, CoM and inertia from joint data.

The arm's links and friction are a known set (``--prior``, e.g. a shipped set or one you
identified before); the recording was made with an unknown rigid payload fixed to the hand
(link 5). The payload's 10 parameters ``pi_p`` (mass, first moment, inertia about frame
5's origin, in frame 5; :mod:`rvm1.regressor`'s block order) enter the torques through the
hand's columns of the regressor, ``tau - Y pi_arm = Y_5 pi_p``. With the other links known
all 10 are identifiable (rank 10 over random states); they are estimated by WLS on the
same derivative and parallel filters as :func:`rvm1.identification.identify`, and refused
unless the excitation determines them (condition number), a payload is found (mass
non-zero by 3 standard deviations) and the estimate is a physical body (its pseudo-inertia,
Wensing et al., positive semidefinite within 3 standard deviations of its smallest
eigenvalue: a point mass lies on the boundary). No consistent (semidefinite) fit as for
the full set: an estimate outside is refused, not projected.

The set written is the known arm with the payload merged into the hand (the parameter
format's ``payload`` is a point mass on the tool axis only); the payload's own mass, CoM
and centroidal inertia with their standard deviations go into the notes and the report.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .identification import MAX_CONDITION, HOLDOUT, _joint_major, _split, excitation
from .identification_checks import check_recording
from .identification_consistent import pseudo_inertia
from .identification_data import (PARALLEL_FACTOR, DataError, JointData, auto_window, filtered,
                                  parallel, spectrum)
from .identification_estimators import BaseEstimate, estimate_base
from .parameters import N_JOINTS, Robot, to_toml
from .regressor import (N_LINK_PARAMS, PARAMETER_NAMES, link_from_block, parameters_from_robot,
                        regressor, robot_from_parameters)

__all__ = ["PayloadIdentification", "identify_payload", "payload_toml", "payload_report"]

N = N_JOINTS
#: The hand's columns in the regressor.
HAND = slice(N_LINK_PARAMS * (N - 1), N_LINK_PARAMS * N)
_CHUNK = 4096


@dataclass
class PayloadIdentification:
    """Result of :func:`identify_payload`.

    Attributes
    ----------
    value, sd : ndarray, shape (10,)
        The payload's parameters in frame 5 and their standard deviations.
    mass : float
        [kg]
    com : ndarray, shape (3,)
        CoM in frame 5 [m].
    inertia : ndarray, shape (3, 3)
        Centroidal inertia in frame 5's axes [kg·m²].
    robot : Robot
        The known arm with the payload merged into the hand.
    estimate : BaseEstimate
    condition_number : float
    validation : dict
        ``{"training"|"held-out": {"identified": (5,), "arm": (5,)}}``: relative RMS torque
        error per joint with the payload and of the arm alone.
    settings : dict
    """

    value: np.ndarray
    sd: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    robot: Robot
    estimate: BaseEstimate
    condition_number: float
    validation: dict
    settings: dict


def identify_payload(data: JointData, arm: Robot, *, window: float | None = None,
                     polyorder: int = 4, torque_hold: float = 0.0,
                     cutoff: float | None = None, max_condition: float = MAX_CONDITION,
                     holdout: float = HOLDOUT, checks: bool = True,
                     name: str = "with_payload") -> PayloadIdentification:
    """Identify the payload on the hand of a known arm (module doc).

    Parameters as :func:`rvm1.identification.identify`; ``arm`` is the known set.

    Raises
    ------
    DataError
        Weak excitation of the payload's parameters, too few samples, or an estimate that
        is not a physical body.
    """
    spec = spectrum(data)
    window = auto_window(data, polyorder, spec) if window is None else window
    cutoff = PARALLEL_FACTOR * spec.bandwidth if cutoff is None else cutoff
    f = filtered(data, window, polyorder, torque_hold)
    pi_arm = parameters_from_robot(arm)
    hand = np.empty((len(f.t), N, N_LINK_PARAMS))
    known = np.empty((len(f.t), N))
    for k in range(0, len(f.t), _CHUNK):
        sl = slice(k, k + _CHUNK)
        Y = regressor(arm, f.q[sl], f.qd[sl], f.qdd[sl])
        hand[sl], known[sl] = Y[..., HAND], Y @ pi_arm
    if checks:
        check_recording(data, f, known, arm.name)
    fs = 1.0 / data.dt
    train, test = _split(len(f.t), holdout, int(round(window / data.dt)))
    rest = f.tau - known

    def part(sl):
        return parallel(fs, cutoff, hand[sl], rest[sl], f.tau[sl])

    Wt, yt, taut, decimation = part(train)
    if len(yt) < 3 * N_LINK_PARAMS:
        raise DataError(f"{data.source}: too short: {len(yt)} samples after filtering and "
                        f"decimation for the payload's {N_LINK_PARAMS} parameters")
    W, y = _joint_major(Wt), yt.T.reshape(-1)
    names = [f"payload {p[:-1]}" for p in PARAMETER_NAMES[HAND]]
    cond, weak = excitation(W, None, max_condition, names)
    if not cond <= max_condition:
        raise DataError(f"{data.source}: weak excitation of the payload: condition number "
                        f"{cond:.4g} (limit {max_condition:g}); left undetermined: "
                        f"{', '.join(weak)}. Move the wrist (joints 4, 5) through a richer "
                        "motion")
    est = estimate_base(W, y, "wls", max(1, int(round(2 * fs / (cutoff * decimation)))))
    value = est.value
    # physical: J positive semidefinite (a point mass lies on the boundary); refused when
    # its smallest eigenvalue is below zero by more than 3 standard deviations
    eig, vec = np.linalg.eigh(pseudo_inertia(value))
    v = vec[:, 0]
    grad = np.array([v @ pseudo_inertia(e) @ v for e in np.eye(N_LINK_PARAMS)])  # d eig / d pi
    eig_sd = float(np.sqrt(grad @ est.cov @ grad))
    if abs(value[0]) < 3 * est.sd[0]:
        raise DataError(f"{data.source}: no payload found: its mass is {value[0]:.3g} ± "
                        f"{est.sd[0]:.2g} kg, zero within 3 standard deviations; is the "
                        "payload on, and the arm set the arm without it?")
    if not (value[0] > 0 and eig[0] >= -3 * eig_sd):
        raise DataError(f"{data.source}: the payload's estimate is not a physical body "
                        f"(mass {value[0]:.4g} ± {est.sd[0]:.2g} kg, first moment "
                        f"{np.round(value[1:4], 6).tolist()} kg·m, smallest pseudo-inertia eigenvalue "
                        f"{eig[0]:.3g} ± {eig_sd:.2g}): the torques do not determine its mass "
                        "distribution (a payload too light for the torque noise, or the arm "
                        "set is not the arm's)")
    m, c, Ic = link_from_block(value)
    pi_total = pi_arm.copy()
    pi_total[HAND] += value
    robot = robot_from_parameters(
        pi_total, arm, name=name, provenance="identified",
        description=f"{arm.name} with a payload identified from {data.source} "
                    f"({len(data.t)} samples): {m:.4g} kg at {np.round(c, 4).tolist()} m in "
                    "frame 5, merged into the hand")
    robot = robot.replace(links=tuple(arm.links[:N - 1]) + (robot.links[N - 1],),
                          provenance=dict(arm.provenance))
    sets = {"identified": value, "arm": np.zeros(N_LINK_PARAMS)}

    def errors(Wp, yp, taup):
        rms = np.sqrt(np.mean(taup ** 2, axis=0))
        return {k: np.sqrt(np.mean((Wp @ v - yp) ** 2, axis=0)) / np.where(rms > 0, rms, 1.0)
                for k, v in sets.items()}

    validation = {"training": errors(Wt, yt, taut)}
    if test is not None:
        We, ye, taue, _ = part(test)
        validation["held-out"] = errors(We, ye, taue)
    return PayloadIdentification(value, est.sd, float(m), c, Ic, robot, est, cond, validation,
                                 {"window": window, "cutoff": cutoff, "decimation": decimation,
                                  "arm": arm.name, "holdout": holdout})


def _short(values):
    return "[" + ", ".join(f"{float(v):.6g}" for v in np.ravel(values)) + "]"


def payload_toml(result) -> str:
    """TOML text of a :class:`~rvm1.identification_payload.PayloadIdentification`: the known
    arm with the payload merged into the hand; the payload's own values in notes and record."""
    sd = result.sd
    note = (f"the {result.settings['arm']} hand with an identified payload merged: payload "
            f"{result.mass:.6g} ± {sd[0]:.2g} kg")
    text = to_toml(result.robot, notes={"links.hand.mass": note})
    lines = ["", "# ---- payload identification record (rvm1 identify --payload) ----",
             f"# known arm {result.settings['arm']}; condition number "
             f"{result.condition_number:.4g}; filter {result.settings}",
             f"# payload mass {result.mass:.6g} kg, CoM {_short(result.com)} m in frame 5, "
             f"centroidal inertia {_short(result.inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])}"
             " kg·m² (xx yy zz xy xz yz)",
             "# payload parameters in frame 5 (WLS ± 1 sigma):"]
    lines += [f"#   {name[:-1]} = {v:.6g} ± {e:.2g}" for name, v, e
              in zip(PARAMETER_NAMES[40:50], result.value, sd)]
    return text + "\n".join(lines) + "\n"


def payload_report(result, data) -> str:
    """Markdown report of a payload identification: the payload and the torque fit."""
    v = result.validation
    lines = [f"# Payload on the {result.settings['arm']} arm", "",
             f"- recording: {data.source}, {len(data.t)} samples at {1 / data.dt:.6g} Hz",
             f"- derivative window {result.settings['window']:.4g} s, parallel filter "
             f"{result.settings['cutoff']:.4g} Hz, decimated by {result.settings['decimation']}",
             f"- condition number of the payload's regressor: {result.condition_number:.4g}",
             f"- mass {result.mass:.6g} ± {result.sd[0]:.2g} kg; CoM {_short(result.com)} m "
             "(frame 5)",
             f"- centroidal inertia xx yy zz xy xz yz: "
             f"{_short(result.inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])} kg·m²", "",
             "## Torque fit (relative RMS error per joint, parallel-filtered torques)", "",
             "| part | set | " + " | ".join(f"joint {j + 1}" for j in range(N_JOINTS)) + " |",
             "|---|---|" + "---|" * N_JOINTS]
    for part in ("training", "held-out"):
        for label in ("identified", "arm"):
            if part in v:
                name = "with payload" if label == "identified" else f"{result.settings['arm']} alone"
                lines.append(f"| {part} | {name} | "
                             + " | ".join(f"{100 * e:.3g} %" for e in v[part][label]) + " |")
    lines.append("")
    return "\n".join(lines)
