"""Scenario files (TOML): one or more runs of the co-simulation.

Top-level keys are the base of every run; each ``[[run]]`` table overrides them for one
run (``controller_params``, ``initial`` and ``final`` are merged key by key). Without
``[[run]]`` tables the file is one run. Keys (SI units, degrees where the name says so):

=====================  ==========================================================
``title``              text for the summary (top level only)
``record_every``       keep every N-th sample in the CSVs (top level only; default:
                       samples 1 ms apart); the full-rate ``.npz`` keeps every sample
``name``               run label (default ``run<k>``)
``fmu``                ``"native"`` (default, C FMU), ``"python"`` (pythonfmu) or an FMU path
``plant_params``       plant parameter set (``cad``, ``solid`` or a TOML path)
``controller``         ``pd_gravity``, ``pid_gravity``, ``computed_torque``, ``lqr``
                       or ``module:factory`` (``module.py`` next to this file first)
``controller_params``  table of factory keyword parameters (gains as lists)
``controller_model``   the controller's parameter set; ``"plant"`` = the plant's
``initial``/``final``  tables ``position = [x, y, z]`` [m], ``rpy_deg = [r, p, y]``
``reference``          ``"quintic"``, ``"cartesian"``, ``"step"``, ``"fourier"``
``fourier``            table of the ``"fourier"`` reference: ``frequency`` [Hz],
                       ``offset`` [rad], ``a``, ``b`` [rad/s] (``rvm1 excite`` writes it)
``move_time``          [s]; ``start`` [s]; ``duration`` [s]; ``step`` [s]; ``h_max`` [s]
``elbow``              ``"up"`` or ``"down"``
``q0_deg``             plant initial joint angles [deg] (default: IK of ``initial``)
``settle_fraction``    settling band, fraction of each joint's move
``settle_floor_deg``   smallest settling band [deg]
``divergence_limit_deg``  joint error that stops a run as diverged [deg]
``check_step``         false: run a step that fails the sampled-loop check anyway
``loop``               ``"auto"`` (default), ``"native"`` (closed loop in C) or ``"python"``
=====================  ==========================================================

Relative paths are relative to the scenario file. Errors name the file, the run and the
key, and say what was expected.
"""

from __future__ import annotations

import math
from pathlib import Path

from rvm1._toml import parse_toml, read_toml

from rvm1.parameters import SHIPPED_SETS, ParameterError
from rvm1.parameters import load as load_parameters
from rvm1.suggest import did_you_mean

from .references import Pose
from .plants import FMU_KINDS
from .spec import RunSpec, ScenarioError, check_spec

__all__ = ["load_scenario", "loads_scenario", "Scenario", "RUN_KEYS"]

_STR = ("name", "fmu", "plant_params", "controller", "controller_model", "reference", "elbow",
        "loop")
_NUM = ("move_time", "start", "duration", "step", "h_max", "settle_fraction")
_DEG = {"settle_floor_deg": "settle_floor", "divergence_limit_deg": "divergence_limit"}
_TABLES = ("controller_params", "initial", "final")
RUN_KEYS = _STR + _NUM + tuple(_DEG) + _TABLES + ("q0_deg", "check_step", "fourier")
_POSE_KEYS = ("position", "rpy_deg")


class Scenario:
    """A parsed scenario file: ``title``, ``path``, ``runs`` (list of RunSpec) and
    ``record_every`` (CSV decimation, None: the default)."""

    def __init__(self, title, path, runs, record_every=None):
        self.title, self.path, self.runs = title, path, runs
        self.record_every = record_every


def load_scenario(path) -> Scenario:
    """Read a scenario file; raises :class:`ScenarioError` naming file, run and key."""
    path = Path(path)
    return _scenario(read_toml(path, ScenarioError, "scenario file"), str(path),
                     path.resolve().parent)


def loads_scenario(text: str, source: str = "<string>", base_dir=None) -> Scenario:
    """Parse scenario TOML text (``source`` names it in messages)."""
    return _scenario(parse_toml(text, source, ScenarioError), source,
                     Path.cwd() if base_dir is None else Path(base_dir))


def _scenario(doc: dict, source: str, base_dir: Path) -> Scenario:
    title = doc.pop("title", Path(source).stem)
    if not isinstance(title, str):
        raise ScenarioError(f"{source}: title: expected a string, got {title!r}")
    record_every = doc.pop("record_every", None)
    if record_every is not None and (isinstance(record_every, bool)
                                     or not isinstance(record_every, int) or record_every < 1):
        raise ScenarioError(f"{source}: record_every: expected a whole number >= 1 (keep every "
                            f"N-th sample in the CSV), got {record_every!r}")
    runs = doc.pop("run", None)
    _check_keys(doc, f"{source}: top level", extra=("title", "run", "record_every"))
    if runs is None:
        runs = [{}]
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs) or not runs:
        raise ScenarioError(f"{source}: run: expected one or more [[run]] tables")
    specs, names = [], set()
    for k, override in enumerate(runs):
        where = f"{source}: [[run]] #{k + 1}"
        _check_keys(override, where)
        merged = dict(doc)
        for key, value in override.items():
            if key in _TABLES and isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        merged.setdefault("name", f"run{k + 1}")
        where = f"{where} ({merged['name']})" if isinstance(merged["name"], str) else where
        spec = _spec(merged, where, base_dir)
        if spec.name in names:
            raise ScenarioError(f"{where}: name: {spec.name!r} is used by an earlier run; "
                                "names must be unique")
        names.add(spec.name)
        specs.append(spec)
    return Scenario(title, source, specs, record_every)


def _check_keys(table, where, extra=()):
    allowed = RUN_KEYS + tuple(extra)
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{where}: unknown key {key!r}{did_you_mean(key, allowed)} "
                                f"(expected one of {', '.join(allowed)})")


def _path_like(value, where, key, names, base_dir):
    if value in names:
        return value
    candidate = Path(value)
    if not candidate.is_absolute():
        candidate = base_dir / candidate
    if not candidate.is_file():
        raise ScenarioError(f"{where}: {key}: expected one of {', '.join(names)} or an existing "
                            f"file, got {value!r} (looked for {candidate})")
    return str(candidate)


def _parameter_file(value, where, key, base_dir, extra=()):
    """A shipped set's name, or a parameter file read now: its errors (not UTF-8, not
    TOML, a non-physical set) are the scenario's, found before any run starts."""
    value = _path_like(value, where, key, SHIPPED_SETS + extra, base_dir)
    if value not in SHIPPED_SETS + extra:
        try:
            load_parameters(value)
        except ParameterError as exc:
            raise ScenarioError(f"{where}: {key}: {exc}") from None
    return value


def _number(value, where, key):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{where}: {key}: expected a finite number, got {value!r}")
    return float(value)


def _pose(value, where, key):
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: {key}: expected a table with position [m] and rpy_deg "
                            f"[deg], got {value!r}")
    for sub in value:
        if sub not in _POSE_KEYS:
            raise ScenarioError(f"{where}: {key}.{sub}: unknown key (expected position, rpy_deg)")
    out = {}
    for sub, default in (("position", None), ("rpy_deg", (180.0, 0.0, 0.0))):
        v = value.get(sub, default)
        if v is None:
            raise ScenarioError(f"{where}: {key}.position: missing (3 numbers [m])")
        if not isinstance(v, list | tuple) or len(v) != 3:
            raise ScenarioError(f"{where}: {key}.{sub}: expected 3 numbers, got {v!r}")
        out[sub] = tuple(_number(x, where, f"{key}.{sub}") for x in v)
    return Pose(out["position"], out["rpy_deg"])


def _spec(d, where, base_dir) -> RunSpec:
    kwargs = {}
    for key in _STR:
        if key in d:
            if not isinstance(d[key], str):
                raise ScenarioError(f"{where}: {key}: expected a string, got {d[key]!r}")
            kwargs[key] = d[key]
    if "plant_params" in kwargs:
        kwargs["plant_params"] = _parameter_file(kwargs["plant_params"], where, "plant_params",
                                                 base_dir)
    if "controller_model" in kwargs:
        model = kwargs["controller_model"]
        kwargs["controller_model"] = (None if model == "plant" else
                                      _parameter_file(model, where, "controller_model",
                                                      base_dir, ("plant",)))
    if "fmu" in kwargs:
        kwargs["fmu"] = _path_like(kwargs["fmu"], where, "fmu", FMU_KINDS, base_dir)
    for key in _NUM:
        if key in d:
            kwargs[key] = _number(d[key], where, key)
    for key, field_ in _DEG.items():
        if key in d:
            kwargs[field_] = math.radians(_number(d[key], where, key))
    if "q0_deg" in d:
        v = d["q0_deg"]
        if not isinstance(v, list) or len(v) != 5:
            raise ScenarioError(f"{where}: q0_deg: expected 5 numbers [deg], got {v!r}")
        kwargs["q0"] = tuple(math.radians(_number(x, where, "q0_deg")) for x in v)
    if "check_step" in d:
        if not isinstance(d["check_step"], bool):
            raise ScenarioError(f"{where}: check_step: expected true or false, got "
                                f"{d['check_step']!r}")
        kwargs["check_step"] = d["check_step"]
    if "controller_params" in d:
        if not isinstance(d["controller_params"], dict):
            raise ScenarioError(f"{where}: controller_params: expected a table, got "
                                f"{d['controller_params']!r}")
        kwargs["controller_params"] = dict(d["controller_params"])
    if "fourier" in d:      # checked with the spec (rvm1.excitation.FourierTrajectory)
        kwargs["fourier"] = d["fourier"]
    for key in ("initial", "final"):
        if key in d:
            kwargs[key] = _pose(d[key], where, key)
    spec = RunSpec(source=where, controller_dir=str(base_dir), **kwargs)
    try:
        check_spec(spec)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return spec
