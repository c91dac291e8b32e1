"""A float64 signal stored losslessly in the form deflate compresses best: the byte planes
of the differences of its samples' bit patterns (the ``.npz`` of a run,
:func:`~rvm1.scenarios.reports.results.write_npz`)."""

from __future__ import annotations

import numpy as np

__all__ = ["PLANES_FORMAT", "planes", "from_planes"]

#: ``__format__`` of an ``.npz`` whose signals are stored as :func:`planes` (files without
#: it hold plain float64 arrays, as rvm1 wrote them before).
PLANES_FORMAT = "rvm1 float64 planes/1"


def planes(values: np.ndarray) -> np.ndarray:
    """A float64 signal as the 8 byte planes of the differences of successive samples'
    bit patterns (uint64, wrapping), least significant byte first, shape (8, K), uint8.

    Lossless (:func:`from_planes` undoes it bit for bit) and what deflate compresses
    best: a smooth signal's neighbours share sign, exponent and leading mantissa bits,
    so the high planes are nearly all zero (or 0xff), where the raw float64 bytes
    interleave them with the noisy low bytes.
    """
    bits = np.ascontiguousarray(values, dtype="<f8").view("<u8")
    diff = np.empty_like(bits)
    if bits.size:
        diff[0] = bits[0]
        np.subtract(bits[1:], bits[:-1], out=diff[1:])
    return np.ascontiguousarray(diff.view(np.uint8).reshape(-1, 8).T)


def from_planes(stored: np.ndarray) -> np.ndarray:
    """The float64 signal of :func:`planes`' byte planes ``stored``, shape (K,)."""
    diff = np.ascontiguousarray(stored.T).view("<u8").reshape(-1)
    return np.cumsum(diff, dtype="<u8").view("<f8").astype(np.float64, copy=False)
