"""rvm1: FMI co-simulation toolkit for the Mitsubishi Movemaster RV-M1 5-axis arm.

The model is data (:class:`rvm1.parameters.Robot`, loaded from TOML); kinematics and
dynamics are free functions over ``(robot, q, qd, ...)`` in :mod:`rvm1.kinematics` and
:mod:`rvm1.dynamics`. SI units inside, radians for angles.
"""

from .parameters import ParameterError, Robot, load
from .kinematics import UnreachableError

__version__ = "0.1.0"
__all__ = ["ParameterError", "Robot", "UnreachableError", "load", "__version__"]
