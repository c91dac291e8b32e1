"""3D replay: the drawn arm is the run's pose; the GIF has a frame per 1/fps of run time."""

import subprocess
import sys

import numpy as np
import pytest

from rvm1.scenarios.reports.replay import (ReplayError, arm_points, frame_indices, read_tracks,
                                   write_animation)

from results_fixture import shared_paper_results


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    return shared_paper_results(tmp_path_factory)


@pytest.mark.slow
def test_arm_polyline_has_the_link_lengths_and_ends_at_the_plants_tool_point(results_dir):
    for track in read_tracks(results_dir):
        robot = track.robot
        tool = track.columns("p", 3)
        for k in np.linspace(0, len(track.time) - 1, 40).astype(int):
            p = arm_points(robot, track.q[k])
            lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
            np.testing.assert_allclose(lengths[1:], [robot.a23, robot.a34, robot.S5, robot.p_z],
                                       atol=1e-12)
            np.testing.assert_allclose(p[-1], tool[k], atol=1e-12)   # the plant's own output


def test_frames_are_about_fps_per_second_and_span_the_run():
    t = np.arange(1501) * 1e-3
    idx = frame_indices(t, fps=25)
    assert idx[0] == 0 and idx[-1] == 1500
    assert np.all(np.diff(idx) > 0)
    assert len(idx) == 39                            # 1.5 s at 25 frames per second, both ends
    np.testing.assert_allclose(np.diff(t[idx]), 1.5 / 38, atol=1e-3)


def test_animation_has_one_frame_per_replay_sample_and_the_arm_moves(results_dir, tmp_path):
    from PIL import Image, ImageChops
    tracks = read_tracks(results_dir)
    gif = write_animation(tracks, tmp_path / "replay.gif", fps=10)
    with Image.open(gif) as im:
        assert im.n_frames == len(frame_indices(tracks[0].time, 10))
        im.seek(0)
        first = im.convert("RGB")
        im.seek(im.n_frames - 1)
        last = im.convert("RGB")
    assert ImageChops.difference(first, last).getbbox() is not None
    assert not list(tmp_path.glob("*.part*"))


def test_gif_written_frame_by_frame_shows_what_pillows_own_save_shows(results_dir, tmp_path):
    """The streamed GIF against Pillow's multi-frame save of the same frames and palette."""
    from PIL import Image
    from rvm1.scenarios.reports import replay
    tracks = read_tracks(results_dir)
    ours = write_animation(tracks, tmp_path / "ours.gif", fps=8, size=200)
    frames = list(replay._frames(tracks, frame_indices(tracks[0].time, 8), 200))
    palette = frames[0].quantize(colors=64, dither=0)
    palette.save(tmp_path / "pillow.gif", save_all=True, loop=0, duration=125, optimize=False,
                 append_images=[f.quantize(palette=palette, dither=0) for f in frames[1:]])
    with Image.open(ours) as a, Image.open(tmp_path / "pillow.gif") as b:
        assert a.n_frames == b.n_frames == len(frames)
        assert a.info["loop"] == b.info["loop"] == 0
        assert a.info["duration"] == b.info["duration"]      # 120 ms: GIF counts 1/100 s
        for k in range(a.n_frames):
            a.seek(k)
            b.seek(k)
            assert np.array_equal(np.asarray(a.convert("RGB")), np.asarray(b.convert("RGB"))), k


@pytest.mark.slow
def test_animate_writes_the_replay_of_a_results_folder(results_dir, tmp_path):
    out = tmp_path / "r.gif"
    proc = subprocess.run([sys.executable, "-m", "rvm1.cli", "animate", str(results_dir),
                           "--fps", "5", "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 1000 and "2 run(s)" in proc.stdout


@pytest.mark.slow
def test_animate_names_a_folder_that_is_not_a_results_folder(tmp_path):
    with pytest.raises(ReplayError, match="summary.json: not found"):
        read_tracks(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "rvm1.cli", "animate", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "summary.json" in proc.stderr


def test_replay_names_a_run_whose_parameter_set_is_gone(results_dir, tmp_path):
    import json
    import shutil
    folder = tmp_path / "copy"
    shutil.copytree(results_dir, folder)
    summary = json.loads((folder / "summary.json").read_text())
    summary["runs"][0]["plant_params"] = str(tmp_path / "deleted.toml")
    (folder / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ReplayError, match="run 'cad'.*deleted.toml"):
        read_tracks(folder)


def test_mp4_is_written_with_ffmpeg_and_refused_clearly_without(results_dir, tmp_path):
    import shutil
    tracks = read_tracks(results_dir)
    with pytest.raises(ReplayError, match=r"\.gif or \.mp4"):
        write_animation(tracks, tmp_path / "replay.avi")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ReplayError, match="needs ffmpeg"):
            write_animation(tracks, tmp_path / "replay.mp4")
    else:
        assert write_animation(tracks, tmp_path / "replay.mp4", fps=5).stat().st_size > 1000


def test_replay_camera_is_orthographic_with_z_up_and_holds_the_view_cube():
    import math

    from rvm1.scenarios.reports.replay import projection
    centre, half, size = np.array([0.1, -0.2, 0.3]), 0.4, 400
    project = projection(centre, half, size)
    az, el = math.radians(-60), math.radians(30)        # matplotlib's default 3D view
    toward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    # depth is lost: points along the line of sight share a pixel
    np.testing.assert_allclose(project(centre + 0.3 * toward), project(centre), atol=1e-9)
    # lengths in the screen plane scale alike in every direction (no distortion)
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.normal(size=3)
        u -= (u @ toward) * toward
        shift = project(centre + u) - project(centre)
        np.testing.assert_allclose(np.linalg.norm(shift), project.scale * np.linalg.norm(u))
    assert project(centre + [0, 0, 0.1])[0, 1] < project(centre)[0, 1]      # z up the image
    corners = centre + half * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1)
                                        for z in (-1, 1)])
    pixels = project(corners)
    assert pixels.min() > 0 and pixels.max() < size


def test_replay_frame_shows_each_run_in_its_colour_at_its_tool_point(results_dir, tmp_path):
    from PIL import Image

    from rvm1.scenarios.reports.replay import COLOURS, projection, view_box
    tracks = read_tracks(results_dir)
    gif = write_animation(tracks, tmp_path / "replay.gif", fps=10, size=400)
    idx = frame_indices(tracks[0].time, 10)
    project = projection(*view_box(tracks, idx), 400)
    last = tracks[-1]                                    # drawn last, so on top
    colour = np.array([int(COLOURS[len(tracks) - 1][i:i + 2], 16) for i in (1, 3, 5)])
    with Image.open(gif) as im:
        for k in (0, len(idx) - 1):
            im.seek(k)
            rgb = np.asarray(im.convert("RGB"), dtype=float)
            x, y = np.round(project(arm_points(last.robot, last.q[idx[k]])[-1])[0]).astype(int)
            assert np.abs(rgb[y, x] - colour).max() < 40, (k, rgb[y, x], colour)
