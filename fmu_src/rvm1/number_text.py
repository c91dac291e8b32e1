"""Numbers as text, the two ways rvm1 writes them: exactly (TOML parameter files, XML of
FMUs and SSPs, generated C) and for people (summaries, pages, sweep reports)."""

from __future__ import annotations

import math

__all__ = ["exact", "shown"]


def exact(x: float) -> str:
    """The shortest text that reads back as the same double (``repr``)."""
    return repr(float(x))


def shown(x, scale: float = 1.0, digits: int = 4, missing: str = "-") -> str:
    """``x * scale`` to ``digits`` significant digits; ``missing`` for None, NaN or inf."""
    if x is None or not math.isfinite(x):
        return missing
    return f"{x * scale:.{digits}g}"
