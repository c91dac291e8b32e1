"""The ``rvm1`` command line. Angles are read and printed in degrees; radians inside.

Each feature module contributes its subcommands through ``register(subparsers)``. Only
the module of the verb being run is imported (:data:`COMMANDS`): ``rvm1 --version``,
``rvm1 fk`` and ``rvm1 ik`` load numpy and the model, not python-control, scipy,
matplotlib or fmpy.

Exit codes (as fmpy's and most Unix tools'): 0 everything ran and every run is ``ok``;
1 something ran and failed (a run, a sweep run, an FMU build); 2 a usage or input error
found before anything ran (bad option, unreadable scenario or parameter file, an
unreachable pose).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import gc
import importlib
import json
import os
import sys
import threading
from pathlib import Path

from . import __version__

#: Verb -> (module whose ``register(subparsers)`` adds it, one-line help for ``rvm1 -h``).
COMMANDS = {
    "fk": ("rvm1.cli", "forward kinematics: tool pose (and link frames) at joint angles"),
    "ik": ("rvm1.cli", "closed-form inverse kinematics: joint angles of a tool pose"),
    "dynamics": ("rvm1.cli", "mass matrix M, Coriolis C, gravity G and torque tau at a state"),
    "build": ("rvm1.fmu_build", "build the plant FMUs (pythonfmu and native C, FMI 2.0/3.0)"),
    "run": ("rvm1.scenarios.cli", "co-simulate a scenario file (controllers + plant FMU)"),
    "sweep": ("rvm1.scenarios.sweeps.cli", "Monte Carlo / gain-grid parameter study (Dask)"),
    "export-model": ("rvm1.robot_description", "write the arm as URDF or MJCF for other tools"),
    "animate": ("rvm1.scenarios.reports.animate_cli", "3D replay (GIF) of a results folder of rvm1 run"),
    "export": ("rvm1.scenarios.exports.cli",
               "export each run as a closed-loop FMU (FMI 2.0, 3.0) and an SSP 1.0 archive"),
    "excite": ("rvm1.identify_cli", "optimise an excitation trajectory, write its scenario"),
    "identify": ("rvm1.identify_cli", "identify a parameter set from joint data (CSV)"),
}
#: Exit codes (130: interrupted, as a shell reports a process ended by SIGINT).
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """Bad input found before anything ran; :func:`main` prints it and exits with 2."""


def check_out_file(path, option: str = "--out", example: str = "") -> None:
    """Refuse, before any work, an output file that cannot be written: ``path`` is a
    folder, or its folder is missing, read-only or not a folder (under a file, /proc).
    A probe file is made and removed where the file is to go; ``example`` is a file name
    suggested for a folder."""
    import tempfile
    out = Path(path)
    if out.is_dir():
        hint = f"; give a file name, e.g. {out / example}" if example else "; give a file name"
        raise UsageError(f"{option} {out}: is a folder{hint}")
    try:
        with tempfile.NamedTemporaryFile(dir=out.parent, prefix=".rvm1-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {out}: cannot write in {out.parent} "
                         f"({exc.strerror or exc}); choose another place") from None


def _finite(values, name, unit):
    """``values`` as floats, refusing NaN and infinities (they would print as invalid JSON)."""
    import numpy as np
    arr = np.array(values, dtype=float)
    bad = [str(v) for v in values if not np.isfinite(float(v))]
    if bad:
        raise UsageError(f"--{name} expects finite numbers ({unit}), got {', '.join(bad)}")
    return arr


def _deg_vector(values, name):
    import numpy as np
    if len(values) != 5:
        raise UsageError(f"--{name} expects 5 values (degrees), got {len(values)}")
    return np.radians(_finite(values, name, "degrees"))


def _load_robot(params):
    from .parameters import ParameterError, load
    try:
        return load(params)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None


def _print(obj, as_json):
    if as_json:
        print(json.dumps(obj, indent=2))
        return
    for key, value in obj.items():
        if isinstance(value, list) and value and isinstance(value[0], list):
            print(f"{key}:")
            for row in value:
                print("  " + "  ".join(f"{x:12.6g}" for x in row))
        elif isinstance(value, list):
            print(f"{key}: " + "  ".join(f"{x:.6g}" for x in value))
        else:
            print(f"{key}: {value}")


def _cmd_fk(args):
    import numpy as np
    from .kinematics import frames, rpy_from_rotation
    robot = _load_robot(args.params)
    q = _deg_vector(args.q, "q")
    fr = frames(robot, q)
    out = {"params": robot.name, "q_deg": list(np.degrees(q)),
           "tool_position_m": list(fr.tool[:3, 3]),
           "tool_rpy_deg": list(np.degrees(rpy_from_rotation(fr.tool[:3, :3]))),
           "tool_pose": fr.tool.tolist()}
    if args.frames:
        out["frame_origins_m"] = fr.o.tolist()
        out["com_positions_m"] = fr.com.tolist()
    _print(out, args.json)
    return 0


def _cmd_ik(args):
    import numpy as np
    from .kinematics import UnreachableError, inverse_all, pose
    robot = _load_robot(args.params)
    target = pose(_finite(args.position, "position", "m"),
                  np.radians(_finite(args.rpy, "rpy", "degrees")))
    try:
        solutions = inverse_all(robot, target, project=args.project)
    except UnreachableError as exc:
        raise UsageError(f"unreachable: {exc}") from None
    branches = ["up", "down"] if args.elbow == "both" else [args.elbow]
    out = {"params": robot.name}
    for branch in branches:
        out[f"q_elbow_{branch}_deg"] = list(np.degrees(solutions[branch]))
    _print(out, args.json)
    return 0


def _cmd_dynamics(args):
    import numpy as np
    from . import dynamics as dyn
    robot = _load_robot(args.params)
    q = _deg_vector(args.q, "q")
    qd = _deg_vector(args.qd, "qd")
    qdd = _deg_vector(args.qdd, "qdd")
    out = {"params": robot.name, "q_deg": list(np.degrees(q)),
           "M_kg_m2": dyn.mass_matrix(robot, q).tolist(),
           "C_kg_m2_per_s": dyn.coriolis_matrix(robot, q, qd).tolist(),
           "G_N_m": list(dyn.gravity(robot, q)),
           "tau_N_m": list(dyn.inverse_dynamics(robot, q, qd, qdd))}
    _print(out, args.json)
    return 0


def add_verb(sub, name, **kwargs):
    """A verb's parser, its one-line help and description from :data:`COMMANDS`."""
    text = COMMANDS[name][1]
    return sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".",
                          **kwargs)


def register(sub):
    """The model commands: fk, ik, dynamics."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--params", default="cad",
                        help="parameter set: a shipped name (cad, solid) or a TOML file "
                        "(default cad)")
    common.add_argument("--json", action="store_true",
                        help="print JSON instead of text (SI units, angles in degrees)")

    p = add_verb(sub, "fk", parents=[common])
    p.add_argument("--q", nargs=5, type=float, required=True, metavar="DEG",
                   help="joint angles phi1 theta2 theta3 theta4 theta5 [deg]")
    p.add_argument("--frames", action="store_true", help="also print every link frame")
    p.set_defaults(func=_cmd_fk)

    p = add_verb(sub, "ik", parents=[common])
    p.add_argument("--position", nargs=3, type=float, required=True, metavar="M",
                   help="tool point x y z [m]")
    p.add_argument("--rpy", nargs=3, type=float, default=[180.0, 0.0, 0.0], metavar="DEG",
                   help="roll pitch yaw [deg] (default 180 0 0: tool pointing down)")
    p.add_argument("--elbow", choices=["up", "down", "both"], default="both",
                   help="elbow branch of the solution (default both)")
    p.add_argument("--project", action="store_true",
                   help="project an orientation a 5-axis arm cannot take onto the nearest one")
    p.set_defaults(func=_cmd_ik)

    p = add_verb(sub, "dynamics", parents=[common])
    p.add_argument("--q", nargs=5, type=float, default=[0.0] * 5, metavar="DEG",
                   help="joint angles [deg] (default 0 0 0 0 0)")
    p.add_argument("--qd", nargs=5, type=float, default=[0.0] * 5, metavar="DEG/S",
                   help="joint velocities [deg/s] (default 0)")
    p.add_argument("--qdd", nargs=5, type=float, default=[0.0] * 5, metavar="DEG/S2",
                   help="joint accelerations [deg/s²] for tau (default 0)")
    p.set_defaults(func=_cmd_dynamics)


def _verb(argv) -> str | None:
    """The verb of ``argv`` (its first word not starting with ``-``), if a known one."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in COMMANDS else None


def build_parser(verbs=None) -> argparse.ArgumentParser:
    """The ``rvm1`` parser with the full parsers of ``verbs`` (default: every verb).

    The other verbs get a placeholder that only lists them in ``rvm1 --help``.
    """
    parser = argparse.ArgumentParser(
        prog="rvm1", description="RV-M1 model, plant FMUs and co-simulation scenarios.",
        epilog="Run `rvm1 VERB --help` for a verb's options. Exit status: 0 all ok, "
        "1 some run or build failed, 2 usage or input error.")
    parser.add_argument("--version", action="version", version=f"rvm1 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="VERB")
    verbs = list(COMMANDS) if verbs is None else list(verbs)
    for module_name in dict.fromkeys(COMMANDS[v][0] for v in verbs):
        module = (sys.modules[__name__] if module_name == __name__
                  else importlib.import_module(module_name))
        module.register(sub)
    for name, (_, text) in COMMANDS.items():
        if name not in sub.choices:
            sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv=None) -> int:
    """Run ``rvm1`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = _verb(argv)
    with heavy_imports():           # a verb's module may load its package (rvm1.scenarios)
        args = build_parser([verb] if verb else []).parse_args(argv)
    try:
        return int(args.func(args) or EXIT_OK)
    except UsageError as exc:
        print(f"rvm1 {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    # what no verb can prevent: Ctrl-C, a full disk or a folder removed while it writes
    except KeyboardInterrupt:
        print(f"rvm1 {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print(f"rvm1 {args.command}: out of memory", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"rvm1 {args.command}: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED


#: Set by :func:`console`: this process is the ``rvm1`` executable, not a test or a script.
_EXECUTABLE = False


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
        if _EXECUTABLE:
            gc.freeze()
        if enabled:
            gc.enable()


def console() -> None:
    """The ``rvm1`` executable: :func:`main`, then exit without freeing every object.

    The interpreter's teardown frees each module's objects one by one: about 0.2 s once
    python-control, scipy and matplotlib are loaded, longer than the paper scenario's two
    runs. By then every file is written, renamed into place and closed, so this runs the
    exit handlers (``atexit``: temporary folders, logging, multiprocessing children),
    flushes stdout and stderr, and ends the process. With another thread still running
    it exits the usual way, which waits for it.
    """
    global _EXECUTABLE
    _EXECUTABLE = True
    try:
        code = main()
    except SystemExit as exc:           # argparse: --help, --version, a usage error
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    if threading.active_count() > 1:
        sys.exit(code)
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):          # a closed pipe: Python's own exit gives 120
        code = code or 120
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    # `python -m rvm1.cli`: run the importable module, not this __main__ copy of it, so
    # that the verbs it registers and the errors they raise are one set of classes.
    from rvm1.cli import console as _console
    _console()
