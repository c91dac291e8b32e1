"""Files that survive a crash: atomic replacement, checked results folders, append-only journals.

* :func:`atomic_write` - write a file as a whole or not at all (temp file in the same
  folder, flushed and fsync'ed, then ``os.replace``), so a reader or a crash never sees
  half a file;
* :func:`prepare_results_dir` - check a results folder before any simulation: writable,
  and not holding earlier results (refused, or replaced with ``overwrite``), so new results
  are never mixed with stale ones;
* :func:`append_durably` / :func:`drop_torn_tail` - journals appended one record at a
  time (flush + fsync), and the torn last line a kill can leave cut off before appending
  or reading again.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from rvm1.atomic import atomic_write

__all__ = ["MARKER", "atomic_write", "prepare_results_dir", "append_durably", "drop_torn_tail"]

#: File that marks a folder as an rvm1 results folder (so ``overwrite`` may clear it).
MARKER = ".rvm1-results"


def prepare_results_dir(out, overwrite: bool = False, what: str = "--out") -> Path:
    """Make ``out`` ready for new results, before anything is simulated.

    Parameters
    ----------
    out : str or Path
        Results folder (created if missing).
    overwrite : bool
        Clear a folder of earlier rvm1 results instead of refusing it.
    what : str
        How the user named the folder, for messages.

    Raises
    ------
    ValueError
        If ``out`` is a file, cannot be created or written, holds earlier results and
        ``overwrite`` is false, or holds files that are not rvm1 results.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{what} {out}: is a file, expected a folder")
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise ValueError(f"{what} {out}: the folder is not empty and holds no rvm1 results; "
                             "choose an empty or new folder")
        if not overwrite:
            raise ValueError(f"{what} {out}: holds earlier results; pass --overwrite to replace "
                             "them, or choose another folder")
        shutil.rmtree(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / MARKER) as fh:
            fh.write("rvm1 results folder: --overwrite may replace its contents\n")
    except OSError as exc:
        raise ValueError(f"{what} {out}: cannot write there ({exc.strerror or exc})") from None
    return out


def drop_torn_tail(path) -> int:
    """Cut a file after its last newline (a record torn by a kill); returns bytes dropped."""
    path = Path(path)
    if not path.is_file():
        return 0
    with open(path, "rb+") as fh:
        data = fh.read()
        if not data or data.endswith(b"\n"):
            return 0
        keep = data.rfind(b"\n") + 1
        fh.truncate(keep)
        fh.flush()
        os.fsync(fh.fileno())
    return len(data) - keep


def append_durably(fh, text: str) -> None:
    """Append ``text`` to the open journal ``fh`` and push it to the disk."""
    fh.write(text)
    fh.flush()
    os.fsync(fh.fileno())
