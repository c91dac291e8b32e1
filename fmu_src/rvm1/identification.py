"""Identification of a parameter set from joint data: base parameters, then a consistent set.

1. **Base parameters** (:mod:`rvm1.base_parameters`) by least squares on the stacked base
   regressor ``W pi_base = tau`` of filtered data (:mod:`rvm1.identification_data`):
   ordinary (OLS), then weighted (WLS, Gautier's scheme: each joint's rows divided by
   that joint's residual standard deviation from OLS). Standard deviations from the
   covariance ``sigma² (WᵀW)⁻¹``, inflated by the residuals' integrated autocorrelation
   time (the smoothing filter correlates neighbouring samples).
2. **Excitation check**: the condition number of W with unit-norm columns; above
   ``max_condition`` the data are refused, naming the base parameters that span the
   weak directions (the right singular vectors of the small singular values).
3. **Physically consistent full set** (:mod:`rvm1.identification_consistent`): the
   semidefinite program ``min |R (K pi - pi_base_hat)|² + lambda² |(pi - pi_prior) / s|²``
   over links whose pseudo-inertias keep a margin from the boundary, friction >= 0; R the
   Cholesky factor of the base estimate's information matrix (the first term equals the
   torque residual up to a constant), the second a weak pull towards a prior set (default
   ``cad``) that only decides the directions the torques do not determine. Solved to a
   certified duality gap; a failed solve is refused. Standard deviations of the full set
   from the linearised posterior ``(Aᵀ A)⁻¹``, ``A = [R K; lambda diag(1/s)]``; a value
   whose standard deviation exceeds its own scale is flagged as set by the prior.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .base_parameters import BaseParameters, base_parameters
from .identification_consistent import SolveResult, solve
from .identification_data import DataError, Filtered, JointData, auto_window, filtered
from .parameters import LINK_NAMES, N_JOINTS, Robot
from .regressor import (N_LINK_PARAMS, link_from_block, parameters_from_robot,
                        regressor, robot_from_parameters)

__all__ = ["BaseEstimate", "Identification", "estimate_base", "estimate_base_iv", "excitation",
           "consistent_parameters", "identify", "predict", "stack", "value_uncertainty"]

N = N_JOINTS
#: Default limit on the column-normalised condition number of the base regressor.
MAX_CONDITION = 1e3
#: Default share of a recording held out for validation.
HOLDOUT = 0.25
#: Fewest held-out samples.
MIN_HELD_OUT = 20
#: Scale floors of the prior term per parameter kind (kg, kg·m, kg·m², friction).
_SCALE_FLOOR = {"m": 0.1, "mc": 0.01, "I": 1e-3, "f": 0.01}


@dataclass
class BaseEstimate:
    """A least-squares estimate of the base parameters.

    Attributes
    ----------
    value, sd : ndarray, shape (r,)
        Estimate and standard deviation (units of :data:`rvm1.regressor.PARAMETER_UNITS`).
    cov : ndarray, shape (r, r)
    method : str
        ``"ols"`` or ``"wls"``.
    residual_rms : ndarray, shape (5,)
        RMS torque residual per joint [N·m].
    """

    value: np.ndarray
    sd: np.ndarray
    cov: np.ndarray
    method: str
    residual_rms: np.ndarray


def stack(robot: Robot, base: BaseParameters, f: Filtered, coulomb_velocity=None):
    """Base regressor and torques of filtered data: W (5K, r), y (5K,) (joint-major rows)."""
    Y = base.reduce(regressor(robot, f.q, f.qd, f.qdd, coulomb_velocity))
    return Y.transpose(1, 0, 2).reshape(-1, base.n_base), f.tau.T.reshape(-1)


def _autocorrelation_time(r, max_lag):
    """1 + 2 sum of the autocorrelation of r up to max_lag (>= 1)."""
    r = r - r.mean()
    var = r @ r
    if var == 0:
        return 1.0
    rho = [r[:-k] @ r[k:] / var for k in range(1, min(max_lag, len(r) - 1) + 1)]
    return max(1.0, 1.0 + 2.0 * float(np.sum(rho)))


def estimate_base(W, y, method: str = "wls", correlation_lag: int = 0) -> BaseEstimate:
    """OLS or WLS estimate of the base parameters (module doc).

    Parameters
    ----------
    W : ndarray, shape (5K, r)
        Stacked base regressor, joint-major rows (joint 1's K rows first).
    y : ndarray, shape (5K,)
        Torques in the same order [N·m].
    method : {"ols", "wls"}
    correlation_lag : int
        Largest lag [samples] over which residuals are taken as correlated (the filter
        window); 0 treats them as independent.
    """
    if method not in ("ols", "wls"):
        raise ValueError(f"method: expected 'ols' or 'wls', got {method!r}")
    rows, r = W.shape
    K = rows // N
    pi, *_ = np.linalg.lstsq(W, y, rcond=None)
    res = (y - W @ pi).reshape(N, K)
    weights = np.ones(N)
    if method == "wls":
        sigma_j = np.sqrt(np.sum(res ** 2, axis=1) / max(K - r / N, 1.0))
        weights = 1.0 / np.where(sigma_j > 0, sigma_j, sigma_j[sigma_j > 0].min()
                                 if np.any(sigma_j > 0) else 1.0)
        w = np.repeat(weights, K)
        pi, *_ = np.linalg.lstsq(W * w[:, None], y * w, rcond=None)
        res = (y - W @ pi).reshape(N, K)
    wres = res * weights[:, None]
    s2 = float(np.sum(wres ** 2) / max(rows - r, 1))
    if not s2 > 0:
        raise DataError("the torques are fitted exactly (residual 0: all-zero or constant "
                        "torques?); no uncertainty can be estimated from them")
    inflation = max(_autocorrelation_time(wres[j], correlation_lag) for j in range(N)) \
        if correlation_lag else 1.0
    Ww = W * np.repeat(weights, K)[:, None]
    cov = s2 * inflation * np.linalg.pinv(Ww.T @ Ww)
    return BaseEstimate(pi, np.sqrt(np.diag(cov)), cov, method,
                        np.sqrt(np.mean(res ** 2, axis=1)))


def estimate_base_iv(W, Z, y, correlation_lag: int = 0) -> BaseEstimate:
    """Instrumental-variable estimate of the base parameters (closed-loop data).

    In a closed loop the torque is computed from the *measured* angles, so the noise of
    the regressor W (built from them) is correlated with the torque and least squares is
    biased. ``Z`` is the same regressor built from signals that follow the motion but
    carry none of its measurement noise (here the tracked reference, which the loop does
    not feed back into): ``pi = (Zᵀ W)⁻¹ Zᵀ y`` (Janot, Vandanjon & Gautier's IDIM-IV uses
    a simulated model output as Z; the reference is the simplest such instrument). Rows
    are weighted per joint by the inverse residual standard deviation of a first IV pass,
    as WLS does. Covariance ``s² (ZᵀW)⁻¹ ZᵀZ (WᵀZ)⁻¹`` (weighted), inflated like
    :func:`estimate_base`'s.
    """
    rows, r = W.shape
    K = rows // N
    weights = np.ones(N)
    for _ in range(2):
        w = np.repeat(weights, K)
        Ww, Zw, yw = W * w[:, None], Z * w[:, None], y * w
        A = Zw.T @ Ww
        pi = np.linalg.solve(A, Zw.T @ yw)
        res = (y - W @ pi).reshape(N, K)
        sigma_j = np.sqrt(np.sum(res ** 2, axis=1) / max(K - r / N, 1.0))
        if not np.all(sigma_j > 0):
            raise DataError("the torques are fitted exactly (residual 0: all-zero or constant "
                            "torques?); no uncertainty can be estimated from them")
        new = 1.0 / sigma_j
        if np.allclose(new, weights):
            break
        weights = new
    wres = res * weights[:, None]
    s2 = float(np.sum(wres ** 2) / max(rows - r, 1))
    inflation = max(_autocorrelation_time(wres[j], correlation_lag) for j in range(N)) \
        if correlation_lag else 1.0
    A_inv = np.linalg.inv(A)
    cov = s2 * inflation * A_inv @ (Zw.T @ Zw) @ A_inv.T
    return BaseEstimate(pi, np.sqrt(np.diag(cov)), cov, "iv", np.sqrt(np.mean(res ** 2, axis=1)))


def excitation(W, base: BaseParameters, max_condition: float = MAX_CONDITION):
    """Condition number of W with unit columns, and the base parameters of weak directions.

    Returns
    -------
    cond : float
    weak : list of str
        Base parameters (``"b7 = YZ2"``) with a large share (> 0.3 in magnitude) in a
        right singular vector whose singular value is below ``s_max / max_condition``.
    """
    norms = np.linalg.norm(W, axis=0)
    if np.any(norms == 0):
        return np.inf, [f"b{k + 1} = {base.names[k]} (never excited)"
                        for k in np.flatnonzero(norms == 0)]
    Wn = W / norms
    ev, V = np.linalg.eigh(Wn.T @ Wn)           # squared singular values, ascending
    s = np.sqrt(np.maximum(ev, 0.0))[::-1]
    Vt = V[:, ::-1].T
    cond = float(s[0] / s[-1]) if s[-1] > 0 else np.inf
    weak = []
    for k in np.flatnonzero(s < s[0] / max_condition):
        for j in np.flatnonzero(np.abs(Vt[k]) > 0.3):
            label = f"b{j + 1} = {base.names[j]}"
            if label not in weak:
                weak.append(label)
    return cond, weak


# ---------------------------------------------------------------- consistent set

def _prior_scale(pi_prior):
    kinds = ["m"] + ["mc"] * 3 + ["I"] * 6
    floor = np.array([_SCALE_FLOOR[k] for k in kinds * N] + [_SCALE_FLOOR["f"]] * 2 * N)
    return np.maximum(np.abs(pi_prior), floor)


def consistent_parameters(base: BaseParameters, est: BaseEstimate, prior: Robot,
                          prior_weight: float = 1e-3):
    """The physically consistent full parameter vector closest to the base estimate.

    Returns
    -------
    pi : ndarray, shape (60,)
    cov : ndarray, shape (60, 60)
        Linearised posterior covariance.
    prior_share : ndarray, shape (60,)
        Posterior over prior standard deviation per parameter: near 1 where the torques
        say nothing and the prior decides.
    """
    pi_prior = parameters_from_robot(prior)
    s = _prior_scale(pi_prior)
    info = np.linalg.pinv(est.cov)
    R = scipy.linalg.cholesky(0.5 * (info + info.T) + 1e-12 * np.trace(info) / len(info)
                              * np.eye(len(info)))
    sol = solve(R @ base.K, R @ est.value, prior_weight / s, pi_prior)
    if not sol.ok:
        raise DataError(f"the physically consistent fit did not reach its optimum: "
                        f"{sol.status} (objective {sol.objective:.6g}, gap {sol.gap:.3g}); "
                        "no parameter set written")
    pi = sol.pi
    A = np.vstack([R @ base.K, np.diag(prior_weight / s)])
    _, sv, Vt = np.linalg.svd(A, full_matrices=False)      # (AᵀA)⁻¹ without squaring cond(A)
    cov = (Vt.T / sv ** 2) @ Vt
    prior_share = np.sqrt(np.diag(cov)) / (s / prior_weight)
    return pi, cov, prior_share, sol


# ---------------------------------------------------------------- top level

@dataclass
class Identification:
    """The result of :func:`identify` (see the module doc for each step)."""

    base: BaseParameters
    ols: BaseEstimate
    wls: BaseEstimate
    condition_number: float
    pi: np.ndarray
    cov: np.ndarray
    prior_share: np.ndarray
    robot: Robot
    n_samples: int
    solve: SolveResult
    settings: dict = field(default_factory=dict)
    #: ``{"training": {"identified": (5,), "prior": (5,)}, "held-out": {...}, "samples":
    #: {...}}``: relative RMS torque errors per joint (:func:`identify`).
    validation: dict = field(default_factory=dict)
    #: The prior set (with the Coulomb velocity used).
    prior: Robot | None = None
    #: The instrumental-variable estimate (closed-loop data), else None.
    iv: BaseEstimate | None = None

    @property
    def estimate(self) -> BaseEstimate:
        """The base estimate the full set was fitted to: IV for closed loop, else WLS."""
        return self.iv or self.wls

    @property
    def sd(self) -> np.ndarray:
        """Standard deviation of each full parameter, shape (60,)."""
        return np.sqrt(np.diag(self.cov))


def identify(data: JointData, prior: Robot, *, window: float | None = None, polyorder: int = 4,
             torque_hold: bool = False, max_condition: float = MAX_CONDITION,
             prior_weight: float = 1e-3, coulomb_velocity: float | None = None,
             name: str = "identified", checks: bool = True,
             holdout: float = HOLDOUT, closed_loop: bool = False) -> Identification:
    """Identify a physically consistent parameter set from joint data.

    Parameters
    ----------
    data : JointData
        Checked joint data (:func:`rvm1.identification_read.read_data`).
    prior : Robot
        Geometry, gravity and Coulomb velocity scale of the arm, and the prior for the
        directions the torques do not determine.
    window, polyorder, torque_hold
        Filter settings (:func:`rvm1.identification_data.filtered`); window None chooses it
        from the motion's bandwidth (:func:`rvm1.identification_data.auto_window`).
    max_condition : float
        Refuse data whose column-normalised base regressor is worse conditioned.
    prior_weight : float
        lambda of the prior term (module doc).
    coulomb_velocity : float, optional
        Velocity scale of the Coulomb term [rad/s]; default the prior's.
    checks : bool
        Run :func:`rvm1.identification_checks.check_recording` (units, signs, scale and
        column order against the prior) before fitting.
    holdout : float
        Share of the recording, at its end, kept out of the fit to validate it (0 fits on
        everything and validates on the training data only).
    closed_loop : bool
        The torques were computed by a controller from the measured angles: estimate the
        base parameters by instrumental variables (:func:`estimate_base_iv`) with the
        recording's tracked reference as instruments (``data.reference`` required).

    Raises
    ------
    DataError
        A recording the checks refuse, too few samples for the base parameters, or weak
        excitation (the message gives the condition number and the base parameters left
        unidentifiable).
    """
    from .identification_checks import check_recording
    base = base_parameters(prior)
    window_from = "given"
    if window is None:
        window, window_from = auto_window(data, polyorder), "from the bandwidth"
    f = filtered(data, window, polyorder, torque_hold)
    if checks:
        check_recording(data, f, predict(prior, f), prior.name)
    if closed_loop and data.reference is None:
        raise DataError(f"{data.source}: closed-loop identification needs the tracked "
                        "reference (columns q_ref, qd_ref, qdd_ref, as rvm1's recordings have) "
                        "for its instruments")
    f_ref = None
    if closed_loop:
        keep = np.searchsorted(data.t, f.t)
        f_ref = Filtered(f.t, *(x[keep] for x in data.reference), f.tau)
    if not 0 <= holdout < 1:
        raise ValueError(f"holdout: expected a share from 0 to below 1, got {holdout!r}")
    lag = int(round(window / data.dt))
    f_all = f
    f, f_test = _split(f, holdout, lag)
    W, y = stack(prior, base, f, coulomb_velocity)
    if f_ref is not None:
        f_ref, _ = _split(f_ref, holdout, lag)
        Z, _ = stack(prior, base, f_ref, coulomb_velocity)
    if len(f.t) < 3 * base.n_base:
        raise DataError(f"{data.source}: too short: {len(f.t)} filtered samples for "
                        f"{base.n_base} base parameters (need at least {3 * base.n_base})")
    cond, weak = excitation(W, base, max_condition)
    if not cond <= max_condition:
        raise DataError(
            f"{data.source}: weak excitation: the base regressor's condition number is "
            f"{cond:.4g} (limit {max_condition:g}); left unidentifiable: {', '.join(weak)}. "
            "Record a richer motion (e.g. `rvm1 excite`) moving every joint")
    try:
        ols = estimate_base(W, y, "ols", lag)
        wls = estimate_base(W, y, "wls", lag)
        iv = estimate_base_iv(W, Z, y, lag) if f_ref is not None else None
    except DataError as exc:
        raise DataError(f"{data.source}: {exc}") from None
    v_c = prior.coulomb_velocity if coulomb_velocity is None else coulomb_velocity
    template = prior if coulomb_velocity is None else prior.replace(coulomb_velocity=v_c)
    pi, cov, share, solve_result = consistent_parameters(base, iv or wls, template,
                                                         prior_weight)
    robot = robot_from_parameters(
        pi, template, name=name, provenance="identified",
        description=f"identified from {data.source} ({len(data.t)} samples); base parameters "
                    f"by {'IV (closed loop)' if iv else 'WLS'}, full set physically consistent, "
                    f"prior set {prior.name}")
    validation = {"training": _fit_errors(f, robot, template)}
    if f_test is not None:
        validation["held-out"] = _fit_errors(f_test, robot, template)
    validation["samples"] = {"training": len(f.t), "held-out": 0 if f_test is None
                             else len(f_test.t), "filtered": len(f_all.t)}
    return Identification(base, ols, wls, cond, pi, cov, share, robot, len(data.t), solve_result,
                          {"window": window, "window_from": window_from,
                           "polyorder": polyorder, "torque_hold": torque_hold,
                           "prior": prior.name, "prior_weight": prior_weight,
                           "coulomb_velocity": v_c, "holdout": holdout,
                           "closed_loop": closed_loop}, validation, template, iv)




def _split(f: Filtered, holdout: float, gap: int):
    """Training and held-out parts of filtered samples (the end held out), ``gap`` samples
    apart so that no filter window spans both; the held-out part None for holdout 0."""
    if holdout == 0:
        return f, None
    k = int(round(len(f.t) * (1 - holdout)))

    def part(sl):
        return Filtered(f.t[sl], f.q[sl], f.qd[sl], f.qdd[sl], f.tau[sl])
    if len(f.t) - k - gap < MIN_HELD_OUT:
        raise DataError(f"too short to hold out {holdout:g} of the recording for validation "
                        f"({max(len(f.t) - k - gap, 0)} samples after the filter's gap, need "
                        f"{MIN_HELD_OUT}); record longer or pass --holdout 0")
    return part(slice(0, k)), part(slice(k + gap, len(f.t)))


def _fit_errors(f: Filtered, robot: Robot, prior: Robot) -> dict:
    """Relative RMS torque error per joint (RMS of predicted minus measured over RMS of
    measured, filtered torques) of the identified and of the prior set."""
    rms = np.sqrt(np.mean(f.tau ** 2, axis=0))
    out = {}
    for label, r in (("identified", robot), ("prior", prior)):
        err = np.sqrt(np.mean((predict(r, f) - f.tau) ** 2, axis=0))
        out[label] = err / np.where(rms > 0, rms, 1.0)
    return out


def predict(robot: Robot, f: Filtered) -> np.ndarray:
    """Torques of a parameter set along filtered samples (K, 5) [N·m], via the regressor."""
    return regressor(robot, f.q, f.qd, f.qdd) @ parameters_from_robot(robot)



def _link_values(block):
    """mass, com (3), centroidal entries xx yy zz xy xz yz of one link's 10 parameters."""
    m, c, Ic = link_from_block(block)
    return np.array([m, *c, Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]])


_VALUE_KEYS = ("mass", "com", "com", "com", "inertia.xx", "inertia.yy", "inertia.zz",
               "inertia.xy", "inertia.xz", "inertia.yz")


def value_uncertainty(result: Identification):
    """Standard deviations of the parameter-file values and whether the prior sets them.

    Returns
    -------
    sd : dict
        ``{"links.<name>.mass": sd, "links.<name>.com": "sd_x, sd_y, sd_z" ...}``, floats
        (a string of three for the CoM); first-order propagation of the posterior
        covariance through (m, m c, I_o) -> (m, c, I_c).
    from_prior : dict
        Same keys: True where the posterior standard deviation exceeds the value's own
        scale ``s`` (the prior's standard deviation is ``s / lambda``): the torques leave
        the value to the prior.
    """
    s_prior = np.sqrt(np.diag(result.cov)) / np.maximum(result.prior_share, 1e-300)
    sd, from_prior = {}, {}
    for i, name in enumerate(LINK_NAMES):
        sl = slice(N_LINK_PARAMS * i, N_LINK_PARAMS * (i + 1))
        block = result.pi[sl]
        J = np.empty((10, N_LINK_PARAMS))
        for k in range(N_LINK_PARAMS):
            h = 1e-7 * max(abs(block[k]), 1e-3)
            e = np.zeros(N_LINK_PARAMS)
            e[k] = h
            J[:, k] = (_link_values(block + e) - _link_values(block - e)) / (2 * h)
        post = np.sqrt(np.maximum(np.diag(J @ result.cov[sl, sl] @ J.T), 0.0))
        prior = np.sqrt(np.diag((J * s_prior[sl] ** 2) @ J.T))
        share = post / np.where(prior > 0, prior, 1.0)
        for key in dict.fromkeys(_VALUE_KEYS):
            idx = [k for k, kk in enumerate(_VALUE_KEYS) if kk == key]
            full = f"links.{name}.{key}"
            sd[full] = ", ".join(f"{post[k]:.3g}" for k in idx) if len(idx) > 1 else float(post[idx[0]])
            from_prior[full] = bool(np.all(share[idx] > result.settings["prior_weight"]))
    return sd, from_prior
