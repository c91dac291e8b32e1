"""rvm1: FMI co-simulation toolkit for the Mitsubishi Movemaster RV-M1 5-axis arm.

The model is data (:class:`rvm1.parameters.Robot`, loaded from TOML); kinematics and
dynamics are free functions over ``(robot, q, qd, ...)`` in :mod:`rvm1.kinematics` and
:mod:`rvm1.dynamics`. SI units inside, radians for angles.

The common path is exported here (docs/api.md): :func:`load` (a parameter set),
:func:`load_scenario`, :func:`run` (one co-simulation run, a :class:`RunResult`) and
:func:`plant_system` (the arm as a python-control system). Names are imported on first
use, so ``import rvm1`` (and ``rvm1 --version``) loads neither numpy nor python-control.
"""

from .lazy import exports


__version__ = "0.1.0"

#: Exported name -> module that defines it (imported on first attribute access).
_EXPORTS = {
    "ParameterError": "rvm1.parameters",
    "Robot": "rvm1.parameters",
    "load": "rvm1.parameters",
    "UnreachableError": "rvm1.kinematics",
    "plant_system": "rvm1.controllers.library",
    "load_scenario": "rvm1.scenarios.config",
    "RunSpec": "rvm1.scenarios.spec",
    "RunResult": "rvm1.scenarios.metrics",
    "run": "rvm1.scenarios.loop",
}
__all__ = [*_EXPORTS, "__version__"]


__getattr__, __dir__ = exports(__name__, _EXPORTS, submodules=True)
