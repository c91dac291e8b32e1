"""What a sweep's runs were computed from, so that ``--resume`` never mixes old and new runs.

A run's result is determined by its job (for the scenario runner: the ``RunSpec`` with this
run's gains, poses, duration and step, and the perturbed plant values), the contents of
every file the job names (the FMU, parameter files) or the backend says it depends on (a
user's controller module; not the modules that one imports), the shipped parameter sets
it names and the rvm1 version. :func:`run_digests` reduces that to one SHA-256 per run; the sweep
keeps them in ``DIR/.rvm1-sweep.json`` (:func:`write_record`) before its first run, and
``--resume`` refuses a table whose runs were computed from other inputs than the sweep
gives now (:func:`changed_runs`, :func:`describe_changes`), naming the files that changed.

Comments or the metric list of a sweep file do not change any run: resuming after such an
edit is allowed (the table's columns are checked separately).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from rvm1.number_text import exact
from rvm1 import __version__
from rvm1.atomic import write_text_atomic
from rvm1.parameters import SHIPPED_SETS

__all__ = ["RECORD", "FileDigests", "canonical", "run_digests", "write_record", "read_record",
           "changed_runs", "describe_changes"]

#: The record of a sweep's inputs, next to its table.
RECORD = ".rvm1-sweep.json"
_FORMAT = 1


class FileDigests:
    """SHA-256 of files by path, each read once (keyed by size and modification time).

    An FMU (a zip archive) is digested by its members' names, sizes and CRC-32s rather than
    its bytes: rebuilding the same FMU changes only the archive's time stamps.
    """

    def __init__(self):
        self._cache = {}

    def __call__(self, path) -> str:
        path = Path(path)
        stat = path.stat()
        key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
        if key not in self._cache:
            digest = hashlib.sha256()
            if zipfile.is_zipfile(path):
                with zipfile.ZipFile(path) as archive:
                    for info in sorted(archive.infolist(), key=lambda i: i.filename):
                        digest.update(f"{info.filename}\0{info.file_size}\0{info.CRC}\n".encode())
            else:
                digest.update(path.read_bytes())
            self._cache[key] = digest.hexdigest()
        return self._cache[key]


def _shipped_set(name: str) -> bytes:
    from rvm1.parameters import _shipped_path
    return _shipped_path(name).read_bytes()


def canonical(obj, files: FileDigests, named: dict):
    """``obj`` as plain JSON data that is equal exactly when the inputs are.

    Floats by ``repr`` (exact), numpy arrays element by element, dataclasses by their
    fields, dicts by sorted key. A string naming an existing file adds the file's digest
    (recorded in ``named``: path -> digest), a shipped parameter set name its contents.
    Anything else by ``repr``.
    """
    if obj is None or isinstance(obj, (bool, int)):
        return obj
    if isinstance(obj, (float, np.floating)):
        return ["float", exact(obj)]
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return ["array", str(obj.dtype), list(obj.shape),
                [canonical(x, files, named) for x in obj.ravel().tolist()]]
    if isinstance(obj, (str, os.PathLike)):
        text = os.fspath(obj)
        if isinstance(obj, str) and text in SHIPPED_SETS:
            return ["shipped set", text, hashlib.sha256(_shipped_set(text)).hexdigest()]
        if text and os.path.isfile(text):
            named[text] = files(text)
            return ["file", text, named[text]]
        return text
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return [type(obj).__qualname__,
                {f.name: canonical(getattr(obj, f.name), files, named)
                 for f in dataclasses.fields(obj)}]
    if isinstance(obj, dict):
        return ["dict", sorted([str(k), canonical(v, files, named)] for k, v in obj.items())]
    if isinstance(obj, (list, tuple)):
        return [canonical(x, files, named) for x in obj]
    return ["repr", repr(obj)]


def run_digests(prepared: list, depends_on=None) -> tuple:
    """Digest of each prepared run and the files they name.

    ``depends_on(job)``, the backend's if it has one, gives further files a job's result
    depends on without naming them (a user's controller module).

    Returns
    -------
    runs : dict
        ``{run index (str): SHA-256 hex}`` of everything that determines the run's result:
        its job, FMU, inputs, the files and shipped sets they name, the rvm1 version.
    files : dict
        ``{path: digest}`` of the files named.
    """
    files, named, runs = FileDigests(), {}, {}
    for p in prepared:
        depends = [str(path) for path in depends_on(p.job)] if depends_on else []
        data = canonical({"rvm1": __version__, "job": p.job, "fmu": p.fmu, "inputs": p.inputs,
                          "error": p.error, "depends": depends}, files, named)
        runs[str(p.point.index)] = hashlib.sha256(
            json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    return runs, named


def write_record(out: Path, runs: dict, files: dict) -> Path:
    """Keep the digests of a sweep's runs in ``out`` (:data:`RECORD`), atomically."""
    return write_text_atomic(Path(out) / RECORD, json.dumps(
        {"format": _FORMAT, "rvm1": __version__, "files": files, "runs": runs}, indent=1) + "\n")


def read_record(out: Path):
    """The record :func:`write_record` left in ``out``, or None (missing or unreadable)."""
    try:
        record = json.loads((Path(out) / RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (not isinstance(record, dict) or record.get("format") != _FORMAT
            or not isinstance(record.get("runs"), dict) or not isinstance(record.get("files"), dict)):
        return None
    return record


def changed_runs(record: dict, runs: dict, indices) -> list:
    """The run indices (of ``indices``) whose recorded digest differs from ``runs``."""
    return [i for i in indices if record["runs"].get(str(i)) != runs.get(str(i))]


def describe_changes(record: dict, files: dict, labels: dict) -> str:
    """What changed between the record and now, for a message: files, else settings.

    ``files``: ``{path: digest}`` now; ``labels``: ``{path: what it is}`` for the files a
    message should name by role (``"scenario file"``).
    """
    old = record["files"]

    def name(path):
        return f"{labels[path]} {path}" if path in labels else path

    parts = []
    for text, paths in (("changed", [p for p in old if p in files and old[p] != files[p]]),
                        ("no longer used", [p for p in old if p not in files]),
                        ("now also used", [p for p in files if p not in old])):
        if paths:
            parts.append(f"{text}: " + ", ".join(name(p) for p in sorted(paths)))
    if record.get("rvm1") != __version__:
        parts.append(f"computed by rvm1 {record.get('rvm1')}, this is {__version__}")
    return "; ".join(parts) or "the sweep's settings changed"
