"""Build products kept between builds, keyed by everything they are made from.

``rvm1 export`` compiles a shared library for each component FMU, and each plant FMU ships
a reference fall computed by the Python model. Both are functions of their inputs only
(the compiler, its flags and every source file; the parameter values and the model's
sources), so a second export of a scenario, a sweep's workers or a test session reuse
them instead of compiling and integrating again: an export's compiles were about two
thirds of its time.

An entry is named by the SHA-256 of its inputs (:func:`key`), written whole (a temporary
file renamed into place, :mod:`rvm1.atomic`), so builds running at the same time never
read half of one, and a changed input is a new name, never a stale hit. The folder
(``<build folder>/cache``, :func:`rvm1.artifacts.build_dir`) keeps the :data:`KEEP`
newest entries.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

from .artifacts import build_dir
from .atomic import atomic_write

__all__ = ["KEEP", "cached", "compiler_identity", "key"]

#: Entries kept (libraries, object files and reference falls, 10-150 kB each); older ones
#: (by last use) are removed when a new one is stored.
KEEP = 1000


def key(*parts) -> str:
    """SHA-256 over ``parts`` (bytes, str or paths of files to read), in order."""
    h = hashlib.sha256()
    for part in parts:
        data = (part.read_bytes() if isinstance(part, Path)
                else part if isinstance(part, bytes) else str(part).encode())
        h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def compiler_identity(compiler: str) -> str:
    """Where ``compiler`` resolves and what ``--version`` prints: a new compiler is a new key."""
    path = shutil.which(compiler) or compiler
    try:
        proc = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=60)
        version = proc.stdout + proc.stderr
    except (OSError, subprocess.SubprocessError) as exc:
        version = f"no version: {exc}"
    return f"{os.path.realpath(path)}\n{version}"


def cached(name: str, make) -> bytes:
    """The bytes stored under ``name`` (a :func:`key` plus a suffix), made by ``make()`` once.

    ``make`` returns the bytes; an exception from it stores nothing and propagates. A cache
    folder that cannot be written (read-only checkout) only costs the reuse.
    """
    folder = build_dir() / "cache"
    path = folder / name
    with contextlib.suppress(OSError):
        data = path.read_bytes()
        os.utime(path)
        return data
    data = make()
    with contextlib.suppress(OSError):
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "wb") as fh:
            fh.write(data)
        _prune(folder)
    return data


def _prune(folder: Path) -> None:
    entries = []
    for entry in folder.iterdir():
        with contextlib.suppress(OSError):
            if not entry.name.startswith("."):
                entries.append((entry.stat().st_mtime, entry))
    for _, entry in sorted(entries, reverse=True)[KEEP:]:
        with contextlib.suppress(OSError):
            entry.unlink()
