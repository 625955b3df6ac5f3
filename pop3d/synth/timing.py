"""The two clocks of a synthetic session: 100 Hz mo-cap and ~29.97 fps video.

Time base
---------
All times are seconds on the **mo-cap clock**, 0 at the first mo-cap row
(file frame number ``mocap_first_frame``). Mo-cap row ``i`` is sampled at
``i / mocap_rate``. Video frame ``k`` (0-based, every camera: the published
videos are synchronised) is exposed at

``t_video(k) = video_t0 + k / (video_fps * (1 + drift_ppm * 1e-6))``

i.e. the camera clock runs ``drift_ppm`` parts per million fast relative to the
mo-cap clock and its frame 0 falls at a non-integer mo-cap frame.

The sync LED switches on at ``flash_times`` for ``flash_duration`` seconds.
The LED box runs on its own clock (a microcontroller, not locked to the mo-cap):
its nominal period is ``led_ppm`` parts per million long on the mo-cap clock, so
the flashes fall at a different phase of the 100 Hz samples each time.

The mo-cap samples instantly (its strobe is ~1 ms): an LED marker is seen in a
row when the LED is lit at that row's time. The video has a global shutter open
for ``exposure`` seconds centred on ``t_video(k)`` (by default the whole frame
period, 1/29.97 s: indoor auto-exposure at 30 fps); a frame's LED brightness is
the lit share of its exposure (:meth:`Clocks.led_fraction`), so the frames
around an onset or an end are partly lit, as on a real camera.

Like the real set-up, a flash is "seen" by each system at the first sample
taken while the LED is on: the video frame ``ceil((t - t0) * rate)`` and the
mo-cap frame ``first + ceil(t * 100)``. Those integer pairs are the SyncArray;
they are quantised (up to one video frame, 33 ms), exactly as the real ones are.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from fractions import Fraction

import numpy as np

__all__ = ["Clocks", "make_clocks", "VIDEO_FPS"]

VIDEO_FPS = Fraction(30000, 1001)  #: nominal camera rate written into the mp4s


@dataclass(frozen=True)
class Clocks:
    """Clock parameters of one session (all seconds on the mo-cap clock).

    Attributes
    ----------
    mocap_rate : float
        Hz (100).
    mocap_first_frame : int
        File frame number of the first mo-cap row (1, or a trial offset).
    n_mocap : int
        T, mo-cap rows.
    video_fps : float
        Nominal video rate (30000/1001).
    drift_ppm : float
        Video clock rate error relative to the mo-cap clock, parts per million.
    video_t0 : float
        Time of video frame 0.
    n_video : int
        F, video frames per camera.
    flash_times : tuple of float
        LED switch-on times (every flash, also those the video does not see).
    flash_duration : float
        Seconds the LED stays on.
    exposure : float
        Video shutter time, s, centred on each frame's time (0: instant samples).
    led_ppm : float
        LED clock rate error relative to the mo-cap clock, ppm (its period is that much longer).
    """

    mocap_rate: float
    mocap_first_frame: int
    n_mocap: int
    video_fps: float
    drift_ppm: float
    video_t0: float
    n_video: int
    flash_times: tuple[float, ...]
    flash_duration: float
    exposure: float = 0.0
    led_ppm: float = 0.0

    @property
    def video_rate(self) -> float:
        """True video frames per mo-cap-clock second."""
        return self.video_fps * (1.0 + self.drift_ppm * 1e-6)

    def video_times(self, frames=None) -> np.ndarray:
        """(F,) float64 s: exposure times of video frames (all by default)."""
        k = np.arange(self.n_video) if frames is None else np.asarray(frames, dtype=np.float64)
        return self.video_t0 + k / self.video_rate

    def mocap_times(self) -> np.ndarray:
        """(T,) float64 s: sample times of the mo-cap rows."""
        return np.arange(self.n_mocap) / self.mocap_rate

    def mocap_frames(self) -> np.ndarray:
        """(T,) int64: the mo-cap file's frame numbers."""
        return self.mocap_first_frame + np.arange(self.n_mocap, dtype=np.int64)

    def led_on(self, times) -> np.ndarray:
        """(N,) bool: LED is lit at these times."""
        t = np.asarray(times, dtype=np.float64)[..., None]
        f = np.asarray(self.flash_times)
        return np.any((t >= f) & (t < f + self.flash_duration), axis=-1)

    def led_fraction(self, frames=None) -> np.ndarray:
        """(F,) float64 in [0, 1]: lit share of each video frame's exposure (all frames by default).

        With ``exposure == 0`` this is :meth:`led_on` at the frame times (0 or 1).
        """
        c = self.video_times(frames)
        if self.exposure <= 0:
            return self.led_on(c).astype(np.float64)
        f = np.asarray(self.flash_times)
        lo, hi = c[:, None] - self.exposure / 2, c[:, None] + self.exposure / 2
        lit = np.clip(np.minimum(hi, f + self.flash_duration) - np.maximum(lo, f), 0, None)
        share = np.clip(lit.sum(axis=1) / self.exposure, 0.0, 1.0)
        return np.where(share > 1 - 1e-9, 1.0, np.where(share < 1e-9, 0.0, share))  # no rounding-error "partial" frames

    def sync_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The SyncArray payload: (video frame, mo-cap frame number) of each seen flash.

        Returns
        -------
        video_frames : (K,) int64
            First video frame at or after each flash onset, flashes inside the video.
        mocap_frames : (K,) int64
            First mo-cap frame number at or after the same onsets.
        """
        f = np.asarray(self.flash_times)
        vk = np.ceil((f - self.video_t0) * self.video_rate - 1e-9).astype(np.int64)
        mk = np.ceil(f * self.mocap_rate - 1e-9).astype(np.int64)
        ok = (vk >= 0) & (vk < self.n_video) & (mk >= 0) & (mk < self.n_mocap)
        return vk[ok], mk[ok] + self.mocap_first_frame

    def video_time_to_mocap_frame(self, times) -> np.ndarray:
        """(N,) float64: fractional mo-cap frame numbers at these times."""
        return self.mocap_first_frame + np.asarray(times, dtype=np.float64) * self.mocap_rate

    def to_dict(self) -> dict:
        """JSON-ready parameters."""
        d = asdict(self)
        d["flash_times"] = list(self.flash_times)
        d["video_fps_fraction"] = "30000/1001"
        d["video_rate_true"] = self.video_rate
        return d


def make_clocks(seconds: float, rng: np.random.Generator, flash_period: float = 5.0,
                mocap_first_frame: int | None = None, exposure_share: float = 1.0,
                led_ppm: float | None = None) -> Clocks:
    """Draw the clocks of a session.

    The video starts on the first seen flash (SyncArray[0][0] == 0, as for the
    published videos) and ends on the frame that sees the last flash, so every
    video frame lies between two flashes; the flash period is adjusted so the
    duration is a whole number of periods (5 s for a 20 s session).

    Parameters
    ----------
    seconds : float
        Wanted video duration (>= 0.5 s).
    rng : numpy Generator
    flash_period : float
        Nominal LED period, s.
    mocap_first_frame : int, optional
        Mo-cap frame number of the first row; drawn (1 or a trial offset) if None.
    exposure_share : float
        Video exposure as a share of the frame period (1: the whole frame; 0: instant).
    led_ppm : float, optional
        LED clock error, ppm; drawn uniformly in +-2000 (a microcontroller's ceramic
        resonator is good to about 0.5 %) if None.
    """
    n_periods = max(1, int(round(seconds / flash_period)))
    period = seconds / n_periods
    fps = float(VIDEO_FPS)
    drift = float(rng.uniform(-60.0, 60.0))
    rate = fps * (1 + drift * 1e-6)
    if mocap_first_frame is None:
        mocap_first_frame = 1 if rng.random() < 0.5 else int(rng.integers(200, 5000))
    t_first = float(rng.uniform(0.6, 1.4))
    t0 = t_first + float(rng.uniform(0.05, 0.95)) / rate
    if led_ppm is None:
        led_ppm = float(rng.uniform(-2000.0, 2000.0))
    period *= 1.0 + led_ppm * 1e-6
    last_onset = t_first + n_periods * period
    n_video = int(np.ceil((last_onset - t0) * rate - 1e-9)) + 1
    t_end = t0 + (n_video - 1) / rate + 1.0
    n_mocap = int(np.ceil(t_end * 100.0)) + 1
    n_flash = int(np.floor((t_end - t_first) / period)) + 1
    flashes = tuple(t_first + period * np.arange(n_flash))
    return Clocks(100.0, int(mocap_first_frame), n_mocap, fps, drift, t0, n_video,
                  tuple(float(f) for f in flashes), 0.2, float(exposure_share) / rate, float(led_ppm))


def reference_mocap_frames(clocks: Clocks) -> np.ndarray:
    """(F,) int64 mo-cap frame numbers the reference pipeline uses per video frame.

    ``round(sync(f))``: piecewise-linear interpolation between the SyncArray
    flashes, rounded to the nearest 100 Hz frame (as the 3D-POP reference code does). Every
    synthetic video frame lies between the first and the last flash.
    """
    from ..sync import SyncMap

    v, m = clocks.sync_arrays()
    f = SyncMap(v, m).video_to_mocap(np.arange(clocks.n_video), outside="linear")
    return np.rint(f).astype(np.int64)
