"""Throughput of the native plant FMU: doStep/s through fmpy, FMI 2.0 and FMI 3.0.

Every step sets the five torque inputs, calls doStep with h = 0.1 ms (the default
experiment step, one RK4 substep at the default h_max) and reads every output (q, qd, qdd,
p, rpy, G), as a co-simulation master with a controller does. Uses the FMUs in build/
(built there first if missing). If the pythonfmu FMU build/RVM1Plant.fmu exists, it is
timed the same way and the ratio is printed. Also times the plain C importer of
tests/c_host (no Python at all) for reference.

Usage: python benchmarks/bench_native.py [--steps N] [--params cad|solid] [--build DIR] [--python-fmu FMU]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy import extract

from rvm1.fmu_interface import DEFAULT_EXPERIMENT, vrs
from rvm1.native_build import build_native_fmu, fmi_header_dir

ROOT = Path(__file__).resolve().parent.parent
OUTPUTS = vrs("q") + vrs("qd") + vrs("qdd") + vrs("p") + vrs("rpy") + vrs("G")
TAU = vrs("tau")


def steps_per_second(fmu_path: Path, n_steps: int) -> float:
    """doStep/s of one FMU with inputs set and outputs read every step."""
    md = read_model_description(str(fmu_path))
    folder = extract(str(fmu_path))
    version = int(md.fmiVersion[0])
    cls = FMU2Slave if version == 2 else FMU3Slave
    guid = md.guid if version == 2 else md.instantiationToken
    fmu = cls(guid=guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="bench")
    fmu.instantiate()
    if version == 2:
        fmu.setupExperiment(startTime=0.0)
        set_real, get_real = fmu.setReal, fmu.getReal
    else:
        set_real, get_real = fmu.setFloat64, fmu.getFloat64
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    h = DEFAULT_EXPERIMENT["stepSize"]
    tau = [0.0] * 5
    t = 0.0
    start = time.perf_counter()
    for k in range(n_steps):
        tau[1] = 0.1 * np.sin(1e-3 * k)          # a changing input, as from a controller
        set_real(TAU, tau)
        fmu.doStep(t, h)
        get_real(OUTPUTS)
        t += h
    elapsed = time.perf_counter() - start
    fmu.terminate()
    fmu.freeInstance()
    return n_steps / elapsed


def c_host_steps_per_second(fmu_path: Path, n_steps: int) -> float | None:
    """doStep/s in the plain C importer (tests/c_host), or None if it cannot be built."""
    src = ROOT / "tests" / "c_host" / "fmi2_host.c"
    md = read_model_description(str(fmu_path))
    folder = Path(extract(str(fmu_path)))
    (binary,) = (folder / "binaries" / "linux64").glob("*.so")
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "host"
        built = subprocess.run(["cc", "-std=c99", "-O2", f"-I{fmi_header_dir()}", str(src), "-o", str(exe),
                                "-ldl", "-lm"], capture_output=True)
        if built.returncode != 0:
            return None
        h = DEFAULT_EXPERIMENT["stepSize"]
        start = time.perf_counter()
        subprocess.run([str(exe), str(binary), md.guid, "run", repr(n_steps * h), repr(h),
                        "0", "0.1", "0", "0", "0"], check=True, capture_output=True)
        return n_steps / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="doStep calls per FMU (default 20000)")
    parser.add_argument("--params", default="cad", help="parameter set (default cad)")
    parser.add_argument("--build", default=str(ROOT / "build"), help="folder of the FMUs (default build/)")
    parser.add_argument("--python-fmu", default=None,
                        help="pythonfmu FMU to compare with (default: RVM1Plant[_set].fmu in --build)")
    args = parser.parse_args(argv)
    build = Path(args.build)
    suffix = "" if args.params == "cad" else f"_{args.params}"
    rates = {}
    for version in (2, 3):
        path = build / f"RVM1Plant_native_fmi{version}{suffix}.fmu"
        if not path.is_file():
            print(f"building {path.name} ...", file=sys.stderr)
            path = build_native_fmu(params=args.params, out_dir=build, fmi_version=version)
        rates[version] = steps_per_second(path, args.steps)
        print(f"native FMI {version}.0 via fmpy: {rates[version]:12.0f} doStep/s "
              f"({1e6 / rates[version]:.1f} us per step incl. setReal + getReal of {len(OUTPUTS)} outputs)")
    host = c_host_steps_per_second(build / f"RVM1Plant_native_fmi2{suffix}.fmu", 10 * args.steps)
    if host is not None:
        print(f"native FMI 2.0 in plain C host: {host:12.0f} doStep/s (set 5 inputs, get q, qd per step)")
    python_fmu = Path(args.python_fmu) if args.python_fmu else build / f"RVM1Plant{suffix}.fmu"
    if python_fmu.is_file():
        n = max(200, args.steps // 20)
        rate = steps_per_second(python_fmu, n)
        print(f"pythonfmu FMU via fmpy:        {rate:12.0f} doStep/s ({n} steps)")
        for version in (2, 3):
            print(f"speed-up native FMI {version}.0 / pythonfmu: {rates[version] / rate:.1f}x (target >= 20x)")
    else:
        print(f"({python_fmu.name} not found: build it with `make fmu` to compare with the pythonfmu FMU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
