"""Numbers as text, the two ways rvm1 writes them: exactly (TOML parameter files, XML of
FMUs and SSPs, generated C) and for people (summaries, pages, sweep reports), and the
values an error message quotes (:func:`quoted`)."""

from __future__ import annotations

import math

__all__ = ["exact", "quoted", "shown"]


def exact(x: float) -> str:
    """The shortest text that reads back as the same double (``repr``)."""
    return repr(float(x))


def shown(x, scale: float = 1.0, digits: int = 4, missing: str = "-") -> str:
    """``x * scale`` to ``digits`` significant digits; ``missing`` for None, NaN or inf."""
    if x is None or not math.isfinite(x):
        return missing
    return f"{x * scale:.{digits}g}"


def quoted(value, digits: int | None = None) -> str:
    """``value`` as an error message quotes it: a number as :func:`exact` (or to ``digits``
    significant digits), a sequence or array of numbers as ``[a, b, c]`` (nested for more
    dimensions; a dict's values alike), anything else as ``repr``.

    ``repr`` of a numpy scalar is ``np.float64(0.998)`` and ``str`` of an array aligns its
    columns (``[0.0042    0.0858]``): neither belongs in a message about a user's value.
    """
    if isinstance(value, (str, bytes, bool)) or value is None:
        return repr(value)
    if hasattr(value, "tolist"):             # numpy scalars and arrays: Python numbers
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(quoted(v, digits) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {quoted(v, digits)}" for k, v in value.items()) + "}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if isinstance(value, int):
            return str(value)
        return exact(value) if digits is None else f"{value:.{digits}g}"
    return repr(value)
