"""A run's loop as native component FMUs: reference, controller, model and the closed loop.

Each function returns a :class:`rvm1.component_build.Component` (data: variable table,
start values, ``CMP_*`` switches, tables) for :func:`rvm1.component_build.build_component_fmu`.
Semantics (docs/export.md): sample-and-hold at the run's step h; the outputs at
``t_k = k h`` are those of sample k, a controller output at ``t_k`` is held over
``[t_k, t_k + h)``.

What a controller becomes (:func:`controller_law`):

* a python-control ``ss``: the generic LTI controller, ``x <- A x + B v``, ``y = C x + D v``
  with the discrete matrices of :class:`rvm1.controllers.Sampled` (continuous systems
  discretised with the zero-order hold at h) as parameters ``A[i,j]`` ... ``D[i,j]``;
* ``pd_gravity`` with ``gravity = "input"`` or ``"none"``, and ``lqr``: the same LTI
  controller (``D`` from ``Kp``, ``Kd`` or ``K``; G read from the plant, from the model
  FMU, or for ``lqr`` compensating a model set in the closed loop, computed from it);
* ``pd_gravity`` with ``gravity = "model"``, ``pid_gravity``, ``computed_torque``: their
  native twins in ``fmu_src/c/control.c`` (gains ``Kp[i]`` ..., the model's parameter
  set as ``model.<plant variable>`` parameters);
* anything else (a user ``nlsys``) is refused by :class:`ExportError`.
"""

from __future__ import annotations

import control as ct
import numpy as np

from rvm1.component_build import Component, plant_map, table
from rvm1.controllers import ControllerError
from rvm1.controllers.c_forms import C_LAWS, GRAVITY_SOURCES
from rvm1.controllers.signals import INPUTS, SIGNALS, TAU, N
from rvm1.fmu_interface import BY_NAME, VARIABLES, start_values, vrs
from rvm1.units import signal_unit

from ..native_loop import native_twin
from ..spec import ScenarioError

__all__ = ["ExportError", "ControllerLaw", "controller_law", "reference_component",
           "controller_component", "model_component", "closed_loop_component"]

_LTI, _PID, _CT = (C_LAWS[name].code for name in ("LTI", "PID_GRAVITY", "COMPUTED_TORQUE"))
#: Plant parameters that are a parameter set's (not the run's q0, qd0, h_max).
_SET_PARAMETERS = tuple(v for v in VARIABLES if v.causality == "parameter"
                        and v.group not in ("q0", "qd0", "h_max"))
_WHAT = {"q_ref": "Reference angle", "qd_ref": "Reference velocity",
         "qdd_ref": "Reference acceleration", "q": "Measured angle", "qd": "Measured velocity",
         "G": "Gravity torque G(q) of the plant (or the model FMU)"}
EXPORTABLE = ("a python-control ss (continuous ones discretised with the zero-order hold at "
              "the step), pd_gravity, pid_gravity (continuous), computed_torque and lqr")


class ExportError(ScenarioError):
    """A run cannot be exported; the message names the part and what can be exported."""


class ControllerLaw:
    """How a controller is exported: kind, parameters, inputs, the model it needs.

    Attributes
    ----------
    kind : int
        0 LTI, 1 PID/PD + G (control.h), 2 computed torque.
    inputs : list of str
        Signals the controller reads (``q_ref[1]`` ...), in its own order.
    params : list of (str, float, str, str)
        ``(name, value, unit, description)`` of each parameter.
    model : Robot or None
        Parameter set whose G or dynamics the controller evaluates natively.
    config : dict
        ``CMP_*`` switches.
    lti : tuple or None
        ``(A, B, C, D, in_index, out_index)`` of the LTI form.
    """

    def __init__(self, kind, inputs, params, model=None, config=None, lti=None):
        self.kind, self.inputs, self.params, self.model = kind, list(inputs), params, model
        self.config = dict(config or {})
        self.lti = lti


def _matrix_params(name, M, what):
    return [(f"{name}[{i + 1},{j + 1}]", float(M[i, j]), "", f"{what}, entry ({i + 1}, {j + 1})")
            for i in range(M.shape[0]) for j in range(M.shape[1])]


def _lti_law(A, B, C, D, labels, out_index):
    nx, nv, ny = A.shape[0], D.shape[1], D.shape[0]
    params = (_matrix_params("A", A, "Discrete state matrix (x <- A x + B v)")
              + _matrix_params("B", B, "Discrete input matrix")
              + _matrix_params("C", C, "Output matrix (y = C x + D v)")
              + _matrix_params("D", D, "Feed-through matrix"))
    in_index = np.array([INPUTS.index(s) for s in labels], dtype=int)
    return ControllerLaw(_LTI, labels, params,
                         config={"CMP_LTI_NX": nx, "CMP_LTI_NV": nv, "CMP_LTI_NY": ny},
                         lti=(A, B, C, D, in_index, np.asarray(out_index, dtype=int)))


def _pd_matrix(params, labels):
    """``D`` (5 x nv) of ``tau = Kp (q_ref - q) + Kd (qd_ref - qd) + G`` over ``labels``."""
    coef = {"q_ref": params["Kp"], "q": -params["Kp"], "qd_ref": params["Kd"], "qd": -params["Kd"],
            "G": np.ones(N)}
    D = np.zeros((N, len(labels)))
    for col, label in enumerate(labels):
        group, i = label.split("[")[0], int(label.split("[")[1][:-1]) - 1
        D[i, col] = coef[group][i]
    return D


def _lqr_matrix(params, labels):
    """``D`` (5 x nv) of ``tau = K_q (q_ref - q) + K_qd (qd_ref - qd) + G`` over ``labels``."""
    K = np.asarray(params["K"], dtype=float)
    D = np.zeros((N, len(labels)))
    for col, label in enumerate(labels):
        group, k = label.split("[")[0], int(label.split("[")[1][:-1]) - 1
        if group == "G":
            D[k, col] = 1.0
        else:
            sign = 1.0 if group.endswith("_ref") else -1.0
            D[:, col] = sign * K[:, k + (N if group.startswith("qd") else 0)]
    return D


def controller_law(sampled, g_port: bool = False) -> ControllerLaw:
    """The exportable form of a run's controller (see the module docstring).

    Parameters
    ----------
    sampled : rvm1.controllers.Sampled
        The run's controller at its step.
    g_port : bool
        For a ``pd_gravity`` compensating a model's G: read G from an input (a model FMU
        supplies it; the SSP) instead of computing it natively (the closed-loop FMU).

    Raises
    ------
    ExportError
        A controller that is neither an ``ss`` nor a shipped controller with a native twin.
    """
    system = sampled.system
    try:
        why = native_twin(sampled)
    except ControllerError as exc:
        raise ExportError(f"{exc}. What can be exported: {EXPORTABLE}") from None
    if why:
        raise ExportError(f"controller {system.name!r} cannot be exported: {why}. What can be "
                          f"exported: {EXPORTABLE}")
    if isinstance(system, ct.StateSpace):
        A, B, C, D = sampled.matrices
        nx = sampled.nstates
        A, B, C = (np.asarray(M, dtype=float).reshape(r, c) for M, r, c in
                   ((A, nx, nx), (B, nx, D.shape[1]), (C, D.shape[0], nx)))
        return _lti_law(A, B, C, np.asarray(D, dtype=float), list(system.input_labels),
                        sampled.output_index)
    twin, p = system.native_twin, system.params
    kind, gravity, model = twin["kind"], twin["gravity"], twin["model"]
    if kind == "lqr" or (kind == "pd_gravity" and (gravity != "model" or g_port)):
        labels = list(system.input_labels)
        if gravity == "model":
            labels += SIGNALS["G"]
        D = _pd_matrix(p, labels) if kind == "pd_gravity" else _lqr_matrix(p, labels)
        law = _lti_law(np.zeros((0, 0)), np.zeros((0, len(labels))), np.zeros((N, 0)), D, labels,
                       np.arange(N))
        if gravity == "model":
            law.model = model
            if not g_port:   # the closed loop computes G(q) of the model set itself
                law.config.update({"CMP_CTRL_MODEL": 1, "CMP_G_FROM_MODEL": 1})
        return law
    gains = [("Kp", "N.m/rad" if kind != "computed_torque" else "1/s2"),
             ("Kd", "N.m.s/rad" if kind != "computed_torque" else "1/s")]
    if kind == "pid_gravity":
        gains += [("Ki", "N.m/(rad.s)"), ("limit", "N.m")]
    params = [(f"{g}[{i + 1}]", float(np.asarray(p[g], dtype=float).reshape(N)[i]), unit,
               f"Gain {g} of joint {i + 1}") for g, unit in gains for i in range(N)]
    if kind == "computed_torque":
        return ControllerLaw(_CT, system.input_labels, params, model,
                             {"CMP_CTRL_MODEL": 1})
    if kind not in ("pd_gravity", "pid_gravity"):
        raise ExportError(f"controller {system.name!r}: kind {kind!r} has no exported form. What "
                          f"can be exported: {EXPORTABLE}")
    return ControllerLaw(_PID, system.input_labels, params,
                         model if gravity == "model" else None,
                         {"CMP_CTRL_MODEL": int(gravity == "model"), "CMP_GRAVITY": GRAVITY_SOURCES[gravity],
                          "CMP_INTEGRAL": int(kind == "pid_gravity")})


# ------------------------------------------------------------------ tables and switches

def _vr_of(variables, names) -> np.ndarray:
    index = {v.name: v.vr for v in variables}
    return np.array([index.get(n, -1) for n in names], dtype=int)


def _defaults(variables, step: float, rows: int = 1) -> tuple:
    config = {"CMP_REFERENCE": 0, "CMP_PLANT": 0, "CMP_CONTROLLER": -1, "CMP_DYNAMICS": 0,
              "CMP_CTRL_MODEL": 0, "CMP_G_FROM_MODEL": 0, "CMP_GRAVITY": 0, "CMP_INTEGRAL": 0, "CMP_READS_G": 0,
              "CMP_LTI_NX": 0, "CMP_LTI_NV": 0, "CMP_LTI_NY": 0, "CMP_STEP": float(step),
              "CMP_REF_ROWS": rows}
    none5, none15 = -np.ones(N, dtype=int), -np.ones(3 * N, dtype=int)
    tables = {"CMP_REF": ("double", np.zeros((1, 3 * N))),
              "CMP_REF_OUT_VR": ("int", none15), "CMP_E_VR": ("int", none5),
              "CMP_TAU_VR": ("int", none5),
              "CMP_PLANT_VR": ("int", -np.ones(len(VARIABLES), dtype=int)),
              "CMP_MODEL_VR": ("int", plant_map(variables, "model.")),
              "CMP_PLANT_TAU": ("int", np.array(vrs("tau"))),
              "CMP_PLANT_QDD": ("int", np.array(vrs("qdd"))),
              "CMP_QDD_VR": ("int", _vr_of(variables, [f"qdd[{i + 1}]" for i in range(N)])),
              "CMP_CTRL_IN_VR": ("int", -np.ones(len(INPUTS), dtype=int)),
              "CMP_LTI_IN": ("int", np.zeros(1, dtype=int)),
              "CMP_LTI_OUT": ("int", np.arange(N)),
              **{f"CMP_LTI_{m}_VR": ("int", np.zeros(1, dtype=int)) for m in "ABCD"},
              **{f"CMP_{g}_VR": ("int", none5) for g in ("KP", "KI", "KD", "LIMIT")},
              "CMP_DYN_IN_VR": ("int", none15), "CMP_DYN_G_VR": ("int", none5),
              "CMP_DYN_TAU_VR": ("int", none5)}
    return config, tables


def _controller_tables(law: ControllerLaw, variables, config, tables) -> None:
    config.update({"CMP_CONTROLLER": law.kind, **law.config})
    config["CMP_READS_G"] = int(any(s.startswith("G[") for s in law.inputs))
    tables["CMP_TAU_VR"] = ("int", _vr_of(variables, TAU))
    if law.kind == _LTI:
        A, B, C, D, in_index, out_index = law.lti
        tables["CMP_LTI_IN"] = ("int", in_index)
        tables["CMP_LTI_OUT"] = ("int", out_index)
        for m, M in zip("ABCD", (A, B, C, D)):
            names = [f"{m}[{i + 1},{j + 1}]" for i in range(M.shape[0]) for j in range(M.shape[1])]
            tables[f"CMP_LTI_{m}_VR"] = ("int", _vr_of(variables, names))
    else:
        for g in ("Kp", "Ki", "Kd", "limit"):
            tables[f"CMP_{g.upper()}_VR"] = ("int", _vr_of(variables, [f"{g}[{i + 1}]" for i in range(N)]))


def _native_model(law: ControllerLaw) -> bool:
    """Whether the FMU evaluates the law's model set itself (``model.*`` parameters)."""
    return law.model is not None and (law.kind != _LTI or law.config.get("CMP_G_FROM_MODEL", 0))


def _law_rows(law: ControllerLaw) -> list:
    rows = [(name, "parameter", unit, what) for name, _, unit, what in law.params]
    if _native_model(law):
        rows += [(f"model.{v.name}", "parameter", v.unit, f"Controller model: {v.description}")
                 for v in _SET_PARAMETERS]
    return rows


def _law_values(law: ControllerLaw) -> dict:
    values = {name: value for name, value, _, _ in law.params}
    if _native_model(law):
        model_values = start_values(law.model)
        values.update({f"model.{v.name}": model_values[v.name] for v in _SET_PARAMETERS})
    return values


def _experiment(step, duration):
    return {"startTime": 0.0, "stopTime": float(duration), "stepSize": float(step)}


def _reference_table(ref) -> np.ndarray:
    return np.ascontiguousarray(np.hstack([ref.q, ref.qd, ref.qdd]), dtype=float)


_REF_NAMES = SIGNALS["q_ref"] + SIGNALS["qd_ref"] + SIGNALS["qdd_ref"]
_SAMPLE_DOC = ("<p>Sample-and-hold at the sample period h = {step} s: the outputs at t_k = k h are "
               "those of sample k; a doStep must cover a whole number of samples.</p>")


# ------------------------------------------------------------------ the components

def reference_component(name: str, ref, step: float, duration: float, set_name: str) -> Component:
    """The scenario's joint reference on the grid, outputs ``q_ref``, ``qd_ref``, ``qdd_ref``."""
    variables = table([(n, "output", signal_unit(n), f"{_WHAT[n.split('[')[0]]} of joint "
                        f"{n.split('[')[1][:-1]} (sample held over the step)") for n in _REF_NAMES])
    config, tables = _defaults(variables, step, len(ref.q))
    config["CMP_REFERENCE"] = 1
    tables["CMP_REF"] = ("double", _reference_table(ref))
    tables["CMP_REF_OUT_VR"] = ("int", _vr_of(variables, _REF_NAMES))
    return Component(name, "RVM1Reference", "RV-M1 joint reference sampled on the communication grid",
                     variables, {}, config, tables, _plant_start_values(), _experiment(step, duration),
                     _SAMPLE_DOC.format(step=step), set_name)


def _plant_start_values(robot=None) -> dict:
    """Plant-table start values (defaults for the entries a component does not set)."""
    from rvm1.parameters import load
    return start_values(load("cad") if robot is None else robot)


def controller_component(name: str, law: ControllerLaw, step: float, duration: float,
                         set_name: str) -> Component:
    """The controller alone: inputs its own signals, outputs ``tau[1..5]``."""
    rows = [(s, "input", signal_unit(s), f"{_WHAT[s.split('[')[0]]}, joint "
             f"{s.split('[')[1][:-1]}") for s in law.inputs]
    rows += [(t, "output", "N.m", f"Joint torque {t}, held over the step", True) for t in TAU]
    rows += _law_rows(law)
    variables = table(rows)
    config, tables = _defaults(variables, step)
    _controller_tables(law, variables, config, tables)
    tables["CMP_CTRL_IN_VR"] = ("int", _vr_of(variables, INPUTS.names))
    values = {s: 0.0 for s in law.inputs}
    values.update(_law_values(law))
    return Component(name, "RVM1Controller", "RV-M1 joint controller, sampled at the step",
                     variables, values, config, tables, _plant_start_values(law.model),
                     _experiment(step, duration), _SAMPLE_DOC.format(step=step), set_name)


def model_component(name: str, robot, step: float, duration: float) -> Component:
    """G(q) and the inverse dynamics of ``robot``: inputs q, qd, qdd; outputs G, tau."""
    rows = [(f"{g}[{i + 1}]", "input", BY_NAME[f"{g}[{i + 1}]"].unit, f"Joint {what} {i + 1}")
            for g, what in (("q", "angle"), ("qd", "velocity"), ("qdd", "acceleration"))
            for i in range(N)]
    rows += [(f"G[{i + 1}]", "output", "N.m", f"Gravity torque G(q) of joint {i + 1}", True)
             for i in range(N)]
    rows += [(f"tau[{i + 1}]", "output", "N.m",
              f"Inverse dynamics M(q) qdd + C(q, qd) qd + G(q) + friction(qd), joint {i + 1}", True)
             for i in range(N)]
    rows += [(v.name, "parameter", v.unit, v.description) for v in _SET_PARAMETERS]
    variables = table(rows)
    config, tables = _defaults(variables, step)
    config["CMP_DYNAMICS"] = 1
    tables["CMP_PLANT_VR"] = ("int", plant_map(variables))
    tables["CMP_DYN_IN_VR"] = ("int", _vr_of(variables, [f"{g}[{i + 1}]" for g in ("q", "qd", "qdd")
                                                          for i in range(N)]))
    tables["CMP_DYN_G_VR"] = ("int", _vr_of(variables, SIGNALS["G"]))
    tables["CMP_DYN_TAU_VR"] = ("int", _vr_of(variables, TAU))
    plant_values = start_values(robot)
    values = {v.name: plant_values[v.name] for v in _SET_PARAMETERS}
    values.update({r[0]: 0.0 for r in rows if r[1] == "input"})
    return Component(name, "RVM1Model", f"RV-M1 gravity and inverse dynamics, parameter set {robot.name}",
                     variables, values, config, tables, plant_values, _experiment(step, duration),
                     "<p>Stateless: the outputs follow the inputs at any time.</p>", robot.name)


def closed_loop_component(name: str, law: ControllerLaw, ref, plant_robot, q0, h_max: float,
                          step: float, duration: float) -> Component:
    """Reference, controller and plant in one FMU without inputs.

    Outputs: the plant's (q, qd, qdd, p, rpy, G), the torque ``tau``, the reference and
    the errors ``e = q_ref - q``; parameters: the plant's (same names as the plant FMU)
    and the controller's.
    """
    rows = []
    for v in VARIABLES:
        if v.group == "tau":
            rows.append((v.name, "output", v.unit,
                         f"Controller torque of sample k, held over [t_k, t_k + h): {v.description}"))
        else:
            rows.append((v.name, v.causality, v.unit, v.description))
    rows += [(n, "output", signal_unit(n), f"{_WHAT[n.split('[')[0]]} of joint "
              f"{n.split('[')[1][:-1]}") for n in _REF_NAMES]
    rows += [(f"e[{i + 1}]", "output", "rad", f"Joint error q_ref - q of joint {i + 1}")
             for i in range(N)]
    rows += _law_rows(law)
    variables = table(rows)
    config, tables = _defaults(variables, step, len(ref.q))
    config.update({"CMP_REFERENCE": 1, "CMP_PLANT": 1})
    _controller_tables(law, variables, config, tables)
    tables["CMP_REF"] = ("double", _reference_table(ref))
    tables["CMP_REF_OUT_VR"] = ("int", _vr_of(variables, _REF_NAMES))
    tables["CMP_E_VR"] = ("int", _vr_of(variables, [f"e[{i + 1}]" for i in range(N)]))
    tables["CMP_PLANT_VR"] = ("int", plant_map(variables, causalities=("parameter", "output")))
    plant_values = start_values(plant_robot, q0=q0, qd0=np.zeros(N), h_max=h_max)
    values = {k: v for k, v in plant_values.items() if BY_NAME[k].causality == "parameter"}
    values.update(_law_values(law))
    return Component(name, "RVM1ClosedLoop",
                     f"RV-M1 controlled arm: reference, controller and plant ({plant_robot.name})",
                     variables, values, config, tables, plant_values, _experiment(step, duration),
                     _SAMPLE_DOC.format(step=step), plant_robot.name)
