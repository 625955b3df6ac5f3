"""100 Hz mo-cap measurements with the faults the QA stage must find.

Measured marker = true marker at the mo-cap sample time + Gaussian jitter (sigma
per axis, default 0.3 mm), then, without overlapping one another on a rigid body:

* ``corrupted_pose``: at ``faults x F`` video frames, the mo-cap frame the
  reference pipeline uses for that frame gets one marker displaced 5-30 mm
  (``mode=displaced_marker``, a ghost / mis-reconstructed marker) or two markers
  exchanged (``mode=wrong_correspondence``, 30 %);
* ``label_swap``: about one per bird per 20 s: two markers of a body exchange
  labels for 3-30 mo-cap frames;
* ``dropout``: a marker is NaN for 1-12 frames (start rate 0.15 % per marker-frame).

Every affected (mo-cap frame, marker) is a row of the returned fault table, with
``size_mm`` (displacement, or the distance between the exchanged markers) and
``size_deg`` (rotation error of the rigid fit to the corrupted markers).

The sync box carries 6 markers: 4 passive ones and 2 on the LED that are seen
only while it is lit (the marker-count change marks the flash).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..mocap import MocapData
from ..species import Species
from .fit import rigid_fit, rotation_error_deg
from .timing import Clocks, reference_mocap_frames

__all__ = ["MocapResult", "SyncBox", "simulate_mocap", "FAULT_COLUMNS"]

FAULT_COLUMNS = ["mocap_frame", "bird", "body_part", "kind", "mode", "marker", "other_marker",
                 "size_mm", "size_deg", "event"]


@dataclass(frozen=True)
class SyncBox:
    """The LED sync box standing on the floor at the arena wall.

    Attributes
    ----------
    center : (3,) float, mm, centre of the box's floor face.
    size : (3,) float, mm.
    """

    center: tuple = (1700.0, 750.0, 0.0)
    size: tuple = (150.0, 150.0, 100.0)

    @property
    def led(self) -> np.ndarray:
        """(3,) LED centre, on top of the box, mm."""
        c = np.asarray(self.center, dtype=float)
        return c + [0.0, 0.0, self.size[2] + 12.0]

    def markers(self) -> tuple[list[str], np.ndarray]:
        """Labels and (6, 3) positions of the box markers (4 passive, 2 LED)."""
        c, (sx, sy, sz) = np.asarray(self.center, float), self.size
        off = np.array([[-0.4 * sx, -0.35 * sy, sz + 8], [0.3 * sx, -0.4 * sy, sz + 8],
                        [0.4 * sx, 0.2 * sy, sz + 8], [-0.25 * sx, 0.4 * sy, sz + 8],
                        [-15.0, 0.0, sz + 20], [15.0, 0.0, sz + 20]])
        labels = [f"SyncBox_m{i}" for i in range(1, 5)] + ["SyncBox_led1", "SyncBox_led2"]
        return labels, c + off


@dataclass
class MocapResult:
    """Simulated mo-cap.

    Attributes
    ----------
    data : MocapData
        Measured markers: birds (``<bird>_<marker>``), then the sync box.
    true_markers : (T, B, Mall, 3) float64 or None
        True bird markers at the sample times (all bodies, species marker order); None in
        a simulated session (:func:`pop3d.synth.session.simulate` drops them once the
        mo-cap is measured: nothing after needs them, ~250 MB at 20 min x 10 birds).
    faults : pandas.DataFrame
        One row per affected (mo-cap frame, marker), columns ``FAULT_COLUMNS``.
    jitter_mm : (3,) float
    """

    data: MocapData
    true_markers: np.ndarray | None
    faults: pd.DataFrame
    jitter_mm: tuple


def _marker_slices(species: Species):
    out, start = [], 0
    for body in species.bodies:
        out.append(slice(start, start + len(body.markers)))
        start += len(body.markers)
    return out


def simulate_mocap(species: Species, templates, poses, clocks: Clocks, rng: np.random.Generator,
                   faults: float = 0.03, jitter=(0.3, 0.3, 0.3), box: SyncBox = SyncBox()) -> MocapResult:
    """Measure the markers at 100 Hz and inject faults.

    Parameters
    ----------
    species : Species
    templates : list of BirdTemplate, (B,)
    poses : (R (T, B, NB, 3, 3), t (T, B, NB, 3))
        True poses at the mo-cap sample times.
    clocks : Clocks
    rng : numpy Generator
    faults : float
        Share of video frames whose reference mo-cap frame gets a corrupted pose.
    jitter : (3,) float
        Marker noise sigma per world axis, mm.
    box : SyncBox
    """
    R, t = poses
    T, B, NB = t.shape[:3]
    slices = _marker_slices(species)
    true = np.concatenate([np.einsum("tbij,bmj->tbmi", R[:, :, k],
                                     np.stack([tp.markers(k, len(species.bodies[k].markers))
                                               for tp in templates])) + t[:, :, k, None]
                           for k in range(NB)], axis=2)
    meas = true + rng.normal(0, 1, true.shape) * np.asarray(jitter, dtype=float)
    rows: list[dict] = []
    occ = np.zeros((T, B, NB), bool)
    ref_rows = reference_mocap_frames(clocks) - clocks.mocap_first_frame
    _corrupt(species, templates, meas, true, R, occ, rows, ref_rows, faults, slices, rng)
    _label_swaps(species, templates, meas, true, R, occ, rows, slices, clocks, rng)
    _dropouts(species, templates, meas, occ, rows, slices, rng)
    labels = [f"{tp.bird_id}_{m}" for tp in templates for body in species.bodies for m in body.markers]
    box_labels, box_pts = box.markers()
    box_meas = box_pts[None] + rng.normal(0, 1, (T, 6, 3)) * np.asarray(jitter, dtype=float)
    box_meas[~clocks.led_on(clocks.mocap_times()), 4:] = np.nan
    pts = np.concatenate([meas.reshape(T, -1, 3), box_meas], axis=1)
    data = MocapData(labels + box_labels, pts, clocks.mocap_frames(), clocks.mocap_rate)
    table = pd.DataFrame(rows, columns=FAULT_COLUMNS)
    table["mocap_frame"] += clocks.mocap_first_frame
    table = table.sort_values(["mocap_frame", "bird", "body_part", "marker"], kind="stable")
    return MocapResult(data, true, table.reset_index(drop=True), tuple(float(j) for j in jitter))


def _fit_error(species, tp, k, markers, R_true) -> float:
    R_fit, _ = rigid_fit(tp.markers(k, len(species.bodies[k].markers)), markers)
    return float(rotation_error_deg(R_fit, R_true))


def _corrupt(species, templates, meas, true, R, occ, rows, ref_rows, share, slices, rng):
    n_video = ref_rows.size
    n = int(round(share * n_video))
    frames = rng.permutation(n_video)
    done = 0
    for event, f in enumerate(frames):
        if done >= n:
            break
        b, k = int(rng.integers(meas.shape[1])), int(rng.integers(len(slices)))
        m = int(ref_rows[f])
        if not 0 <= m < meas.shape[0] or occ[max(m - 1, 0):m + 2, b, k].any():
            continue
        sl = slices[k]
        names = species.bodies[k].markers
        i = int(rng.integers(len(names)))
        if rng.random() < 0.3:
            j = int((i + 1 + rng.integers(len(names) - 1)) % len(names))
            meas[m, b, [sl.start + i, sl.start + j]] = meas[m, b, [sl.start + j, sl.start + i]]
            mode, other = "wrong_correspondence", names[j]
            size = float(np.linalg.norm(true[m, b, sl.start + i] - true[m, b, sl.start + j]))
        else:
            v = rng.normal(size=3)
            size = float(rng.uniform(5.0, 30.0))
            meas[m, b, sl.start + i] += v / np.linalg.norm(v) * size
            mode, other = "displaced_marker", ""
        deg = _fit_error(species, templates[b], k, meas[m, b, sl], R[m, b, k])
        occ[max(m - 1, 0):m + 2, b, k] = True
        rows.append(dict(mocap_frame=m, bird=templates[b].bird_id, body_part=species.bodies[k].prefix,
                         kind="corrupted_pose", mode=mode, marker=names[i], other_marker=other,
                         size_mm=size, size_deg=deg, event=f"c{event}"))
        done += 1


def _label_swaps(species, templates, meas, true, R, occ, rows, slices, clocks, rng):
    T, B = meas.shape[:2]
    n = max(1, rng.poisson(B * clocks.n_video / clocks.video_fps / 20.0))
    event = done = 0
    while done < n and event < 20 * n:
        event += 1
        b, k = int(rng.integers(B)), int(rng.integers(len(slices)))
        length = int(rng.integers(3, 31))
        start = int(rng.integers(0, max(T - length, 1)))
        if occ[max(start - 1, 0):start + length + 1, b, k].any():
            continue
        done += 1
        names, sl = species.bodies[k].markers, slices[k]
        i, j = (int(v) for v in rng.choice(len(names), 2, replace=False))
        span = slice(start, start + length)
        a, c = sl.start + i, sl.start + j
        meas[span, b, [a, c]] = meas[span, b, [c, a]]
        occ[max(start - 1, 0):start + length + 1, b, k] = True
        for m in range(start, start + length):
            rows.append(dict(mocap_frame=m, bird=templates[b].bird_id, body_part=species.bodies[k].prefix,
                             kind="label_swap", mode="label_swap", marker=names[i], other_marker=names[j],
                             size_mm=float(np.linalg.norm(true[m, b, a] - true[m, b, c])),
                             size_deg=_fit_error(species, templates[b], k, meas[m, b, sl], R[m, b, k]),
                             event=f"s{event}"))


def _dropouts(species, templates, meas, occ, rows, slices, rng, rate=0.0015):
    T, B = meas.shape[:2]
    starts = np.argwhere(rng.random((T, B, meas.shape[2])) < rate)
    body_of = np.concatenate([[k] * (s.stop - s.start) for k, s in enumerate(slices)])
    for event, (m0, b, mi) in enumerate(starts):
        k = int(body_of[mi])
        length = int(min(rng.geometric(0.25), 12))
        span = slice(int(m0), min(int(m0) + length, T))
        if occ[span, b, k].any():
            continue
        meas[span, b, mi] = np.nan
        name = species.bodies[k].markers[mi - slices[k].start]
        for m in range(span.start, span.stop):
            rows.append(dict(mocap_frame=m, bird=templates[b].bird_id,
                             body_part=species.bodies[k].prefix, kind="dropout", mode="dropout",
                             marker=name, other_marker="", size_mm=np.nan, size_deg=np.nan,
                             event=f"d{event}"))
