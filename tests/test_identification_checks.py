"""Wrongly recorded data are refused before fitting, with the reason; correct data pass.

The recording is the excitation of scenarios/excite.toml with torques from rvm1.dynamics
(cad plus friction: the truth); the prior is the solid set (not the truth), so the checks
must hold with a prior that is off by the difference between the shipped sets."""

from pathlib import Path

import numpy as np
import pytest

from rvm1 import dynamics as dyn
from rvm1.excitation import FourierTrajectory
from rvm1.identification import predict
from rvm1.identification_checks import check_recording
from rvm1.identification_data import DataError, JointData, check, filtered, resample
from rvm1.parameters import load
from rvm1.scenarios.config import load_scenario

EXCITE = Path(__file__).resolve().parents[1] / "scenarios" / "excite.toml"


@pytest.fixture(scope="module")
def recording():
    traj = FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)
    truth = load("cad").replace(viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.02]),
                                coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.01]))
    t = np.arange(0, traj.period, 2e-3)
    q, qd, qdd = traj.evaluate(t)
    tau = np.array([dyn.inverse_dynamics(truth, *s) for s in zip(q, qd, qdd)])
    tau += np.random.default_rng(1).normal(0, 0.05, tau.shape)
    return JointData(t, q, tau, qd, source="rec.csv")


def run_checks(data):
    prior = load("solid")
    f = filtered(data, 0.05, 3)
    check_recording(data, f, predict(prior, f), prior.name)


def altered(data, q=None, qd=None, tau=None, keep_qd=True):
    return JointData(data.t, data.q if q is None else q, data.tau if tau is None else tau,
                     (data.qd if qd is None else qd) if keep_qd else None, data.source)


def test_correct_data_pass(recording):
    run_checks(recording)
    run_checks(altered(recording, keep_qd=False))


def swap(a, j, k):
    a = a.copy()
    a[:, [j, k]] = a[:, [k, j]]
    return a


@pytest.mark.parametrize("mistake, match", [
    (lambda d: altered(d, q=np.degrees(d.q), qd=np.degrees(d.qd)), r"joint \d's angles span .* degrees\?"),
    (lambda d: altered(d, q=np.degrees(d.q), keep_qd=False), r"joint \d's angles span .* degrees\?"),
    (lambda d: altered(d, qd=np.degrees(d.qd)), r"velocities look like deg/s"),
    (lambda d: altered(d, qd=-d.qd), r"joint 1's recorded velocity is not the derivative"),
    (lambda d: altered(d, tau=-d.tau), r"joint 1's torque looks negated"),
    (lambda d: altered(d, tau=d.tau * np.array([1, 1, -1, 1, 1])), r"joint 3's torque looks negated"),
    (lambda d: altered(d, tau=100 * d.tau), r"joint 1's torque is \d+ x the solid set's prediction"),
    (lambda d: altered(d, tau=d.tau / 1000), r"torque is 0\.00\d+ x the solid set's"),
    (lambda d: altered(d, tau=swap(d.tau, 1, 2)), r"torque columns 2 and 3 look swapped"),
    (lambda d: altered(d, tau=swap(d.tau, 0, 3)), r"torque columns 1 and 4 look swapped"),
])
def test_a_wrongly_recorded_file_is_refused_with_the_reason(recording, mistake, match):
    with pytest.raises(DataError, match=r"rec\.csv: .*" + match):
        run_checks(mistake(recording))


def test_jittered_time_stamps_are_refused_unless_resampled(recording):
    rng = np.random.default_rng(2)
    dt = 2e-3
    t = recording.t + rng.uniform(-0.02, 0.02, recording.t.shape) * dt     # +-2 % of a step
    # the signals at the jittered instants: resampling must recover the uniform grid's
    traj = FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)
    q, qd, _ = traj.evaluate(t)
    jittered = JointData(t, q, recording.tau, qd, "jit.csv")
    with pytest.raises(DataError, match=r"jit\.csv: non-uniform sampling: .*pass --resample"):
        check(jittered)
    out = resample(jittered)
    check(out)
    q_true, qd_true, _ = traj.evaluate(out.t)
    assert np.max(np.abs(out.q - q_true)) < 1e-7 and np.max(np.abs(out.qd - qd_true)) < 1e-5


def test_a_gap_is_not_bridged_by_resampling(recording):
    keep = np.ones(len(recording.t), bool)
    keep[100:103] = False
    gap = JointData(recording.t[keep], recording.q[keep], recording.tau[keep],
                    recording.qd[keep], "gap.csv")
    with pytest.raises(DataError, match=r"gap\.csv: a gap of 0\.008 s .*samples are missing"):
        resample(gap)


def test_cli_refuses_unlabelled_degrees_with_exit_2_and_writes_nothing(recording, tmp_path,
                                                                        capsys):
    from rvm1.cli import main
    header = ["t"] + [f"q{j}" for j in range(1, 6)] + [f"tau{j}" for j in range(1, 6)]
    body = np.column_stack([recording.t, np.degrees(recording.q), recording.tau])
    path = tmp_path / "deg.csv"
    np.savetxt(path, body, delimiter=",", header=",".join(header), comments="")
    out = tmp_path / "arm.toml"
    assert main(["identify", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "deg.csv: joint 1's angles span" in err and "[deg]" in err and not out.exists()


def test_the_filter_window_follows_the_motions_bandwidth(recording):
    """Bandwidth of a Fourier excitation with a known top harmonic, under angle noise; the
    chosen window's -3 dB point (its own frequency response) at 10x that bandwidth."""
    from scipy.signal import freqz, savgol_coeffs
    from rvm1.identification_data import CUTOFF_FACTOR, auto_window, bandwidth
    traj = FourierTrajectory.from_table(load_scenario(EXCITE).runs[0].fourier)
    top = traj.frequency * traj.a.shape[1]                      # 5 harmonics of 0.2 Hz
    rng = np.random.default_rng(3)
    for dt, noise in ((1e-3, 1e-4), (1e-3, 1e-3), (2e-3, 1e-3)):
        t = np.arange(0, 2 * traj.period, dt)
        q = traj.evaluate(t)[0] + rng.normal(0, noise, (len(t), 5))
        data = JointData(t, q, np.zeros_like(q), None, "bw.csv")
        bw = bandwidth(data)
        assert top <= bw <= 1.5 * top, (dt, noise, bw)
        n = int(round(auto_window(data, 3) / dt))
        w, h = freqz(savgol_coeffs(n, 3), worN=8192, fs=1 / dt)
        f3 = w[np.argmax(np.abs(h) < 2 ** -0.5)]
        assert 0.8 <= f3 / (CUTOFF_FACTOR * bw) <= 1.25, (dt, noise, f3, bw)
