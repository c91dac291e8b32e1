"""The arm as a python-control system (:func:`plant_system`), for design and analysis."""

from __future__ import annotations

import control as ct
import numpy as np

from rvm1 import dynamics
from rvm1.fmu_interface import outputs as fmu_outputs, vrs
from rvm1.parameters import Robot

from .errors import ControllerError
from .signals import N, SIGNALS, TAU, signal_names

__all__ = ["PLANT_SYSTEM_OUTPUTS", "plant_system"]

#: Output groups :func:`plant_system` can give (those of the plant FMUs but ``qdd``).
PLANT_SYSTEM_OUTPUTS = ("q", "qd", "p", "rpy", "G")


def plant_system(robot: Robot, name: str = "rvm1_plant",
                 outputs=PLANT_SYSTEM_OUTPUTS) -> ct.NonlinearIOSystem:
    """The arm's rigid-body model as a continuous python-control system.

    States ``q[i]``, ``qd[i]`` (x = (q, qd), shape (10,)), inputs ``tau[i]`` [N·m];
    ``dx/dt = rvm1.dynamics.state_derivative(robot, x, tau)``. Outputs, named as the
    plant FMUs' (``rvm1.fmu_interface.outputs``): ``q[i]`` [rad], ``qd[i]`` [rad/s],
    ``p[k]`` tool point [m], ``rpy[k]`` tool roll-pitch-yaw [rad], ``G[i]`` gravity
    torque [N·m]. Use it for design and analysis (``ct.linearize``,
    ``ct.input_output_response``, ``ct.interconnect`` with a controller).

    Parameters
    ----------
    robot : Robot
    name : str
        System name (python-control).
    outputs : sequence of str
        Output groups, in order (default all of :data:`PLANT_SYSTEM_OUTPUTS`); fewer
        groups make each evaluation cheaper.
    """
    if not isinstance(robot, Robot):
        raise ControllerError(f"robot: expected an rvm1 Robot (parameter set), got "
                              f"{type(robot).__name__}")
    groups = tuple(outputs)
    unknown = [g for g in groups if g not in PLANT_SYSTEM_OUTPUTS]
    if unknown or not groups:
        raise ControllerError(f"plant_system outputs: expected some of "
                              f"{', '.join(PLANT_SYSTEM_OUTPUTS)}, got {list(outputs)!r}")
    states = SIGNALS["q"] + SIGNALS["qd"]
    labels = [label for g in groups for label in signal_names(g, len(vrs(g)))]
    zero = np.zeros(N)
    if groups == ("q", "qd"):
        out = lambda t, x, u, params: x      # noqa: E731 - the state itself, no model call
    else:
        def out(t, x, u, params):
            values = fmu_outputs(robot, x[:N], x[N:], zero, groups)
            return np.concatenate([values[g] for g in groups])
    return ct.nlsys(lambda t, x, u, params: dynamics.state_derivative(robot, x, u), out,
                    inputs=TAU, outputs=labels, states=states, name=name)
