"""Reading a joint recording for identification: rvm1's own files and the plain CSV form.

Accepted files (the columns are found by name, in any order; other columns are ignored):

* rvm1's own results (``rvm1 run``): ``<run>.csv`` with headers such as ``time [s]``,
  ``q[1] [rad]``, ``qd[1] [rad/s]``, ``tau[1] [N.m]``, and the full-rate ``<run>.npz``
  (keys ``time``, ``q[1]``...). Both are read by :mod:`rvm1.scenarios.reports.results`'s readers,
  the same code that reads them everywhere else. Their ``q_ref[i]``, ``qd_ref[i]``,
  ``qdd_ref[i]`` (the tracked reference) are kept: they mark a closed-loop recording and
  give its instruments (:mod:`rvm1.identification`).
* The plain form: ``t, q1..q5, tau1..tau5`` and optionally ``qd1..qd5``.

Units: SI (s, rad, rad/s, N·m). A unit in the header (``q1 [deg]``, ``qd[2] [deg/s]``) is
read and degrees are converted; any other unit is refused, naming the column. The file
must be UTF-8 (a byte-order mark is allowed); a binary or UTF-16 file, a file over
:data:`MAX_CSV_BYTES` (CSV) or :data:`MAX_NPZ_BYTES` (``.npz``), or more than
:data:`MAX_SAMPLES` samples is refused before it is parsed, with the remedy.
"""

from __future__ import annotations

import csv
import difflib
import io
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np

from .identification_data import SAMPLING_TOL, DataError, JointData, check
from .identification_data import resample as resample_data
from .parameters import N_JOINTS

__all__ = ["read_data", "run_step", "MAX_CSV_BYTES", "MAX_NPZ_BYTES", "MAX_SAMPLES"]

N = N_JOINTS
#: Largest CSV read (its text parse needs several times its size in memory) [bytes].
MAX_CSV_BYTES = 150_000_000
#: Largest ``.npz`` read, as its arrays unpack (read whole) [bytes].
MAX_NPZ_BYTES = 1_000_000_000
#: Most samples accepted (one hour at 1 kHz is 3.6e6).
MAX_SAMPLES = 4_000_000

_UNIT = re.compile(r"^(.*?)\s*\[([^\]]*)\]$")
#: Column name -> (signal, joint index or None); both spellings.
_NAME = re.compile(r"^(t|time|q|qd|tau|q_ref|qd_ref|qdd_ref)(?:\[(\d)\]|(\d))?$")
_SCALE = {"angle": {"rad": 1.0, "deg": np.pi / 180},
          "velocity": {"rad/s": 1.0, "deg/s": np.pi / 180},
          "acceleration": {"rad/s^2": 1.0, "rad/s2": 1.0, "rad/s²": 1.0, "deg/s^2": np.pi / 180,
                           "deg/s2": np.pi / 180, "deg/s²": np.pi / 180},
          "torque": {"n*m": 1.0, "nm": 1.0, "n·m": 1.0, "n m": 1.0, "n.m": 1.0},
          "time": {"s": 1.0}}
_KIND = {"t": "time", "time": "time", "q": "angle", "q_ref": "angle", "qd": "velocity",
         "qd_ref": "velocity", "qdd_ref": "acceleration", "tau": "torque"}
_SIGNAL = {"time": "t"}


def _classify(columns, units, path):
    """Map column names to signals: {("q", 0): (column, scale)...}; DataError on a bad unit."""
    found = {}
    for col in columns:
        m = _NAME.match(col)
        if not m:
            continue
        sig, idx = _SIGNAL.get(m.group(1), m.group(1)), m.group(2) or m.group(3)
        if (sig == "t") != (idx is None):
            continue
        j = None if idx is None else int(idx) - 1
        if j is not None and not 0 <= j < N:
            continue
        unit = units.get(col, "")
        kind = _KIND[sig]
        if unit:
            scale = _SCALE[kind].get(unit.strip().lower())
            if scale is None:
                raise DataError(f"{path}: column {col!r} has unit {unit!r}; expected one of "
                                f"{', '.join(_SCALE[kind])} ({kind})")
        else:
            scale = 1.0
        key = (sig, j)
        if key in found:
            raise DataError(f"{path}: columns {found[key][0]!r} and {col!r} both hold "
                            f"{sig}{'' if j is None else j + 1}")
        found[key] = (col, scale, unit)
    return found


def _missing(found, columns, path):
    need = [("t", None)] + [(s, j) for s in ("q", "tau") for j in range(N)]
    missing = [k for k in need if k not in found]
    if not missing:
        has_qd = [("qd", j) in found for j in range(N)]
        if any(has_qd) and not all(has_qd):
            raise DataError(f"{path}: velocity columns must be all of qd1..qd5 or none; "
                            "missing " + ", ".join(f"qd{j + 1}" for j in range(N) if not has_qd[j]))
        return
    hints = []
    unknown = [c for c in columns if not _NAME.match(c)]
    for s, j in missing:
        name = s if j is None else f"{s}{j + 1}"
        close = difflib.get_close_matches(name, unknown, n=1)
        hints.append(f"{name} (found {close[0]!r}?)" if close else name)
    raise DataError(f"{path}: missing column(s) {', '.join(hints)}; expected t, q1..q5, "
                    "tau1..tau5 and optionally qd1..qd5 (SI units), or rvm1's own "
                    f"`time [s]`, `q[1] [rad]`, `tau[1] [N.m]`; header is {columns}")


def _unpacked_size(path: Path) -> int:
    """Bytes of an .npz's arrays once read (the sum its zip directory declares); 0 if it has none."""
    import zipfile
    try:
        with zipfile.ZipFile(path) as z:
            return sum(info.file_size for info in z.infolist())
    except (OSError, zipfile.BadZipFile):
        return 0                     # not a zip: np.load's own error names it


def _sniff(path: Path) -> str:
    """'npz', 'csv', or a DataError for a file that is neither (checked on its first bytes)."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(4096)
    if head.startswith(b"PK\x03\x04") or path.suffix.lower() == ".npz":
        size = max(size, _unpacked_size(path))     # rvm1 compresses its .npz
        if size > MAX_NPZ_BYTES:
            raise DataError(f"{path}: {size / 1e6:.0f} MB, more than identify reads "
                            f"({MAX_NPZ_BYTES / 1e6:.0f} MB); keep fewer signals or a shorter record")
        return "npz"
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise DataError(f"{path}: UTF-16 text; save the CSV as UTF-8")
    if b"\x00" in head:
        raise DataError(f"{path}: a binary file, not a CSV (nor an .npz); expected a text "
                        "header row such as t, q1..q5, tau1..tau5")
    if size > MAX_CSV_BYTES:
        raise DataError(f"{path}: {size / 1e6:.0f} MB of CSV, more than identify parses "
                        f"({MAX_CSV_BYTES / 1e6:.0f} MB); pass the run's .npz (rvm1 run writes "
                        "one beside the CSV) or decimate the recording")
    return "csv"


def _read_csv_columns(path: Path):
    from .scenarios.reports.results import read_csv as read_table
    try:
        with path.open(encoding="utf-8-sig", newline="") as fh:
            header = next(csv.reader(io.StringIO(fh.readline())), [])
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (byte {exc.start} of the header); save the "
                        "CSV as UTF-8") from None
    header = [h.strip() for h in header]
    if not any(header):
        raise DataError(f"{path}: empty file (expected a header row t, q1..q5, tau1..tau5)")
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise DataError(f"{path}: column(s) {', '.join(map(repr, dup))} appear more than once")
    names, units = [], {}
    for h in header:
        m = _UNIT.match(h)
        name = m.group(1).strip() if m else h
        names.append(name)
        if m:
            units[name] = m.group(2)
    found = _classify(names, units, path)
    _missing(found, names, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # an empty body is reported below
        try:
            table = read_table(path)
        except UnicodeDecodeError as exc:
            raise DataError(f"{path}: not UTF-8 text (byte {exc.start}); save the CSV as "
                            "UTF-8") from None
        except ValueError as exc:
            m = re.search(r"string '(.*)' to float64 at row (\d+), column (\d+)", str(exc))
            if m:
                col = names[int(m.group(3)) - 1] if int(m.group(3)) <= len(names) else "?"
                raise DataError(f"{path}: row {int(m.group(2)) + 2}, column {col}: expected a "
                                f"number, got {m.group(1)!r}") from None
            m = re.search(r"columns changed from (\d+) to (\d+) at row (\d+)", str(exc))
            if m:
                raise DataError(f"{path}: row {int(m.group(3)) + 1} has {m.group(2)} cells, "
                                f"the header {len(names)}") from None
            raise DataError(f"{path}: not a numeric CSV: {exc}") from None
        except IndexError:                       # header but no data row
            raise DataError(f"{path}: header only, no data rows") from None
    if len(table) != len(names) or any(v.shape[0] == 0 for v in table.values()):
        raise DataError(f"{path}: header only, no data rows" if not any(
            v.shape[0] for v in table.values()) else
            f"{path}: the data rows have {len(table)} cells, the header {len(names)}")
    # the report reader keys by the header's names; ours have the BOM and units stripped
    return dict(zip(names, table.values())), found


def _read_npz_columns(path: Path):
    from .scenarios.reports.results import read_npz
    try:
        arrays, units = read_npz(path, with_units=True)
    except (OSError, ValueError, zipfile.BadZipFile, KeyError) as exc:
        raise DataError(f"{path}: not a readable .npz ({exc})") from None
    found = _classify(list(arrays), units, path)
    _missing(found, list(arrays), path)
    for col, *_ in found.values():
        a = arrays[col]
        if a.ndim != 1 or not np.issubdtype(a.dtype, np.number):
            raise DataError(f"{path}: {col!r} is not a 1-D numeric array (shape {a.shape}, "
                            f"{a.dtype})")
    return arrays, found


def read_data(path, resample: bool = False) -> JointData:
    """Read a joint recording (module doc) and :func:`~rvm1.identification_data.check` it.

    Parameters
    ----------
    path : str or Path
    resample : bool
        Interpolate jittered time stamps onto a uniform grid
        (:func:`rvm1.identification_data.resample`) instead of refusing them.

    Returns
    -------
    JointData
        ``columns`` says which columns were used for what (shown by ``rvm1 identify``).

    Raises
    ------
    DataError
        Naming the file and what is wrong with it, before anything is fitted.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such data file")
    kind = _sniff(path)
    arrays, found = (_read_npz_columns if kind == "npz" else _read_csv_columns)(path)
    n = len(arrays[found[("t", None)][0]])
    if n > MAX_SAMPLES:
        raise DataError(f"{path}: {n} samples, more than identify takes ({MAX_SAMPLES}); "
                        "decimate the recording or cut it into shorter pieces")
    lengths = {len(arrays[c]) for c, *_ in found.values()}
    if len(lengths) > 1:
        raise DataError(f"{path}: the columns have different lengths {sorted(lengths)}")

    def block(sig):
        if not all((sig, j) in found for j in range(N)):
            return None
        return np.column_stack([np.asarray(arrays[found[(sig, j)][0]], float) * found[(sig, j)][1]
                                for j in range(N)])

    refs = [block(s) for s in ("q_ref", "qd_ref", "qdd_ref")]
    used = [f"{found[('t', None)][0]} -> t"]
    for sig in ("q", "qd", "tau", "q_ref", "qd_ref", "qdd_ref"):
        if all((sig, j) in found for j in range(N)):
            cols = [found[(sig, j)] for j in range(N)]
            conv = " (converted from deg)" if cols[0][2].strip().lower().startswith("deg") else ""
            used.append(f"{cols[0][0]}..{cols[-1][0]} -> {sig}1..{sig}5{conv}")
    t0 = np.asarray(arrays[found[("t", None)][0]], float)
    data = JointData(t=t0, q=block("q"), tau=block("tau"), qd=block("qd"), source=str(path),
                     reference=tuple(refs) if all(r is not None for r in refs) else None,
                     columns="; ".join(used))
    data = _drop_short_last_row(data)
    if resample:
        return resample_data(data)
    check(data)
    return data


def _drop_short_last_row(data: JointData) -> JointData:
    """Without a last sample that ends a shorter interval than the others.

    rvm1's CSVs keep every N-th sample *and* the last one (``decimated_rows``), so the
    last interval of a decimated run is usually shorter; that is the file's layout, not
    non-uniform sampling.
    """
    dt = np.diff(data.t)
    if len(dt) < 3:
        return data
    med = float(np.median(dt[:-1]))
    if not 0 < dt[-1] < med * (1 - SAMPLING_TOL):
        return data
    cut = slice(0, len(data.t) - 1)
    ref = None if data.reference is None else tuple(x[cut] for x in data.reference)
    return JointData(data.t[cut], data.q[cut], data.tau[cut],
                     None if data.qd is None else data.qd[cut], data.source, ref,
                     data.columns + "; last row dropped (shorter interval)")


def run_step(path):
    """The simulation step of an ``rvm1 run`` recording, which is how long its torques
    were held (the controller's command is held over each step), or None.

    The file is one of ``rvm1 run``'s when the ``summary.json`` beside it names it as a
    run's ``csv`` or ``npz``; that run's full-rate ``.npz`` holds one sample per step, so
    the step is the interval of its ``time``. Nothing is guessed: a file the
    summary does not name, a missing or unreadable summary or ``.npz`` gives None.

    Returns
    -------
    (float, str) or None
        The step [s] and where it was read, for the user.
    """
    from .scenarios.reports.replay import ReplayError, read_summary
    path = Path(path)
    try:
        rows = read_summary(path.parent)["runs"]
    except ReplayError:
        return None
    row = next((r for r in rows if path.name in (r.get("csv"), r.get("npz"))), None)
    if row is None or not isinstance(row.get("npz"), str):
        return None
    npz = path.parent / row["npz"]
    from .scenarios.reports.results import read_npz
    try:
        t = np.asarray(read_npz(npz, names=("time",))["time"], float)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    if t.ndim != 1 or len(t) < 2 or not np.all(np.isfinite(t)):
        return None
    step = float((t[-1] - t[0]) / (len(t) - 1))     # uniform: the mean interval, to rounding
    if not step > 0:
        return None
    return step, (f"the step of run {row['name']!r}, the sample interval of {npz} "
                  f"(named in {path.parent / 'summary.json'})")
