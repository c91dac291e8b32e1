"""``rvm1 animate RESULTS``: the 3D replay of a results folder (and, with ``--html``, its
browser report), from the files ``rvm1 run`` wrote."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..durable import lock_folder, releasing
from .views import ANIMATION_NAME, PAGE_NAME

__all__ = ["register"]


def _cmd_animate(args) -> int:
    from rvm1.verbs import EXIT_FAILED, UsageError, check_out_file

    from .page import ReportError, write_html_report
    from .replay import ReplayError, read_tracks, write_animation

    out = Path(args.out) if args.out else Path(args.results) / ANIMATION_NAME
    try:
        tracks = read_tracks(args.results)
        check_out_file(out, "--out" if args.out else "the replay", example=ANIMATION_NAME)
        if args.html:
            check_out_file(Path(args.results) / PAGE_NAME, "--html:")
        # it rewrites files of the folder: not while rvm1 run (or another animate) writes it
        lock_folder(args.results, "RESULTS")
    except (ReplayError, ReportError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    try:
        write_animation(tracks, out, fps=args.fps)
        print(f"wrote {out} ({len(tracks)} run(s))")
        if args.html:
            page = write_html_report(args.results, fps=args.fps, tracks=tracks)
            print(f"wrote {page} ({page.stat().st_size / 1e6:.2f} MB)")
    except (ReplayError, ReportError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:                      # disk full, the folder removed meanwhile
        print(f"rvm1 animate: writing {exc.filename or out} failed: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_FAILED
    return 0


def _frame_rate(text: str) -> float:
    """``--fps``: a finite number of frames per simulated second above 0."""
    import argparse
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= 1000):
        raise argparse.ArgumentTypeError(f"expected frames per simulated second, a number "
                                         f"above 0 and at most 1000, got {text!r}")
    return value


def register(sub):
    """The ``animate`` subcommand."""
    from rvm1.verbs import add_verb
    p = add_verb(sub, "animate")
    p.add_argument("results", help="results folder, e.g. results/paper")
    p.add_argument("--out", help=f"GIF file, or MP4 where ffmpeg is installed "
                                 f"(default RESULTS/{ANIMATION_NAME})")
    p.add_argument("--fps", type=_frame_rate, default=25.0, help="frames per simulated second")
    p.add_argument("--html", action="store_true", help="also (re)write RESULTS/index.html")
    p.set_defaults(func=releasing(_cmd_animate))
