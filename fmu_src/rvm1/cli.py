"""The ``rvm1`` command line. Angles are read and printed in degrees; radians inside.

Each feature module contributes its subcommands through ``register(subparsers)``. Only
the module of the verb being run is imported (:data:`rvm1.verbs.COMMANDS`, by name: the
feature modules import :mod:`rvm1.verbs`, not this module): ``rvm1 --version``,
``rvm1 fk`` and ``rvm1 ik`` load numpy and the model, not python-control, scipy,
matplotlib or fmpy.

Exit codes: :mod:`rvm1.verbs`.
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import os
import sys
import threading

from . import __version__, verbs as shared
from .verbs import (COMMANDS, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, UsageError,
                    heavy_imports)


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
        importlib.import_module(module_name).register(sub)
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


def console() -> None:
    """The ``rvm1`` executable: :func:`main`, then exit without freeing every object.

    The interpreter's teardown frees each module's objects one by one: about 0.2 s once
    python-control, scipy and matplotlib are loaded, longer than the paper scenario's two
    runs. By then every file is written, renamed into place and closed, so this runs the
    exit handlers (``atexit``: temporary folders, logging, multiprocessing children),
    flushes stdout and stderr, and ends the process. With another thread still running
    it exits the usual way, which waits for it.
    """
    shared.EXECUTABLE = True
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
