"""The sampled co-simulation loop: :func:`run` one :class:`~rvm1.scenarios.spec.RunSpec`.

A communication step at sample ``k`` (``t_k = start_time + k h``): read the plant outputs
(q, qd, p, rpy, G at ``t_k``), evaluate the controller output ``tau_k``, set it, step the
plant over ``[t_k, t_k + h]`` with ``tau_k`` held, advance the controller state. Samples
``k = 0 .. n`` are recorded (``n = round(duration / h)``), the last one without a step.
The controller's input vector and the plant's output row are addressed by signal group
(:data:`~rvm1.controllers.signals.INPUTS`, :data:`~rvm1.controllers.signals.PLANT_OUTPUTS`);
the Python loop keeps both in one row per sample (:class:`.loop_table.InputTable`) and
reads sample ``k + 1`` in the same native call as the step, before the controller's
update (which reads no plant output, so the order changes no result; docs/scenario.md,
the Python loop).

Before the loop the sampled loop is checked (docs/scenario.md, the sampled-loop limit): with the torque held over
``h``, joint ``j`` needs ``h < 2 M_jj / K_v,j``, M the plant's mass matrix at the initial
configuration and ``K_v = -d tau / d qd`` from the controller's linearisation (``Kd``
for the PD family). A step that fails it is refused with the numbers. A joint error
beyond the spec's limit, or a non-finite value, stops the run as diverged.

Over 400 lines on purpose: the Python loop and the native one (:mod:`.native_loop`) share
the run's preparation, the divergence verdict and the recording of signals, so both give
the same result object from one piece of code.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from rvm1 import dynamics
from rvm1.controllers import ControllerError, Sampled, make_controller, velocity_gain
from rvm1.controllers.signals import INPUTS, PLANT_OUTPUTS, N
from rvm1.fmu_interface import start_values
from rvm1.kinematics import UnreachableError
from rvm1.native import NativeError, library
from rvm1.parameters import SHIPPED_SETS, ParameterError, Robot, load

from .loop_table import InputTable
from .metrics import RunResult, empty_metrics, metrics
from .native_loop import BLOCK, CHUNK, NativeLoop, native_twin
from .plants import FMUPlant, ModelPlant, fmu_path, same_parameters
from .references import reference
from .spec import JOINT_NAMES, RunSpec, SampledLoopError, ScenarioError, check_spec

__all__ = ["run", "check_sampled_loop"]

_Q_OUT, _QD_OUT = PLANT_OUTPUTS.find("q"), PLANT_OUTPUTS.find("qd")


def check_sampled_loop(plant_robot: Robot, system, u0, h: float, q0, strict: bool = True) -> dict:
    """The sampled-loop estimate ``h < 2 M_jj / K_v,j`` (docs/scenario.md, the sampled-loop limit).

    Parameters
    ----------
    plant_robot : Robot
    system : python-control controller system
    u0 : ndarray, shape (30,)
        Controller input (:data:`rvm1.controllers.signals.INPUTS`) at the operating point.
    h : float
        Communication step [s].
    q0 : ndarray, shape (5,)
        Initial configuration [rad] (M is evaluated there).

    Returns
    -------
    dict
        ``h``, ``M_diag`` (5,), ``velocity_gain`` (5,), ``limit`` (5,) [s] (inf: no
        velocity gain), ``ok``.

    Raises
    ------
    SampledLoopError
        If ``strict`` and ``h`` is not below every joint's limit; the message gives
        each violation.
    """
    M = np.diag(dynamics.mass_matrix(plant_robot, q0))
    kv = np.diag(velocity_gain(system, u0))
    with np.errstate(divide="ignore"):
        limit = np.where(kv > 0, 2 * M / np.where(kv > 0, kv, 1.0), np.inf)
    info = {"h": h, "M_diag": M.tolist(), "velocity_gain": kv.tolist(), "limit": limit.tolist(),
            "ok": bool(np.all(h < limit))}
    if strict and not info["ok"]:
        raise SampledLoopError(_step_refusal(info, plant_robot.name))
    return info


def _step_refusal(info: dict, set_name: str) -> str:
    """Why :func:`check_sampled_loop`'s ``info`` refuses its step, with each joint's numbers."""
    h, M, kv, limit = info["h"], info["M_diag"], info["velocity_gain"], info["limit"]
    bad = [f"joint {j + 1} {JOINT_NAMES[j]}: 2 M{j + 1}{j + 1}/Kv{j + 1} = 2 x {M[j]:.4g} kg·m² / "
           f"{kv[j]:.4g} N·m·s/rad = {limit[j] * 1e3:.4g} ms" for j in range(N) if h >= limit[j]]
    return (f"communication step {h * 1e3:.4g} ms is too long for the controller's velocity "
            f"gains (the torque is held over each step; the loop diverges for h >= 2 M_jj/Kv_j, "
            f"M of plant set {set_name!r} at the initial configuration): "
            + "; ".join(bad) + f". Use a step below {min(limit) * 1e3:.4g} ms or lower Kd.")


class _NoBar:
    """What :func:`_progress_bar` gives where no bar is shown (tqdm is not even imported):
    the count of a tqdm bar, nothing drawn."""

    n = 0

    def update(self, n):
        self.n += n

    def close(self):
        pass


def _progress_bar(label, total, enabled):
    """A tqdm bar on stderr for a run that takes over a second, on a terminal only."""
    if not (enabled and sys.stderr.isatty()):
        return _NoBar()
    from tqdm import tqdm

    class Bar(tqdm):
        # no monitor thread (tqdm starts one for every bar, even a disabled one): a thread
        # alive after the runs would keep rvm1 run from forking its drawing worker
        monitor_interval = 0

    return Bar(total=total, desc=label[:30], unit="step", unit_scale=True, delay=1.0,
               mininterval=0.2, leave=True)


_SHIPPED: dict = {}


def _load(name, what):
    if isinstance(name, Robot):
        return name
    if name in SHIPPED_SETS:
        # package data never changes: parse it once per process, not once per sweep run
        if name not in _SHIPPED:
            _SHIPPED[name] = load(name)
        return _SHIPPED[name]
    try:
        return load(name)
    except ParameterError as exc:
        raise ScenarioError(f"{what}: {exc}") from None


def _prepare(spec: RunSpec):
    check_spec(spec)
    plant_robot = _load(spec.plant_params, "plant_params")
    model = plant_robot if spec.controller_model is None else _load(spec.controller_model,
                                                                     "controller_model")
    use_g = same_parameters(plant_robot, model)
    try:
        system = make_controller(spec.controller, model, spec.controller_params,
                                 gravity_input=use_g, dt=spec.step,
                                 search_dir=spec.controller_dir)
        sampled = Sampled(system, spec.step, spec.controller)
    except ControllerError as exc:
        raise ScenarioError(f"controller: {exc}") from None
    n = int(round(spec.duration / spec.step))
    t = spec.step * np.arange(n + 1)
    try:
        ref = reference(plant_robot, spec.reference, spec.initial, spec.final, t, spec.start,
                        spec.move_time, spec.elbow, fourier=spec.fourier)
    except UnreachableError as exc:
        raise ScenarioError(f"reference: {exc}") from None
    q0 = ref.q_initial if spec.q0 is None else np.asarray(spec.q0, dtype=float)
    return plant_robot, model, system, sampled, t, ref, q0


def run(spec: RunSpec, plant: FMUPlant | ModelPlant | None = None,
        progress: bool = False, fmus: dict | None = None) -> RunResult:
    """Co-simulate one run.

    Parameters
    ----------
    spec : RunSpec
    plant : FMUPlant or ModelPlant, optional
        A plant to reuse (it is reset with the spec's parameter set); default: open the
        spec's FMU for this run and close it afterwards.
    progress : bool
        Show a progress bar on stderr for runs longer than a second.
    fmus : dict, optional
        Without ``plant``: FMUs opened for earlier runs, by the spec's ``fmu``; a run
        reuses one or adds it, and the caller closes them (opening an FMU costs more than
        the paper run's loop).

    Returns
    -------
    RunResult
        Never raises for a bad spec, a refused step or a failed run: ``status`` is
        ``"error"`` (or ``"diverged"``) and ``message`` says why.
    """
    t_start = time.perf_counter()
    result = RunResult(spec.name, np.zeros(0), {}, empty_metrics(), "error", spec=spec)
    try:
        plant_robot, model, system, sampled, t, ref, q0 = _prepare(spec)
        u0 = np.zeros(len(INPUTS))
        u0[INPUTS.find("q_ref")] = u0[INPUTS.find("q")] = q0
        u0[INPUTS.find("G")] = dynamics.gravity(plant_robot, q0)
        # kept on the result even when the step is refused (a sweep counts that as refused)
        result.sampled_loop = check_sampled_loop(plant_robot, system, u0, spec.step, q0,
                                                 strict=False)
        if spec.check_step and not result.sampled_loop["ok"]:
            raise SampledLoopError(_step_refusal(result.sampled_loop, plant_robot.name))
        result.loop = _loop_kind(spec, sampled, plant)
        own = plant is None and fmus is None
        if own:
            plant = FMUPlant(fmu_path(spec.fmu))
        elif plant is None:
            if spec.fmu not in fmus:
                fmus[spec.fmu] = FMUPlant(fmu_path(spec.fmu))
            plant = fmus[spec.fmu]
    except (ScenarioError, ParameterError, ControllerError) as exc:
        result.message = str(exc)
        result.timing = {"total": time.perf_counter() - t_start}
        return result
    except Exception as exc:  # noqa: BLE001 - the sampled-loop check runs the user's controller
        result.message = f"controller check before the run: {type(exc).__name__}: {exc}"
        result.timing = {"total": time.perf_counter() - t_start}
        return result
    try:
        plant.reset(start_values(plant_robot, q0=q0, qd0=np.zeros(N), h_max=spec.h_max))
        if result.loop == "native":
            _native(spec, plant, sampled, t, ref, result, progress, t_start)
        else:
            _loop(spec, plant, sampled, t, ref, result, progress, t_start)
    except Exception as exc:  # noqa: BLE001 - a user's controller may raise anything
        result.status, result.message = "error", f"{type(exc).__name__}: {exc}"
        if isinstance(exc, ValueError) and "read-only" in str(exc):
            result.message += (" (the controller's input vector u is read-only during a run: "
                               "compute into new arrays instead of writing into u)")
    finally:
        if own:
            plant.close()
    if result.time.size:
        t_m = time.perf_counter()
        result.metrics = metrics(result, plant_robot, ref, spec)
        result.timing["metrics"] = time.perf_counter() - t_m
    result.timing["total"] = time.perf_counter() - t_start
    return result


def _loop_kind(spec, sampled, plant) -> str:
    """``"native"`` or ``"python"`` for the spec's ``loop`` (auto: native when the
    controller has a C form, the library is there and the plant is an FMU)."""
    if spec.loop == "python":
        return "python"
    why = native_twin(sampled)
    if isinstance(plant, ModelPlant):
        why = why or "the plant is the model package (ModelPlant), not an FMU"
    if spec.loop == "native":
        if why:
            raise ScenarioError(f"loop: 'native' asked for, but {why}; use loop = 'python' or 'auto'")
        try:
            library(required=True)
        except NativeError as exc:
            raise ScenarioError(f"loop: 'native' asked for, but {exc}") from None
        return "native"
    return "native" if not why and library() is not None else "python"


#: One step in this many is timed piece by piece (``timing["fmu"]``, ``["controller"]``).
TIMED_EVERY = 16


def _loop(spec, plant, sampled, t, ref, result, progress, t_start):
    h = spec.step
    n = len(t) - 1
    table = InputTable(sampled.system.input_labels, ref, n)
    W, UC = table.rows, table.inputs
    TAU = np.full((n + 1, N), np.nan)
    read, _, step_read = plant.bind(table.read_names, W, table.read_start, TAU, table.copies)
    output, update = sampled.own_output, sampled.own_update
    q_cols, qd_cols = table.y_cols[_Q_OUT], table.y_cols[_QD_OUT]
    limit = spec.divergence_limit
    bar = _progress_bar(spec.name, n, progress)
    shown = 0
    clock = time.perf_counter
    # the FMU / controller split is timed on one sample in TIMED_EVERY (six clock reads
    # every step would cost about 0.4 us, a twentieth of the step) and scaled
    split = np.zeros((n // TIMED_EVERY + 1, 2))
    timed_steps = 0
    block = BLOCK
    stop = None
    failure = ""
    loop_start, cpu_start = clock(), time.process_time()
    result.timing["setup"] = loop_start - t_start
    recorded = 0
    try:
        read(0)
        for k, tk in enumerate(t.tolist()):
            timed = not k % TIMED_EVERY
            if timed:
                c2 = clock()
            uc = UC[k]
            TAU[k] = output(tk, uc)
            recorded = k + 1
            if k == n:
                break
            if timed:
                c3 = clock()
            try:
                # the controller's update needs no plant output: read sample k + 1 first
                step_read(k, tk, h)
            except RuntimeError as exc:
                # a blown-up state can make the FMU fail: report it as divergence if it is one
                stop = _divergence(W, TAU, ref.q, 0, k + 1, limit, q_cols, qd_cols)
                if stop is None:
                    raise
                failure = f" (then the FMU failed: {exc})"
                break
            if timed:
                c4 = clock()
            update(tk, uc)
            if timed:
                split[timed_steps] = c4 - c3, c3 - c2 + clock() - c4
                timed_steps += 1
            if k % block == block - 1:
                stop = _divergence(W, TAU, ref.q, k - block + 1, k + 1, limit, q_cols, qd_cols)
                if stop is not None:
                    break
                bar.update(k - shown)
                shown = k
    except BaseException:
        # the FMU refused a call, the user's controller raised, or Ctrl-C: keep the samples
        # recorded so far with the run, then let run() (or the caller) report the failure
        bar.close()
        result.time = t[:recorded].copy()
        result.signals = _signals(table.plant_outputs(recorded), TAU[:recorded].copy(), ref,
                                  recorded)
        raise
    if stop is None:
        stop = _divergence(W, TAU, ref.q, (n // block) * block, min(k + 1, n + 1), limit,
                           q_cols, qd_cols)
    bar.update(min(k, n) - shown)
    bar.close()
    loop_time = clock() - loop_start
    t_fmu, t_ctrl = (_robust_mean(split[:timed_steps]) * min(k, n)).tolist() \
        if timed_steps else (0.0, 0.0)
    result.timing.update(fmu=t_fmu, controller=t_ctrl, runner=loop_time - t_fmu - t_ctrl,
                         loop_cpu=time.process_time() - cpu_start)
    _finish(result, t, table.plant_outputs(n + 1), TAU, ref, stop, spec, failure)


def _robust_mean(samples):
    """Column means of per-step times with each sample clipped at 10x its column's median:
    a preempted sample (milliseconds) would otherwise count TIMED_EVERY times."""
    return np.minimum(samples, 10 * np.median(samples, axis=0)).mean(axis=0)


def _native(spec, plant, sampled, t, ref, result, progress, t_start):
    """:func:`_loop` in C (:class:`~rvm1.scenarios.native_loop.NativeLoop`) on the same
    plant FMU instance, CHUNK samples a call."""
    native = NativeLoop(plant, sampled, ref, spec.step)
    n = len(t) - 1
    bar = _progress_bar(spec.name, n, progress)
    loop_start, cpu_start = time.perf_counter(), time.process_time()
    result.timing["setup"] = loop_start - t_start
    stop, failure = None, ""
    for k0 in range(0, n + 1, CHUNK):
        code, stop, error = native.run(k0, min(k0 + CHUNK, n + 1), spec.divergence_limit)
        if code == -1:
            # keep what was recorded (the samples before the failed call), as _loop does
            recorded = stop[0]
            bar.close()
            result.time = t[:recorded].copy()
            result.signals = _signals(native.Y[:recorded].copy(), native.TAU[:recorded].copy(),
                                      ref, recorded)
            raise error
        if code == 2:
            failure = f" (then the FMU failed: {error})"
        if stop is not None:
            break
        bar.update(min(k0 + CHUNK, n) - bar.n)
    bar.close()
    if stop is not None:
        # the verdict in the Python loop's terms (a non-finite torque is named as such)
        stop = _divergence(native.Y, native.TAU, ref.q, 0, stop[0] + 1,
                           spec.divergence_limit) or (*stop, "error")
    result.timing.update(native_loop=time.perf_counter() - loop_start,
                         loop_cpu=time.process_time() - cpu_start)
    _finish(result, t, native.Y, native.TAU, ref, stop, spec, failure)


def _finish(result, t, Y, TAU, ref, stop, spec, failure):
    """Status, message, times and signals of a loop that ended (``stop``: its divergence)."""
    end = len(t)
    if stop is not None:
        end = stop[0]
        # the samples kept, not the whole run's arrays they would be views of
        Y, TAU = Y[:end].copy(), TAU[:end].copy()
        result.status = "diverged"
        result.message = _divergence_message(stop, t, spec.step, spec.divergence_limit,
                                             result.sampled_loop) + failure
    else:
        result.status, result.message = "ok", ""
    result.time = t[:end].copy()
    result.signals = _signals(Y[:end], TAU[:end], ref, end)


def _divergence_message(stop, t, h, limit, sampled_loop) -> str:
    """Why a run stopped at ``stop = (sample, joint, value, cause)``, with the step check's verdict.

    ``cause`` is ``"torque"`` (the controller's torque is not finite: ``value`` is it) or
    ``"error"`` (``value`` is the joint error [rad], beyond the limit or non-finite).
    """
    k_bad, joint, value, cause = stop
    if cause == "torque":
        return (f"diverged at t = {t[k_bad]:.6g} s: the controller's torque tau[{joint + 1}] = "
                f"{value!r} N·m is not finite (step {h:g} s)")
    what = (f"joint {joint + 1} {JOINT_NAMES[joint]} error {value:.4g} rad exceeds the limit "
            f"{limit:.4g} rad" if math.isfinite(value) else
            f"a non-finite value of joint {joint + 1} {JOINT_NAMES[joint]}")
    why = ("the sampled-loop estimate passed, so the cause is beyond the linear check: "
           "try a shorter step or lower gains" if sampled_loop.get("ok", True) else
           "the step fails the sampled-loop estimate, h < "
           f"{min(sampled_loop['limit']):.4g} s, and check_step was off")
    return f"diverged at t = {t[k_bad]:.6g} s: {what} (step {h:g} s; {why})"


def _divergence(Y, TAU, q_ref, lo, hi, limit, q_cols=_Q_OUT, qd_cols=_QD_OUT):
    """First (sample, joint, value, cause) in samples [lo, hi) beyond ``limit`` or non-finite
    (``q_cols``, ``qd_cols``: the columns of q and qd in ``Y``)."""
    if hi <= lo:
        return None
    err = np.abs(q_ref[lo:hi] - Y[lo:hi, q_cols])
    bad = ~(err <= limit) | ~np.isfinite(TAU[lo:hi]) | ~np.isfinite(Y[lo:hi, qd_cols])
    if not bad.any():
        return None
    k, j = np.argwhere(bad)[0]
    if not np.isfinite(TAU[lo + k, j]):
        return lo + int(k), int(j), float(TAU[lo + k, j]), "torque"
    return lo + int(k), int(j), float(err[k, j]), "error"


def _signals(Y, TAU, ref, end):
    """The run's signals as columns of the recorded arrays (views, not copies: a 15 s run's
    columns are 50 MB that the copies held a second time); the errors ``e[i]`` computed.
    Reference columns of a shared reference (:mod:`.references`) are read-only; a run
    that stopped early keeps copies of its samples (the caller copies ``Y`` and ``TAU``)."""
    sig = {}
    for key, arr in (("q_ref", ref.q), ("qd_ref", ref.qd), ("qdd_ref", ref.qdd)):
        part = arr[:end] if end == len(arr) else arr[:end].copy()   # a run cut short: copies
        for i in range(N):
            sig[f"{key}[{i + 1}]"] = part[:, i]
    for j, name in enumerate(PLANT_OUTPUTS.names):
        sig[name] = Y[:, j]
    for i in range(N):
        sig[f"e[{i + 1}]"] = sig[f"q_ref[{i + 1}]"] - sig[f"q[{i + 1}]"]
    for i in range(N):
        sig[f"tau[{i + 1}]"] = TAU[:, i]
    return sig
