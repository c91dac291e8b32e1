"""The sweep's backend on the scenario runner: a sweep point -> a runnable RunSpec.

:class:`RunnerBackend` turns each point of an expanded sweep into a :class:`Prepared`
run (its table inputs, FMU, the runner's ``RunSpec`` and perturbed plant values, or why
it cannot run) on the submitting side, and runs it on a worker
(:func:`rvm1.scenarios.loop.run`; a batch's runs on the Python loop share one
:class:`~rvm1.scenarios.plants.FMUPlant`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rvm1.fmu_interface import robot_from_values, start_values
from rvm1.number_text import quoted
from rvm1.parameters import ParameterError, load

from .design import MAX_ATTEMPTS, Point, Sweep, SweepError, apply_sample, draw_sample
from .execute import REFUSED

__all__ = ["Prepared", "RunnerBackend", "plant_values", "point_inputs"]


@dataclass(frozen=True)
class Prepared:
    """One run ready to execute: table inputs, FMU path, backend job, or why it cannot run."""

    point: Point
    inputs: dict
    fmu: str
    job: object
    error: str | None = None


def plant_values(base_values: dict, draws: dict) -> tuple:
    """Perturbed FMU parameter values and why they are invalid (or None).

    Returns
    -------
    values : dict
        ``{FMU variable: float}`` with the draws applied.
    error : str or None
        The :class:`rvm1.parameters.ParameterError` message if the perturbed set is not
        physically valid (e.g. an inertia tensor breaking the triangle inequality).
    """
    values, _, error = _perturbed(base_values, draws)
    return values, error


def _perturbed(base_values: dict, draws: dict) -> tuple:
    """:func:`plant_values` and the perturbed set (``Robot`` named "perturbed", or None)."""
    values = apply_sample(base_values, draws)
    try:
        return values, robot_from_values(values, name="perturbed"), None
    except ParameterError as exc:
        return values, None, f"invalid perturbed parameters: {exc}"


#: FMU start values that are not plant parameters (the scenario's initial state and
#: the integrator's substep are the runner's business).
_NOT_PLANT = ("tau[", "q0[", "qd0[", "h_max")


def _gains(spec, key: str, axis: str, sweep: Sweep) -> list:
    """The controller's gain vector ``key`` (``Kp``/``Kd``): the run's, or the factory's default."""
    import inspect

    import numpy as np

    from rvm1.controllers import ControllerError, resolve_factory

    if key in spec.controller_params:
        value = spec.controller_params[key]
    else:
        try:
            param = inspect.signature(resolve_factory(spec.controller,
                                                        spec.controller_dir)).parameters.get(key)
        except (ControllerError, TypeError, ValueError) as exc:
            raise SweepError(f"{sweep.path}: [grid.{axis}]: {exc}") from None
        if param is None or param.default is inspect.Parameter.empty:
            raise SweepError(f"{sweep.path}: [grid.{axis}]: controller {spec.controller!r} of run "
                             f"{spec.name!r} has no {key} gain to scale")
        value = param.default
    try:
        return [float(x) for x in np.atleast_1d(np.asarray(value, dtype=float))]
    except (TypeError, ValueError):
        raise SweepError(f"{sweep.path}: [grid.{axis}]: run {spec.name!r} has {key} = {quoted(value)}, "
                         "expected numbers") from None


def _resample(sweep: Sweep, point: Point, nominal: dict, error: str):
    """Redraw a sample until its plant is physical (``physical = "resample"``).

    Returns ``(point with the kept draws, values, plant, None)``, or the first error noting
    that no attempt gave a physical plant.
    """
    for attempt in range(1, MAX_ATTEMPTS):
        draws = draw_sample(sweep, point.sample, attempt)
        values, robot, again = _perturbed(nominal, draws)
        if again is None:
            return dataclasses.replace(point, draws=draws), values, robot, None
    return point, apply_sample(nominal, point.draws), None, \
        f"{error} (and no physical plant in {MAX_ATTEMPTS} draws of this sample)"


def point_inputs(point: Point, values: dict) -> dict:
    """The table's input cells of a run: grid settings, sample, perturbed values."""
    inputs = dict(point.settings)
    if point.sample is not None:
        inputs["sample"] = point.sample
    inputs.update({v: values[v] for v in point.draws})
    return inputs


class RunnerBackend:
    """The scenario runner (:func:`rvm1.scenarios.loop.run`) as a sweep backend.

    A job is ``(spec, values)``: the runner's ``RunSpec`` with this run's gains, step,
    duration and plant (a perturbed plant as its checked ``Robot``), and the plant's FMU
    parameter values when they differ from a named set (perturbed), else None. The controller keeps the base run's model (its nominal set
    when the base says "the plant's"): a perturbation is unknown to the controller, the
    point of a robustness study.
    """

    def __init__(self):
        from ..metrics import METRIC_NAMES
        self.metric_names = tuple(METRIC_NAMES)

    # ---------------------------------------------------------------- submitting side
    def prepare(self, sweep: Sweep, points: list) -> list:
        from ..config import load_scenario
        from ..plants import fmu_path
        from ..spec import ScenarioError

        try:
            runs = {s.name: s for s in load_scenario(sweep.scenario).runs}
        except ScenarioError as exc:
            raise SweepError(f"{sweep.path}: [sweep.scenario]: {exc}") from None
        wanted = sweep.grid.get("run") or ((sweep.run,) if sweep.run else None)
        if wanted is None:
            if len(runs) != 1:
                raise SweepError(f"{sweep.path}: [sweep.run]: expected the name of one run of "
                                 f"{sweep.scenario} ({', '.join(runs)})")
            wanted = tuple(runs)
        key = "grid.run" if "run" in sweep.grid else "sweep.run"
        for name in wanted:
            if name not in runs:
                raise SweepError(f"{sweep.path}: [{key}]: expected one of {', '.join(runs)}, "
                                 f"got {name!r}")
        changes = {k: sweep.overrides[k] for k in ("duration", "step") if k in sweep.overrides}
        fmus = {}

        def resolve_fmu(kind):
            if kind not in fmus:
                try:
                    fmus[kind] = str(fmu_path(kind))
                except ScenarioError as exc:
                    raise SweepError(f"{sweep.path}: [sweep.fmu]: {exc}") from None
            return fmus[kind]

        bases = {}
        for name in wanted:
            spec = runs[name].replace(**changes)
            if "fmu" in sweep.overrides:
                spec = spec.replace(fmu=sweep.overrides["fmu"])
            gains = {k: _gains(spec, k, axis, sweep)
                     for axis, k in (("kp_scale", "Kp"), ("kd_scale", "Kd")) if axis in sweep.grid}
            bases[name] = (spec, gains, resolve_fmu(spec.fmu))
        sets = {}

        def set_values(params):
            if params not in sets:
                try:
                    sets[params] = {k: v for k, v in start_values(load(params)).items()
                                    if not k.startswith(_NOT_PLANT)}
                except ParameterError as exc:
                    raise SweepError(f"{sweep.path}: [grid.params]: {exc}") from None
            return sets[params]

        out = []
        for point in points:
            settings = point.settings
            spec, gains, fmu = bases[settings.get("run", wanted[0])]
            nominal = settings.get("params", spec.plant_params)
            values, robot, error = (set_values(nominal), None, None) if not point.draws else \
                _perturbed(set_values(nominal), point.draws)
            if error is not None and sweep.physical == "resample":
                point, values, robot, error = _resample(sweep, point, set_values(nominal), error)
            params = dict(spec.controller_params)
            for axis, k in (("kp_scale", "Kp"), ("kd_scale", "Kd")):
                if axis in settings:
                    params[k] = [settings[axis] * g for g in gains[k]]
            poses = {}
            for which in ("initial", "final"):
                position = list(getattr(spec, which).position)
                for k, c in enumerate("xyz"):
                    position[k] = settings.get(f"{which}_{c}", position[k])
                poses[which] = dataclasses.replace(getattr(spec, which), position=tuple(position))
            # a perturbed plant travels as the set checked here (not rebuilt on the worker)
            spec = spec.replace(
                plant_params=nominal if robot is None else robot, controller_params=params,
                **poses,
                controller_model=spec.controller_model or nominal,
                **{k: settings[k] for k in ("step", "duration") if k in settings})
            job = (spec, values if point.draws else None)
            out.append(Prepared(point, point_inputs(point, values), fmu, job, error))
        return out

    def depends_on(self, job) -> list:
        """Files a job's result depends on that it does not name: the module file of a
        user's controller (``module:factory`` next to the scenario file)."""
        from rvm1.controllers.user_modules import module_file
        spec = job[0]
        if ":" not in spec.controller:
            return []
        path = module_file(spec.controller.partition(":")[0], spec.controller_dir)
        return [] if path is None else [path]

    # ------------------------------------------------------------------- worker side
    def open_plant(self, fmu_path: str):
        # FMUs opened by the batch's runs (run(..., fmus=)): opened by the first run that
        # names one, reset by each later one (10-50 ms to open an FMU)
        return {}

    def close_plant(self, plant) -> None:
        while plant:
            plant.popitem()[1].close()

    def run(self, job, fmu_path: str, plant):
        from ..loop import run
        spec = job[0].replace(fmu=fmu_path)
        result = run(spec, fmus=plant)
        status = result.status
        if status == "error" and spec.check_step and not result.sampled_loop.get("ok", True):
            status = REFUSED            # the runner refused the step before the run
        return status, result.message or "", result.metrics


