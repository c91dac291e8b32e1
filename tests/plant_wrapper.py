"""A plant FMU from elsewhere, for the tests and benchmarks: the shipped FMI 2.0 plant with
its binary wrapped (tests/c_host/scaled_plant.c) so that it scales the torque inputs."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

from fmpy import read_model_description

from rvm1.native_build import fmi_header_dir

SOURCE = Path(__file__).resolve().parent / "c_host" / "scaled_plant.c"


def wrap_plant_fmu(fmu: Path, out: Path, scale: float) -> Path:
    """Write ``out``: ``fmu`` (FMI 2.0, linux64) with the same modelDescription and a binary
    that forwards every call to the original one, torques set times ``scale``."""
    md = read_model_description(str(fmu))
    if md.fmiVersion != "2.0":
        raise ValueError(f"{fmu}: the wrapper is FMI 2.0 only, not {md.fmiVersion}")
    tau = [v.valueReference for v in md.modelVariables
           if v.causality == "input" and v.name.startswith("tau[")]
    if len(tau) != 5:
        raise ValueError(f"{fmu}: expected 5 torque inputs tau[1..5], found {len(tau)}")
    with tempfile.TemporaryDirectory(prefix="rvm1_wrap_") as tmp:
        folder = Path(tmp) / "fmu"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
        binary = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        binary.rename(binary.with_name("inner.so"))
        subprocess.run(["cc", "-std=c99", "-O2", "-shared", "-fPIC", "-Wall", "-Werror",
                        f"-I{fmi_header_dir()}", f"-DTAU_VRS={{{','.join(map(str, tau))}}}",
                        f"-DSCALE={scale!r}", str(SOURCE), "-o", str(binary), "-ldl"],
                       check=True, capture_output=True, text=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(out.name + ".part")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            for path in sorted(folder.rglob("*")):
                if path.is_file():
                    z.write(path, path.relative_to(folder).as_posix())
        shutil.move(partial, out)
    return out
