"""Files that survive a crash: atomic replacement, checked results folders, append-only journals.

* :func:`atomic_write` - write a file as a whole or not at all (temp file in the same
  folder, flushed and fsync'ed, then ``os.replace``), so a reader or a crash never sees
  half a file;
* :func:`prepare_results_dir` - check a results folder before any simulation: writable,
  not in use by another process, and not holding earlier results (refused, or replaced
  with ``overwrite``), so new results are never mixed with stale ones;
* :func:`lock_folder` - make this process the one writer of a folder (``rvm1 run`` and
  ``rvm1 sweep`` hold it until they end, :func:`releasing`; a second process is refused,
  naming the first); :func:`remove_leftovers` then drops the temporary files a killed
  writer left;
* :func:`append_durably` / :func:`drop_torn_tail` - journals appended one record at a
  time (flush + fsync), and the torn last line a kill can leave cut off before appending
  or reading again.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
from pathlib import Path

from rvm1.atomic import atomic_write

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: folders are not locked
    fcntl = None

__all__ = ["MARKER", "LOCK", "atomic_write", "prepare_results_dir", "lock_folder",
           "unlock_folder", "releasing", "remove_leftovers", "append_durably",
           "drop_torn_tail"]

#: File that marks a folder as an rvm1 results folder (so ``overwrite`` may clear it).
MARKER = ".rvm1-results"
#: Lock file of a folder being written (:func:`lock_folder`); holds the writer's pid.
LOCK = ".rvm1-lock"
#: Folders this process holds locked: resolved path -> open lock file descriptor.
_HELD: dict = {}


def _is_leftover(name: str) -> bool:
    """A temporary file of :func:`atomic_write` (``.NAME.XXXX.tmp``) or a ``.part`` file."""
    return (name.startswith(".") and name.endswith(".tmp")) or name.endswith(".part")


def lock_folder(out, what: str = "--out") -> bool:
    """Make this process the only writer of the folder ``out`` until it ends.

    An advisory lock (``flock``) on ``out/.rvm1-lock``, which records the holder's pid:
    the kernel drops it when the process ends, however it ends (a kill included), so a
    stale lock file never blocks anyone. A forked child shares the lock (it writes the
    same folder); a child started with exec does not. Locking a folder this process
    already holds does nothing. Without ``fcntl`` (Windows) nothing is locked.

    Returns
    -------
    bool
        Whether this call took the lock (False: held already, or no ``fcntl``).

    Raises
    ------
    ValueError
        If another process holds the folder, naming its pid, or the lock file cannot be
        made.
    """
    out = Path(out)
    key = str(out.resolve())
    if fcntl is None or key in _HELD:
        return False
    path = out / LOCK
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        raise ValueError(f"{what} {out}: cannot write there ({exc.strerror or exc})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
        os.close(fd)
        raise ValueError(f"{what} {out}: in use by another rvm1 process (pid {holder}) writing "
                         "results there; wait for it to end or choose another folder") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _HELD[key] = fd
    return True


def unlock_folder(out) -> None:
    """Give up the lock :func:`lock_folder` took on ``out`` (nothing if not held)."""
    fd = _HELD.pop(str(Path(out).resolve()), None)
    if fd is not None:
        os.close(fd)


def releasing(fn):
    """``fn`` that gives up, when it returns or raises, the folders it locked.

    A verb's function (``rvm1 run``) locks its results folder through
    :func:`prepare_results_dir`; the process would otherwise hold it until it ends,
    which a script or a test calling several verbs in one process does not want.
    """
    @functools.wraps(fn)
    def call(*args, **kwargs):
        before = set(_HELD)
        try:
            return fn(*args, **kwargs)
        finally:
            for key in set(_HELD) - before:
                unlock_folder(key)
    return call


def remove_leftovers(out) -> list:
    """Delete the temporary files a killed writer left in ``out`` and its sub-folders.

    Only while holding the folder (:func:`lock_folder`), and only in a folder rvm1
    writes (one with its marker or a sweep's record): another writer's temporary files are
    files it is about to rename into place, and another program's are its own. Returns
    the paths removed, relative to ``out``.
    """
    out = Path(out)
    removed = []
    for entry in out.rglob("*"):
        if _is_leftover(entry.name) and entry.is_file() and not entry.is_symlink():
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
                removed.append(str(entry.relative_to(out)))
    return removed


def _results_in(out: Path) -> list:
    """The entries of ``out`` other than its marker, its lock and (in an rvm1 results
    folder: elsewhere they may be anyone's) leftover temporary files."""
    ours = (out / MARKER).is_file()
    return [p for p in out.iterdir() if p.name not in (MARKER, LOCK)
            and not (ours and p.is_file() and _is_leftover(p.name))]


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

    Afterwards this process holds the folder (:func:`lock_folder`) until it ends.

    Raises
    ------
    ValueError
        If ``out`` is a file, cannot be created or written, is in use by another process,
        holds earlier results and ``overwrite`` is false, or holds files that are not
        rvm1 results.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{what} {out}: is a file, expected a folder")
    if out.is_dir() and _results_in(out) and not (out / MARKER).is_file():
        _check_contents(out, overwrite, what)     # refused before a lock file is made in it
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{what} {out}: cannot write there ({exc.strerror or exc})") from None
    lock_folder(out, what)
    try:
        _check_contents(out, overwrite, what)
        for entry in _results_in(out):
            # the folder itself stays: its lock file is the one other processes lock
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
        remove_leftovers(out)
        with atomic_write(out / MARKER) as fh:
            fh.write("rvm1 results folder: --overwrite may replace its contents\n")
    except OSError as exc:
        unlock_folder(out)
        raise ValueError(f"{what} {out}: cannot write there ({exc.strerror or exc})") from None
    except ValueError:
        unlock_folder(out)
        raise
    return out


def _check_contents(out: Path, overwrite: bool, what: str) -> None:
    """Refuse a folder holding files that are not rvm1 results, or results without ``overwrite``."""
    if not out.is_dir() or not _results_in(out):
        return
    if not (out / MARKER).is_file():
        raise ValueError(f"{what} {out}: the folder is not empty and holds no rvm1 results; "
                         "choose an empty or new folder")
    if not overwrite:
        raise ValueError(f"{what} {out}: holds earlier results; pass --overwrite to replace "
                         "them, or choose another folder")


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
