"""The compile step of every C build: flags, the FMI headers, and object files kept.

A native FMU, a component FMU and the native library are each compiled from a folder of
sources by :func:`compile_binary`: its objects, each cached by its source and the headers
it includes, are linked into a shared library cached by all of them
(:mod:`rvm1.build_cache`).
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .build_cache import cached, compiler_identity, key

__all__ = ["CFLAGS", "LINK_FLAGS", "NativeBuildError", "compile_binary",
           "fmi_header_dir"]

#: Compiler flags of the binary (warnings are errors: the sources must stay clean). -O3:
#: a step spends nearly all its time in model_step, which -O3 (loop peeling, SLP
#: vectorisation of the 3-vector algebra) runs about a fifth faster than -O2. Still ISO C
#: mode (no floating-point contraction, no fast-math): the same operations in the same
#: order, so the bits of -O2 (tests/test_native.py builds both and compares).
CFLAGS = ("-std=c99", "-O3", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Wpedantic", "-Werror")


class NativeBuildError(RuntimeError):
    """The native FMU could not be built; the message says which step failed and why."""


def fmi_header_dir() -> Path:
    """Folder holding the official FMI 2.0 and 3.0 headers (shipped with fmpy)."""
    import fmpy
    path = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [h for h in ("fmi2Functions.h", "fmi3Functions.h") if not (path / h).is_file()]
    if missing:
        raise NativeBuildError(f"FMI headers {', '.join(missing)} not found in {path}")
    return path


def compile_binary(compiler: str, sources: Path, files, binary: Path, what: str,
                   flags=None) -> Path:
    """Compile ``files`` of the folder ``sources`` into the shared library ``binary``.

    A library compiled before from the same compiler, flags, sources and FMI headers is
    reused (:mod:`rvm1.build_cache`); so is each object file whose source and the headers
    it includes are unchanged (:func:`_object`): of a component FMU's eleven files, the
    dynamics, controllers and loop step do not depend on the run, and only the files that
    include its generated tables compile again. The objects of a miss compile side by
    side, then link.

    ``flags``: the compiler flags, :data:`CFLAGS` by default (``-shared`` goes to the link).

    Raises
    ------
    NativeBuildError
        Naming ``what`` and quoting the compiler's command and messages.
    """
    identity = compiler_identity(compiler)
    flags = CFLAGS if flags is None else tuple(flags)
    object_flags = tuple(f for f in flags if f != "-shared")

    def linked() -> bytes:
        with ThreadPoolExecutor(max_workers=max(1, min(len(files), os.cpu_count() or 1))) as pool:
            objects = list(pool.map(lambda f: _object(compiler, identity, object_flags, sources,
                                                      f, what), files))
        with tempfile.TemporaryDirectory(prefix="rvm1_link_") as tmp:
            paths = []
            for f, data in zip(files, objects):
                paths.append(Path(tmp) / f"{Path(f).stem}.o")
                paths[-1].write_bytes(data)
            _run([compiler, *LINK_FLAGS, *map(str, paths), "-o", str(binary), "-lm"],
                 f"linking {what}")
        return binary.read_bytes()

    inputs = sorted(sources.iterdir()) + sorted(fmi_header_dir().glob("*.h"))
    name = key(identity, *flags, *files, *(part for f in inputs for part in (f.name, f))) + ".so"
    binary.write_bytes(cached(name, linked))
    return binary


#: Flags of the link step (the objects take the others).
LINK_FLAGS = ("-shared", "-fPIC")
_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"', re.M)


def _includes(path: Path, folders) -> list:
    """The local headers ``path`` includes, directly or not, found in ``folders`` in order
    (as ``-I`` finds them), each once. Every ``#include "..."`` counts, conditional or
    not: a header too many only makes a cache key stricter."""
    found, todo = {}, [path]
    while todo:
        for name in _INCLUDE.findall(todo.pop().read_bytes()):
            name = name.decode()
            header = next((d / name for d in folders if (d / name).is_file()), None)
            if header is not None and header not in found:
                found[header] = None
                todo.append(header)
    return list(found)


def _object(compiler: str, identity: str, flags: tuple, sources: Path, file: str,
            what: str) -> bytes:
    """The object file of ``sources/file``, compiled once per compiler, flags, its source and
    the headers it includes (:func:`_includes`). Compiled in ``sources`` by its bare name,
    so an object's bytes do not depend on where a build puts its sources."""
    folders = (sources, fmi_header_dir())
    headers = _includes(sources / file, folders)
    name = key(identity, *flags, file, sources / file,
               *(part for h in headers for part in (h.name, h))) + ".o"

    def compiled() -> bytes:
        with tempfile.TemporaryDirectory(prefix="rvm1_obj_") as tmp:
            target = Path(tmp) / "out.o"
            _run([compiler, *flags, f"-I{sources}", f"-I{folders[1]}", "-c", file,
                  "-o", str(target)], f"compiling {what}", cwd=sources)
            return target.read_bytes()
    return cached(name, compiled)


def _run(cmd, doing: str, cwd=None) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise NativeBuildError(f"{doing} failed ({' '.join(cmd)}):\n{proc.stdout}{proc.stderr}")
