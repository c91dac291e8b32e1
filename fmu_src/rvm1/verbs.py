"""What every ``rvm1`` verb shares: the verb table, exit codes, the usage error, argument checks.

The feature modules that add verbs import this module, never :mod:`rvm1.cli` (which
loads them by name, :data:`COMMANDS`), so no import runs in a circle.

Exit codes (as fmpy's and most Unix tools'): 0 everything ran and every run is ``ok``;
1 something ran and failed (a run, a sweep run, an FMU build); 2 a usage or input error
found before anything ran (bad option, unreadable scenario or parameter file, an
unreachable pose).
"""

from __future__ import annotations

import contextlib
import gc
from pathlib import Path

#: Verb -> (module whose ``register(subparsers)`` adds it, one-line help for ``rvm1 -h``).
COMMANDS = {
    "fk": ("rvm1.model_cli", "forward kinematics: tool pose (and link frames) at joint angles"),
    "ik": ("rvm1.model_cli", "closed-form inverse kinematics: joint angles of a tool pose"),
    "dynamics": ("rvm1.model_cli",
                 "mass matrix M, Coriolis C, gravity G and torque tau at a state"),
    "build": ("rvm1.fmu_build", "build the plant FMUs (pythonfmu and native C, FMI 2.0/3.0)"),
    "run": ("rvm1.scenarios.cli", "co-simulate a scenario file (controllers + plant FMU)"),
    "sweep": ("rvm1.scenarios.sweeps.cli", "Monte Carlo / gain-grid parameter study (Dask)"),
    "export-model": ("rvm1.robot_description", "write the arm as URDF or MJCF for other tools"),
    "animate": ("rvm1.scenarios.reports.animate_cli",
                "3D replay (GIF) of a results folder of rvm1 run"),
    "export": ("rvm1.scenarios.exports.cli",
               "export each run as a closed-loop FMU (FMI 2.0, 3.0) and an SSP 1.0 archive"),
    "excite": ("rvm1.identify_cli", "optimise an excitation trajectory, write its scenario"),
    "identify": ("rvm1.identify_cli", "identify a parameter set from joint data (CSV)"),
}
#: Exit codes (130: interrupted, as a shell reports a process ended by SIGINT).
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """Bad input found before anything ran; :func:`rvm1.cli.main` prints it and exits with 2."""


def check_out_file(path, option: str = "--out", example: str = "") -> None:
    """Refuse, before any work, an output file that cannot be written: ``path`` is a
    folder, or its folder cannot be made or written (read-only, under a file, /proc).
    A missing folder is made, as ``rvm1 run --out`` makes its own; a probe file is made
    and removed where the file is to go; ``example`` is a file name suggested for a folder."""
    import tempfile
    out = Path(path)
    if out.is_dir():
        hint = f"; give a file name, e.g. {out / example}" if example else "; give a file name"
        raise UsageError(f"{option} {out}: is a folder{hint}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out.parent, prefix=".rvm1-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {out}: cannot write in {out.parent} "
                         f"({exc.strerror or exc}); choose another place") from None


def finite(values, name, unit):
    """``values`` as floats, refusing NaN and infinities (they would print as invalid JSON)."""
    import numpy as np
    arr = np.array(values, dtype=float)
    bad = [str(v) for v in values if not np.isfinite(float(v))]
    if bad:
        raise UsageError(f"--{name} expects finite numbers ({unit}), got {', '.join(bad)}")
    return arr


def deg_vector(values, name, unit="degrees"):
    """Five joint values given in degrees at the command line (``--name``), in radians
    (``unit``: how the messages name what was expected, e.g. ``"deg/s"`` for velocities)."""
    import numpy as np
    if len(values) != 5:
        raise UsageError(f"--{name} expects 5 values ({unit}), got {len(values)}")
    return np.radians(finite(values, name, unit))


def load_robot(params):
    """The parameter set ``--params`` names (shipped name or TOML file); a bad one: usage error."""
    from .parameters import ParameterError, load
    try:
        return load(params)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None


def add_verb(sub, name, **kwargs):
    """A verb's parser, its one-line help and description from :data:`COMMANDS`."""
    text = COMMANDS[name][1]
    return sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".",
                          **kwargs)


#: Set by :func:`rvm1.cli.console`: this process is the ``rvm1`` executable, not a test or
#: a script.
EXECUTABLE = False


@contextlib.contextmanager
def heavy_imports():
    """Around a verb's lazy imports of python-control, scipy, matplotlib: no collections.

    Those imports make a few hundred thousand objects and no garbage, and the collector
    scanned them over and over (about 0.15 s of ``rvm1 run``). In the ``rvm1`` executable
    they are then frozen (``gc.freeze``: later collections skip them, and a forked child
    does not copy their pages to mark them); in any other process only the collector's
    pause is undone.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if EXECUTABLE:
            gc.freeze()
        if enabled:
            gc.enable()
