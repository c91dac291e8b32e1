""""Did you mean" hints for misspelt keys and names in the files users write (difflib)."""

from __future__ import annotations

import difflib

__all__ = ["did_you_mean"]


def did_you_mean(word: str, choices) -> str:
    """`` (did you mean 'mass'?)`` for the closest of ``choices`` to ``word``, or ``""``."""
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
