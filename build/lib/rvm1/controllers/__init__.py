"""Joint controllers of the RV-M1 as python-control I/O systems (``rvm1.controllers``).

See :mod:`rvm1.controllers.library` for the signal interface and the shipped factories,
and :mod:`rvm1.controllers.sampled` for running a controller at a communication step.
"""

from .library import (FACTORIES, PAPER_KD, PAPER_KP, SIGNALS, TAU, ControllerError,
                      check_system, computed_torque, lqr, make_controller, pd_gravity,
                      pid_gravity, plant_system, resolve_factory)
from .sampled import LAYOUT, Sampled, velocity_gain

__all__ = [
    "FACTORIES", "PAPER_KD", "PAPER_KP", "SIGNALS", "TAU", "LAYOUT", "ControllerError",
    "check_system", "computed_torque", "lqr", "make_controller", "pd_gravity",
    "pid_gravity", "plant_system", "resolve_factory", "Sampled", "velocity_gain",
]
