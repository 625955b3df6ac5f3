"""LED synchronisation on synthetic flash trains with a known clock offset and drift."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from pop3d.calib import ledsync
from pop3d.camera import Camera
from pop3d.errors import Pop3dError
from pop3d.pickles import load_pickle

FPS, RATE = 29.97, 100.0
M0, DRIFT = 1234.37, 15e-6            # mo-cap frame at video frame 0; clock drift
B = RATE / FPS * (1 + DRIFT)


def true_map(v):
    return M0 + B * np.asarray(v, float)


def flash_starts(n=120, period_s=5.0 * (1 + 40e-6), first_s=2.0, jitter_s=0.001, seed=0):
    """LED onsets in video frames: the LED box has its own clock (40 ppm off) and 1 ms jitter."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    return (first_s + k * period_s + rng.uniform(-jitter_s, jitter_s, n)) * FPS  # video frames


def video_signal(starts, n_frames, dur=15.0, seed=1):
    """Brightness = fraction of each frame's exposure [k-0.5, k+0.5] with the LED lit."""
    k = np.arange(n_frames, dtype=float)[:, None]
    lit = np.clip(np.minimum(k + 0.5, starts + dur) - np.maximum(k - 0.5, starts), 0, 1).sum(axis=1)
    return 40 + 180 * lit + np.random.default_rng(seed).normal(0, 1.0, n_frames)


def mocap_count(starts, frames, dur=15.0):
    on_m, off_m = true_map(starts), true_map(starts + dur)
    j = frames[:, None].astype(float)
    lit = ((j >= on_m) & (j < off_m)).any(axis=1)
    return np.where(lit, 6, 4)


@pytest.fixture(scope="module")
def trains():
    starts = flash_starts()
    n_frames = int(starts[-1] + 100)
    sig = video_signal(starts, n_frames)
    frames = np.arange(1, int(true_map(n_frames)) + 1)
    count = mocap_count(starts, frames)
    return starts, sig, frames, count


def _check(res, lo, hi):
    v = np.arange(lo, hi)
    err_ms = np.abs(res.a + res.b * v - true_map(v)) / RATE * 1e3
    assert err_ms.max() < 2.0, err_ms.max()
    assert abs((res.b / B - 1) * 1e6) < 20


def test_onsets_subframe(trains):
    starts, sig, frames, count = trains
    v = ledsync.detect_video_flashes(sig)
    assert v.size == starts.size
    assert np.abs(v - starts).max() < 0.05
    m = ledsync.detect_mocap_flashes(count, frames)
    assert m.size == starts.size and np.abs(m - true_map(starts)).max() <= 0.5 + 1e-9


def test_clean_sync(trains):
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    assert res.shift == 0 and len(res.pairs) == 120
    assert not any("quantisation" in w for w in res.warnings)
    _check(res, 0, sig.size)
    assert abs(res.drift_ppm - ((1 + DRIFT) - 1) * 1e6) < 20
    assert res.sync.first == pytest.approx(starts[0], abs=4) and len(res.sync.video_frames) == 120


def _missed_first_and_spurious(trains):
    starts, _, frames, count = trains
    sig = video_signal(starts[1:], int(starts[-1] + 100))          # first flash not seen on video
    mid = int(starts[40] + 70)
    sig[mid:mid + 2] += 150                                          # a reflection: spurious flash
    cm = count.copy()
    gap = (frames >= true_map(starts[60]) - 1) & (frames < true_map(starts[60] + 20))
    cm[gap] = 4                                                      # a flash missed by the mo-cap
    return sig, ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(cm, frames)


def test_missed_first_flash_is_ambiguous_without_check(trains):
    sig, v, m = _missed_first_and_spurious(trains)
    res = ledsync.synchronise(v, m, FPS, RATE)
    assert res.ambiguous and any("--shift" in w for w in res.warnings)
    assert len(res.spurious_video) == 1


def _scene(seed=2):
    """A marker flying a non-periodic path, seen by one camera (cv2.projectPoints as truth)."""
    t = np.arange(0, 70000, dtype=float)
    path = np.stack([800 * np.sin(t / 97.0) + 300 * np.sin(t / 23.0), 900 * np.cos(t / 131.0),
                     600 + 200 * np.sin(t / 41.0)], axis=1)[:, None, :]      # (T, 1, 3) mm
    K = np.array([[1400.0, 0, 960], [0, 1400, 540], [0, 0, 1]])
    dist = np.array([-0.1, 0.02, 0, 0, 0])
    rvec, tvec = np.array([2.0, 0.6, -0.4]), np.array([-100.0, -400.0, 3500.0])
    cam = Camera(K, dist, rvec, tvec, (1920, 1080))
    rng = np.random.default_rng(seed)
    vf = np.sort(rng.choice(np.arange(200, 17000), 15, replace=False))
    frames = np.arange(1, t.size + 1)
    exact = ledsync.interpolate_points(path, 1, true_map(vf))
    obs, _ = cv2.projectPoints(exact.reshape(-1, 3), rvec, tvec, K, dist)
    obs = obs.reshape(-1, 1, 2) + rng.normal(0, 1.0, (vf.size, 1, 2))
    return ledsync.reprojection_scorer(cam, path, frames, vf, obs)


def test_missed_first_flash_resolved_by_reprojection(trains):
    sig, v, m = _missed_first_and_spurious(trains)
    res = ledsync.synchronise(v, m, FPS, RATE, scorer=_scene())
    assert not res.ambiguous and res.shift == 1
    assert res.filled >= 1 and len(res.spurious_video) == 1
    _check(res, int(v[0]), sig.size)


def test_irregular_flashes_need_no_check():
    starts = flash_starts(n=60, jitter_s=0.3, seed=4)
    sig = video_signal(starts[1:], int(starts[-1] + 100))
    frames = np.arange(1, int(true_map(sig.size)) + 1)
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig),
                              ledsync.detect_mocap_flashes(mocap_count(starts, frames), frames), FPS, RATE)
    assert res.shift == 1 and not res.ambiguous
    _check(res, int(starts[1]), sig.size)


def test_best_lag_finds_shifted_sync():
    scorer = _scene()
    lag, scores = ledsync.best_lag(scorer, lambda f: true_map(f) - 3.0, np.arange(-100, 101, 10), RATE)
    assert lag == 30 and scores.min() < 2.0


def test_write_sync_array(trains, tmp_path):
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    err = ledsync.write_sync_array(tmp_path / "T-Cam1-SyncArray.p", res)
    video, mocap = load_pickle(tmp_path / "T-Cam1-SyncArray.p")
    assert video.dtype == np.int64 and mocap.dtype == np.int64 and video.size == 120
    exact = res.a + res.b * video
    assert err == pytest.approx(np.abs(mocap - exact).max() / RATE * 1e3)
    assert err <= 1.4  # ms: each pair on a frame whose fitted mo-cap frame is nearly whole (the lit ones: 1.7 ms)
    assert np.abs(mocap - exact)[1:-1].max() / RATE * 1e3 <= 0.6  # the end pairs search 30 frames, the others 75
    map_ms = np.abs(exact - true_map(video)).max() / RATE * 1e3
    assert np.abs(mocap - true_map(video)).max() / RATE * 1e3 <= map_ms + 0.6 + 1e-9
    flash = res.sync.video_frames
    assert np.all(np.diff(video) > 0) and np.abs(video - flash).max() <= 75
    assert flash[0] <= video[0] <= flash[0] + 30 and flash[-1] - 30 <= video[-1] <= flash[-1] + 3
    lit = (video >= flash) & (video <= flash + 3)
    assert lit.any() and not lit.all()  # on a lit frame where one rounds well enough, else moved


def test_write_sync_array_first_lit_frames(trains, tmp_path):
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    err = ledsync.write_sync_array(tmp_path / "lit.p", res, reach=0, search=0, end_search=0)
    video, _ = load_pickle(tmp_path / "lit.p")
    assert np.array_equal(video, res.sync.video_frames) and 1.7 < err <= 5.0 + 1e-9


def test_too_few_and_mismatched_flashes():
    with pytest.raises(Pop3dError, match="only 2 flash"):
        ledsync.synchronise(np.array([10.0, 160.0]), np.arange(5) * 500.0, FPS, RATE)
    v = np.arange(10) * 149.85
    with pytest.raises(Pop3dError, match="flash period"):
        ledsync.synchronise(v, np.arange(10) * 300.0, FPS, RATE)


# ----------------------------------------------------------------------------- video + CLI
def _write_video(path, starts, n_frames, fps=FPS):
    import av
    from fractions import Fraction

    k = np.arange(n_frames, dtype=float)[:, None]
    lit = np.clip(np.minimum(k + 0.5, starts + 15) - np.maximum(k - 0.5, starts), 0, 1).sum(axis=1)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=Fraction(30000, 1001))
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        s.options = {"bf": "2", "g": "30", "crf": "10"}
        for i in range(n_frames):
            img = np.full((48, 64, 3), 30, np.uint8)
            img[10:22, 40:52] = int(30 + 200 * lit[i])
            for pkt in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)
    return lit


def test_video_flash_signal(tmp_path):
    starts = flash_starts(n=3)
    lit = _write_video(tmp_path / "v.mp4", starts, 400)
    sig = ledsync.video_flash_signal(tmp_path / "v.mp4", (38, 8, 16, 16))
    assert sig.size == 400
    np.testing.assert_allclose(sig, 30 + 200 * lit, atol=6)
    with pytest.raises(Pop3dError, match="leaves the 64x48"):
        ledsync.video_flash_signal(tmp_path / "v.mp4", (60, 8, 16, 16))


def test_cli_sync(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    from pop3d.mocap.vicon import write_vicon_csv
    from pop3d.mocap import MocapData

    starts = flash_starts(n=8)
    n = int(starts[-1] + 60)
    _write_video(tmp_path / "v.mp4", starts, n)
    frames = np.arange(1, int(true_map(n)) + 1)
    count = mocap_count(starts, frames)
    pts = np.zeros((frames.size, 7, 3))
    pts[:, 4:6][count == 4] = np.nan          # two LED markers dark
    labels = [f"syncbox:m{i}" for i in range(6)] + ["bird:bp1"]
    write_vicon_csv(tmp_path / "trial.csv", MocapData(labels, pts, frames, RATE), extra_sections=True)
    out = tmp_path / "T-Cam1-SyncArray.p"
    r = subprocess.run([sys.executable, "-m", "pop3d", "sync", tmp_path / "v.mp4", tmp_path / "trial.csv",
                        "--box", "38,8,16,16", "--sync-object", "syncbox", "--out", out, "--json",
                        "--plot", tmp_path / "sync.png"], capture_output=True, text=True,
                       cwd=Path(__file__).parents[2])
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["n_pairs"] == 8 and s["shift"] == 0 and abs(s["drift_ppm"] - DRIFT * 1e6) < 200
    video, mocap = load_pickle(out)
    assert np.abs(mocap - true_map(video)).max() < 0.6   # mo-cap frames (short clip: 8 flashes)
    r = subprocess.run([sys.executable, "-m", "pop3d", "sync", tmp_path / "v.mp4", tmp_path / "trial.csv",
                        "--box", "38,8,16,16", "--sync-object", "nobody", "--out", out],
                       capture_output=True, text=True, cwd=Path(__file__).parents[2])
    assert r.returncode == 2 and "syncbox" in r.stderr and "Traceback" not in r.stderr


def test_locked_led_warns_about_quantisation():
    """An LED locked to the mo-cap clock keeps one phase: the result says how uncertain it is."""
    starts = (2.0 + np.arange(120) * 5.0 / (1 + DRIFT)) * FPS        # exactly 500 mo-cap frames apart
    sig = video_signal(starts, int(starts[-1] + 100))
    frames = np.arange(1, int(true_map(sig.size)) + 1)
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig),
                              ledsync.detect_mocap_flashes(mocap_count(starts, frames), frames), FPS, RATE)
    assert any("quantisation does not average out" in w for w in res.warnings)


def test_full_overlap_is_not_ambiguous(trains):
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    assert not res.ambiguous and res.shift == 0


@pytest.mark.slow
@pytest.mark.video
def test_sync_on_pop3d_synthetic_session(tmp_path):
    """End to end on `pop3d synth` output: H.264 with B-frames, a video that starts on a lit flash."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).parents[2]
    r = subprocess.run([sys.executable, "-m", "pop3d", "synth", tmp_path / "ds", "--birds", "1", "--seconds", "10",
                        "--resolution", "320x180", "--no-progress", "--json"], capture_output=True, text=True, cwd=root)
    assert r.returncode == 0, r.stderr
    seq = Path(json.loads(r.stdout)["sequence"])
    truth = json.loads((seq / "GroundTruth" / "truth.json").read_text())
    cam1 = truth["cameras"][0]
    x, y = (int(round(v)) for v in cam1["led_px"])
    clocks = truth["clocks"]
    r = subprocess.run([sys.executable, "-m", "pop3d", "sync", next((seq / "Videos").glob("*-Cam1.mp4")),
                        seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv", "--box", f"{x - 6},{y - 6},12,12",
                        "--sync-object", "SyncBox", "--out", tmp_path / "sync.p", "--json"],
                       capture_output=True, text=True, cwd=root)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["video_starts_lit"] and s["n_flashes"] == 3 and s["shift"] == 0 and not s["ambiguous"]
    video, mocap = load_pickle(tmp_path / "sync.p")
    assert s["first_video_frame"] == 0 and 0 <= video[0] <= 30          # near the first flash, never before
    # the last flash lit only the video's last frame: its pair moves inwards to a frame that rounds well
    assert video.size == 3 and truth["n_video_frames"] - 1 - 30 <= video[-1] <= truth["n_video_frames"] - 1
    assert s["rounding_ms"] <= 1.4
    t_video = clocks["video_t0"] + video / clocks["video_rate_true"]          # mo-cap clock, s
    true_m = clocks["mocap_first_frame"] + t_video * clocks["mocap_rate"]
    # the synthetic camera samples instantly (no partial frames): +-half a video frame per flash
    assert np.abs(mocap - true_m).max() < 2.5
    assert abs(s["drift_ppm"]) <= 200  # 10 s of flashes cannot measure the drift: held to what clocks do
    # --box auto: the LED is found from flashes on the mo-cap's period, and gives the same sync
    r = subprocess.run([sys.executable, "-m", "pop3d", "sync", next((seq / "Videos").glob("*-Cam1.mp4")),
                        seq / "POP3DAP_Data" / "Data" / "Raw3DTrackingData.csv", "--box", "auto",
                        "--sync-object", "SyncBox", "--out", tmp_path / "auto.p", "--json"],
                       capture_output=True, text=True, cwd=root)
    assert r.returncode == 0, r.stderr
    bx, by, bw, bh = json.loads(r.stdout)["box"]
    assert bx <= x < bx + bw and by <= y < by + bh and bw * bh < 0.05 * 320 * 180
    np.testing.assert_array_equal(load_pickle(tmp_path / "auto.p")[1], mocap)


def test_cli_sync_check_resolves_missed_first_flash(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    from pop3d.calib.formats import write_calibration
    from pop3d.mocap.vicon import write_vicon_csv
    from pop3d.mocap import MocapData

    starts = flash_starts(n=8)
    n = int(starts[-1] + 60)
    _write_video(tmp_path / "v.mp4", starts[1:], n)                 # the video misses the first flash
    frames = np.arange(1, int(true_map(n)) + 1)
    count = mocap_count(starts, frames)
    t = frames.astype(float)
    bird = np.stack([800 * np.sin(t / 97.0) + 300 * np.sin(t / 23.0), 900 * np.cos(t / 131.0),
                     600 + 200 * np.sin(t / 41.0)], axis=1)
    pts = np.zeros((frames.size, 7, 3))
    pts[:, 4:6][count == 4] = np.nan
    pts[:, 6] = bird
    write_vicon_csv(tmp_path / "trial.csv", MocapData([f"box:m{i}" for i in range(6)] + ["b:bp1"], pts, frames, RATE))
    K = np.array([[1400.0, 0, 960], [0, 1400, 540], [0, 0, 1]])
    rvec, tvec = np.array([2.0, 0.6, -0.4]), np.array([-100.0, -400.0, 3500.0])
    write_calibration(tmp_path / "cam.toml", [Camera(K, np.zeros(5), rvec, tvec, (1920, 1080), "Cam1")])
    vf = np.arange(100, n - 100, 97)
    xyz = ledsync.interpolate_points(bird[:, None], 1, true_map(vf))[:, 0]
    uv, _ = cv2.projectPoints(xyz, rvec, tvec, K, np.zeros(5))
    (tmp_path / "seen.csv").write_text("frame,label,u_px,v_px\n" + "".join(
        f"{f},b:bp1,{u},{v}\n" for f, (u, v) in zip(vf, uv.reshape(-1, 2))))
    args = [sys.executable, "-m", "pop3d", "sync", tmp_path / "v.mp4", tmp_path / "trial.csv", "--box", "38,8,16,16",
            "--sync-object", "box", "--out", tmp_path / "s.p", "--json"]
    root = Path(__file__).parents[2]
    plain = json.loads(subprocess.run(args, capture_output=True, text=True, cwd=root).stdout)
    assert plain["ambiguous"]
    r = subprocess.run(args + ["--check-camera", tmp_path / "cam.toml", "--check-points", tmp_path / "seen.csv"],
                       capture_output=True, text=True, cwd=root)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert not s["ambiguous"] and s["shift"] == 1 and s["check"]["median_px"] < 3
    assert abs(s["check"]["best_lag_ms"]) <= 10


def test_bird_in_the_box_with_the_mocap_period():
    """Spurious video flashes from a bird (and a missed one) break the video's own median period,
    not the mo-cap's: on the mo-cap period the trains still match, and the drift is held to the bound."""
    fps, rate = 30000 / 1001, 100.0
    t = 1.3 + 5.0 * np.arange(4)                                   # LED onsets, s on the mo-cap clock
    m_on = np.floor(t * rate) + 0.5 + 1000
    video = (t - 0.9) * fps
    v_on = np.sort(np.concatenate([np.floor(video[[0, 1, 3]]) + 0.5,           # flash 3 hidden by the bird
                                   np.floor(video[0]) + [20.5, 41.5, 62.5]]))  # the bird walking through
    with pytest.raises(Pop3dError):
        ledsync.synchronise(v_on, m_on, fps, rate, max_drift_ppm=200)
    res = ledsync.synchronise(v_on, m_on, fps, rate, max_drift_ppm=200, period_from_mocap=True)
    assert res.shift == 0 and len(res.spurious_video) == 3 and abs(res.drift_ppm) <= 200
    true_a = 1000 + 0.9 * rate                                      # mo-cap frame at video frame 0
    assert abs(res.a - true_a) < 0.5 * rate / fps + 0.5                # within the frame quantisation


def test_write_sync_array_keeps_a_flash_cut_by_the_video_end(trains, tmp_path):
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    last = int(res.sync.video_frames[-1])
    for end in range(last + 1, last + 4):  # the video ends on the last flash's first lit frame, or just after
        err = ledsync.write_sync_array(tmp_path / "cut.p", res, 3, n_video_frames=end)
        video, mocap = load_pickle(tmp_path / "cut.p")
        assert video.size == res.sync.video_frames.size  # the flash stays: its pair moves inwards instead
        assert video.max() <= end - 1 and last - 30 <= video[-1]
        assert err <= 1.4 and np.abs(mocap - true_map(video)).max() / RATE * 1e3 < 2.0

def test_write_sync_array_span_reaches_the_video_ends(trains, tmp_path):
    """``span=True``: the video's ends that the flashes' pairs leave out get a pair on the fitted map."""
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    end = int(res.sync.video_frames[-1]) + 40  # 40 frames after the last flash: more than a flash pair reaches
    ledsync.write_sync_array(tmp_path / "flashes.p", res, 3, n_video_frames=end)
    err = ledsync.write_sync_array(tmp_path / "span.p", res, 3, n_video_frames=end, span=True)
    only, _ = load_pickle(tmp_path / "flashes.p")
    video, mocap = load_pickle(tmp_path / "span.p")
    assert only[-1] < end - ledsync.END_REACH <= video[-1] <= end - 1  # the end pair within the last frames
    assert set(only.tolist()) <= set(video.tolist()) and np.all(np.diff(video) > 0)
    assert err <= 1.7 and np.abs(mocap - true_map(video)).max() / RATE * 1e3 < 2.5


def test_write_sync_array_span_lets_the_flashes_end_pairs_round_well(trains, tmp_path):
    """With ``span=True`` the video's own end pairs keep the file's span, so the first and last flashes'
    pairs search as far inwards as the others and round within the tolerance like them (without ``span``
    they stay within 30 frames and round up to 1.3 ms at 29.97 fps)."""
    starts, sig, frames, count = trains
    res = ledsync.synchronise(ledsync.detect_video_flashes(sig), ledsync.detect_mocap_flashes(count, frames), FPS, RATE)
    flash, end = res.sync.video_frames, len(sig)
    worst = {}
    for a0 in np.linspace(0.0, 1.0, 21)[:-1]:  # every phase of the first flash within its mo-cap frame
        r = replace(res, a=res.a + a0)
        held = ledsync.write_sync_array(tmp_path / "held.p", r, 3, n_video_frames=end)
        err = ledsync.write_sync_array(tmp_path / "span.p", r, 3, n_video_frames=end, span=True)
        video, mocap = load_pickle(tmp_path / "span.p")
        pairs = (video >= flash[0]) & (video <= flash[-1] + 3)
        rounding = np.abs(mocap - (r.a + r.b * video)) / RATE * 1e3
        assert rounding[pairs].max() <= 0.6 + 1e-9 and err <= 1.7 + 1e-9
        assert video[0] <= ledsync.END_REACH and video[-1] >= end - ledsync.END_REACH  # still the whole video
        worst[a0] = held
    assert max(worst.values()) > 1.0  # the 30-frame end search alone rounds worse at some phases
