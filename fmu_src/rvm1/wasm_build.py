"""The native library's closed loop compiled to WebAssembly, for the live report page.

The module is compiled from the native library's own C files (:data:`rvm1.native.LIB_SOURCES`,
the list ``rvm1.native`` compiles with ``cc``) plus ``web_api.c`` (the model linked in
as the loop's plant), by zig's clang for ``wasm32-wasi`` as a reactor module with no
imports. The toolchain is the ``ziglang`` package from PyPI, the ``web`` extra
(``pip install 'rvm1[web]'``); without it :func:`toolchain` is None and the report page
stays the static one (docs/live_page.md).

Like the native library, the module is built once per version of the sources into the
build folder (:func:`rvm1.artifacts.build_dir`) and written whole under its name
(:mod:`rvm1.atomic`).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

from .artifacts import build_dir
from .atomic import atomic_write
from .native import LIB_SOURCES, prototypes, source_digest, write_library_sources
from .native_build import c_source_dir

__all__ = ["WEB_SOURCES", "WasmBuildError", "build_wasm", "exported_functions", "toolchain",
           "wasm_path"]

#: C files of the module: the native library's and the page's plant.
WEB_SOURCES = LIB_SOURCES + ("web_api.c",)
#: Compiler flags. ISO C with floating-point contraction off, as the native library
#: (clang, unlike gcc's -std=c99, contracts a * b + c into an fma by default); the page's
#: run must round as `rvm1 run` does.
WASM_CFLAGS = ("--target=wasm32-wasi", "-mexec-model=reactor", "-std=c99", "-O3",
               "-ffp-contract=off", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-s")
_API_FILES = ("native_api.c", "web_api.c")


class WasmBuildError(RuntimeError):
    """The WebAssembly module could not be built; the message quotes the compiler."""


def toolchain() -> list[str] | None:
    """The C compiler command for WebAssembly (``python -m ziglang cc``), or None if the
    ``ziglang`` package is not installed."""
    if importlib.util.find_spec("ziglang") is None:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def exported_functions() -> list[str]:
    """The functions the module exports: every ``RVM1_API`` function of ``native_api.c``
    and ``web_api.c``, and the allocator the page lays its arrays out with."""
    src = c_source_dir()
    names = [n for f in _API_FILES for n in prototypes((src / f).read_text())]
    return names + ["malloc", "free"]


def wasm_path(out_dir=None) -> Path:
    """Where the module of the current sources is (or would be) built."""
    out_dir = build_dir() if out_dir is None else Path(out_dir)
    return out_dir / f"rvm1_web_{source_digest(('web_api.c',), WASM_CFLAGS)}.wasm"


def build_wasm(out_dir=None) -> Path:
    """Compile the module (if not built yet) and return its path.

    Raises
    ------
    WasmBuildError
        No toolchain (``pip install 'rvm1[web]'``), or the compiler failed.
    """
    path = wasm_path(out_dir)
    if path.is_file():
        return path
    cc = toolchain()
    if cc is None:
        raise WasmBuildError("no WebAssembly toolchain: pip install 'rvm1[web]' (the ziglang package)")
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rvm1_wasm_") as tmp:
        tmp = Path(tmp)
        write_library_sources(tmp, ("web_api.c",))
        binary = tmp / path.name
        cmd = [*cc, *WASM_CFLAGS, *(str(tmp / f) for f in WEB_SOURCES), "-o", str(binary),
               *(f"-Wl,--export={name}" for name in exported_functions())]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        if proc.returncode != 0 or not binary.is_file():
            raise WasmBuildError(f"compiling the WebAssembly module failed ({' '.join(cmd)}):\n"
                                 f"{proc.stdout}{proc.stderr}")
        with atomic_write(path, "wb") as fh:
            fh.write(binary.read_bytes())
    return path
