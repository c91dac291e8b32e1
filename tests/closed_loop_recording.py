"""A closed-loop recording for identification, simulated without the identification code
(for tests/test_identification_closed_loop.py and benchmarks/identify_accuracy.py).

The arm ``truth`` (rvm1.dynamics forward dynamics, friction included, RK4 at ``h``) under
a computed-torque controller built on ``model`` that runs every ``Ts`` seconds on the
measured angles (true angles plus white noise ``sigma_q``; velocity by differencing
them), its torque held until the next sample. The recorded torque is that command plus
white noise ``sigma_tau`` (a torque sensor's; the loop uses the exact command)."""

import numpy as np

from rvm1 import dynamics as dyn
from rvm1.identification_data import JointData


def record(truth, model, traj, *, Ts=0.01, h=0.001, sigma_q=5e-4, sigma_tau=0.0, seed=7,
           periods=2, Kp=400.0, Kd=40.0, source="loop.csv"):
    """JointData of ``periods`` periods of ``traj`` (a FourierTrajectory) with its
    reference (q_ref, qd_ref, qdd_ref) for instruments."""
    rng = np.random.default_rng(seed)
    q, qd = traj.evaluate([0.0])[0][0], np.zeros(5)
    out = {k: [] for k in ("t", "q", "tau", "qr", "qdr", "qddr")}
    qm_prev = None

    def f(x, tau):
        return np.concatenate([x[5:], dyn.forward_dynamics(truth, x[:5], x[5:], tau)])

    for k in range(int(round(periods * traj.period / Ts))):
        t = k * Ts
        qr, qdr, qddr = (a[0] for a in traj.evaluate([t]))
        qm = q + rng.normal(0, sigma_q, 5)
        qdm = np.zeros(5) if qm_prev is None else (qm - qm_prev) / Ts
        qm_prev = qm
        v = qddr + Kp * (qr - qm) + Kd * (qdr - qdm)
        tau = dyn.mass_matrix(model, qm) @ v + dyn.inverse_dynamics(model, qm, qdm, np.zeros(5))
        tau_meas = tau + rng.normal(0, sigma_tau, 5) if sigma_tau else tau
        for key, val in zip(out, (t, qm, tau_meas, qr, qdr, qddr)):
            out[key].append(val)
        x = np.concatenate([q, qd])
        for _ in range(int(round(Ts / h))):
            k1 = f(x, tau)
            k2 = f(x + h / 2 * k1, tau)
            k3 = f(x + h / 2 * k2, tau)
            k4 = f(x + h * k3, tau)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q, qd = x[:5], x[5:]
    a = {k: np.array(v) for k, v in out.items()}
    return JointData(a["t"], a["q"], a["tau"], None, source, (a["qr"], a["qdr"], a["qddr"]))
