"""Joint data for identification: the recorded signals, their checks, filtered derivatives.

The signals (read from a file by :mod:`rvm1.identification_read`; SI units):

==========================  ================================================
``t``                       sample time [s], uniform sampling
``q1`` .. ``q5``            joint angles [rad] (waist, shoulder, elbow, wrist pitch, roll)
``qd1`` .. ``qd5``          joint velocities [rad/s] (optional: else from q)
``tau1`` .. ``tau5``        joint torques [N·m] (motor torque at the joint, after gearing)
==========================  ================================================

Two filters, as Gautier (1997) prescribes:

1. **Derivatives** by a Savitzky-Golay filter (``scipy.signal.savgol_filter``, a local
   polynomial fit of ``polyorder`` over ``window`` samples): qd and qdd from q, or qdd
   from qd when velocities are recorded. Its cut-off is wide (at least
   :data:`CUTOFF_FACTOR` x the motion's bandwidth) so that it hardly distorts the motion:
   the regressor is non-linear in q, qd, so no filter on q commutes with it. The first and
   last half-windows are dropped (the filter is not centred there).
2. **Parallel filter and decimation** (:func:`parallel`): the columns of the regressor and
   the torques pass through the same narrow zero-phase low-pass (:data:`PARALLEL_FACTOR` x
   the bandwidth) and are then decimated. ``tau = Y pi`` is linear, so this filter keeps
   it exact while it removes the noise of the derivatives and the torques above the
   motion's band; decimation drops the samples that the narrow band made redundant.

``torque_hold`` is for a torque *command* held constant for ``h`` seconds from each
sample (a zero-order hold, as in the project's co-simulation, where ``h`` is the
simulation step): the smooth torque the motion follows lags the held one by ``h / 2``, so
the torques are interpolated ``h / 2`` back (linearly between samples; for ``h`` = one
sample interval this is the mean ``(tau_{k-1} + tau_k) / 2``).
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from .number_text import exact
from .parameters import N_JOINTS
from scipy.signal import savgol_filter

__all__ = ["DataError", "JointData", "Filtered", "check", "filtered", "resample", "bandwidth",
           "auto_window", "parallel", "Spectrum"]

N = N_JOINTS
#: Relative deviation of any sample interval from the median that counts as non-uniform.
SAMPLING_TOL = 1e-3


class DataError(ValueError):
    """Data that cannot identify a parameter set; the message names the problem."""


@dataclass
class JointData:
    """Sampled joint data: t (K,) [s]; q, tau (K, 5); qd (K, 5) or None; source text.

    ``reference`` is the tracked reference ``(q_ref, qd_ref, qdd_ref)``, each (K, 5), when
    the recording has one (rvm1's own files); ``columns`` says which file columns were read.
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    qd: np.ndarray | None = None
    source: str = "<data>"
    reference: tuple | None = None
    columns: str = ""

    @property
    def dt(self) -> float:
        """Median sample interval [s]."""
        return float(np.median(np.diff(self.t)))


def check(data: JointData, min_samples: int = 50) -> None:
    """Refuse non-finite values and non-uniform or non-increasing time; name the place."""
    src = data.source
    if len(data.t) < min_samples:
        raise DataError(f"{src}: too short: {len(data.t)} samples, need at least {min_samples}")
    arrays = {"t": data.t[:, None], "q": data.q, "tau": data.tau}
    if data.qd is not None:
        arrays["qd"] = data.qd
    if data.reference is not None:
        arrays.update(zip(("q_ref", "qd_ref", "qdd_ref"), data.reference))
    for name, arr in arrays.items():
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            r, j = bad[0]
            column = name if name == "t" else f"{name}{j + 1}"
            raise DataError(f"{src}: non-finite value {exact(arr[r, j])} in column {column} at "
                            f"data row {r + 1} (t = {exact(data.t[r])}); {len(bad)} non-finite value(s) "
                            f"in {name}")
    dt = np.diff(data.t)
    if np.any(dt <= 0):
        r = int(np.flatnonzero(dt <= 0)[0])
        raise DataError(f"{src}: time is not increasing at data rows {r + 1}-{r + 2} "
                        f"(t = {exact(data.t[r])}, {exact(data.t[r + 1])})")
    med = float(np.median(dt))
    dev = np.abs(dt - med) / med
    if np.any(dev > SAMPLING_TOL):
        r = int(np.argmax(dev > SAMPLING_TOL))
        raise DataError(
            f"{src}: non-uniform sampling: interval {dt[r]:.6g} s at data rows {r + 1}-{r + 2} "
            f"differs from the median {med:.6g} s by {100 * dev[r]:.3g} % ({int(np.sum(dev > SAMPLING_TOL))} "
            f"interval(s) beyond {100 * SAMPLING_TOL:g} %); pass --resample to interpolate onto a "
            "uniform grid, or resample it yourself")


#: Largest interval, in median intervals, that :func:`resample` bridges.
MAX_GAP = 1.5


def resample(data: JointData) -> JointData:
    """The data interpolated onto a uniform grid of the median interval (cubic splines).

    For time stamps with jitter (a logger's clock); a gap longer than :data:`MAX_GAP`
    median intervals (lost samples) is refused rather than bridged.
    """
    from scipy.interpolate import CubicSpline
    dt = np.diff(data.t)
    if np.any(dt <= 0):
        check(data)                     # names the rows where time does not increase
    med = float(np.median(dt))
    if np.any(dt > MAX_GAP * med):
        r = int(np.argmax(dt > MAX_GAP * med))
        raise DataError(f"{data.source}: a gap of {dt[r]:.6g} s ({dt[r] / med:.3g} median "
                        f"intervals) at data rows {r + 1}-{r + 2}: samples are missing, "
                        "resampling would invent them; cut the record there")
    n = int(np.floor((data.t[-1] - data.t[0]) / med + 1e-9)) + 1
    t = data.t[0] + med * np.arange(n)

    def at(x):
        return None if x is None else CubicSpline(data.t, x, axis=0)(t)

    ref = None if data.reference is None else tuple(at(x) for x in data.reference)
    out = JointData(t, at(data.q), at(data.tau), at(data.qd), data.source + " (resampled)",
                    ref, data.columns)
    check(out)
    return out


@dataclass
class Filtered:
    """Filtered samples ready for the regressor: t (K,); q, qd, qdd, tau (K, 5).

    ``tau`` is the recorded torque (after the hold correction), not smoothed: the parallel
    filter (:func:`parallel`) smooths it together with the regressor.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray

    def part(self, sl) -> "Filtered":
        """The samples of a slice."""
        return Filtered(self.t[sl], self.q[sl], self.qd[sl], self.qdd[sl], self.tau[sl])


def filtered(data: JointData, window: float = 0.05, polyorder: int = 4,
             torque_hold: float = 0.0) -> Filtered:
    """Savitzky-Golay derivatives and the hold correction of the torques (module doc).

    Parameters
    ----------
    data : JointData
    window : float
        Filter window [s]; rounded to an odd number of samples (at least polyorder + 2).
    polyorder : int
        Degree of the local polynomial.
    torque_hold : float or bool
        Duration [s] each torque sample was held (zero-order hold); True means one sample
        interval, 0 or False a measured torque.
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

    hold = dt if torque_hold is True else float(torque_hold)
    tau = data.tau
    if hold:
        back = min(hold / (2 * dt), 1.0)         # share of an interval to go back
        tau = tau.copy()
        tau[1:] = data.tau[1:] - back * (data.tau[1:] - data.tau[:-1])
    if data.qd is None:
        q, qd, qdd = sg(data.q), sg(data.q, 1), sg(data.q, 2)
    else:
        q, qd, qdd = sg(data.q), sg(data.qd), sg(data.qd, 1)
    keep = slice(n // 2 + 1, len(data.t) - n // 2)
    return Filtered(data.t[keep], q[keep], qd[keep], qdd[keep], tau[keep])


#: Least derivative-filter cut-off over motion bandwidth (Gautier's rule: 5 to 10).
CUTOFF_FACTOR = 10.0
#: Parallel-filter cut-off over motion bandwidth: passes the whole motion, little above.
PARALLEL_FACTOR = 2.0
#: Samples per period of the parallel filter's cut-off kept by the decimation.
SAMPLES_PER_CUTOFF = 20.0
#: Order of the parallel filter (Butterworth, applied forwards and backwards).
PARALLEL_ORDER = 8
#: A spectral line counts as motion where its power exceeds the noise floor this much ...
SIGNAL_OVER_FLOOR = 1e3
#: ... and this share of the strongest line (noise-free data have no floor).
DYNAMIC_RANGE = 1e-10
#: The signal stands out of the noise where its power exceeds the floor this much.
SIGNAL_OVER_NOISE = 10.0


@dataclass(frozen=True)
class Spectrum:
    """What the recording's spectrum says about filtering.

    Attributes
    ----------
    bandwidth : float
        Highest frequency of the motion [Hz] (:func:`bandwidth`).
    clean_to : float
        Lowest frequency at which the differentiated signal (q, or qd if recorded) no longer
        stands :data:`SIGNAL_OVER_NOISE` above its white noise [Hz] (the noise's variance
        from the signal's 4th differences, var / 70): below it a wider derivative band
        adds more signal than noise.
    """

    bandwidth: float
    clean_to: float


def spectrum(data: JointData) -> Spectrum:
    """Bandwidth and clean band of a recording (see :class:`Spectrum`).

    Per joint, the power spectrum of the differentiated signal (mean and trend removed, a
    Blackman-Harris window, whose sidelobes sit 92 dB down); the noise floor is the median
    power above a quarter of the sampling rate; the bandwidth the highest frequency whose
    power exceeds :data:`SIGNAL_OVER_FLOOR` times it and :data:`DYNAMIC_RANGE` of the peak.
    """
    from scipy.signal import detrend, get_window
    fs = 1.0 / data.dt
    n = len(data.t)
    win = get_window("blackmanharris", n)
    freq = np.fft.rfftfreq(n, data.dt)
    high = freq > fs / 4
    x = data.q if data.qd is None else data.qd
    band, clean = 0.0, 0.0
    for j in range(x.shape[1]):
        P = np.abs(np.fft.rfft(detrend(x[:, j]) * win)) ** 2
        floor = float(np.median(P[high])) if np.any(high) else 0.0
        level = max(SIGNAL_OVER_FLOOR * floor, DYNAMIC_RANGE * float(P.max()), 1e-300)
        above = np.flatnonzero(P[1:] > level) + 1
        if above.size:
            band = max(band, float(freq[above[-1]]))
            # white noise's level from 4th differences (a smooth signal's are of order
            # dt^4 times its 4th derivative), not from the high band, where the window's
            # leakage can stand above clean data's noise
            noise = float(np.mean(np.diff(x[:, j], 4) ** 2)) / 70.0 * float(win @ win)
            clear = np.flatnonzero(P[1:] <= SIGNAL_OVER_NOISE * noise)
            clean = max(clean, float(freq[clear[0]]) if clear.size else fs / 2)
    if band == 0.0:
        raise DataError(f"{data.source}: no motion found in the angles' spectrum (every "
                        "joint at rest or noise only); cannot choose a filter window")
    return Spectrum(band, max(clean, band))


def bandwidth(data: JointData) -> float:
    """Highest frequency of the recorded motion [Hz], over the joints (:func:`spectrum`)."""
    return spectrum(data).bandwidth


def auto_window(data: JointData, polyorder: int, spec: Spectrum | None = None) -> float:
    """Savitzky-Golay window [s] of the derivative filter, chosen from the spectrum.

    Its -3 dB cut-off is the wider of :data:`CUTOFF_FACTOR` x the bandwidth (Gautier's
    rule: the filter must not distort the motion) and the band where the signal stands
    out of its noise (:attr:`Spectrum.clean_to`; on clean data a wider band only removes
    distortion). Schafer (2011, "What is a Savitzky-Golay filter?"): a window of
    2M + 1 samples and degree N has its -3 dB point near ``(N + 1) / (3.2 M - 4.6)`` of
    the Nyquist frequency, solved for M. At least ``polyorder + 2`` samples, at most a
    quarter of the record.
    """
    spec = spec or spectrum(data)
    fs = 1.0 / data.dt
    fc = min(max(CUTOFF_FACTOR * spec.bandwidth, spec.clean_to), 0.45 * fs)
    M = ((polyorder + 1) * fs / (2 * fc) + 4.6) / 3.2
    n = min(max(2 * int(round(M)) + 1, polyorder + 2), len(data.t) // 4)
    return n / fs


def parallel(fs: float, cutoff: float, *signals):
    """Parallel filter and decimation (module doc) of arrays sampled at ``fs`` [Hz].

    Each array (time on axis 0) passes through the same zero-phase Butterworth low-pass
    of order :data:`PARALLEL_ORDER` at ``cutoff`` [Hz] (``scipy.signal.sosfiltfilt``,
    odd extension at the ends: a linear map, so a linear relation between the arrays
    holds after it exactly), then every d-th sample is kept, d the largest whole number
    with :data:`SAMPLES_PER_CUTOFF` samples per cut-off period. Returns the arrays and d.
    A cut-off at or above 0.45 fs filters nothing.
    """
    from scipy.signal import butter, sosfiltfilt
    if cutoff >= 0.45 * fs:
        return (*signals, 1)
    sos = butter(PARALLEL_ORDER, cutoff, fs=fs, output="sos")
    d = max(1, int(fs / (SAMPLES_PER_CUTOFF * cutoff)))
    n = len(signals[0])
    pad = min(3 * (2 * len(sos) + 1) * 10, n - 1)
    out = [sosfiltfilt(sos, x, axis=0, padlen=pad)[::d] for x in signals]
    return (*out, d)
