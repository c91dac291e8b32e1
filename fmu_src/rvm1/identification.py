"""Identification of a parameter set from joint data: base parameters, then a consistent set.

1. **Base parameters** (:mod:`rvm1.base_parameters`) by least squares on the stacked base
   regressor ``W pi_base = tau`` of filtered data (:mod:`rvm1.identification_data`: the
   regressor from Savitzky-Golay derivatives, then it and the torques through the same
   parallel low-pass and decimation): ordinary (OLS), then weighted (WLS, Gautier's
   scheme: each joint's rows divided by that joint's residual standard deviation from
   OLS). Standard deviations from the covariance ``sigma² (WᵀW)⁻¹``, inflated by the
   residuals' integrated autocorrelation time (the parallel filter correlates
   neighbouring samples). The regressor is computed once; the validation's predictions
   are its products with each set's base parameters.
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
from .identification_estimators import BaseEstimate, estimate_base, estimate_base_iv
from .identification_terms import Terms, check_identifiable
from .identification_floor import lower_bound, noise_floor, overall_errors
from .identification_window import choose_window
from .identification_data import (PARALLEL_FACTOR, DataError, Filtered, JointData, auto_window,
                                  filtered, parallel, spectrum)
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


def stack(robot: Robot, base: BaseParameters, f: Filtered, coulomb_velocity=None):
    """Base regressor and torques of filtered data: W (5K, r), y (5K,) (joint-major rows)."""
    Y = base.reduce(regressor(robot, f.q, f.qd, f.qdd, coulomb_velocity))
    return Y.transpose(1, 0, 2).reshape(-1, base.n_base), f.tau.T.reshape(-1)


def excitation(W, base: BaseParameters | None, max_condition: float = MAX_CONDITION, extra=()):
    """Condition number of W with unit columns, and the base parameters of weak directions.

    ``extra`` names W's columns beyond the base parameters (optional model terms,
    :mod:`rvm1.identification_terms`); ``base`` None: ``extra`` names them all.

    Returns
    -------
    cond : float
    weak : list of str
        Base parameters (``"b7 = YZ2"``) with a large share (> 0.3 in magnitude) in a
        right singular vector whose singular value is below ``s_max / max_condition``.
    """
    labels = ([f"b{k + 1} = {name}" for k, name in enumerate(base.names)] if base else []) \
        + list(extra)
    norms = np.linalg.norm(W, axis=0)
    if np.any(norms == 0):
        return np.inf, [f"{labels[k]} (never excited)" for k in np.flatnonzero(norms == 0)]
    Wn = W / norms
    ev, V = np.linalg.eigh(Wn.T @ Wn)           # squared singular values, ascending
    s = np.sqrt(np.maximum(ev, 0.0))[::-1]
    Vt = V[:, ::-1].T
    cond = float(s[0] / s[-1]) if s[-1] > 0 else np.inf
    weak = []
    for k in np.flatnonzero(s < s[0] / max_condition):
        for j in np.flatnonzero(np.abs(Vt[k]) > 0.3):
            label = labels[j]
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
    #: {...}}``: relative RMS torque errors per joint (:func:`identify`); ``"overall":
    #: {"training": {"identified": float, "prior": float}, "held-out": {...}}`` the same
    #: over all joints together, ``"lower bound"`` the least overall held-out error any
    #: base-parameter vector reaches, ``"noise floor"`` about the one an exact set would
    #: score on data this noisy (None for closed loop); :mod:`rvm1.identification_floor`.
    validation: dict = field(default_factory=dict)
    #: The prior set (with the Coulomb velocity used).
    prior: Robot | None = None
    #: The instrumental-variable estimate (closed-loop data), else None.
    iv: BaseEstimate | None = None
    #: Optional model terms identified beside the set (:mod:`rvm1.identification_terms`).
    terms: Terms = field(default_factory=Terms)
    #: Their values given the written set, and standard deviations, shapes (len(terms),).
    term_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    term_sd: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def estimate(self) -> BaseEstimate:
        """The estimate the full set was fitted to: IV for closed loop, else WLS (base
        parameters, then the optional terms)."""
        return self.iv or self.wls

    @property
    def sd(self) -> np.ndarray:
        """Standard deviation of each full parameter, shape (60,)."""
        return np.sqrt(np.diag(self.cov))


def identify(data: JointData, prior: Robot, *, window: float | None = None, polyorder: int = 4,
             torque_hold: float = 0.0, max_condition: float = MAX_CONDITION,
             prior_weight: float = 1e-3, coulomb_velocity: float | None = None,
             name: str = "identified", checks: bool = True,
             holdout: float = HOLDOUT, closed_loop: bool = False,
             cutoff: float | None = None, terms: Terms | None = None) -> Identification:
    """Identify a physically consistent parameter set from joint data.

    Parameters
    ----------
    data : JointData
        Checked joint data (:func:`rvm1.identification_read.read_data`).
    prior : Robot
        Geometry, gravity and Coulomb velocity scale of the arm, and the prior for the
        directions the torques do not determine.
    window, polyorder, torque_hold
        Derivative filter settings (:func:`rvm1.identification_data.filtered`); window None
        chooses it from the spectrum (:func:`rvm1.identification_data.auto_window`).
    cutoff : float, optional
        Cut-off of the parallel filter [Hz] (:func:`rvm1.identification_data.parallel`);
        default :data:`~rvm1.identification_data.PARALLEL_FACTOR` x the motion's bandwidth.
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
    terms : Terms, optional
        Rotor inertias and torque offsets to identify beside the set
        (:mod:`rvm1.identification_terms`); refused if the torques cannot tell them apart.

    Raises
    ------
    DataError
        A recording the checks refuse, too few samples for the base parameters, or weak
        excitation (the message gives the condition number and the base parameters left
        unidentifiable).
    """
    from .identification_checks import check_recording
    if not 0 <= holdout < 1:
        raise ValueError(f"holdout: expected a share from 0 to below 1, got {holdout!r}")
    if closed_loop and data.reference is None:
        raise DataError(f"{data.source}: closed-loop identification needs the tracked "
                        "reference (columns q_ref, qd_ref, qdd_ref, as rvm1's recordings have) "
                        "for its instruments")
    base = base_parameters(prior)
    terms = terms or Terms()
    check_identifiable(terms, prior, base)
    v_c = prior.coulomb_velocity if coulomb_velocity is None else coulomb_velocity
    template = prior if coulomb_velocity is None else prior.replace(coulomb_velocity=v_c)
    spec = spectrum(data)
    cutoff_from = "given"
    if cutoff is None:
        cutoff, cutoff_from = PARALLEL_FACTOR * spec.bandwidth, "from the bandwidth"

    def columns(g):
        """The regressor's columns of filtered samples: base parameters, then terms."""
        return np.concatenate([_base_regressor(template, base, g), terms.columns(g.qdd)],
                              axis=2)

    window_from, auto = "given", window is None
    if auto:
        window, window_from = auto_window(data, polyorder, spec), "from the spectrum"
    f = filtered(data, window, polyorder, torque_hold)
    Wf = _base_regressor(template, base, f)
    pi_prior = base.K @ parameters_from_robot(template)
    if checks:          # units, signs, scale: before any fit, on the spectrum's window
        check_recording(data, f, Wf @ pi_prior, prior.name)
    if auto and not closed_loop:
        # closed loop: the cross-validation's least squares is biased (it chose windows
        # that doubled the IV estimate's bias, in sd), so the spectrum's window stays
        first = window
        window, scores = choose_window(data, columns, first, polyorder, torque_hold, cutoff,
                                       1 - holdout)
        if scores:
            window_from = (f"cross-validated on the training part: {window / first:.3g}x "
                           f"the spectrum's {first:.4g} s, error {100 * scores[window]:.3g} "
                           f"% against {100 * scores.get(first, np.nan):.3g} %")
        if window != first:
            f = filtered(data, window, polyorder, torque_hold)
            Wf = _base_regressor(template, base, f)
    Wf = np.concatenate([Wf, terms.columns(f.qdd)], axis=2)
    Zf = None
    if closed_loop:
        keep = np.searchsorted(data.t, f.t)
        ref = Filtered(f.t, *(x[keep] for x in data.reference), f.tau)
        Zf = np.concatenate([_base_regressor(template, base, ref), terms.columns(ref.qdd)],
                            axis=2)
    lag = int(round(window / data.dt))
    fs = 1.0 / data.dt
    train, test = _split(len(f.t), holdout, lag)

    def part(sl):
        """Parallel-filtered, decimated regressor (K', 5, r), torques (K', 5), instruments."""
        out = parallel(fs, cutoff, Wf[sl], f.tau[sl], *(() if Zf is None else (Zf[sl],)))
        return out[0], out[1], (out[2] if Zf is not None else None), out[-1]

    Wt, taut, Zt, decimation = part(train)
    n_est = base.n_base + len(terms)
    if len(taut) < 3 * n_est:
        raise DataError(f"{data.source}: too short: {len(taut)} samples after filtering and "
                        f"decimation by {decimation} for {n_est} parameters (need at least "
                        f"{3 * n_est}); record longer")
    W, y = _joint_major(Wt), taut.T.reshape(-1)
    cond, weak = excitation(W, base, max_condition, [f"{name} ({text})" for name, text in
                                                     zip(terms.names, terms.descriptions)])
    if not cond <= max_condition:
        raise DataError(
            f"{data.source}: weak excitation: the base regressor's condition number is "
            f"{cond:.4g} (limit {max_condition:g}); left unidentifiable: {', '.join(weak)}. "
            "Record a richer motion (e.g. `rvm1 excite`) moving every joint")
    # residuals stay correlated over the parallel filter's impulse response
    corr_lag = max(1, int(round(2 * fs / (cutoff * decimation))))
    try:
        ols = estimate_base(W, y, "ols", corr_lag)
        wls = estimate_base(W, y, "wls", corr_lag)
        iv = estimate_base_iv(W, _joint_major(Zt), y, corr_lag) if Zt is not None else None
    except DataError as exc:
        raise DataError(f"{data.source}: {exc}") from None
    est = iv or wls
    r = base.n_base
    pi, cov, share, solve_result = consistent_parameters(
        base, BaseEstimate(est.value[:r], est.sd[:r], est.cov[:r, :r], est.method,
                           est.residual_rms), template, prior_weight)
    # the terms given the written set: their conditional mean under the estimate's
    # covariance (the consistent fit minimised over them in closed form)
    C = est.cov
    term_values = est.value[r:] + C[r:, :r] @ np.linalg.lstsq(C[:r, :r], base.K @ pi
                                                               - est.value[:r], rcond=None)[0]
    robot = robot_from_parameters(
        pi, template, name=name, provenance="identified",
        description=f"identified from {data.source} ({len(data.t)} samples); base parameters "
                    f"by {'IV (closed loop)' if iv else 'WLS'}, full set physically consistent, "
                    f"prior set {prior.name}")
    sets = {"identified": np.concatenate([base.K @ pi, term_values]),
            "prior": np.concatenate([pi_prior, np.zeros(len(terms))])}
    validation = {"training": _fit_errors(Wt, taut, sets),
                  "overall": {"training": overall_errors(Wt, taut, sets)}}
    n_test = 0
    if test is not None:
        We, taue, _, _ = part(test)
        validation["held-out"] = _fit_errors(We, taue, sets)
        validation["overall"]["held-out"] = overall_errors(We, taue, sets)
        validation["lower bound"] = lower_bound(We, taue)
        validation["noise floor"] = None if closed_loop else noise_floor(
            data, f, columns, sets["identified"], window, polyorder, cutoff, f.t[test.start])
        n_test = len(taue)
    validation["samples"] = {"training": len(taut), "held-out": n_test, "filtered": len(f.t)}
    return Identification(base, ols, wls, cond, pi, cov, share, robot, len(data.t), solve_result,
                          {"window": window, "window_from": window_from,
                           "polyorder": polyorder, "torque_hold": torque_hold,
                           "cutoff": cutoff, "cutoff_from": cutoff_from,
                           "decimation": decimation, "bandwidth": spec.bandwidth,
                           "prior": prior.name, "prior_weight": prior_weight,
                           "coulomb_velocity": v_c, "holdout": holdout,
                           "closed_loop": closed_loop}, validation, template, iv,
                          terms, term_values, est.sd[r:])


#: Samples per block of the regressor (bounds its memory: about 100 kB a sample).
_CHUNK = 4096


def _base_regressor(robot: Robot, base: BaseParameters, f: Filtered) -> np.ndarray:
    """Base regressor of filtered samples, (K, 5, r), computed in blocks of samples."""
    out = np.empty((len(f.t), N, base.n_base))
    for k in range(0, len(f.t), _CHUNK):
        sl = slice(k, k + _CHUNK)
        out[sl] = base.reduce(regressor(robot, f.q[sl], f.qd[sl], f.qdd[sl]))
    return out


def _joint_major(Y):
    """(K, 5, r) -> (5K, r), joint 1's K rows first (the order of :func:`stack`)."""
    return Y.transpose(1, 0, 2).reshape(-1, Y.shape[2])


def _split(n: int, holdout: float, gap: int):
    """Training and held-out slices of ``n`` filtered samples (the end held out), ``gap``
    samples apart so that no derivative window spans both; the held-out one None for
    holdout 0. Each part is parallel-filtered on its own, so that filter mixes none."""
    if holdout == 0:
        return slice(0, n), None
    k = int(round(n * (1 - holdout)))
    if n - k - gap < MIN_HELD_OUT:
        raise DataError(f"too short to hold out {holdout:g} of the recording for validation "
                        f"({max(n - k - gap, 0)} samples after the filter's gap, need "
                        f"{MIN_HELD_OUT}); record longer or pass --holdout 0")
    return slice(0, k), slice(k + gap, n)


def _fit_errors(W, tau, sets: dict) -> dict:
    """Relative RMS torque error per joint (RMS of predicted minus measured over RMS of
    measured torques, both parallel-filtered) of each set's base parameters.

    W (K, 5, r), tau (K, 5); sets ``{label: pi_base}``."""
    rms = np.sqrt(np.mean(tau ** 2, axis=0))
    return {label: np.sqrt(np.mean((W @ pb - tau) ** 2, axis=0)) / np.where(rms > 0, rms, 1.0)
            for label, pb in sets.items()}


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
