"""The Python loop's table of samples: the controller's inputs, then the plant outputs.

:class:`InputTable` lays out one row per sample so that the plant FMU's getReal writes
each row in place and the controller's input vector is a view of it (no per-step copy
for the usual input order); the reference columns are filled before the loop.
"""

from __future__ import annotations

import numpy as np

from rvm1.controllers.signals import PLANT_OUTPUTS

__all__ = ["InputTable"]

#: The controller inputs the reference gives: group -> Reference attribute.
_REFERENCE = {"q_ref": "q", "qd_ref": "qd", "qdd_ref": "qdd"}


class InputTable:
    """One row a sample: the controller's inputs (its own order), then the plant outputs.

    The plant's getReal writes each row in place from column ``read_start`` on: the
    controller's trailing plant-output inputs (``q``, ``qd``, ``G`` ...) first, then the
    other plant outputs, so that for the usual input order (references first) the
    controller's input vector ``rows[k, :n_in]`` is complete without a copy. Plant outputs
    the controller reads before a reference input are copied into place after each read
    (``copies``, done by the plant's bound read: in C on the native path).

    Attributes
    ----------
    rows : ndarray, shape (n + 1, width)
        Reference columns filled for every sample, the rest NaN until read.
    inputs : ndarray, shape (n + 1, n_in)
        Read-only view of the controller's input columns.
    read_names : list of str
        Plant outputs in the order read into ``rows[k, read_start:]``.
    y_cols : ndarray, shape (21,)
        Column of each :data:`PLANT_OUTPUTS` entry.
    copies : list of (int, int)
        ``rows[k, dst] = rows[k, src]`` after each read (column numbers).
    """

    def __init__(self, names, ref, n: int):
        names = list(names)
        measured = [name in PLANT_OUTPUTS.names for name in names]
        start = len(names)
        while start > 0 and measured[start - 1]:
            start -= 1
        tail = names[start:]
        self.read_start = start
        self.read_names = tail + [name for name in PLANT_OUTPUTS.names if name not in tail]
        column = {name: start + i for i, name in enumerate(self.read_names)}
        self.y_cols = np.array([column[name] for name in PLANT_OUTPUTS.names], dtype=np.intp)
        self.rows = np.full((n + 1, start + len(self.read_names)), np.nan)
        self.inputs = self.rows[:, :len(names)]
        # a controller that wrote into its input vector would rewrite the recorded outputs
        self.inputs.flags.writeable = False
        pairs = []
        for i, name in enumerate(names[:start]):
            if measured[i]:
                pairs.append((i, column[name]))
            else:
                group, _, index = name[:-1].partition("[")
                self.rows[:, i] = getattr(ref, _REFERENCE[group])[:n + 1, int(index) - 1]
        self.copies = pairs

    def plant_outputs(self, end: int) -> np.ndarray:
        """The plant outputs of samples ``[0, end)`` in :data:`PLANT_OUTPUTS` order, shape (end, 21)."""
        return self.rows[:end, self.y_cols]

