"""Run the native plant FMU's model exchange in a process of its own (tests/test_model_exchange.py).

A fault in the FMU can then only end this process, never the test session. Usage::

    python fmu_me_worker.py request.json result.npz

``request.json`` holds ``{"task": ..., "fmu": path, "start_values": {name: value}, ...}``:

``points``
    At each row of ``states`` (k, 10) and ``taus`` (k, 5): the state derivatives, the
    values of ``names`` and their Jacobian d(names)/d(q, qd, tau) (one directional
    derivative per column, :class:`rvm1.fmu_linearize.ModelExchange`); for FMI 3.0 also
    the adjoint Jacobian, one seed row at a time.
``linearize``
    :func:`rvm1.fmu_linearize.linearize` at ``x0``, ``u0``: A, B, C, D.
``simulate``
    ``fmpy.simulate_fmu(fmu, start_values=..., **kwargs)``: every recorded column.
``cs_jacobian``
    A co-simulation instance's Jacobian d(names)/d(q, qd, tau) after initialization
    (at q0, qd0 and the start values' tau).
``scipy``
    Integrates model exchange with scipy's explicit ``DOP853`` (``rtol``, ``atol``) from
    the start values with tau = 0, reading the derivatives through the FMI calls; samples
    at ``t_eval``.
``lqr_example``
    ``design(fmu)`` of ``example`` (docs/examples/lqr_from_fmu.py): K and the eigenvalues.
``faults``
    Calls that must be refused with an error status, none of which may crash or change
    the state; result: which were refused, and the derivatives before and after.
"""

from __future__ import annotations

import ctypes
import json
import sys

import numpy as np

from rvm1.fmu_linearize import ModelExchange, linearize


def _doubles(x) -> ctypes.Array:
    return (ctypes.c_double * len(x))(*[float(v) for v in x])


def points(request):
    result = {"dx": [], "values": [], "jac": [], "adj": []}
    with ModelExchange(request["fmu"], request.get("start_values")) as me:
        unknowns = [me.vr[n] for n in request["names"]]
        for x, tau in zip(request["states"], request["taus"]):
            me.set_point(x, tau)
            result["dx"].append(me.derivatives())
            result["values"].append(me.values(request["names"]))
            result["jac"].append(me.jacobian(request["names"]))
            if me.fmi3:
                rows = []
                for i in range(len(unknowns)):
                    seed = [0.0] * len(unknowns)
                    seed[i] = 1.0
                    rows.append(me.fmu.getAdjointDerivative(unknowns, me.knowns, seed, len(me.knowns)))
                result["adj"].append(rows)
    return {k: np.array(v) for k, v in result.items()}


def linearize_task(request):
    sys_ = linearize(request["fmu"], request["x0"], request["u0"], start_values=request.get("start_values"))
    return {"A": sys_.A, "B": sys_.B, "C": sys_.C, "D": sys_.D,
            "outputs": np.array(sys_.output_labels), "states": np.array(sys_.state_labels)}


def simulate(request):
    """fmpy.simulate_fmu with the request's keyword arguments (``kwargs``)."""
    import fmpy
    res = fmpy.simulate_fmu(request["fmu"], start_values=request.get("start_values", {}), **request["kwargs"])
    return {name: res[name] for name in res.dtype.names}


def cs_jacobian(request):
    """The co-simulation instance's Jacobian d(names)/d(q, qd, tau) after initialization."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(request["fmu"])
    fmi3 = md.fmiVersion.startswith("3")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = (FMU3Slave if fmi3 else FMU2Slave)(
        guid=md.instantiationToken if fmi3 else md.guid, unzipDirectory=extract(request["fmu"]),
        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="cs")
    fmu.instantiate()
    start = request["start_values"]
    set_real = fmu.setFloat64 if fmi3 else fmu.setReal
    if fmi3:
        fmu.enterInitializationMode(startTime=0.0)
    else:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    set_real([vr[n] for n in start], [float(v) for v in start.values()])
    fmu.exitInitializationMode()
    knowns = [vr[f"{g}[{i}]"] for g in ("q", "qd", "tau") for i in range(1, 6)]
    unknowns = [vr[n] for n in request["names"]]
    cols = [fmu.getDirectionalDerivative(unknowns, knowns, list(np.eye(15)[k])) for k in range(15)]
    fmu.terminate()
    fmu.freeInstance()
    return {"jac": np.array(cols).T}


def scipy_run(request):
    from scipy.integrate import solve_ivp
    with ModelExchange(request["fmu"], request.get("start_values")) as me:
        x0 = (ctypes.c_double * 10)()
        me.fmu.getContinuousStates(x0, 10)

        def rhs(t, x):
            me.fmu.setTime(t)
            me.fmu.setContinuousStates(_doubles(x), 10)
            return me.derivatives()

        sol = solve_ivp(rhs, (0.0, request["t_eval"][-1]), np.array(x0), method="DOP853",
                        t_eval=request["t_eval"], rtol=request["rtol"], atol=request["atol"])
    return {"t": sol.t, "x": sol.y.T, "nfev": np.array(sol.nfev)}


def faults(request):
    with ModelExchange(request["fmu"], request.get("start_values")) as me:
        fmu, vr = me.fmu, me.vr
        get_dx = fmu.getContinuousStateDerivatives if me.fmi3 else fmu.getDerivatives
        set_real = fmu.setFloat64 if me.fmi3 else fmu.setReal
        # fmpy's model-exchange classes do not bind doStep: call the binary's own
        if me.fmi3:
            step = fmu.dll.fmi3DoStep
            step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool] + [ctypes.c_void_p] * 4
            do_step = lambda: step(fmu.component, 0.0, 1e-3, False, None, None, None, None)  # noqa: E731
        else:
            step = fmu.dll.fmi2DoStep
            step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
            do_step = lambda: step(fmu.component, 0.0, 1e-3, 0)  # noqa: E731
        step.restype = ctypes.c_int
        cases = {
            "non-finite state": lambda: fmu.setContinuousStates(_doubles([np.nan] * 10), 10),
            "wrong number of states": lambda: fmu.setContinuousStates(_doubles([0.0] * 9), 9),
            "wrong number of derivatives": lambda: get_dx((ctypes.c_double * 11)(), 11),
            "known is an output": lambda: fmu.getDirectionalDerivative([vr["q[1]"]], [vr["p[1]"]], [1.0]),
            "known is a parameter": lambda: fmu.getDirectionalDerivative([vr["q[1]"]], [vr["m[1]"]], [1.0]),
            "unknown is a parameter": lambda: fmu.getDirectionalDerivative([vr["m[1]"]], [vr["q[1]"]], [1.0]),
            "parameter set in continuous-time mode": lambda: set_real([vr["m[1]"]], [1.0]),
            "non-finite torque": lambda: (set_real([vr["tau[1]"]], [np.inf]), get_dx((ctypes.c_double * 10)(), 10)),
            "doStep on a model-exchange instance": do_step,
        }
        before = me.derivatives()
        refused = {}
        for name, call in cases.items():
            try:
                status = call()
                refused[name] = status is not None and not isinstance(status, tuple) and status != 0
            except Exception as exc:   # fmpy raises FMICallException on an error status
                refused[name] = "failed with status" in str(exc) or type(exc).__name__ == "FMICallException"
            set_real([vr["tau[1]"]], [0.0])
        after = me.derivatives()
    return {"refused": np.array(json.dumps(refused)), "before": before, "after": after}


def lqr_example(request):
    """docs/examples/lqr_from_fmu.py's design() on the request's FMU."""
    import runpy
    design = runpy.run_path(request["example"])["design"]
    K, open_loop, closed = design(request["fmu"])
    return {"K": K, "open": open_loop, "closed": closed}


def main():
    request_path, result_path = sys.argv[1:3]
    with open(request_path) as fh:
        request = json.load(fh)
    task = {"points": points, "linearize": linearize_task, "simulate": simulate, "cs_jacobian": cs_jacobian,
            "scipy": scipy_run, "faults": faults, "lqr_example": lqr_example}[request["task"]]
    np.savez(result_path, **task(request))


if __name__ == "__main__":
    main()
