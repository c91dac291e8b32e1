"""3D replay of a results folder: the arm of every run overlaid, the reference as a ghost.

A results folder (``rvm1 run``) holds ``summary.json`` and one CSV per run; this module
reads them back as :class:`Track` objects (joint angles over time plus the run's parameter
set), draws the arm from :func:`rvm1.kinematics.frames` and writes ``replay.gif``
through matplotlib's PillowWriter (Pillow comes with matplotlib), decimated to about
``fps`` frames per simulated second. ``rvm1 animate RESULTS_DIR`` does it for earlier
results; the browser report (:mod:`rvm1.scenarios.html_report`) uses the same tracks.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rvm1.kinematics import frames
from rvm1.parameters import ParameterError, Robot, load
from rvm1.robot_description import WAIST_COLUMN

from .report import read_csv

__all__ = ["Track", "ReplayError", "read_tracks", "arm_points", "frame_indices", "view_box",
           "write_animation", "register"]

N = 5
#: Animation file written next to the figures.
ANIMATION_NAME = "replay.gif"


class ReplayError(ValueError):
    """A results folder cannot be replayed; the message names the file and the fix."""


@dataclass(frozen=True)
class Track:
    """One run to replay.

    Attributes
    ----------
    name : str
    robot : Robot
        The run's plant parameter set (its geometry places the links).
    table : dict[str, ndarray (K,)]
        The run's CSV columns (``time``, ``q[i]``, ``q_ref[i]``, ``e[i]``, ``e_p[k]`` ...).
    """

    name: str
    robot: Robot
    table: dict

    @property
    def time(self) -> np.ndarray:
        """Sample times [s], shape (K,)."""
        return self.table["time"]

    @property
    def q(self) -> np.ndarray:
        """Joint angles [rad], shape (K, 5)."""
        return self.columns("q")

    @property
    def q_ref(self) -> np.ndarray:
        """Reference joint angles [rad], shape (K, 5)."""
        return self.columns("q_ref")

    def columns(self, key: str, n: int = N) -> np.ndarray:
        """Columns ``key[1..n]`` side by side, shape (K, n)."""
        return np.column_stack([self.table[f"{key}[{i + 1}]"] for i in range(n)])


_REQUIRED = ("time",) + tuple(f"{k}[{i + 1}]" for k in ("q", "q_ref", "e") for i in range(N))


def read_tracks(results_dir) -> list[Track]:
    """The runs of a results folder that have samples, in summary order.

    Raises
    ------
    ReplayError
        If ``summary.json`` or a run's CSV is missing or unreadable, or a run's parameter
        set cannot be loaded (the message names it).
    """
    folder = Path(results_dir)
    summary_path = folder / "summary.json"
    if not summary_path.is_file():
        raise ReplayError(f"{summary_path}: not found; RESULTS_DIR must be a folder written "
                          "by `rvm1 run`")
    try:
        rows = json.loads(summary_path.read_text(encoding="utf-8"))["runs"]
    except (ValueError, KeyError) as exc:
        raise ReplayError(f"{summary_path}: not a summary of rvm1 run ({exc})") from None
    tracks = []
    for row in rows:
        if not row.get("csv"):
            continue
        csv_path = folder / row["csv"]
        if not csv_path.is_file():
            raise ReplayError(f"{csv_path}: run {row['name']!r} has no CSV")
        try:
            robot = load(row["plant_params"])
        except ParameterError as exc:
            raise ReplayError(f"{summary_path}: run {row['name']!r}: its parameter set "
                              f"cannot be loaded for the replay: {exc}") from None
        table = read_csv(csv_path)
        missing = [c for c in _REQUIRED if c not in table]
        if missing:
            raise ReplayError(f"{csv_path}: no column(s) {', '.join(missing[:3])}; not a run "
                              "CSV of rvm1 run")
        tracks.append(Track(row["name"], robot, table))
    if not tracks:
        raise ReplayError(f"{summary_path}: no run with samples to replay")
    return tracks


def arm_points(robot: Robot, q) -> np.ndarray:
    """Polyline of the arm at ``q`` in F [m], shape (6, 3).

    Foot of the waist column, shoulder (origin of frames 1, 2), elbow (o3), wrist (o4),
    wrist roll (o5), tool point.
    """
    fr = frames(robot, q)
    return np.vstack([(0.0, 0.0, -WAIST_COLUMN), fr.o[0], fr.o[2], fr.o[3], fr.o[4],
                      fr.tool[:3, 3]])


def frame_indices(time, fps: float = 25.0) -> np.ndarray:
    """Sample indices of the replay frames: about ``fps`` per simulated second, first and
    last sample included."""
    time = np.asarray(time, dtype=float)
    if time.size < 2:
        return np.arange(time.size)
    n = max(2, int(math.ceil((time[-1] - time[0]) * fps)) + 1)
    wanted = np.linspace(time[0], time[-1], n)
    return np.unique(np.clip(np.searchsorted(time, wanted), 0, time.size - 1))


def view_box(tracks, idx):
    """Centre [m], shape (3,), and half-width [m] of a cube holding every drawn pose
    (the reference of the first track and every run at the frame samples ``idx``)."""
    first = tracks[0]
    poses = [(first.robot, first.q_ref[k]) for k in idx]
    poses += [(t.robot, q) for t in tracks for q in t.q[idx[idx < len(t.q)]]]
    cloud = np.vstack([arm_points(robot, q) for robot, q in poses])
    centre = (cloud.max(axis=0) + cloud.min(axis=0)) / 2
    return centre, float((cloud.max(axis=0) - cloud.min(axis=0)).max() / 2 + 0.03)


def write_animation(tracks, path, fps: float = 25.0, dpi: int = 72) -> Path:
    """Write the replay of ``tracks`` (runs overlaid, reference of the first as a ghost).

    Parameters
    ----------
    tracks : list of Track
    path : str or Path
        Output ``.gif`` (Pillow), or ``.mp4`` where ffmpeg is on the PATH (written to a
        temporary name and renamed when complete).
    fps : float
        Frames per simulated second (the GIF plays in real time).
    dpi : int
        Resolution of the 5 x 5 inch figure.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, PillowWriter, writers

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ReplayError(f"{path}: the replay is written as .gif or .mp4, not {suffix or 'no suffix'}")
    if suffix == ".mp4" and not writers.is_available("ffmpeg"):
        raise ReplayError(f"{path}: an MP4 needs ffmpeg on the PATH (not found); write a .gif")
    first = tracks[0]
    idx = frame_indices(first.time, fps)
    centre, half = view_box(tracks, idx)
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    for axis, c in zip("xyz", centre):     # equal scales: the arm is not distorted
        getattr(ax, f"set_{axis}lim")(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ghost, = ax.plot([], [], [], "o-", color="0.4", alpha=0.3, lw=7, label="reference")
    lines = [ax.plot([], [], [], marker, lw=3, alpha=0.8, label=t.name)[0]
             for t, marker in zip(tracks, itertools.cycle(("o-", "s-", "^-", "d-")))]
    ax.legend(loc="upper left", fontsize=8)
    title = ax.set_title("")

    def draw(k):
        sample = idx[k]
        shown = [(ghost, first.robot, first.q_ref[sample])]
        shown += [(line, t.robot, t.q[min(sample, len(t.q) - 1)]) for line, t in zip(lines, tracks)]
        for line, robot, q in shown:
            p = arm_points(robot, q)
            line.set_data(p[:, 0], p[:, 1])
            line.set_3d_properties(p[:, 2])
        title.set_text(f"t = {first.time[sample]:.2f} s")

    tmp = path.with_name(path.name + ".part" + suffix)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)
    try:
        # one draw per frame (FuncAnimation.save draws each frame twice)
        with writer.saving(fig, tmp, dpi):
            for k in range(len(idx)):
                draw(k)
                writer.grab_frame()
        tmp.replace(path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path


def _cmd_animate(args) -> int:
    import sys
    try:
        tracks = read_tracks(args.results)
    except ReplayError as exc:
        print(f"rvm1 animate: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(args.results) / ANIMATION_NAME
    try:
        write_animation(tracks, out, fps=args.fps)
    except ReplayError as exc:
        print(f"rvm1 animate: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({len(tracks)} run(s))")
    if args.html:
        from .html_report import ReportError, write_html_report
        try:
            page = write_html_report(args.results, fps=args.fps, tracks=tracks)
        except ReportError as exc:
            print(f"rvm1 animate: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {page} ({page.stat().st_size / 1e6:.2f} MB)")
    return 0


def register(sub):
    """The ``animate`` subcommand."""
    p = sub.add_parser("animate", help="3D replay (GIF) of a results folder of rvm1 run")
    p.add_argument("results", help="results folder, e.g. results/paper")
    p.add_argument("--out", help=f"GIF file, or MP4 where ffmpeg is installed "
                                 f"(default RESULTS/{ANIMATION_NAME})")
    p.add_argument("--fps", type=float, default=25.0, help="frames per simulated second")
    p.add_argument("--html", action="store_true", help="also (re)write RESULTS/index.html")
    p.set_defaults(func=_cmd_animate)
