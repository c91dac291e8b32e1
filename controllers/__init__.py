"""Joint controllers of the RV-M1 as python-control I/O systems (``rvm1.controllers``).

See :mod:`rvm1.controllers.signals` for the signal groups and the vectors laid out from
them, :mod:`rvm1.controllers.library` for the interface and the shipped factories,
:mod:`rvm1.controllers.lookup` for finding, calling and checking a factory, and
:mod:`rvm1.controllers.sampled` for running a controller at a communication step.
"""

from .library import (FACTORIES, PAPER_KD, PAPER_KP, SIGNALS, TAU, ControllerError,
                      computed_torque, lqr, pd_gravity, pid_gravity, plant_system)
from .lookup import check_system, make_controller, resolve_factory
from .plant import PLANT_SYSTEM_OUTPUTS
from .sampled import Sampled, velocity_gain
from .signals import INPUTS, LAYOUT, PLANT_OUTPUTS, Layout, controller_inputs

__all__ = [
    "FACTORIES", "PAPER_KD", "PAPER_KP", "SIGNALS", "TAU", "LAYOUT", "INPUTS",
    "PLANT_OUTPUTS", "PLANT_SYSTEM_OUTPUTS", "Layout", "controller_inputs", "ControllerError",
    "check_system", "computed_torque", "lqr", "make_controller", "pd_gravity",
    "pid_gravity", "plant_system", "resolve_factory", "Sampled", "velocity_gain",
]
