"""Co-simulation scenarios: python-control controllers closing the loop on the plant FMU.

One run: :mod:`~rvm1.scenarios.spec` (:class:`RunSpec`, its checks),
:mod:`~rvm1.scenarios.plants` (the plant FMU and the model plant),
:mod:`~rvm1.scenarios.loop` (:func:`run`, the sampled loop),
:mod:`~rvm1.scenarios.metrics` (:class:`RunResult`, :data:`METRIC_NAMES`), over the FMI
host :mod:`~rvm1.scenarios.host`. :mod:`~rvm1.scenarios.config` reads scenario TOML
files; :mod:`~rvm1.scenarios.report` writes CSV, figures and summaries; ``rvm1 run``
(:mod:`~rvm1.scenarios.cli`) does all three. ``rvm1 sweep``
(:mod:`~rvm1.scenarios.sweep`) runs parameter studies.
"""

# python-control before the modules below: imported after them (config, references, the
# model), the same set of modules loads ~0.1-0.15 s slower here, measured in every process
# timing of `rvm1 run` (benchmarks/bench_peers.py --parts process); the time goes to the
# bodies of numpy.f2py and scipy modules. The cause is not pinned down; the order is free.
import control  # noqa: F401

from .config import Scenario, load_scenario
from .host import FMUError, FMUHost
from .loop import check_sampled_loop, run
from .metrics import METRIC_NAMES, RunResult
from .plants import FMU_KINDS, FMUPlant, ModelPlant, fmu_path
from .references import Pose
from .spec import RunSpec, SampledLoopError, ScenarioError, check_spec

__all__ = ["FMU_KINDS", "METRIC_NAMES", "FMUError", "FMUHost", "FMUPlant", "ModelPlant",
           "Pose", "RunResult", "RunSpec", "SampledLoopError", "ScenarioError",
           "Scenario", "check_sampled_loop", "check_spec", "fmu_path", "load_scenario", "run"]
