"""FMI status codes, identical in FMI 2.0 and 3.0: the host (:mod:`.host`) and the per-step
calls (:mod:`.fmi_rows`) read them from here, so neither imports the other's module."""

__all__ = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "STATUS_NAMES"]

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
STATUS_NAMES = {OK: "OK", WARNING: "WARNING", DISCARD: "DISCARD", ERROR: "ERROR", FATAL: "FATAL"}
