"""Ctrl-C at safe moments: :func:`deferred_interrupt` holds SIGINT back during a block (a
finished run's files and the summaries being written) and raises the ``KeyboardInterrupt``
when the block is done, so a run that has finished is always written whole, whatever moment
Ctrl-C comes.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["deferred_interrupt"]


@contextlib.contextmanager
def deferred_interrupt():
    """SIGINT during the block is held back and raised (``KeyboardInterrupt``) when it ends.

    If the block raises an exception of its own, that one propagates (the interrupt is then
    moot: the command ends anyway). Outside the main thread, where Python receives no
    signal, the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        if previous is signal.default_int_handler:
            raise KeyboardInterrupt
        if callable(previous):
            previous(signal.SIGINT, None)
