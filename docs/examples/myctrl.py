"""An own controller: PD plus inverse-dynamics feed-forward, discrete at the step dt.

Used by docs/examples/own.toml (``controller = "myctrl:pd_ff"``); the README's example.
"""
import control as ct
import numpy as np
from rvm1.controllers import SIGNALS, TAU
from rvm1.dynamics import inverse_dynamics


def pd_ff(model, dt, Kp=(18, 56, 20, 40, 6), Kd=(2, 8, 5, 2, 1)):
    """tau = Kp (q_ref - q) + Kd (qd_ref - qd) + ID(q_ref, qd_ref, qdd_ref), every dt [s]."""
    Kp, Kd = np.asarray(Kp, float), np.asarray(Kd, float)

    def out(t, x, u, p):  # u holds the signals of `inputs`, in that order
        q_ref, qd_ref, q, qd, qdd_ref = np.split(u, 5)
        return Kp * (q_ref - q) + Kd * (qd_ref - qd) + inverse_dynamics(model, q_ref, qd_ref, qdd_ref)

    inputs = [s for g in ("q_ref", "qd_ref", "q", "qd", "qdd_ref") for s in SIGNALS[g]]
    return ct.nlsys(None, out, inputs=inputs, outputs=TAU, dt=dt, name="pd_ff")
