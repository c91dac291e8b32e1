"""Fault injection: both plant FMUs driven with bad calls, each case in a fresh subprocess.

A case that crashes the FMU's host kills only its subprocess, and the test fails with
the exit status and the stderr, instead of killing pytest. The driver (:data:`DRIVER`)
speaks raw fmpy FMI 2.0 calls, prints one JSON line per call (accepted or not, and what
the FMU logged during it), then terminates and frees the instance: a test asserts on
those lines and on a clean exit. Binary checks (glibc baseline, exported symbols, two
source FMUs in one binary) read the native FMUs with objdump/nm and the C compiler. The
runner, CLI and sweep faults are in ``tests/test_faults_cli.py``. One file of about 500
lines: every case goes through the one subprocess driver and its JSON protocol.

Faults of the pythonfmu 0.7.0 runtime that the slave cannot reach are marked ``xfail``
(strict: they fail once pythonfmu fixes them) and named in the README, "Faults and limits".
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from rvm1.fmu_interface import BY_NAME, vrs
from rvm1.native_build import fmi_header_dir
from rvm1.scenarios.host import FMUError, FMUHost

HERE = Path(__file__).resolve().parent
KINDS = ("python", "native")
Q0 = [0.4, 0.7, -1.1, 0.5, 0.3]
QD1 = BY_NAME["qd[1]"].vr                      # a Real output's value reference
GLIBC_BASELINE = (2, 17)                       # manylinux2014 (RHEL 7, Ubuntu 14.04 and later)

#: Runs a list of FMI 2.0 calls on a fresh instance; see the module docstring.
DRIVER = textwrap.dedent(r'''
    import json, sys
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks

    folder, spec = sys.argv[1], json.loads(sys.argv[2])
    md = read_model_description(folder)
    messages = []

    def logger(env, name, status, category, message):
        messages.append(message.decode("utf-8", "replace"))

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    fmu = FMU2Slave(guid=spec.get("guid") or md.guid, unzipDirectory=folder,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="faulty")

    def report(name, ok, value=None):
        print(json.dumps({"call": name, "ok": ok, "value": value, "messages": list(messages)}),
              flush=True)
        del messages[:]

    try:
        fmu.instantiate(callbacks=callbacks, loggingOn=spec.get("logging", True))
    except Exception:
        report("instantiate", False)
        sys.exit(0)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal(spec["q0_vrs"], spec["q0"])
    fmu.exitInitializationMode()
    states = {}
    for name, call, args in spec["calls"]:
        args = [bytes.fromhex(a[4:]) if isinstance(a, str) and a.startswith("hex:")
                else states.get(a, a) if isinstance(a, str) else a for a in args]
        try:
            value, ok = getattr(fmu, call)(*args), True
        except Exception:
            value, ok = None, False
        if call in ("getFMUstate", "deSerializeFMUstate") and ok:
            states[name], value = value, None
        elif value is not None and not isinstance(value, (int, float)):
            value = [float(v) for v in value]
        report(name, ok, value)
    for call in ("terminate", "freeInstance"):
        try:
            getattr(fmu, call)()
        except Exception:
            pass
    report("freed", True)
''')


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def folders(tmp_path_factory, plant_fmus):
    """Unpacked FMUs: pythonfmu FMI 2, native FMI 2 and 3 (cad), native FMI 2 (solid)."""
    fmus = {"python": plant_fmus("python"), "native": plant_fmus("native"),
            "native3": plant_fmus("native", "cad", 3), "native_solid": plant_fmus("native", "solid")}
    return {k: Path(extract(str(p), str(tmp_path_factory.mktemp(f"unzip_{k}"))))
            for k, p in fmus.items()}


def drive(folder: Path, calls, timeout=120, **spec) -> dict:
    """Run ``calls`` (``[name, fmpy method, args]``) in a fresh process; results by name.

    Fails the test if the process does not exit cleanly (crash, abort, hang) or the
    instance could not be freed.
    """
    spec = {"calls": calls, "q0": Q0, "q0_vrs": vrs("q0"), **spec}
    proc = subprocess.run([sys.executable, "-c", DRIVER, str(folder), json.dumps(spec)],
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, (f"host process died with status {proc.returncode}\n"
                                  f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr[-3000:]}")
    results = {}
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            row = json.loads(line)
            results[row["call"]] = row
    assert "freed" in results or "instantiate" in results, proc.stdout + proc.stderr
    return results


def refused(result, *words):
    """The call was refused and the FMU's message says each of ``words``."""
    text = " ".join(result["messages"])
    assert not result["ok"], result
    for word in words:
        assert word in text, (word, result)


# --------------------------------------------------------------------------- both FMUs


@pytest.mark.parametrize("kind", KINDS)
def test_typed_accessors_on_a_real_refuse_and_the_instance_frees(folders, kind):
    """getInteger ... setString on a Real's value reference: refused, then terminate/free.

    The pythonfmu FMU crashed the host here (pythonfmu over-releases the slave after an
    exception the slave did not guard)."""
    calls = [["getInteger", "getInteger", [[QD1]]], ["getBoolean", "getBoolean", [[QD1]]],
             ["getString", "getString", [[QD1]]], ["setInteger", "setInteger", [[QD1], [1]]],
             ["setBoolean", "setBoolean", [[QD1], [True]]],
             ["setString", "setString", [[QD1], ["x"]]]]
    calls.append(["after", "getReal", [[QD1]]])
    out = drive(folders[kind], calls)
    for name in ("getInteger", "getBoolean", "getString", "setInteger", "setBoolean", "setString"):
        refused(out[name])
        assert out[name]["messages"], f"{name}: refused without a message"
    assert out["after"]["ok"] and out["after"]["value"] == [0.0]


@pytest.mark.parametrize("kind", KINDS)
def test_garbage_serialized_states_are_refused_and_the_instance_lives(folders, kind):
    """Empty, short and random bytes as a serialized state: never accepted as a state;
    the instance keeps stepping and frees cleanly (two refusals crashed pythonfmu)."""
    calls = [["d1", "deSerializeFMUstate", ["hex:"]],
             ["d2", "deSerializeFMUstate", ["hex:"]],
             ["d3", "deSerializeFMUstate", ["hex:" + "7b2278223a317d"]],     # {"x":1}
             ["d4", "deSerializeFMUstate", ["hex:" + "00ff" * 40]]]
    loaded = ["d1", "d2", "d3", "d4"]
    calls += [[f"set_{d}", "setFMUstate", [d]] for d in loaded]
    calls += [["good", "getFMUstate", []], ["restore", "setFMUstate", ["good"]],
              ["step", "doStep", [0.0, 1e-3]], ["q", "getReal", [vrs("q")]]]
    out = drive(folders[kind], calls)
    for d in loaded:
        # the native FMU refuses the bytes; the pythonfmu one (whose class-level
        # deserializer must not raise) refuses the state when it is set
        if out[d]["ok"]:
            refused(out[f"set_{d}"], "not a serialized state")
        else:
            assert out[d]["messages"], out[d]
    assert out["restore"]["ok"] and out["step"]["ok"]
    assert out["q"]["value"] == pytest.approx(Q0, abs=1e-3)


@pytest.mark.parametrize("kind", KINDS)
def test_step_needing_too_many_substeps_is_refused_at_once(folders, kind):
    """doStep(0, 1e9) never returned from the pythonfmu FMU; both refuse > 1e6 substeps."""
    out = drive(folders[kind], [["huge", "doStep", [0.0, 1e9]],
                                ["long", "doStep", [0.0, 1e3]],
                                ["fine", "doStep", [0.0, 1e-3]]], timeout=60)
    refused(out["huge"], "substeps")
    refused(out["long"], "substeps")
    assert out["fine"]["ok"]


@pytest.mark.parametrize("kind", KINDS)
def test_set_real_after_terminate_is_refused(folders, kind):
    out = drive(folders[kind], [["terminate", "terminate", []],
                                ["set", "setReal", [[0], [1.0]]]])
    assert out["terminate"]["ok"]
    refused(out["set"])


@pytest.mark.parametrize("kind", KINDS)
def test_state_outputs_stay_readable_with_a_non_finite_torque(folders, kind):
    """q, qd, p, rpy, G do not depend on tau: readable while tau[2] is NaN; qdd is not."""
    out = drive(folders[kind], [["nan", "setReal", [[1], [float("nan")]]],
                                ["q", "getReal", [vrs("q")]],
                                ["G", "getReal", [vrs("G")]],
                                ["qdd", "getReal", [vrs("qdd")]],
                                ["step", "doStep", [0.0, 1e-3]]])
    assert out["q"]["ok"] and out["q"]["value"] == pytest.approx(Q0, abs=0)
    assert out["G"]["ok"] and all(abs(g) < 1e3 for g in out["G"]["value"])
    if kind == "native":
        refused(out["qdd"], "tau[2]")
    else:                       # pythonfmu: qdd is read as what it is, NaN
        assert out["qdd"]["ok"] is False or any(v != v for v in out["qdd"]["value"])
    refused(out["step"], "tau[2]")


def test_native_fmi3_state_outputs_stay_readable_with_a_non_finite_torque(folders):
    with FMUHost(folders["native3"], "nan3") as host:
        host.initialize({f"q0[{i + 1}]": q for i, q in enumerate(Q0)})
        host.set_real(["tau[1]"], [float("inf")])
        assert host.get_real(vrs("q")).tolist() == Q0
        with pytest.raises(FMUError, match=r"qdd\[1\].*tau\[1\]"):
            host.get_real(["qdd[1]"])


def test_native_fmu_refuses_a_wrong_guid(folders):
    out = drive(folders["native"], [], guid="{00000000-0000-0000-0000-000000000000}")
    assert out["instantiate"]["ok"] is False and out["instantiate"]["messages"]


@pytest.mark.xfail(strict=True, reason="pythonfmu 0.7.0 does not pass the GUID to the slave "
                   "(README, Faults and limits)")
def test_python_fmu_refuses_a_wrong_guid(folders):
    out = drive(folders["python"], [], guid="{00000000-0000-0000-0000-000000000000}")
    assert "instantiate" in out and out["instantiate"]["ok"] is False


@pytest.mark.parametrize("kind", [
    "native",
    pytest.param("python", marks=pytest.mark.xfail(
        strict=True, reason="pythonfmu 0.7.0 forwards messages only while loggingOn is true "
        "(README, Faults and limits)"))])
def test_refused_step_is_reported_with_logging_off(folders, kind):
    """FMI 2.0: loggingOn switches debug logging; errors are reported regardless."""
    out = drive(folders[kind], [["nan", "setReal", [[0], [float("nan")]]],
                                ["step", "doStep", [0.0, 1e-3]]], logging=False)
    refused(out["step"], "tau[1]")


# --------------------------------------------------------------------------- memory

CYCLES = textwrap.dedent(r'''
    import resource, sys
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    folder, n, n_states = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    md = read_model_description(folder)
    def cycle():
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        for _ in range(n_states):
            fmu.getFMUstate()                 # never freed by this host
        fmu.terminate()
        fmu.freeInstance()
    for _ in range(50):
        cycle()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for _ in range(n):
        cycle()
    print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / n)
''')


def growth_per_cycle_kb(folder, n, n_states=0) -> float:
    proc = subprocess.run([sys.executable, "-c", CYCLES, str(folder), str(n), str(n_states)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return float(proc.stdout.split()[-1])


@pytest.mark.slow
def test_python_fmu_instantiate_free_cycles_stay_small(folders):
    """Was about 60 KB per cycle (pythonfmu reran the slave file and kept every class it
    made); what is left is pythonfmu's own sys.path entry and MRO lists per instance."""
    assert growth_per_cycle_kb(folders["python"], 300) < 15.0


def test_native_fmu_frees_states_the_host_left_at_free_instance(folders):
    """100 unfreed states per cycle are about 300 KB; freeInstance must free them."""
    assert growth_per_cycle_kb(folders["native"], 100, n_states=100) < 20.0


# --------------------------------------------------------------------------- C hosts


def _libpython() -> Path | None:
    name = sysconfig.get_config_var("LDLIBRARY") or ""
    path = Path(sysconfig.get_config_var("LIBDIR") or "") / name
    return path if name.endswith(".so") and path.is_file() else None


@pytest.mark.slow
def test_c_host_preloading_libpython_runs_instances_of_the_python_fmu(folders, tmp_path):
    """Three instances in a C host that preloads libpython (the slave's part: every call OK).

    At process exit pythonfmu 0.7.0's library destructor then uses its interpreter handle
    after the C++ runtime destroyed it (valgrind: invalid read in
    finalizePythonInterpreter), which may abort the process after "done": upstream
    NTNU-IHB/PythonFMU#228, README "Faults and limits". That abort is tolerated here only
    after every FMI call succeeded."""
    libpython = _libpython()
    if libpython is None or shutil.which("cc") is None:
        pytest.skip("needs a shared libpython and a C compiler")
    exe = tmp_path / "pythonfmu_host"
    subprocess.run(["cc", "-std=c99", "-O1", "-Wall", "-Wextra", "-Wpedantic", "-Werror", f"-I{fmi_header_dir()}",
                    str(HERE / "c_host" / "pythonfmu_host.c"), "-o", str(exe), "-ldl"],
                   check=True, capture_output=True, text=True)
    folder = folders["python"]
    (binary,) = (folder / "binaries" / "linux64").glob("*.so")
    # the embedded interpreter finds its standard library from PYTHONHOME, numpy from PYTHONPATH
    env = {**os.environ, "LD_PRELOAD": str(libpython), "PYTHONHOME": sys.base_prefix,
           "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    proc = subprocess.run([str(exe), str(binary), read_model_description(str(folder)).guid,
                           (folder / "resources").as_uri(), "3"],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.stdout.strip() == "done", proc.stderr[-3000:]
    assert proc.returncode in (0, -6), proc.stderr[-3000:]


def _glibc_versions(binary: Path) -> list:
    out = subprocess.run(["objdump", "-T", str(binary)], check=True, capture_output=True,
                         text=True).stdout
    return sorted({tuple(map(int, v.split("."))) for v in re.findall(r"GLIBC_([0-9.]+)", out)})


@pytest.mark.parametrize("kind", ["native", "native3"])
def test_native_binary_needs_no_glibc_newer_than_the_baseline(folders, kind):
    if shutil.which("objdump") is None:
        pytest.skip("objdump (binutils) not installed")
    (binary,) = (folders[kind] / "binaries").glob("*/*.so")
    versions = _glibc_versions(binary)
    assert versions, "no versioned glibc symbol found: objdump output not understood"
    assert versions[-1] <= GLIBC_BASELINE, f"needs GLIBC_{'.'.join(map(str, versions[-1]))}"


@pytest.mark.parametrize("kind", ["native", "native3"])
def test_native_binary_exports_only_fmi_functions_and_test_entry_points(folders, kind):
    if shutil.which("nm") is None:
        pytest.skip("nm (binutils) not installed")
    (binary,) = (folders[kind] / "binaries").glob("*/*.so")
    out = subprocess.run(["nm", "-D", "--defined-only", str(binary)], check=True,
                         capture_output=True, text=True).stdout
    names = [line.split()[-1] for line in out.splitlines() if line.strip()]
    prefix = "fmi2" if kind == "native" else "fmi3"
    others = [n for n in names if not n.startswith(prefix) and not n.startswith("rvm1_test_")]
    assert names and not others, others


#: An FMI 2.0 header that prefixes the function names as the standard's does (fmpy's copy
#: is patched to add no prefix).
PREFIXING_HEADER = """#include "{fmpy}/fmi2Functions.h"
#undef fmi2FullName
#define fmi2Paste(a, b) a##b
#define fmi2PasteB(a, b) fmi2Paste(a, b)
#define fmi2FullName(name) fmi2PasteB(FMI2_FUNCTION_PREFIX, name)
"""


@pytest.mark.slow
def test_two_source_fmus_with_different_prefixes_link_into_one_binary(folders, tmp_path):
    """cad and solid sources, compiled with FMI2_FUNCTION_PREFIX cad_ and solid_, in one .so:
    no duplicate symbol, and each instantiates with its own GUID only."""
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "fmi2Functions.h").write_text(PREFIXING_HEADER.format(fmpy=fmi_header_dir()))
    objects, guids = [], {}
    for prefix, key in (("cad_", "native"), ("solid_", "native_solid")):
        sources = folders[key] / "sources"
        guids[prefix] = read_model_description(str(folders[key])).guid
        for src in sources.glob("*.c"):
            obj = tmp_path / f"{prefix}{src.stem}.o"
            subprocess.run(["cc", "-std=c99", "-O1", "-fPIC", "-Wall", "-Wextra", "-Wpedantic",
                            "-Werror", f"-DFMI2_FUNCTION_PREFIX={prefix}", f"-I{sources}",
                            f"-I{shim}", f"-I{fmi_header_dir()}", "-c", str(src), "-o", str(obj)],
                           check=True, capture_output=True, text=True)
            objects.append(str(obj))
    lib = tmp_path / "both.so"
    link = subprocess.run(["cc", "-shared", "-o", str(lib), *objects, "-lm"],
                          capture_output=True, text=True)
    assert link.returncode == 0, link.stderr[-3000:]
    from fmpy.fmi2 import defaultCallbacks
    dll = ctypes.CDLL(str(lib))
    for prefix, guid in guids.items():
        other = next(g for p, g in guids.items() if p != prefix)
        inst = getattr(dll, f"{prefix}fmi2Instantiate")
        inst.restype = ctypes.c_void_p
        inst.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                         ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
        free = getattr(dll, f"{prefix}fmi2FreeInstance")
        free.argtypes = [ctypes.c_void_p]
        callbacks = ctypes.addressof(defaultCallbacks)
        component = inst(b"x", 1, guid.encode(), b"", callbacks, 0, 0)
        assert component, f"{prefix}fmi2Instantiate refused its own GUID"
        free(component)
        assert not inst(b"x", 1, other.encode(), b"", callbacks, 0, 0)


#: A host breaking an FMI 2.0 precondition of fmi2Instantiate: a NULL instanceName, or a
#: NULL logger callback (with loggingOn as given), then a step the FMU refuses (it logs why).
NULL_HOST = textwrap.dedent(r'''
    import sys
    from ctypes import byref
    from pathlib import Path
    from fmpy import read_model_description
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CoSimulation, defaultCallbacks)

    folder, case = sys.argv[1], sys.argv[2]
    md = read_model_description(folder)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName="x",
                    modelIdentifier=md.coSimulation.modelIdentifier)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = (fmi2CallbackLoggerTYPE() if case.startswith("no logger")
                        else defaultCallbacks.logger)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    component = fmu.fmi2Instantiate(None if case == "no name" else b"x", fmi2CoSimulation,
                                    md.guid.encode(), Path(folder, "resources").as_uri().encode(),
                                    byref(callbacks), False, case != "no logger, logging off")
    print("instantiated" if component else "refused", flush=True)
    if component:
        fmu.component = component
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        print("initialised", flush=True)
        try:
            fmu.doStep(0.0, 1e9)                 # refused: far too many substeps
        except Exception:
            print("step refused", flush=True)
        fmu.terminate()
        fmu.fmi2FreeInstance(component)
    print("clean", flush=True)
''')


@pytest.mark.parametrize("case, python_fmu", [
    ("no name", ("abort", [])),                              # SIGABRT in fmi2Instantiate
    ("no logger, logging on", ("segfault", ["instantiated", "initialised"])),  # at the message
    ("no logger, logging off", ("clean", ["instantiated", "initialised", "step refused"])),
])
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.slow
def test_host_precondition_violations_at_instantiate_end_as_the_readme_says(folders, kind,
                                                                             case, python_fmu):
    """The native FMU refuses a NULL instanceName and logs nothing without a logger. The
    pythonfmu 0.7.0 FMU aborts its host on a NULL instanceName (``basic_string::_M_construct
    null``) and, with a NULL logger and loggingOn true, segfaults at the first message it
    logs (here the refused step): README, Faults and limits, says exactly this. If a
    pythonfmu release fixes either, this test fails: update the README."""
    import signal
    proc = subprocess.run([sys.executable, "-c", NULL_HOST, str(folders[kind]), case],
                          capture_output=True, text=True, timeout=120)
    said = [line for line in proc.stdout.splitlines() if line and not line.startswith("[")]
    if kind == "native":
        assert proc.returncode == 0, proc.stderr[-2000:]
        if case == "no name":                  # fmpy's default logger prints the message
            assert "[ERROR] fmi2Instantiate: instanceName" in proc.stdout, proc.stdout
        assert said == (["refused", "clean"] if case == "no name" else
                        ["instantiated", "initialised", "step refused", "clean"])
        return
    ending, before = python_fmu
    status = {"abort": -signal.SIGABRT, "segfault": -signal.SIGSEGV, "clean": 0}[ending]
    assert proc.returncode == status, (proc.returncode, proc.stdout, proc.stderr[-2000:])
    assert said == before + (["clean"] if ending == "clean" else [])
    if ending == "abort":
        assert "basic_string::_M_construct null not valid" in proc.stderr
