"""Sweep files: parsing, perturbation sampling and design-of-experiments expansion.

A sweep file (TOML) names a base run of a scenario file and says what varies:

.. code-block:: toml

    [sweep]
    scenario = "paper.toml"      # relative to the sweep file
    run = "cad"                  # which run of it (optional if it has one)
    seed = 20161216              # required when [[perturb]] is present
    samples = 200                # random draws (default 1)
    design = "product"           # grid axes: "product" (full factorial) or "zip"
    metrics = ["rms_joint_error"]  # optional subset of the runner's metrics
    duration = 0.2               # optional overrides of the base run [s]
    step = 1e-4
    fmu = "native"               # optional: "python", "native" or an FMU path

    [grid]                       # optional; every value is a list
    kp_scale = [0.5, 1.0, 2.0]   # factor on the controller's K_P
    kd_scale = [0.5, 1.0, 2.0]   # factor on the controller's K_D
    step = [1e-4, 2e-4]          # communication step [s]
    duration = [0.5, 1.5]        # simulated time [s]
    run = ["cad", "solid"]       # base run of the scenario file (replaces sweep.run)
    params = ["cad", "solid"]    # plant parameter set only (shipped name or file)
    final_z = [-0.05, 0.0]       # a coordinate of the final (or initial_*) tool position [m]

    [[perturb]]
    target = "mass"              # "mass" | "com" | "inertia" | FMU parameter name(s)
    links = "all"                # or a list of link indices 1..5 (groups only)
    relative = 0.10              # or: absolute = 0.01 (SI unit of the variable)
    distribution = "uniform"     # "uniform": +-value; "normal": standard deviation = value
    share = "none"               # "link": one draw per link for all its selected entries

    [[perturb]]
    target = "m[5]"
    absolute = [0.0, 0.5]        # uniform: a range [low, high] of the offset d instead of +-value
    # distribution = "normal"; absolute = 0.1; truncate = [-0.2, 0.2]: a normal offset
    # redrawn until it lies in [low, high] (a truncated normal)

A perturbed value is ``nominal * (1 + d)`` (relative) or ``nominal + d`` (absolute).
``sweep.physical`` says what happens to a draw that makes the plant impossible (a mass
or principal moment <= 0, an inertia tensor breaking the triangle inequality):
``"refuse"`` (default) records the run as refused, naming the value; ``"resample"``
redraws that sample (draw attempt ``a`` uses ``default_rng([seed, s, a])``, at most
100 attempts), so every run is physical and the distribution is truncated to the
physical region.

Perturbations apply to the plant parameter values of each run's base (its set, or the
``params`` axis). Runs are the grid points (outer) times the samples (inner). Sample ``s`` draws from
``numpy.random.default_rng([seed, s])``, so a sample does not depend on how many samples
or grid points there are, and every grid point sees the same draws (common random
numbers: differences between grid points are not sampling noise).

Over 400 lines on purpose: this is the sweep file format whole (its key tables, the reader
that names each bad field, the draws and the expansion), which the docstring above
documents in one place.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rvm1.fmu_interface import BY_NAME, VARIABLES
from rvm1.parameters import LINK_NAMES

from rvm1._toml import parse_toml, read_toml
from rvm1.suggest import did_you_mean

__all__ = [
    "SweepError",
    "Perturbation",
    "Sweep",
    "Point",
    "GRID_AXES",
    "SIGNED_AXES",
    "GROUPS",
    "load_sweep",
    "loads_sweep",
    "with_samples",
    "draw_sample",
    "apply_sample",
    "expand",
]

#: Grid axes and the type of their values.
GRID_AXES = {"run": str, "params": str, "kp_scale": float, "kd_scale": float, "step": float,
             "duration": float,
             **{f"{pose}_{k}": float for pose in ("initial", "final") for k in "xyz"}}
#: Axes that may take zero or negative values (tool coordinates [m]); the others are > 0.
SIGNED_AXES = tuple(a for a in GRID_AXES if a.startswith(("initial_", "final_")))
#: Parameter groups a perturbation can target, as FMU variable names per link (1..5).
GROUPS = {
    "mass": lambda i: [f"m[{i}]"],
    "com": lambda i: [f"com[{i},{k}]" for k in (1, 2, 3)],
    "inertia": lambda i: [f"I{e}[{i}]" for e in ("xx", "yy", "zz", "xy", "xz", "yz")],
}
#: FMU parameters a sweep may not perturb: the scenario sets the initial state.
_NOT_PERTURBABLE = ("q0[", "qd0[")
#: FMU kinds the runner builds and finds itself (``rvm1.scenarios.runner.FMU_KINDS``).
_FMU_KINDS = ("python", "native")
#: Most runs a sweep may hold (its points and rows are held in memory).
MAX_RUNS = 1_000_000
_SWEEP_KEYS = ("scenario", "run", "name", "seed", "samples", "design", "metrics",
               "duration", "step", "fmu", "physical")
_PERTURB_KEYS = ("target", "links", "relative", "absolute", "distribution", "share", "truncate")
#: What ``sweep.physical`` may say about draws that make the plant impossible.
PHYSICAL = ("refuse", "resample")
#: Draw attempts per sample under ``physical = "resample"``.
MAX_ATTEMPTS = 100


class SweepError(ValueError):
    """An invalid sweep file or output folder; the message names file, key and expectation."""


@dataclass(frozen=True)
class Perturbation:
    """One ``[[perturb]]`` entry, resolved to FMU variable names.

    Attributes
    ----------
    variables : tuple of tuple of str
        Groups of FMU parameter names; each group takes one draw (one variable per group
        unless ``share = "link"``).
    kind : {"relative", "absolute"}
        ``value * (1 + d)`` or ``value + d``.
    scale : float
        Half-width (uniform) or standard deviation (normal) of ``d``; relative: a
        fraction, absolute: the variable's SI unit.
    distribution : {"uniform", "normal"}
    bounds : tuple of float
        ``(low, high)`` of ``d``: the uniform range (``(-scale, scale)`` unless a range
        is given), or the truncation of the normal (``(-inf, inf)``: none).
    """

    variables: tuple
    kind: str
    scale: float
    distribution: str
    bounds: tuple = (-math.inf, math.inf)

    def draw(self, rng) -> float:
        """One draw of ``d`` (a normal is redrawn until it lies within ``bounds``)."""
        low, high = self.bounds
        if self.distribution == "uniform":
            return float(rng.uniform(low, high))
        while True:
            d = float(rng.normal(0.0, self.scale))
            if low <= d <= high:
                return d


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    Attributes
    ----------
    path : Path
        The sweep file.
    name : str
    scenario : Path
        Scenario file of the base run (resolved against the sweep file's folder).
    run : str or None
        Name of the base run in the scenario file.
    seed : int or None
    samples : int
    design : {"product", "zip"}
    grid : dict
        Axis name -> tuple of values, in file order.
    perturbations : tuple of Perturbation
    metrics : tuple of str or None
        Metrics to keep (None: all of the runner's).
    overrides : dict
        ``duration``, ``step`` [s] and ``fmu`` (path) replacing the base run's.
    physical : {"refuse", "resample"}
        What happens to a draw that makes the plant impossible (module docstring).
    """

    path: Path
    name: str
    scenario: Path
    run: str | None
    seed: int | None
    samples: int
    design: str
    grid: dict
    perturbations: tuple
    metrics: tuple | None
    overrides: dict = field(default_factory=dict)
    physical: str = "refuse"

    @property
    def perturbed_variables(self) -> tuple:
        """Every perturbed FMU variable, in draw order."""
        return tuple(v for p in self.perturbations for group in p.variables for v in group)

    @property
    def input_columns(self) -> tuple:
        """Names of the varied inputs, as columns of the result table."""
        cols = list(self.grid)
        if self.perturbations:
            cols.append("sample")
        return tuple(cols) + self.perturbed_variables

    @property
    def factor_columns(self) -> tuple:
        """The varied inputs that can move a metric (the sample number is only a label)."""
        return tuple(self.grid) + self.perturbed_variables

    @property
    def n_runs(self) -> int:
        sizes = [len(v) for v in self.grid.values()]
        points = (math.prod(sizes) if self.design == "product" else (sizes[0] if sizes else 1))
        return points * self.samples


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its index, grid settings and random draw.

    Attributes
    ----------
    index : int
        Run number, 0-based, stable for a given sweep file.
    settings : dict
        Grid axis -> value for this run.
    sample : int or None
        Sample number (None without perturbations).
    draws : dict
        FMU variable -> (kind, d) of this run's perturbation.
    """

    index: int
    settings: dict
    sample: int | None
    draws: dict


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, expected: str):
        raise SweepError(f"{self.source}: [{key}]: {expected}")

    def table(self, value, key, allowed, required=()):
        if not isinstance(value, dict):
            self.fail(key, f"expected a table, got {type(value).__name__}")
        unknown = [k for k in value if k not in allowed]
        if unknown:
            self.fail(key, f"unknown key(s) {', '.join(unknown)}{did_you_mean(unknown[0], allowed)}; "
                      f"expected one of {', '.join(allowed)}")
        missing = [k for k in required if k not in value]
        if missing:
            self.fail(key, f"missing key(s) {', '.join(missing)}")
        return value

    def number(self, value, key, positive=False):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(key, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(key, f"expected a number > 0, got {value!r}")
        return float(value)

    def integer(self, value, key, minimum, maximum=None):
        if (isinstance(value, bool) or not isinstance(value, int) or value < minimum
                or (maximum is not None and value > maximum)):
            bound = f"in [{minimum}, {maximum}]" if maximum is not None else f">= {minimum}"
            self.fail(key, f"expected an integer {bound}, got {value!r}")
        return value

    def string(self, value, key, choices=None):
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a non-empty string, got {value!r}")
        if choices and value not in choices:
            self.fail(key, f"expected one of {', '.join(map(repr, choices))}, got {value!r}")
        return value


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file.

    Raises
    ------
    SweepError
        Naming the file, the key and what was expected.
    """
    path = Path(path)
    return _sweep(read_toml(path, SweepError, "sweep file"), path)


def loads_sweep(text: str, path: str | Path) -> Sweep:
    """Parse sweep TOML ``text``; ``path`` names it and anchors relative paths."""
    path = Path(path)
    return _sweep(parse_toml(text, str(path), SweepError), path)


def _sweep(doc: dict, path: Path) -> Sweep:
    r = _Reader(str(path))
    r.table(doc, "top level", ("sweep", "grid", "perturb"), required=("sweep",))
    top = r.table(doc["sweep"], "sweep", _SWEEP_KEYS, required=("scenario",))

    scenario = path.parent / r.string(top["scenario"], "sweep.scenario")
    if not scenario.is_file():
        r.fail("sweep.scenario", f"expected an existing scenario file, {scenario} does not exist")
    run = r.string(top["run"], "sweep.run") if "run" in top else None
    name = r.string(top.get("name", path.stem), "sweep.name")
    samples = r.integer(top.get("samples", 1), "sweep.samples", 1, MAX_RUNS)
    design = r.string(top.get("design", "product"), "sweep.design", ("product", "zip"))
    physical = r.string(top.get("physical", "refuse"), "sweep.physical", PHYSICAL)
    overrides = {}
    for key in ("duration", "step"):
        if key in top:
            overrides[key] = r.number(top[key], f"sweep.{key}", positive=True)
    if "fmu" in top:
        fmu = r.string(top["fmu"], "sweep.fmu")
        if fmu not in _FMU_KINDS:
            fmu = path.parent / fmu
            if not fmu.is_file():
                r.fail("sweep.fmu", f"expected {' or '.join(map(repr, _FMU_KINDS))} or an existing "
                       f"FMU file, {fmu} does not exist")
        overrides["fmu"] = str(fmu)
    metrics = None
    if "metrics" in top:
        value = top["metrics"]
        if not isinstance(value, list) or not value:
            r.fail("sweep.metrics", f"expected a non-empty list of metric names, got {value!r}")
        metrics = tuple(r.string(m, "sweep.metrics") for m in value)

    grid = {}
    for axis, values in r.table(doc.get("grid", {}), "grid", tuple(GRID_AXES)).items():
        key = f"grid.{axis}"
        if not isinstance(values, list) or not values:
            r.fail(key, f"expected a non-empty list of values, got {values!r}")
        kind = GRID_AXES[axis]
        if kind is float:
            grid[axis] = tuple(r.number(v, key, positive=axis not in SIGNED_AXES) for v in values)
        else:
            grid[axis] = tuple(r.string(v, key) for v in values)
        if len(set(grid[axis])) != len(grid[axis]):
            r.fail(key, f"expected distinct values, got {values!r}")
    if "run" in grid and run is not None:
        r.fail("grid.run", "the run axis replaces sweep.run: give one of them, not both")
    if design == "zip" and len({len(v) for v in grid.values()}) > 1:
        r.fail("grid", "design = \"zip\" expects every axis to have the same length, got "
               + ", ".join(f"{k}: {len(v)}" for k, v in grid.items()))

    entries = doc.get("perturb", [])
    if not isinstance(entries, list):
        r.fail("perturb", "expected an array of tables ([[perturb]])")
    perturbations = tuple(_perturbation(r, e, i) for i, e in enumerate(entries))
    seen = {}
    for i, p in enumerate(perturbations):
        for group in p.variables:
            for var in group:
                if var in seen:
                    r.fail(f"perturb[{i}].target",
                           f"variable {var} is already perturbed by perturb[{seen[var]}]")
                seen[var] = i
    seed = None
    if "seed" in top:
        seed = r.integer(top["seed"], "sweep.seed", 0)
    elif perturbations:
        r.fail("sweep.seed", "expected an integer seed >= 0 (required with [[perturb]])")
    if samples > 1 and not perturbations:
        r.fail("sweep.samples", f"samples = {samples} needs at least one [[perturb]] entry "
               "(without perturbations every sample would be the same run)")
    sweep = Sweep(path=path, name=name, scenario=scenario, run=run, seed=seed, samples=samples,
                  design=design, grid=grid, perturbations=perturbations, metrics=metrics,
                  overrides=overrides, physical=physical)
    if sweep.n_runs > MAX_RUNS:
        r.fail("sweep", f"{sweep.n_runs} runs (grid points x samples); at most {MAX_RUNS}")
    return sweep


def _perturbation(r: _Reader, entry, index: int) -> Perturbation:
    where = f"perturb[{index}]"
    r.table(entry, where, _PERTURB_KEYS, required=("target",))
    targets = entry["target"]
    targets = [targets] if isinstance(targets, str) else targets
    if not isinstance(targets, list) or not targets:
        r.fail(f"{where}.target", f"expected a name or a list of names, got {targets!r}")
    links = entry.get("links", "all")
    if links == "all":
        links = list(range(1, len(LINK_NAMES) + 1))
    elif (not isinstance(links, list) or not links
          or any(isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= 5 for i in links)):
        r.fail(f"{where}.links", f"expected \"all\" or a list of link indices 1..5, got {links!r}")
    share = r.string(entry.get("share", "none"), f"{where}.share", ("none", "link"))

    groups = []
    for target in targets:
        r.string(target, f"{where}.target")
        if target in GROUPS:
            per_link = [GROUPS[target](i) for i in links]
        elif target in BY_NAME and BY_NAME[target].causality == "parameter" \
                and not target.startswith(_NOT_PERTURBABLE):
            if "links" in entry:
                r.fail(f"{where}.links", f"links applies to the groups {', '.join(GROUPS)}, "
                       f"not to the single variable {target!r}")
            per_link = [[target]]
        else:
            names = [v.name for v in VARIABLES if v.causality == "parameter"
                     and not v.name.startswith(_NOT_PERTURBABLE)]
            r.fail(f"{where}.target", f"expected one of the groups {', '.join(GROUPS)} or an FMU "
                   f"parameter ({', '.join(names[:8])}, ...), got {target!r}")
        if share == "link":
            groups.extend(tuple(vars_) for vars_ in per_link)
        else:
            groups.extend((v,) for vars_ in per_link for v in vars_)
    kinds = [k for k in ("relative", "absolute") if k in entry]
    if len(kinds) != 1:
        r.fail(where, "expected exactly one of relative = FRACTION or absolute = VALUE")
    kind = kinds[0]
    distribution = r.string(entry.get("distribution", "uniform"), f"{where}.distribution",
                            ("uniform", "normal"))
    value = entry[kind]
    if isinstance(value, list):
        if distribution != "uniform":
            r.fail(f"{where}.{kind}", f"a [low, high] range is a uniform distribution; a normal "
                   f"takes a standard deviation ({kind} = SIGMA) and optionally truncate = "
                   f"[low, high], got {value!r}")
        bounds = _range(r, value, f"{where}.{kind}")
        scale = (bounds[1] - bounds[0]) / 2
    else:
        scale = r.number(value, f"{where}.{kind}", positive=True)
        bounds = (-scale, scale) if distribution == "uniform" else (-math.inf, math.inf)
    if "truncate" in entry:
        low, high = _range(r, entry["truncate"], f"{where}.truncate")
        bounds = (max(bounds[0], low), min(bounds[1], high))
        if bounds[0] >= bounds[1] or (distribution == "normal" and _normal_mass(bounds, scale)
                                      < 1e-6):
            r.fail(f"{where}.truncate", f"[{low}, {high}] leaves no room for the draws "
                   f"(distribution {distribution}, {kind} = {value!r})")
    if kind == "relative" and bounds[0] <= -1:
        r.fail(f"{where}.{kind}", f"a relative change reaching {bounds[0]:g} makes values "
               "<= 0 (value * (1 + d)); use a smaller change or truncate = [low, high] with "
               "low > -1")
    return Perturbation(tuple(groups), kind, scale, distribution, bounds)


def _normal_mass(bounds: tuple, sigma: float) -> float:
    """Probability of a centred normal of deviation ``sigma`` to lie within ``bounds``."""
    def cdf(x):
        return 0.5 * (1.0 + math.erf(x / (sigma * math.sqrt(2.0))))
    return cdf(bounds[1]) - cdf(bounds[0])


def _range(r: _Reader, value, key: str) -> tuple:
    """``[low, high]`` with low < high, as floats."""
    if not isinstance(value, list) or len(value) != 2:
        r.fail(key, f"expected [low, high], got {value!r}")
    low, high = (r.number(v, key) for v in value)
    if not low < high:
        r.fail(key, f"expected low < high, got [{low}, {high}]")
    return low, high


def with_samples(sweep: Sweep, samples: int) -> Sweep:
    """``sweep`` with ``samples`` random draws per grid point (``rvm1 sweep --samples``).

    Sample ``s`` draws the same values whatever the count, so a short study's runs are
    the first samples of a long one.
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise SweepError(f"--samples: expected an integer >= 1, got {samples!r}")
    if samples > 1 and not sweep.perturbations:
        raise SweepError(f"--samples {samples}: {sweep.path} has no [[perturb]] entry, so "
                         "every sample would be the same run")
    return dataclasses.replace(sweep, samples=samples)


def draw_sample(sweep: Sweep, sample: int, attempt: int = 0) -> dict:
    """The perturbation draws of sample ``sample``: ``{FMU variable: (kind, d)}``.

    ``attempt`` > 0: a redraw of the sample (``physical = "resample"``).
    """
    rng = np.random.default_rng([sweep.seed, sample] + ([attempt] if attempt else []))
    draws = {}
    for p in sweep.perturbations:
        for group in p.variables:
            d = p.draw(rng)
            for var in group:
                draws[var] = (p.kind, d)
    return draws


def apply_sample(values: dict, draws: dict) -> dict:
    """Perturbed copy of the FMU parameter ``values`` (``{name: float}``)."""
    out = dict(values)
    for var, (kind, d) in draws.items():
        out[var] = values[var] * (1.0 + d) if kind == "relative" else values[var] + d
    return out


def expand(sweep: Sweep) -> list:
    """Every run of the sweep as a :class:`Point`, in run-index order."""
    axes = list(sweep.grid)
    if not axes:
        combos = [()]
    elif sweep.design == "product":
        combos = list(itertools.product(*sweep.grid.values()))
    else:
        combos = list(zip(*sweep.grid.values()))
    samples = [(s, draw_sample(sweep, s)) for s in range(sweep.samples)] if sweep.perturbations \
        else [(None, {})]
    points = []
    for combo in combos:
        for sample, draws in samples:
            points.append(Point(len(points), dict(zip(axes, combo)), sample, draws))
    return points
