"""3D replay: the drawn arm is the run's pose; the GIF has a frame per 1/fps of run time."""

import subprocess
import sys

import numpy as np
import pytest

from rvm1.scenarios.replay import (ReplayError, arm_points, frame_indices, read_tracks,
                                   write_animation)

from results_fixture import shared_paper_results


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    return shared_paper_results(tmp_path_factory)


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
