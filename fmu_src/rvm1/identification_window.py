"""The derivative filter's window chosen by cross-validation on the training part.

:func:`rvm1.identification_data.auto_window` puts the Savitzky-Golay cut-off at 10x the
motion's bandwidth (Gautier's rule). On noisy angles that is too wide a band: the noise
of the second derivative grows with the band's cube, and the spectrum's bandwidth (the
highest line above the noise floor) overstates the motion's. A wider window removes more
noise and distorts the motion more; which wins depends on the data. So the window is
chosen by what it is for, predicting torques: for each candidate (the spectrum's window
times :data:`WINDOW_FACTORS`) the base parameters are fitted by least squares on the
first two thirds of the training part and predict its last third (both parallel-filtered
as in the fit); the window of the least overall relative error (over all joints) wins,
or the narrowest within :data:`TIE` of it (a wider one distorts the motion more).
The held-out end of the recording is not used, so its figures stay a validation.
"""

from __future__ import annotations

import numpy as np

from .identification_data import JointData, filtered, parallel

__all__ = ["WINDOW_FACTORS", "choose_window"]

#: Candidate windows, as multiples of the spectrum's (:func:`~rvm1.identification_data.auto_window`):
#: their cut-offs span Gautier's 10x to 5x the bandwidth (the cut-off falls about as
#: the window grows). Wider ones scored better on noisy angles but distorted the motion
#: (their fitted parameters absorb the distortion, which predicting along the filtered
#: motion does not see and the true motion does: benchmarks/identify_accuracy.py).
WINDOW_FACTORS = (1.0, 1.5, 2.0)
#: Share of the training part the candidates are fitted on (the rest scores them).
FIT_SHARE = 2 / 3
#: The narrowest window whose error is within this share of the least is taken.
TIE = 0.1


def choose_window(data: JointData, columns, first: float, polyorder: int, torque_hold,
                  cutoff: float, train_share: float):
    """The window of least cross-validated torque error (module doc).

    Parameters
    ----------
    data : JointData
    columns : callable
        ``columns(filtered) -> (K, 5, p)``: the regressor's columns of filtered samples
        (base parameters and any optional terms).
    first : float
        The spectrum's window [s]; the candidates are its multiples, at most a quarter of
        the record.
    polyorder, torque_hold
        As for :func:`~rvm1.identification_data.filtered`.
    cutoff : float
        Parallel filter's cut-off [Hz].
    train_share : float
        Share of the recording at its start that is the training part.

    Returns
    -------
    window : float
        [s]
    scores : dict
        ``{window: relative error}`` of every candidate tried (over all joints, the
        scoring third's torques); a candidate too long for the data is left out.
    """
    fs = 1.0 / data.dt
    t_end = data.t[0] + train_share * (data.t[-1] - data.t[0])
    longest = len(data.t) // 4 / fs
    scores = {}
    for factor in WINDOW_FACTORS:
        w = min(factor * first, longest)
        if w in scores:
            continue
        f = filtered(data, w, polyorder, torque_hold)
        n = int(np.searchsorted(f.t, t_end))
        a, gap = int(round(FIT_SHARE * n)), int(round(w * fs))
        if a < 10 or n - a - gap < 10:
            continue
        W = columns(f.part(slice(0, n)))
        Wa, ta, _ = parallel(fs, cutoff, W[:a], f.tau[:a])
        Wv, tv, _ = parallel(fs, cutoff, W[a + gap:n], f.tau[a + gap:n])
        if Wa.shape[0] * Wa.shape[1] < 3 * Wa.shape[2] or not len(tv):
            continue
        pb = np.linalg.lstsq(Wa.reshape(-1, Wa.shape[2]), ta.reshape(-1), rcond=None)[0]
        scale = np.sqrt(np.mean(tv ** 2))
        scores[w] = float(np.sqrt(np.mean((Wv @ pb - tv) ** 2)) / (scale if scale > 0 else 1.0))
    if not scores:
        return first, {}
    best = min(scores.values())
    # a wider window distorts more: it must do clearly better to be taken
    return min(w for w, e in scores.items() if e <= (1 + TIE) * best), scores
