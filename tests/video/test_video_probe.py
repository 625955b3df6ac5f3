"""pop3d.video.probe: the header probe, the sequential scan and the H.264 writer (real videos)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from pop3d.errors import FormatError, Pop3dError
from pop3d.video.probe import h264_writer, iter_frames, probe_video
from pop3d.video.testvideo import read_barcode, render_test_frame
from video_fixtures import N_FRAMES

pytestmark = pytest.mark.video


def test_probe_reads_size_rate_and_frame_count(camera_video):
    info = probe_video(camera_video)
    assert info.size == (320, 240)
    assert 29.0 < info.fps < 30.0  # 29.97 Hz with one dropped frame: the header's average is lower
    assert info.n_frames == N_FRAMES
    assert info.path == camera_video


def test_scan_gives_every_frame_in_presentation_order(camera_video, reference_frames):
    got = list(iter_frames(camera_video))
    assert [n for n, _ in got] == list(range(len(reference_frames)))
    assert all(np.array_equal(img, ref) for (_, img), ref in zip(got, reference_frames))


def test_scan_with_a_step_and_threads_in_grey(camera_video, reference_frames):
    got = list(iter_frames(camera_video, "gray", step=7, threads=True))
    assert [n for n, _ in got] == list(range(0, len(reference_frames), 7))
    assert got[0][1].shape == (240, 320) and got[0][1].dtype == np.uint8


@pytest.mark.parametrize("content, what", [(b"", "empty"), (b"not a video at all" * 10, "not an MP4")])
def test_unusable_files_are_refused_naming_the_file(tmp_path, content, what):
    bad = tmp_path / "Cam1.mp4"
    bad.write_bytes(content)
    with pytest.raises(FormatError, match=what) as err:
        probe_video(bad)
    assert str(bad) in str(err.value)


def test_a_missing_video_is_named(tmp_path):
    with pytest.raises(Pop3dError, match="Cam9.mp4: video file not found"):
        probe_video(tmp_path / "Cam9.mp4")
    with pytest.raises(Pop3dError, match="Cam9.mp4"):
        list(iter_frames(tmp_path / "Cam9.mp4"))


def test_writer_round_trip(tmp_path):
    path = tmp_path / "out.mp4"
    with h264_writer(path, (160, 120), options={"crf": "10", "preset": "veryfast", "bf": "2"}) as w:
        for n in range(12):
            w.write(render_test_frame(n, (160, 120)))
    assert w.n_written == 12
    info = probe_video(path)
    assert info.size == (160, 120) and info.n_frames == 12
    assert info.fps == pytest.approx(float(Fraction(30000, 1001)), rel=1e-3)
    assert [read_barcode(img) for _, img in iter_frames(path)] == list(range(12))


def test_the_callers_keep_their_contracts(tmp_path, camera_video):
    from pop3d.checks import check_video
    from pop3d.io.calibration import video_size

    assert video_size(camera_video) == (320, 240)
    assert video_size(tmp_path / "missing.mp4") is None
    empty = tmp_path / "Cam1.mp4"
    empty.write_bytes(b"")
    assert video_size(empty) is None
    assert check_video(empty) == ("Cam1.mp4: video file is empty (0 bytes)", None, 0)
    assert check_video(camera_video) == (None, (320, 240), N_FRAMES)
