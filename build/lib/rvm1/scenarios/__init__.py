"""Co-simulation scenarios: python-control controllers closing the loop on the plant FMU.

:mod:`rvm1.scenarios.runner` runs one :class:`RunSpec`; :mod:`rvm1.scenarios.config`
reads scenario TOML files; :mod:`rvm1.scenarios.report` writes CSV, figures and
summaries; ``rvm1 run`` (:mod:`rvm1.scenarios.cli`) does all three.
"""

from .references import Pose
from .runner import (FMU_KINDS, METRIC_NAMES, FMUPlant, ModelPlant, RunResult, RunSpec,
                     SampledLoopError, ScenarioError, check_sampled_loop, run)

__all__ = ["FMU_KINDS", "METRIC_NAMES", "FMUPlant", "ModelPlant", "Pose", "RunResult",
           "RunSpec", "SampledLoopError", "ScenarioError", "check_sampled_loop", "run"]
