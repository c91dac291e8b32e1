"""Fault injection: both plant FMUs driven with bad calls, each case in a fresh subprocess.

A case that crashes the FMU's host kills only its subprocess, and the test fails with
the exit status and the stderr, instead of killing pytest. The driver (:data:`DRIVER`)
speaks raw fmpy FMI 2.0 calls, prints one JSON line per call (accepted or not, and what
the FMU logged during it), then terminates and frees the instance: a test asserts on
those lines and on a clean exit. Binary checks (glibc baseline, exported symbols, two
source FMUs in one binary) read the native FMUs with objdump/nm and the C compiler.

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

from rvm1.fmu_build import build_python_fmu
from rvm1.fmu_interface import BY_NAME, vrs
from rvm1.native_build import build_native_fmu, fmi_header_dir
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
def folders(tmp_path_factory):
    """Unpacked FMUs: pythonfmu FMI 2, native FMI 2 and 3 (cad), native FMI 2 (solid)."""
    out = tmp_path_factory.mktemp("faults_fmu")
    fmus = {"python": build_python_fmu("cad", out),
            "native": build_native_fmu("cad", out, fmi_version=2),
            "native3": build_native_fmu("cad", out, fmi_version=3),
            "native_solid": build_native_fmu("solid", out, fmi_version=2)}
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


# --------------------------------------------------------------------------- CLI and runner

CLI = "import sys; from rvm1.cli import main; sys.exit(main(sys.argv[1:]))"


def scenario(tmp_path, runs: str, duration=0.02, name="s.toml") -> Path:
    """A short scenario file on the native FMU with the given ``[[run]]`` tables."""
    path = tmp_path / name
    path.write_text(f'fmu = "native"\nduration = {duration}\nstep = 2e-4\n'
                    f'q0_deg = [0, 60, -70, 10, 0]\n{runs}')
    return path


def rvm1(*args, timeout=300, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


@pytest.fixture
def native_fmu_file(folders, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli_fmu")
    return build_native_fmu("cad", out, fmi_version=2)


def test_unwritable_out_is_refused_before_any_run(native_fmu_file, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    path = scenario(tmp_path, '[[run]]\nname = "a"\n')
    proc = rvm1("run", path, "--out", blocker / "sub", "--fmu", native_fmu_file, "--quiet")
    assert proc.returncode == 2
    assert "--out" in proc.stderr and "a: " not in proc.stdout


def test_earlier_results_are_refused_or_replaced_never_mixed(native_fmu_file, tmp_path):
    out = tmp_path / "out"
    first = scenario(tmp_path, '[[run]]\nname = "old"\n[[run]]\nname = "kept"\n', name="1.toml")
    assert rvm1("run", first, "--out", out, "--fmu", native_fmu_file, "--quiet").returncode == 0
    second = scenario(tmp_path, '[[run]]\nname = "new"\n', name="2.toml")
    refused_run = rvm1("run", second, "--out", out, "--fmu", native_fmu_file, "--quiet")
    assert refused_run.returncode == 2 and "--overwrite" in refused_run.stderr
    assert (out / "old.csv").is_file()                       # untouched
    assert rvm1("run", second, "--out", out, "--fmu", native_fmu_file, "--quiet",
                "--overwrite").returncode == 0
    assert sorted(p.name for p in out.glob("*.csv")) == ["new.csv"]
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == ["new"]
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    proc = rvm1("run", second, "--out", foreign, "--fmu", native_fmu_file, "--overwrite")
    assert proc.returncode == 2 and (foreign / "notes.txt").is_file()


def test_run_names_sharing_a_file_are_refused(native_fmu_file, tmp_path):
    path = scenario(tmp_path, '[[run]]\nname = "a b"\n[[run]]\nname = "a_b"\n')
    proc = rvm1("run", path, "--out", tmp_path / "o", "--fmu", native_fmu_file)
    assert proc.returncode == 2 and "a_b.csv" in proc.stderr


@pytest.mark.parametrize("where", ["import", "output"])
def test_a_raising_user_controller_fails_only_its_run(native_fmu_file, tmp_path, where):
    """A module raising at import (not ImportError), or an output function raising in the
    sampled-loop check: a clean per-run error; the other run and its files are kept."""
    (tmp_path / "badctl.py").write_text(textwrap.dedent('''
        import numpy as np
        import control as ct
        if IMPORT_FAILS:
            raise RuntimeError("broken at import")
        def factory(model, **_):
            def out(t, x, u, params):
                raise ZeroDivisionError("output function broken")
            from rvm1.controllers.signals import INPUTS
            return ct.nlsys(None, out, inputs=INPUTS.names, outputs=[f"tau[{i}]" for i in range(1, 6)],
                            dt=True, name="bad")
    ''').replace("IMPORT_FAILS", str(where == "import")))
    path = scenario(tmp_path, '[[run]]\nname = "good"\n[[run]]\nname = "bad"\n'
                              'controller = "badctl:factory"\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", CLI, "run", str(path), "--out", str(out), "--fmu",
                           str(native_fmu_file), "--quiet"], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "good: ok" in proc.stdout
    bad = next(line for line in proc.stdout.splitlines() if line.startswith("bad:"))
    assert "error" in bad and ("broken at import" in bad or "output function broken" in bad)
    assert (out / "good.csv").is_file()


def test_interrupted_run_keeps_finished_runs_and_says_so(native_fmu_file, tmp_path):
    import signal
    import time
    runs = "".join(f'[[run]]\nname = "r{i}"\n' for i in range(3))
    path = scenario(tmp_path, runs, duration=1.5)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", CLI, "run", str(path), "--out", str(out),
                             "--fmu", str(native_fmu_file), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()                # the first run finished
    assert first.startswith("r0: ok"), first + proc.stderr.read()
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    rest, err = proc.communicate(timeout=120)
    if "r2:" in rest:
        pytest.skip("the runs finished before the interrupt arrived")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "kept" in err
    assert (out / "r0.csv").is_file()
    names = [r["name"] for r in json.loads((out / "summary.json").read_text())["runs"]]
    assert names[0] == "r0" and "r2" not in names


@pytest.fixture(scope="session")
def fmu_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("run_fmus")
    return {"python": build_python_fmu("cad", out),
            "native": build_native_fmu("cad", out, fmi_version=2),
            "native3": build_native_fmu("cad", out, fmi_version=3)}


@pytest.mark.parametrize("kind", ["python", "native", "native3"])
def test_a_failed_step_keeps_the_samples_and_the_fmu_message(fmu_files, kind):
    """The FMU's own refusal reaches the run's message (pythonfmu only logs with loggingOn,
    which FMUPlant sets for it); samples before it are kept."""
    from rvm1.scenarios.loop import run
    from rvm1.scenarios.plants import FMUPlant
    from rvm1.scenarios.spec import RunSpec

    spec = RunSpec(name="blow", fmu="native", duration=0.05, step=2e-4, h_max=1e-12)
    with FMUPlant(fmu_files[kind]) as plant:
        result = run(spec, plant)
    assert result.status == "error"
    assert "substeps" in result.message              # the FMU's words, not only a status
    assert result.time.size >= 1 and all(k in result.signals for k in ("q[1]", "tau[1]"))


def test_non_finite_controller_torque_is_reported_as_such(native_fmu_file, tmp_path, monkeypatch):
    from rvm1.scenarios.loop import run
    from rvm1.scenarios.plants import FMUPlant
    from rvm1.scenarios.spec import RunSpec

    (tmp_path / "nanctl.py").write_text(textwrap.dedent('''
        import numpy as np
        import control as ct
        from rvm1.controllers.signals import INPUTS
        def factory(model, **_):
            def out(t, x, u, params):
                return np.full(5, np.nan) if t > 0.01 else np.zeros(5)
            return ct.nlsys(None, out, inputs=INPUTS.names,
                            outputs=[f"tau[{i}]" for i in range(1, 6)], dt=True, name="nan")
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = RunSpec(name="nan", fmu="native", duration=0.05, step=2e-4, controller="nanctl:factory",
                   check_step=False)
    with FMUPlant(native_fmu_file) as plant:
        result = run(spec, plant)
    assert result.status == "diverged"
    assert "torque tau[1]" in result.message and "not finite" in result.message
    assert "error 0 rad" not in result.message


# --------------------------------------------------------------------------- sweep journal


def test_journal_torn_at_any_byte_keeps_complete_rows_and_appends_cleanly(tmp_path):
    from rvm1.scenarios.sweep_table import TableWriter, read_rows

    columns = ("run_index", "x", "status", "message")
    rows = [{"run_index": i, "x": 0.1 * i, "status": "ok", "message": f"m,{i}"} for i in range(3)]
    full = tmp_path / "full.csv"
    writer = TableWriter(full, columns)
    writer.write(rows)
    writer.close()
    data = full.read_bytes()
    header_end = data.index(b"\n") + 1
    for cut in range(header_end, len(data) + 1):
        path = tmp_path / f"cut{cut}.csv"
        path.write_bytes(data[:cut])
        _, got = read_rows(path)
        complete = data[:cut].count(b"\n") - 1        # rows whose newline survived
        assert [int(r["run_index"]) for r in got] == list(range(complete)), cut
        writer = TableWriter(path, columns)          # resume: append the missing rows
        writer.write(rows[complete:])
        writer.close()
        assert read_rows(path)[1] == read_rows(full)[1], cut


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("argv, named", [
    (["fk", "--q", "nan", "0", "0", "0", "0"], "--q"),
    (["fk", "--q", "inf", "0", "0", "0", "0"], "--q"),
    (["dynamics", "--q", "0", "0", "0", "0", "0", "--qd", "0", "inf", "0", "0", "0"], "--qd"),
    (["ik", "--position", "0.15", "nan", "0", "--rpy", "180", "0", "45"], "--position")])
def test_non_finite_numbers_on_the_command_line_are_refused_naming_the_option(argv, named):
    proc = rvm1(*argv)
    assert proc.returncode != 0 and named in proc.stderr and "finite" in proc.stderr
    assert "Traceback" not in proc.stderr and "nan" not in proc.stdout.lower()


def test_huge_duration_is_refused_before_allocating(tmp_path):
    from rvm1.scenarios.config import load_scenario
    from rvm1.scenarios.spec import MAX_SAMPLES, ScenarioError

    path = tmp_path / "huge.toml"
    path.write_text('duration = 1e9\nstep = 1e-4\n[[run]]\nname = "a"\n')
    with pytest.raises(ScenarioError, match=rf"huge\.toml.*duration.*at most {MAX_SAMPLES}"):
        load_scenario(path)


def test_huge_sweep_samples_and_zero_batch_size_are_refused(tmp_path):
    from rvm1.scenarios.sweep_design import MAX_RUNS, SweepError, load_sweep

    path = tmp_path / "sw.toml"
    path.write_text('[sweep]\nscenario = "PAPER"\nsamples = 1000000000000\nseed = 1\n'
                    '[[perturb]]\ntarget = "m[2]"\nrelative = 0.1\n'.replace(
                        "PAPER", str(Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml")))
    with pytest.raises(SweepError, match=rf"sweep\.samples.*{MAX_RUNS}"):
        load_sweep(path)
    proc = rvm1("sweep", Path(__file__).resolve().parents[1] / "scenarios" / "gains.toml",
                "--batch-size", "0", "--out", tmp_path / "o")
    assert proc.returncode == 2 and "--batch-size" in proc.stderr


@pytest.mark.parametrize("command", ["build", "sweep"])
def test_unwritable_out_of_build_and_sweep_is_a_clean_error(tmp_path, command):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    args = (["build"] if command == "build" else
            ["sweep", Path(__file__).resolve().parents[1] / "scenarios" / "gains.toml",
             "--workers", "0"])
    proc = rvm1(*args, "--out", blocker / "sub")
    assert proc.returncode != 0 and "--out" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_sweep_killed_mid_run_resumes_without_redoing_finished_runs(tmp_path):
    """SIGKILL while the serial sweep journals; --resume runs only what is missing."""
    import signal
    import time
    from rvm1.scenarios.sweep_table import TABLE_NAME, read_rows

    paper = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
    sweep = tmp_path / "k.toml"
    sweep.write_text(f'[sweep]\nscenario = "{paper}"\nrun = "cad"\nduration = 0.3\n'
                     '[grid]\nkp_scale = [0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]\n')
    out = tmp_path / "out"
    table = out / TABLE_NAME
    proc = subprocess.Popen([sys.executable, "-c", CLI, "sweep", str(sweep), "--out", str(out),
                             "--workers", "0", "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if table.is_file() and table.read_bytes().count(b"\n") >= 3:   # header + 2 runs
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the kill")
    _, before = read_rows(table)
    assert 2 <= len(before) < 8
    done = rvm1("sweep", sweep, "--out", out, "--workers", "0", "--resume", "--quiet")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{8 - len(before)} run now" in done.stdout
    _, after = read_rows(table)
    assert sorted(int(r["run_index"]) for r in after) == list(range(8))
