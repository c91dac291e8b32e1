"""Joint controllers of the RV-M1 as python-control I/O systems (``rvm1.controllers``).

See :mod:`rvm1.controllers.signals` for the signal groups and the vectors laid out from
them, :mod:`rvm1.controllers.library` for the interface and the shipped factories,
:mod:`rvm1.controllers.lookup` for finding, calling and checking a factory, and
:mod:`rvm1.controllers.sampled` for running a controller at a communication step.
"""

from rvm1.lazy import exports

# Loaded on first use (PEP 562): a module that needs only the signal layout
# (rvm1.controllers.signals) does not import python-control with the package.
_WHERE = {**dict.fromkeys(("FACTORIES", "PAPER_KD", "PAPER_KP", "computed_torque", "lqr",
                           "pd_gravity", "pid_gravity", "plant_system"), "library"),
          **dict.fromkeys(("SIGNALS", "TAU", "INPUTS", "LAYOUT", "PLANT_OUTPUTS", "Layout",
                           "controller_inputs"), "signals"),
          "ControllerError": "errors", "PLANT_SYSTEM_OUTPUTS": "plant",
          **dict.fromkeys(("check_system", "make_controller", "resolve_factory"), "lookup"),
          **dict.fromkeys(("Sampled", "velocity_gain"), "sampled")}

__all__ = sorted(_WHERE)


__getattr__, __dir__ = exports(__name__, _WHERE)
