"""Throughput of the native plant FMU in the plain C importer of tests/c_host (no Python).

`bench_fmu.py` times every FMU through fmpy beside the pythonfmu one; this script shows
what the C FMU costs without fmpy's per-call overhead: the host sets five torques and
reads q, qd every step, h = 0.1 ms (one RK4 substep at the default h_max).

Usage: python benchmarks/bench_native.py [--steps N] [--params cad|solid] [--build DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmpy import extract, read_model_description

from rvm1.fmu_interface import DEFAULT_EXPERIMENT
from rvm1.native_build import build_native_fmu, fmi_header_dir

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402


def c_host_steps_per_second(fmu_path: Path, n_steps: int) -> float:
    """doStep/s of the FMU's binary driven by tests/c_host/fmi2_host.c."""
    src = ROOT / "tests" / "c_host" / "fmi2_host.c"
    md = read_model_description(str(fmu_path))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(extract(str(fmu_path), unzipdir=str(Path(tmp) / "fmu")))
        (binary,) = (folder / "binaries" / "linux64").glob("*.so")
        exe = Path(tmp) / "host"
        subprocess.run(["cc", "-std=c99", "-O2", f"-I{fmi_header_dir()}", str(src), "-o", str(exe),
                        "-ldl", "-lm"], check=True, capture_output=True)
        h = DEFAULT_EXPERIMENT["stepSize"]
        start = time.perf_counter()
        subprocess.run([str(exe), str(binary), md.guid, "run", repr(n_steps * h), repr(h),
                        "0", "0.1", "0", "0", "0"], check=True, capture_output=True)
        return n_steps / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200000, help="doStep calls (default 200000)")
    parser.add_argument("--params", default="cad", help="parameter set (default cad)")
    parser.add_argument("--build", default=str(ROOT / "build"), help="folder of the FMUs (default build/)")
    args = parser.parse_args(argv)
    print(describe())
    suffix = "" if args.params == "cad" else f"_{args.params}"
    path = Path(args.build) / f"RVM1Plant_native_fmi2{suffix}.fmu"
    if not path.is_file():
        path = build_native_fmu(params=args.params, out_dir=args.build, fmi_version=2)
    rate = c_host_steps_per_second(path, args.steps)
    print(f"native FMI 2.0 in the plain C host: {rate:.0f} doStep/s "
          f"({1e6 / rate:.2f} us per step, process start included), real-time factor "
          f"{rate * DEFAULT_EXPERIMENT['stepSize']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
