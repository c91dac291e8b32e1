"""Least-squares and instrumental-variable estimates of the base parameters.

Used by :func:`rvm1.identification.identify` on the stacked, filtered base regressor (and
the optional terms' columns): OLS, WLS (Gautier's per-joint weights) and IV for closed-loop
data (the tracked reference's regressor as instruments). See :mod:`rvm1.identification`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .identification_data import DataError
from .parameters import N_JOINTS

__all__ = ["BaseEstimate", "estimate_base", "estimate_base_iv"]

N = N_JOINTS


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
