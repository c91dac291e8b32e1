"""Write a file as a whole or not at all: a temporary file in the same folder, flushed and
fsync'ed, then ``os.replace``; a reader or a crash never sees half a file.

One implementation for every writer in rvm1 (results, parameter files, robot
descriptions, scenario files).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "write_text_atomic"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp creates files readable by their owner only; a results or parameter file should get
# the permissions an ordinary open() would give it.
_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **kwargs):
    """Open a temporary file next to ``path``; on success it replaces ``path`` atomically.

    Use as ``with atomic_write(p) as fh: fh.write(...)``; ``mode`` is ``"w"`` or ``"wb"``
    (text mode defaults to UTF-8). On an exception the temporary file is removed and
    ``path`` is left as it was. The file gets the permissions of a plain ``open()``
    (0666 less the umask).
    """
    path = Path(path)
    if "b" not in mode:
        kwargs.setdefault("encoding", "utf-8")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text_atomic(path, text: str) -> Path:
    """``text`` into ``path`` (its folder created if missing) by :func:`atomic_write`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as fh:
        fh.write(text)
    return path
