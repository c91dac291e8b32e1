"""What the recording's noise alone does to the held-out figure: its noise floor.

The held-out figure compares a set's torques along the *measured* motion with the
measured torques (:mod:`rvm1.identification`); noise in the angles reaches the prediction
through their derivatives and noise in the torques reaches the comparison, so even the
exact parameters do not score zero. This estimates that score from the recording alone,
a parametric bootstrap: the white noise level of each angle (and velocity, if recorded)
and torque is read from its 4th differences (a smooth signal's are of order dt⁴ times
its 4th derivative; white noise's variance is 70 σ²); a synthetic recording is made of
the filtered motion plus fresh noise of those levels, with the identified set's torques
along that motion plus torque noise; it passes through the same filters, and the
identified set's held-out figure on it is the floor: what a set that were exactly right
would score on data this noisy. Not for closed-loop recordings: there the torques were
computed from the noisy angles, their high-frequency content is the controller's answer
to that noise, not an independent noise (the estimate came out 5x the truth's figure).
On clean data the 4th differences measure the motion itself (dt⁴ times its 4th
derivative), so the estimate is then a small figure above the truth's (1.7e-5 % against
the README recording's 5e-6 %), harmless against any target.
"""

from __future__ import annotations

import numpy as np

from .identification_data import Filtered, JointData, filtered, parallel

__all__ = ["overall_errors", "lower_bound", "noise_level", "noise_floor"]


def overall_errors(W, tau, sets: dict) -> dict:
    """Relative RMS torque error over all joints: the RMS over joints and samples of
    predicted minus measured torques over the RMS of the measured ones (both
    parallel-filtered), one figure per set; the gravity-loaded joints dominate it.

    W (K, 5, r), tau (K, 5); sets ``{label: pi_base}``."""
    scale = np.sqrt(np.mean(tau ** 2))
    return {label: float(np.sqrt(np.mean((W @ pb - tau) ** 2)) / (scale if scale > 0 else 1.0))
            for label, pb in sets.items()}


def lower_bound(W, tau) -> float:
    """The least overall relative error (:func:`overall_errors`) that *any* base-parameter
    vector reaches on these samples: their own least-squares fit. No set of the model,
    the truth included, predicts them better; what remains is the noise of the torques
    and what the angles' noise does to the regressor."""
    A, y = W.reshape(-1, W.shape[2]), tau.reshape(-1)
    pb = np.linalg.lstsq(A, y, rcond=None)[0]
    scale = np.sqrt(np.mean(y ** 2))
    return float(np.sqrt(np.mean((A @ pb - y) ** 2)) / (scale if scale > 0 else 1.0))


def noise_level(x: np.ndarray) -> np.ndarray:
    """White noise standard deviation of each column of ``x`` (K, n) from its 4th
    differences (module doc), shape (n,)."""
    return np.sqrt(np.mean(np.diff(x, 4, axis=0) ** 2, axis=0) / 70.0)


def noise_floor(data: JointData, f: Filtered, columns, pb: np.ndarray, window: float,
                polyorder: int, cutoff: float, t_held: float, draws: int = 3,
                seed: int = 0) -> float:
    """Overall held-out relative error of ``pb`` on a synthetic recording as noisy as
    ``data`` (module doc).

    Parameters
    ----------
    data : JointData
        The recording.
    f : Filtered
        Its filtered samples (the motion the synthetic recording follows).
    columns : callable
        ``columns(filtered) -> (K, 5, p)``, the regressor's columns (as the fit's).
    pb : ndarray, shape (p,)
        The identified base parameters (and optional terms).
    window, polyorder, cutoff
        The fit's derivative and parallel filters.
    t_held : float
        Time [s] from which samples are held out.
    draws : int
        Synthetic recordings averaged (in mean square).
    seed : int
        Of the synthetic noise.

    Returns
    -------
    float
        An estimate: on a short held-out part the exact set's own figure varies from
        one noise draw to the next (by a factor 2 at 1 mrad of angle noise,
        benchmarks/identify_accuracy.py), and this one came out up to 1.7 times above it.
    """
    rng = np.random.default_rng(seed)
    noisy = {"q": noise_level(data.q), "tau": noise_level(data.tau)}
    if data.qd is not None:
        noisy["qd"] = noise_level(data.qd)
    tau = columns(f) @ pb
    total = 0.0
    for _ in range(draws):
        syn = JointData(f.t, f.q + rng.normal(size=f.q.shape) * noisy["q"],
                        tau + rng.normal(size=tau.shape) * noisy["tau"],
                        None if data.qd is None
                        else f.qd + rng.normal(size=f.qd.shape) * noisy["qd"],
                        data.source + " (synthetic)")
        g = filtered(syn, window, polyorder, 0.0)
        keep = g.t >= t_held
        W, y, _ = parallel(1.0 / data.dt, cutoff, columns(g.part(keep)), g.tau[keep])
        scale = np.mean(y ** 2)
        total += float(np.mean((W @ pb - y) ** 2) / (scale if scale > 0 else 1.0))
    return float(np.sqrt(total / draws))
