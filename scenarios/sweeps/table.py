"""The sweep's result table: one row per run, appended as runs finish, read back to resume.

The CSV file is both the journal (rows are appended, flushed and fsync'ed as batches
finish, so a sweep stopped half way keeps its finished runs; a last line torn by a kill is
dropped when the journal is read or appended to again) and the final table (rewritten in run
order at the end). Floats are written with ``repr``, so they read back bit for bit.
If pyarrow is installed, a Parquet copy of the final table is written next to it.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from rvm1.number_text import exact
from ..durable import append_durably, drop_torn_tail

__all__ = ["TABLE_NAME", "INDEX", "TAIL_COLUMNS", "TableWriter", "read_rows", "write_table",
           "format_value", "numeric_column"]

TABLE_NAME = "results.csv"
#: First column: the run's index in the sweep (0-based, stable for a sweep file).
INDEX = "run_index"
#: Columns after the inputs and metrics.
TAIL_COLUMNS = ("status", "message", "wall_time_s", "worker")


def format_value(value) -> str:
    """Text of one cell: exact for floats, empty for a missing value."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1.0" if value else "0.0"
    if isinstance(value, (float, np.floating)):
        return exact(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


class TableWriter:
    """Appends rows to a CSV table, writing the header if the file is new."""

    def __init__(self, path: Path, columns: tuple):
        self.path = Path(path)
        self.columns = tuple(columns)
        drop_torn_tail(self.path)          # appending to a torn line would corrupt a row
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", newline="", encoding="utf-8")
        if new:
            self._append([self.columns])

    def _append(self, records) -> None:
        text = io.StringIO()
        writer = csv.writer(text)
        for record in records:
            writer.writerow(record)
        append_durably(self._fh, text.getvalue())

    def write(self, rows: list) -> None:
        self._append([[format_value(row.get(c)) for c in self.columns] for row in rows])

    def close(self) -> None:
        self._fh.close()


def read_rows(path: Path) -> tuple:
    """``(columns, rows)`` of a table; rows are ``{column: text}``.

    A last line cut short by a kill (no final newline, or fewer cells than the header)
    is dropped.
    """
    data = Path(path).read_bytes()
    if not data.endswith(b"\n"):
        data = data[:data.rfind(b"\n") + 1]
    with io.StringIO(data.decode("utf-8", "replace"), newline="") as fh:
        reader = csv.reader(fh)
        try:
            columns = tuple(next(reader))
        except StopIteration:
            return (), []
        rows = [dict(zip(columns, cells)) for cells in reader if len(cells) == len(columns)]
    return columns, rows


def write_table(path: Path, columns: tuple, rows: list) -> list:
    """Rewrite the table in run order; returns the files written (CSV, and Parquet if possible)."""
    path = Path(path)
    rows = sorted(rows, key=lambda r: int(r[INDEX]))
    partial = path.with_suffix(".csv.part")
    with open(partial, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([row.get(c, "") for c in columns])
    partial.replace(path)
    written = [path]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    data = {}
    for c in columns:
        values = [row.get(c, "") for row in rows]
        numbers = _floats(values)
        data[c] = numbers if numbers is not None else values
    parquet = path.with_suffix(".parquet")
    partial = parquet.with_suffix(".parquet.part")      # renamed whole, as the CSV
    pq.write_table(pa.table(data), partial)
    partial.replace(parquet)
    written.append(path.with_suffix(".parquet"))
    return written


def _floats(values):
    try:
        return [float(v) if v != "" else math.nan for v in values]
    except ValueError:
        return None


def numeric_column(rows: list, column: str):
    """The column as floats (NaN for empty cells), or None if it holds text."""
    values = _floats([r.get(column, "") for r in rows])
    return None if values is None else np.array(values, dtype=float)
