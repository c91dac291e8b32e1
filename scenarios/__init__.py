"""Co-simulation scenarios: python-control controllers closing the loop on the plant FMU.

One run: :mod:`~rvm1.scenarios.spec` (:class:`RunSpec`, its checks),
:mod:`~rvm1.scenarios.plants` (the plant FMU and the model plant),
:mod:`~rvm1.scenarios.loop` (:func:`run`, the sampled loop),
:mod:`~rvm1.scenarios.metrics` (:class:`RunResult`, :data:`METRIC_NAMES`), over the FMI
host :mod:`~rvm1.scenarios.host`. :mod:`~rvm1.scenarios.config` reads scenario TOML
files; :mod:`~rvm1.scenarios.reports.results` writes CSV, figures and summaries; ``rvm1 run``
(:mod:`~rvm1.scenarios.cli`) does all three. ``rvm1 sweep``
(:mod:`~rvm1.scenarios.sweeps.study`) runs parameter studies.
"""

from rvm1.lazy import exports

# The package loads its modules on first use (PEP 562): a verb's `-h`, which imports only
# that verb's module, then starts without python-control, scipy or fmpy.
_WHERE = {"Scenario": "config", "load_scenario": "config", "FMUError": "host",
          "FMUHost": "host", "check_sampled_loop": "loop", "run": "loop",
          "METRIC_NAMES": "metrics", "RunResult": "metrics", "FMU_KINDS": "plants",
          "FMUPlant": "plants", "ModelPlant": "plants", "fmu_path": "plants",
          "Pose": "references", "RunSpec": "spec", "SampledLoopError": "spec",
          "ScenarioError": "spec", "check_spec": "spec"}

__all__ = sorted(_WHERE)


__getattr__, __dir__ = exports(__name__, _WHERE)
