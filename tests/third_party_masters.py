"""Run an exported SSP, or one FMU alone, in another project's co-simulation master.

``python tests/third_party_masters.py TOOL ARCHIVE STEP STOP OUT.npz NAME [NAME ...]``
records the variables ``NAME`` (``"<component>.<variable>"``; for a single FMU the
component is ``loop``) at every communication point and writes ``time`` [s] and ``values``
(rows: communication points) to ``OUT.npz``. The tests run it in a subprocess
(:func:`run_in`), because these masters are C++ libraries loaded into the process:
libcosim, for one, segfaults in ``add_local_slave`` on an FMI 3.0 FMU.

Each tool is used as a user would, with no help beyond what it documents:

* ``libcosim`` (``libcosimpy``): ``CosimExecution.from_ssp_file`` with the step, a
  last-value observer read after every ``step()``; FMI 2.0 only (refused here before
  libcosim is asked, since it would crash on FMI 3.0).
* ``ecos`` (``ecospy``): ``EcosSimulation(ssp_path=...)``, ``init()`` without a parameter
  set, ``get_real("<component>::<variable>")`` before the first and after every step.
  ``ecospy`` loads ``libtbb.so.12`` from the ``tbb`` wheel, which pip puts in the
  environment's ``lib/``, outside the loader's path: it is loaded first, by its full path.
* ``fmpy`` (SSPs only): ``fmpy.ssp.simulation.simulate_ssp`` with ``step_size`` and
  ``stop_time``. Its row labelled ``t`` holds the values after the step from ``t``; they are
  returned at ``t + h``, the communication point they belong to.

The returned time is each tool's own (libcosim's ``current_time``, ecos's
``get_time()``), not a grid made up here.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

TOOLS = ("libcosim", "ecos", "fmpy")


class ToolLimit(RuntimeError):
    """The tool cannot run this artifact (a documented limit, not a failure of the artifact)."""


def _fmi_versions(archive: Path) -> set:
    """FMI versions of an FMU or of every FMU inside an SSP."""
    import re
    with zipfile.ZipFile(archive) as z:
        if "modelDescription.xml" in z.namelist():
            texts = [z.read("modelDescription.xml")]
        else:
            texts = []
            for m in z.namelist():
                if m.endswith(".fmu"):
                    with z.open(m) as fh, zipfile.ZipFile(fh) as inner:
                        texts.append(inner.read("modelDescription.xml"))
    return {re.search(rb'fmiVersion="([^"]+)"', t).group(1).decode() for t in texts}


def _libcosim(archive: Path, step: float, stop: float, names):
    if _fmi_versions(archive) != {"2.0"}:
        raise ToolLimit(f"libcosim loads FMI 2.0 FMUs only ({archive.name}: FMI "
                        f"{', '.join(sorted(_fmi_versions(archive)))})")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    nanoseconds = int(round(step * 1e9))
    if archive.suffix == ".ssp":
        ex = CosimExecution.from_ssp_file(str(archive), step_size=nanoseconds)
    else:
        ex = CosimExecution.from_step_size(nanoseconds)
        ex.add_local_slave(CosimLocalSlave(str(archive), "loop"))
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    taps = []
    for name in names:
        component, variable = name.split(".", 1)
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(index[component])}
        taps.append((index[component], refs[variable]))
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    times, rows = [], []
    for _ in range(int(round(stop / step))):
        if not ex.step():
            raise RuntimeError(f"libcosim: step at t = {ex.status().current_time * 1e-9} s failed")
        times.append(ex.status().current_time * 1e-9)
        rows.append([observer.last_real_values(i, [vr])[0] for i, vr in taps])
    return np.array(times), np.array(rows)


def _load_tbb():
    import importlib.metadata as md
    files = [f for f in (md.files("tbb") or []) if f.name == "libtbb.so.12"]
    if not files:
        raise ToolLimit("ecospy needs libtbb.so.12 from the tbb wheel (pip install tbb)")
    ctypes.CDLL(str(files[0].locate().resolve()), mode=ctypes.RTLD_GLOBAL)


def _ecos(archive: Path, step: float, stop: float, names):
    _load_tbb()
    from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
    EcosLib.set_log_level("warn")
    if archive.suffix == ".ssp":
        sim = EcosSimulation(step_size=step, ssp_path=str(archive))
    else:
        structure = EcosSimulationStructure()
        structure.add_model("loop", str(archive))
        sim = EcosSimulation(step_size=step, structure=structure)
    if not sim.init():
        raise RuntimeError(f"ecos: init failed: {EcosLib.get_last_error()}")
    ids = [name.replace(".", "::", 1) for name in names]
    times, rows = [sim.get_time()], [[sim.get_real(i) for i in ids]]
    for _ in range(int(round(stop / step))):
        sim.step()
        times.append(sim.get_time())
        rows.append([sim.get_real(i) for i in ids])
    sim.terminate()
    return np.array(times), np.array(rows)


def _fmpy(archive: Path, step: float, stop: float, names):
    if archive.suffix != ".ssp":
        raise ToolLimit("fmpy: this runner covers fmpy's simulate_ssp (single FMUs: "
                        "fmpy.simulate_fmu, tested in tests/test_export.py)")
    if _fmi_versions(archive) - {"1.0", "2.0"}:
        raise ToolLimit("fmpy's simulate_ssp runs FMI 1.0 and 2.0 components only")
    from fmpy.ssp.simulation import simulate_ssp
    res = simulate_ssp(str(archive), stop_time=stop, step_size=step)
    # its loop runs `while time < stop` with time += h: one row too many when the sum of
    # the steps falls short of stop by rounding; only whole steps inside [0, stop] are kept
    n = int(round(stop / step))
    return res["time"][:n] + step, np.stack([res[name][:n] for name in names], axis=1)


def run_in(tool: str, archive, step: float, stop: float, names, timeout: float = 900.0):
    """Run ``archive`` in ``tool`` in a subprocess; ``(time (m,), values (m, len(names)))``.

    Raises
    ------
    ToolLimit
        The tool cannot run this artifact (stated by the subprocess, which exits 3).
    RuntimeError
        The subprocess failed or died (its signal and stderr in the message).
    """
    with tempfile.TemporaryDirectory(prefix="rvm1_master_") as tmp:
        out = Path(tmp) / "out.npz"
        proc = subprocess.run([sys.executable, __file__, tool, str(archive), repr(step), repr(stop),
                               str(out), *names], capture_output=True, text=True, timeout=timeout)
        if proc.returncode == 3:
            raise ToolLimit(proc.stderr.strip().splitlines()[-1])
        if proc.returncode != 0:
            how = f"signal {-proc.returncode}" if proc.returncode < 0 else f"exit {proc.returncode}"
            raise RuntimeError(f"{tool} on {archive}: {how}: {proc.stderr[-2000:]}")
        data = np.load(out)
        return data["time"], data["values"]


def main(argv) -> int:
    tool, archive, step, stop, out, *names = argv
    runner = {"libcosim": _libcosim, "ecos": _ecos, "fmpy": _fmpy}[tool]
    try:
        time, values = runner(Path(archive), float(step), float(stop), names)
    except ToolLimit as exc:
        print(exc, file=sys.stderr)
        return 3
    np.savez(out, time=time, values=values)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
