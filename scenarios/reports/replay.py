"""3D replay of a results folder: the arm of every run overlaid, the reference as a ghost.

A results folder (``rvm1 run``) holds ``summary.json`` and one CSV per run; this module
reads them back as :class:`Track` objects (joint angles over time plus the run's parameter
set), draws the arm from :func:`rvm1.kinematics.frames` with Pillow on a fixed
orthographic view and writes ``replay.gif``, decimated to about ``fps`` frames per
simulated second. ``rvm1 animate RESULTS_DIR`` does it for earlier results; the browser
report (:mod:`rvm1.scenarios.reports.page`) uses the same tracks.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from rvm1.kinematics import frames
from rvm1.parameters import N_JOINTS, ParameterError, Robot, load
from rvm1.robot_description import WAIST_COLUMN

from ..metrics import column_block
from .views import COLOURS, run_colour
from .results import read_csv

__all__ = ["Track", "ReplayError", "read_summary", "read_tracks", "tracks_from_results", "projection",
           "COLOURS", "run_colour", "arm_points", "frame_indices", "view_box",
           "write_animation"]

N = N_JOINTS
#: Animation file written next to the figures.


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
    spec : RunSpec or None
        The run's settings where at hand (a run just made; the live page repeats it).
    """

    name: str
    robot: Robot
    table: dict
    spec: object = None

    @property
    def time(self) -> np.ndarray:
        """Sample times [s], shape (K,)."""
        return self.table["time"]

    @cached_property        # frames index them sample by sample: stacked once, not per sample
    def q(self) -> np.ndarray:
        """Joint angles [rad], shape (K, 5)."""
        return self.columns("q")

    @cached_property
    def q_ref(self) -> np.ndarray:
        """Reference joint angles [rad], shape (K, 5)."""
        return self.columns("q_ref")

    def columns(self, key: str, n: int = N) -> np.ndarray:
        """Columns ``key[1..n]`` side by side, shape (K, n) (a read-only view where they
        are the recorded arrays' columns, :func:`~rvm1.scenarios.metrics.column_block`)."""
        return column_block([self.table[f"{key}[{i + 1}]"] for i in range(n)])


_REQUIRED = ("time",) + tuple(f"{k}[{i + 1}]" for k in ("q", "q_ref", "e") for i in range(N))


def read_summary(results_dir) -> dict:
    """The ``summary.json`` of a results folder (UTF-8, with or without a byte-order mark),
    its ``runs`` checked to be a list of named runs.

    Raises
    ------
    ReplayError
        If it is missing, not UTF-8 or not such a summary (the message names it).
    """
    from rvm1._toml import decode_text
    summary_path = Path(results_dir) / "summary.json"
    if not summary_path.is_file():
        raise ReplayError(f"{summary_path}: not found; RESULTS_DIR must be a folder written "
                          "by `rvm1 run`")
    text = decode_text(summary_path.read_bytes(), str(summary_path), ReplayError)
    try:
        summary = json.loads(text)
        rows = summary["runs"]
        if not isinstance(rows, list) or not all(
                isinstance(r, dict) and isinstance(r.get("name"), str) for r in rows):
            raise ValueError("'runs' is not a list of runs with a name")
        for row in rows:
            if row.get("csv") and not isinstance(row.get("csv"), str):
                raise ValueError(f"run {row['name']!r}: 'csv' is not a file name")
    except (ValueError, KeyError, TypeError) as exc:
        raise ReplayError(f"{summary_path}: not a summary of rvm1 run ({exc})") from None
    return summary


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
    rows = read_summary(folder)["runs"]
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
        table = _read_run_csv(csv_path)
        missing = [c for c in _REQUIRED if c not in table]
        if missing:
            raise ReplayError(f"{csv_path}: no column(s) {', '.join(missing[:3])}; not a run "
                              "CSV of rvm1 run")
        tracks.append(Track(row["name"], robot, table))
    if not tracks:
        raise ReplayError(f"{summary_path}: no run with samples to replay")
    return tracks


def _read_run_csv(path) -> dict:
    """:func:`~rvm1.scenarios.reports.results.read_csv`, every way it can fail (binary, truncated,
    header only) a :class:`ReplayError` naming the file."""
    import warnings
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # numpy's "input contained no data"
            table = read_csv(path)
    except StopIteration:
        raise ReplayError(f"{path}: empty; not a run CSV of rvm1 run") from None
    except (ValueError, IndexError, OSError) as exc:     # UnicodeDecodeError is a ValueError
        with open(path, "rb") as fh:
            rows = sum(1 for _ in fh)
        why = ("header only, no data rows" if rows <= 1 else
               str(exc).split("; use `usecols`")[0])     # numpy's advice is for its caller
        raise ReplayError(f"{path}: not readable as a run CSV of rvm1 run "
                          f"(truncated or not a CSV?): {why}") from None
    if "time" in table and table["time"].size == 0:
        raise ReplayError(f"{path}: a header and no samples; nothing to replay")
    return table


def tracks_from_results(results) -> list[Track]:
    """The runs of ``results`` (:class:`~rvm1.scenarios.metrics.RunResult`) that have
    samples, as tracks at full rate: what :func:`read_tracks` gives for their results
    folder, without reading the files back."""
    tracks = []
    for r in results:
        if r.time.size:
            params = r.spec.plant_params
            robot = params if isinstance(params, Robot) else load(params)
            tracks.append(Track(r.name, robot, r.table(), r.spec))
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


_GHOST, _INK, _GRID, _PAPER = "#c8c8c8", "#222222", "#e2e2e2", "#ffffff"
#: matplotlib's default 3D view (azimuth -60°, elevation 30°): the replay looks like its plots.
_AZIMUTH, _ELEVATION = math.radians(-60.0), math.radians(30.0)
_SUPERSAMPLE = 2      # drawn at twice the size and reduced: smooth lines without a slow renderer


def projection(centre, half: float, size: int):
    """Orthographic camera on the view cube: world points [m], shape (K, 3) -> pixels (K, 2).

    The cube of half-width ``half`` [m] around ``centre`` fits a ``size`` x ``size`` image;
    pixel rows grow downwards, world z points up the image.
    """
    right = np.array([-math.sin(_AZIMUTH), math.cos(_AZIMUTH), 0.0])
    toward_viewer = np.array([math.cos(_ELEVATION) * math.cos(_AZIMUTH),
                              math.cos(_ELEVATION) * math.sin(_AZIMUTH), math.sin(_ELEVATION)])
    up = np.cross(toward_viewer, right)
    scale = 0.46 * size / (half * math.sqrt(3.0))       # the cube's diagonal fits
    centre = np.asarray(centre, dtype=float)

    def project(points) -> np.ndarray:
        d = np.atleast_2d(np.asarray(points, dtype=float)) - centre
        return np.column_stack([size / 2 + scale * (d @ right), size / 2 - scale * (d @ up)])

    project.scale = scale            # pixels per metre, for the scale bar
    return project


def _frames(tracks, idx, size: int):
    """The replay frames as RGB images of ``size`` x ``size`` pixels, one per sample of ``idx``."""
    from PIL import Image, ImageDraw, ImageFont

    big = size * _SUPERSAMPLE
    first = tracks[0]
    centre, half = view_box(tracks, idx)
    project = projection(centre, half, big)
    font = ImageFont.load_default(size=12 * _SUPERSAMPLE)
    s = _SUPERSAMPLE

    # the scene that does not move: floor grid, frame F, scale bar, legend
    scene = Image.new("RGB", (big, big), _PAPER)
    draw = ImageDraw.Draw(scene)
    floor = centre[2] - half
    for a in np.linspace(-half, half, 7):
        for line in (((centre[0] + a, centre[1] - half), (centre[0] + a, centre[1] + half)),
                     ((centre[0] - half, centre[1] + a), (centre[0] + half, centre[1] + a))):
            ends = project([(x, y, floor) for x, y in line])
            draw.line([tuple(p) for p in ends], fill=_GRID, width=s)
    axis = 0.05                                        # frame F's axes, 5 cm
    o = project([(0, 0, 0)])[0]
    for k, name in enumerate("xyz"):
        tip = project([np.eye(3)[k] * axis])[0]
        draw.line([tuple(o), tuple(tip)], fill=_INK, width=s)
        draw.text(tuple(tip + (2 * s, -7 * s)), name, fill=_INK, font=font)
    bar = 0.1 * project.scale                          # 0.1 m in the screen plane
    y_bar = big - 14 * s
    draw.line([(10 * s, y_bar), (10 * s + bar, y_bar)], fill=_INK, width=2 * s)
    draw.text((10 * s, y_bar - 16 * s), "0.1 m", fill=_INK, font=font)
    legend = [("reference", _GHOST)] + [(t.name, run_colour(k))
                                        for k, t in enumerate(tracks)]
    for k, (name, colour) in enumerate(legend):
        y = (10 + 16 * k) * s
        draw.line([(10 * s, y + 7 * s), (30 * s, y + 7 * s)], fill=colour, width=3 * s)
        draw.text((36 * s, y), name, fill=_INK, font=font)

    for sample in idx:
        image = scene.copy()
        draw = ImageDraw.Draw(image)
        shown = [(first.robot, first.q_ref[sample], _GHOST, 8)]
        shown += [(t.robot, t.q[min(sample, len(t.q) - 1)], run_colour(k), 3)
                  for k, t in enumerate(tracks)]
        for robot, q, colour, width in shown:
            points = [tuple(p) for p in project(arm_points(robot, q))]
            draw.line(points, fill=colour, width=width * s, joint="curve")
            r = (width + 1) * s / 2 + s
            for x, y in points:
                draw.ellipse((x - r, y - r, x + r, y + r), fill=colour)
        draw.text((big / 2, 8 * s), f"t = {first.time[sample]:.2f} s", fill=_INK, font=font,
                  anchor="mt")
        yield image.reduce(_SUPERSAMPLE)


def _write_gif(frames, path, duration: int) -> None:
    """A looping GIF of the RGB ``frames`` (an iterator), ``duration`` [ms] each, written
    frame by frame as they are drawn.

    One adaptive palette for every frame (the first frame's 64 colours: the scene's few,
    no dithering); each later frame only the box where it differs from the one before (a
    1-pixel box where none does, so that every frame stays). Pillow's own multi-frame save
    holds every frame until it writes: 120 MB for a 15 s run's 376 frames.
    """
    from PIL import GifImagePlugin, ImageChops

    palette = next(frames).quantize(colors=64, dither=0)
    info = {"loop": 0, "duration": duration}
    header, _ = GifImagePlugin.getheader(palette, info=info)
    with open(path, "wb") as fh:
        fh.write(b"".join(header))
        fh.write(b"".join(GifImagePlugin.getdata(palette, duration=duration)))
        previous = palette
        for frame in frames:
            image = frame.quantize(palette=palette, dither=0)
            box = ImageChops.difference(image, previous).getbbox() or (0, 0, 1, 1)
            fh.write(b"".join(GifImagePlugin.getdata(image.crop(box), offset=box[:2],
                                                     duration=duration)))
            previous = image
        fh.write(b";")                                  # the GIF trailer


def write_animation(tracks, path, fps: float = 25.0, size: int = 400) -> Path:
    """Write the replay of ``tracks`` (runs overlaid, reference of the first as a ghost).

    The arm is drawn with Pillow on a fixed orthographic view (matplotlib's default 3D
    view angles, equal scales, frame F's axes and a 0.1 m scale bar): a few milliseconds
    a frame, where matplotlib's 3D axes took about 70.

    Parameters
    ----------
    tracks : list of Track
    path : str or Path
        Output ``.gif``, or ``.mp4`` where ffmpeg is on the PATH; written to a temporary
        name and renamed when complete.
    fps : float
        Frames per simulated second (the replay plays in real time).
    size : int
        Width and height of the frames [pixels].
    """
    import shutil
    import subprocess

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ReplayError(f"{path}: the replay is written as .gif or .mp4, not {suffix or 'no suffix'}")
    ffmpeg = shutil.which("ffmpeg")
    if suffix == ".mp4" and ffmpeg is None:
        raise ReplayError(f"{path}: an MP4 needs ffmpeg on the PATH (not found); write a .gif")
    size += size % 2                                     # H.264 wants even sides
    idx = frame_indices(tracks[0].time, fps)
    frames = _frames(tracks, idx, size)
    tmp = path.with_name(path.name + ".part" + suffix)
    try:
        if suffix == ".gif":
            _write_gif(frames, tmp, round(1000 / fps))
        else:
            cmd = [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
                   "-s", f"{size}x{size}", "-r", f"{fps:g}", "-i", "-", "-pix_fmt", "yuv420p",
                   "-f", "mp4", str(tmp)]
            with subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
                for frame in frames:
                    proc.stdin.write(frame.tobytes())
                _, err = proc.communicate()
            if proc.returncode != 0:
                raise ReplayError(f"{path}: ffmpeg failed: {err.decode(errors='replace').strip()}")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
