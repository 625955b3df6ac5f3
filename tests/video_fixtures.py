"""Small test videos shared by the video tests (session-scoped): B-frames, 29.97 fps,
a non-zero start time and a dropped frame, like real camera files."""

from __future__ import annotations

import pytest

from pop3d.video.testvideo import write_test_video

__all__ = ["video_dir", "camera_video", "open_gop_video", "reference_frames", "N_FRAMES", "GOP", "DROP"]

N_FRAMES = 90
GOP = 12
DROP = 40

@pytest.fixture(scope="session")
def video_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("videos")


@pytest.fixture(scope="session")
def camera_video(video_dir):
    """Like a camera file: B-frames, 29.97 fps, start at 1.5 s, one dropped frame."""
    return write_test_video(video_dir / "cam.mp4", N_FRAMES, (320, 240), start_time=1.5,
                            gop=GOP, drops=(DROP,))


@pytest.fixture(scope="session")
def open_gop_video(video_dir):
    return write_test_video(video_dir / "open.mp4", 60, (160, 120), gop=10, open_gop=True)


@pytest.fixture(scope="session")
def reference_frames(camera_video):
    """Every frame of ``camera_video`` from one plain sequential decode (no seeks)."""
    import av

    with av.open(str(camera_video)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]
