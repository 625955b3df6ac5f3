"""Video rendering through a path independent of ``Camera.project``.

Each frame is first ray-cast as an **undistorted pinhole image** (own maths:
``K^-1`` rays against the floor, the far arena walls, the sync box and every
bird ellipsoid, nearest hit wins) on a canvas padded so that it covers the whole
distorted view. The lens distortion is then applied with ``cv2.remap``; its maps
come from ``cv2.initUndistortRectifyMap`` (pinhole pixel -> distorted pixel),
inverted by fixed-point iteration to distorted pixel -> pinhole pixel. A
projection bug in pop3d therefore cannot cancel out against the renderer.

Frames are encoded with PyAV / libx264 (yuv420p, B-frames, CRF 20), frame ``k``
at pts ``k`` in time base 1001/30000 (29.97 fps).
"""

from __future__ import annotations

from fractions import Fraction

import cv2
import numpy as np

from ..video.probe import h264_writer
from . import marker_pixels
from .mocap import SyncBox
from .rig import Arena
from .scene import MARKER, PROBE, SHADOW, Primitives, quadrics

__all__ = ["CameraRenderer", "floor_texture", "encode_video", "distortion_maps"]

_LIGHT = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
_TEXEL_MM = 2.5
_SIZES = np.array([12, 18, 27, 40, 60, 90, 135, 200, 300, 450, 675, 1000, 1500])


def floor_texture(rng: np.random.Generator, n: int = 2048) -> np.ndarray:
    """(n, n, 3) uint8 BGR floor texture (sand and wood shavings), ``_TEXEL_MM`` per texel."""
    tex = np.zeros((n, n), np.float32)
    for cells, amp in ((8, 10.0), (32, 8.0), (128, 7.0), (512, 5.0), (n, 4.0)):
        tex += amp * cv2.resize(rng.normal(size=(cells, cells)).astype(np.float32), (n, n),
                                interpolation=cv2.INTER_CUBIC)
    img = np.stack([140 + tex, 170 + tex * 1.05, 192 + tex * 1.1], -1)
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(6000):
        c = (int(rng.integers(n)), int(rng.integers(n)))
        axes = (int(rng.integers(3, 9)), int(rng.integers(1, 3)))
        shade = int(rng.integers(-45, 35))
        col = tuple(int(np.clip(v + shade, 0, 255)) for v in (120, 150, 175))
        cv2.ellipse(img, c, axes, float(rng.uniform(0, 180)), 0, 360, col, -1, cv2.LINE_AA)
    return img


def distortion_maps(cam, pad: int, iters: int = 30):
    """Maps from distorted pixels to the padded pinhole canvas.

    Parameters
    ----------
    cam : Camera
    pad : int
        Canvas margin in px; the pinhole canvas has K with ``cx + pad, cy + pad``.

    Returns
    -------
    map_x, map_y : (H, W) float32
        Pinhole-canvas coordinates of each distorted pixel centre.
    residual : float
        Largest |forward(map) - pixel| in px after the iteration.
    forward : (fx, fy), each (H + 2 pad, W + 2 pad) float32
        ``cv2.initUndistortRectifyMap``: distorted pixel of each pinhole-canvas pixel.
    """
    w, h = cam.size
    Kp = cam.K.copy()
    Kp[0, 2] += pad
    Kp[1, 2] += pad
    size_p = (w + 2 * pad, h + 2 * pad)
    fx, fy = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, Kp, size_p, cv2.CV_32FC1)
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    qx, qy = gx + pad, gy + pad
    for _ in range(iters):
        ex = gx - cv2.remap(fx, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ey = gy - cv2.remap(fy, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        qx, qy = qx + ex, qy + ey
        if max(np.abs(ex).max(), np.abs(ey).max()) < 1e-4:
            break
    res = max(np.abs(ex).max(), np.abs(ey).max())
    return qx, qy, float(res), (fx, fy)


def _canvas_pad(cam) -> int:
    """Margin (px) the pinhole canvas needs to cover the whole distorted image."""
    w, h = cam.size
    t = np.linspace(0, 1, 65)
    border = np.concatenate([np.stack([t * (w - 1), np.zeros_like(t)], 1),
                             np.stack([t * (w - 1), np.full_like(t, h - 1)], 1),
                             np.stack([np.zeros_like(t), t * (h - 1)], 1),
                             np.stack([np.full_like(t, w - 1), t * (h - 1)], 1)])
    und = cv2.undistortPoints(border[:, None], cam.K, cam.dist, P=cam.K,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10))
    und = und.reshape(-1, 2)
    need = max(0.0, -und[:, 0].min(), und[:, 0].max() - w, -und[:, 1].min(), und[:, 1].max() - h)
    return int(np.ceil(need)) + 8


class CameraRenderer:
    """Renders frames of one camera.

    Parameters
    ----------
    cam : Camera
    arena : Arena
    box : SyncBox
    texture : (n, n, 3) uint8
        Floor texture from :func:`floor_texture`.
    """

    def __init__(self, cam, arena: Arena, box: SyncBox, texture: np.ndarray):
        self.cam = cam
        w, h = cam.size
        self.pad = _canvas_pad(cam)
        mx, my, self.map_residual, self._fwd = distortion_maps(cam, self.pad)
        if mx.min() < 0 or my.min() < 0 or mx.max() > w + 2 * self.pad - 1 or my.max() > h + 2 * self.pad - 1:
            raise RuntimeError(f"{cam.name}: distortion needs a wider pinhole canvas")
        self._m1, self._m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        self.K = cam.K.copy()
        self.K[0, 2] += self.pad
        self.K[1, 2] += self.pad
        self.size_p = (w + 2 * self.pad, h + 2 * self.pad)
        self._light = cam.R @ _LIGHT
        self.backgrounds = self._background(arena, box, texture)
        self.backgrounds_distorted = [cv2.remap(bg, self._m1, self._m2, cv2.INTER_LINEAR)
                                      for bg in self.backgrounds]
        self._work = [bg.copy() for bg in self.backgrounds]
        self._out = self.backgrounds_distorted[0].copy()
        self._out_led, self._dirty = 0.0, []
        self.led_px = self._led_pixel(box)

    # ----- static scene ---------------------------------------------------------
    def _rays(self):
        wp, hp = self.size_p
        u, v = np.meshgrid(np.arange(wp, dtype=np.float64), np.arange(hp, dtype=np.float64))
        K = self.K
        y = (v - K[1, 2]) / K[1, 1]
        x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
        d = np.stack([x, y, np.ones_like(x)], -1)
        # world-frame directions; float32 is plenty for the static background (< 1 mm at 10 m)
        return d, (d @ self.cam.R).astype(np.float32)

    def _background(self, arena: Arena, box: SyncBox, texture) -> list:
        """Pinhole backgrounds [LED off, LED on]: (Hp, Wp, 3) uint8 each."""
        d_cam, d = self._rays()
        C = self.cam.center
        img = np.empty(d.shape, np.float32)
        img[:] = (58 + 20 * np.clip(-d[..., 2:3], 0, 1)) * np.array([1.0, 1.02, 1.05])
        depth = np.full(d.shape[:2], np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(d[..., 2] < 0, -C[2] / d[..., 2], np.inf)
            p = C + s[..., None] * d
            inside = ((p[..., 0] >= arena.x_range[0]) & (p[..., 0] <= arena.x_range[1])
                      & (p[..., 1] >= arena.y_range[0]) & (p[..., 1] <= arena.y_range[1]))
            tx = ((p[..., 0] - arena.x_range[0] + 100) / _TEXEL_MM).astype(np.float32)
            ty = ((p[..., 1] - arena.y_range[0] + 100) / _TEXEL_MM).astype(np.float32)
        tx, ty = np.nan_to_num(tx, nan=-1), np.nan_to_num(ty, nan=-1)
        floor = cv2.remap(texture, tx, ty, cv2.INTER_LINEAR, borderValue=(90, 95, 100)).astype(np.float32)
        floor = np.where(inside[..., None], floor, np.array([88, 92, 96], np.float32))
        hit = np.isfinite(s)
        img[hit], depth[hit] = floor[hit] * 0.92, s[hit]
        self._walls(arena, C, d, img, depth)
        lit = self._box(box, C, d, img, depth)
        off = img.copy()
        off[lit] = (45, 45, 120)
        img[lit] = (255, 250, 255)
        self._glow(img, box.led)
        return [np.clip(v, 0, 255).astype(np.uint8) for v in (off, img)]

    def _walls(self, arena: Arena, C, d, img, depth):
        for axis, value, inner in ((0, arena.x_range[0], 1), (0, arena.x_range[1], -1),
                                   (1, arena.y_range[0], 1), (1, arena.y_range[1], -1)):
            if (C[axis] - value) * inner <= 0:
                continue  # camera outside this wall: seen from behind, drawn as a see-through net
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (value - C[axis]) / d[..., axis]
                p = C + s[..., None] * d
            other = 1 - axis
            rng_o = arena.y_range if axis == 0 else arena.x_range
            ok = ((s > 0) & (s < depth) & (p[..., 2] >= 0) & (p[..., 2] <= arena.wall_height)
                  & (p[..., other] >= rng_o[0]) & (p[..., other] <= rng_o[1]))
            z = np.clip(p[..., 2] / arena.wall_height, 0, 1)
            shade = np.where(z < 0.12, 0.6, 0.78 + 0.22 * z)
            img[ok] = (np.array([196, 202, 206], np.float32) * shade[..., None])[ok]
            depth[ok] = s[ok]

    def _box(self, box: SyncBox, C, d, img, depth) -> np.ndarray:
        """Draw the box; return the (Hp, Wp) bool mask of the LED dome."""
        c, size = np.asarray(box.center, float), np.asarray(box.size, float)
        lo = c - [size[0] / 2, size[1] / 2, 0]
        hi = c + [size[0] / 2, size[1] / 2, size[2]]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - C) / d, (hi - C) / d
        tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
        t_in, face = tmin.max(-1), tmin.argmax(-1)
        ok = (t_in <= tmax.min(-1)) & (t_in > 0) & (t_in < depth)
        normal = np.zeros(d.shape)
        np.put_along_axis(normal, face[..., None], -np.sign(np.take_along_axis(d, face[..., None], -1)), -1)
        shade = 0.45 + 0.55 * np.clip(normal @ _LIGHT, 0, 1)
        img[ok] = (np.array([48, 50, 52], np.float32) * shade[..., None])[ok] + 10
        depth[ok] = t_in[ok]
        # LED dome
        oc = C - box.led
        b = np.einsum("...i,i->...", d, oc)
        a = np.einsum("...i,...i->...", d, d)
        disc = b * b - a * (oc @ oc - 14.0**2)
        on = disc >= 0
        s = (-b - np.sqrt(np.where(on, disc, 0))) / a
        on &= (s > 0) & (s < depth)
        depth[on] = s[on]
        return on

    def _glow(self, img, point):
        pc = self.cam.R @ point + self.cam.tvec
        u = self.K[0, 0] * pc[0] / pc[2] + self.K[0, 2]
        v = self.K[1, 1] * pc[1] / pc[2] + self.K[1, 2]
        r = 3.0 * self.K[0, 0] * 14.0 / pc[2] + 2
        h, w = img.shape[:2]
        x0, x1 = int(max(u - 4 * r, 0)), int(min(u + 4 * r, w))
        y0, y1 = int(max(v - 4 * r, 0)), int(min(v + 4 * r, h))
        if x1 <= x0 or y1 <= y0:
            return
        yy, xx = np.mgrid[y0:y1, x0:x1]
        g = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * r * r))[..., None]
        img[y0:y1, x0:x1] += g * np.array([90, 110, 230], np.float32)

    def _led_pixel(self, box: SyncBox) -> list:
        """LED centre in the distorted image (px), via cv2.projectPoints."""
        px, _ = cv2.projectPoints(box.led[None].astype(np.float64), self.cam.rvec, self.cam.tvec,
                                  self.cam.K, self.cam.dist)
        return [float(v) for v in px.ravel()]

    # ----- birds -----------------------------------------------------------------
    def prepare(self, prims: Primitives):
        """Camera-frame quadrics of all time samples: (A, c, pixel centre, patch size)."""
        A, c = quadrics(prims, self.cam.R, self.cam.tvec)
        z = np.maximum(c[..., 2], 1.0)
        u = self.K[0, 0] * c[..., 0] / z + self.K[0, 2]
        v = self.K[1, 1] * c[..., 1] / z + self.K[1, 2]
        # bounding-sphere radius in px, grown by 1/cos(off-axis angle) for oblique views
        r = 1.1 * prims.axes.max(-1) * max(self.K[0, 0], self.K[1, 1]) * np.linalg.norm(c, axis=-1) \
            / (z * z) + 1.5
        size = _SIZES[np.minimum(np.searchsorted(_SIZES, 2 * r + 2), _SIZES.size - 1)]
        return A, c, np.stack([u, v], -1), size

    def _led_backgrounds(self, led: float):
        """(distorted background, pinhole work canvas, pinhole background) with the LED lit for a
        share ``led`` of the exposure: pixel values mix linearly (a linear sensor response)."""
        if led <= 0 or led >= 1:
            k = int(led >= 1)
            return self.backgrounds_distorted[k], self._work[k], self.backgrounds[k]

        def mix(pair):
            return ((1 - led) * pair[0].astype(np.float32) + led * pair[1] + 0.5).astype(np.uint8)

        pinhole = mix(self.backgrounds)
        return mix(self.backgrounds_distorted), pinhole.copy(), pinhole

    def render(self, prims: Primitives, prep, n: int, led: float) -> np.ndarray:
        """The distorted BGR frame at time sample ``n``: (H, W, 3) uint8.

        ``led`` is the lit share of the frame's exposure (0-1; a bool works).
        The returned array is reused by the next call (copy it to keep it).
        """
        out = self._out
        led = float(led)
        bg, canvas, pinhole = self._led_backgrounds(led)
        if led != self._out_led:
            out[:] = bg
            self._out_led = led
        else:
            for v0, v1, u0, u1 in self._dirty:
                out[v0:v1, u0:u1] = bg[v0:v1, u0:u1]
        self._dirty = []
        A, c, uv, size = (x[n] for x in prep)
        idx = np.flatnonzero(c[:, 2] > 10.0)
        balls = prims.kind[idx] == MARKER  # integrated over the pixel area (pop3d.synth.marker_pixels)
        hit = self._hits(A, c, uv, size, idx[~balls])
        samples = self._ball_samples(A, c, uv, size, idx[balls])
        if hit is None and samples is None:
            return out
        lin, dep, e, dd = hit if hit is not None else (np.empty(0, np.int64), np.empty(0), np.empty(0, np.int64),
                                                       np.empty((0, 3)))
        dep = np.where(prims.kind[e] == PROBE, dep - 1e5, dep)
        order = np.argsort(dep, kind="stable")
        pick = order[np.unique(lin[order], return_index=True)[1]]
        lin, dep, e, dd = lin[pick], dep[pick], e[pick], dd[pick]
        flat = canvas.reshape(-1, 3)
        flat[lin] = self._shade(A, c, prims, lin, dep, e, dd, flat)
        if samples is not None:
            px, pe = marker_pixels.composite(
                flat, lin, dep, samples, lambda q, qd, qe, qr: self._shade(A, c, prims, q, qd, qe, qr, flat),
                marker_pixels.SUB ** 2)
            lin, e = np.concatenate([lin, px]), np.concatenate([e, pe])
        wp = self.size_p[0]
        bird = prims.bird[e]
        for b in np.unique(bird):
            sel = lin[bird == b]
            self._remap_roi(out, canvas, sel % wp, sel // wp)
        flat[lin] = pinhole.reshape(-1, 3)[lin]
        return out

    def _shade(self, A, c, prims: Primitives, lin, depth, e, dd, flat) -> np.ndarray:
        """(n, 3) uint8 colours of the visible surface points (Lambert + specular)."""
        kind = prims.kind[e]
        depth = np.where(kind == PROBE, depth + 1e5, depth)
        normal = np.sum(A[e] * (depth[:, None] * dd - c[e])[:, None, :], axis=-1)
        normal /= np.sqrt(np.sum(normal * normal, axis=-1, keepdims=True))
        lam = np.clip(normal @ self._light, 0, 1)
        col = prims.color[e] * (0.42 + 0.7 * lam)[:, None]
        half = self._light - dd / np.sqrt(np.sum(dd * dd, axis=-1, keepdims=True))
        half /= np.sqrt(np.sum(half * half, axis=-1, keepdims=True))
        spec = np.clip(np.sum(normal * half, axis=-1), 0, 1) ** 24
        col += np.where(kind == MARKER, 150.0, 25.0)[:, None] * spec[:, None]
        probe = kind == PROBE
        col[probe] = prims.color[e[probe]]
        shadow = kind == SHADOW
        col[shadow] = flat[lin[shadow]] * 0.62
        return np.clip(col, 0, 255).astype(np.uint8)

    def _remap_roi(self, out, canvas, xs, ys):
        """Re-distort the part of ``out`` whose source lies in the pinhole box of xs, ys.

        The box is clipped to the canvas (a bird at the canvas border: a negative
        start would wrap around and select nothing).
        """
        if len(xs) == 0:
            return
        hp, wp = self._fwd[0].shape
        x0, x1 = max(int(xs.min()) - 2, 0), min(int(xs.max()) + 3, wp)
        y0, y1 = max(int(ys.min()) - 2, 0), min(int(ys.max()) + 3, hp)
        if x1 <= x0 or y1 <= y0:
            return
        h, w = out.shape[:2]
        fx, fy = self._fwd[0][y0:y1, x0:x1], self._fwd[1][y0:y1, x0:x1]
        u0, u1 = max(int(np.floor(fx.min())) - 1, 0), min(int(np.ceil(fx.max())) + 2, w)
        v0, v1 = max(int(np.floor(fy.min())) - 1, 0), min(int(np.ceil(fy.max())) + 2, h)
        if u1 <= u0 or v1 <= v0:
            return
        out[v0:v1, u0:u1] = cv2.remap(canvas, self._m1[v0:v1, u0:u1], self._m2[v0:v1, u0:u1],
                                      cv2.INTER_LINEAR)
        self._dirty.append((v0, v1, u0, u1))

    def _hits(self, A, c, uv, size, idx, sub=(0.0, 0.0)):
        """Ray-cast a size x size pixel patch around each ellipsoid in ``idx``.

        Ellipsoids are grouped by patch size so that each group is one batched
        matrix product. Returns (canvas pixel index, depth mm, primitive index,
        ray) of every hit, or None.
        """
        hits = []
        for s in np.unique(size[idx]):
            g = idx[size[idx] == s]
            hit = self._patch(A[g], c[g], uv[g], int(s), g, sub)
            if hit is not None:
                hits.append(hit)
        if not hits:
            return None
        return tuple(np.concatenate(v) for v in zip(*hits))

    def _ball_samples(self, A, c, uv, size, idx):
        """Every ray of :data:`marker_pixels.SUB` ``**2`` per pixel of the patches of the balls ``idx``
        that hits a ball: (canvas pixel, sub-ray, depth mm, primitive, ray), or None."""
        hits = []
        for k, sub in enumerate(marker_pixels.sub_offsets()):
            got = self._hits(A, c, uv, size, idx, sub)
            if got is not None:
                hits.append((got[0], np.full(got[0].size, k), *got[1:]))
        return tuple(np.concatenate(v) for v in zip(*hits)) if hits else None

    def _patch(self, A, c, uv, s: int, g, sub=(0.0, 0.0)):
        """Ray-cast an s x s pixel patch around each ellipsoid of group ``g``, through the pixel centres
        moved by ``sub`` (x, y) px."""
        wp, hp = self.size_p
        off = np.arange(s) - s // 2
        x = np.floor(uv[:, 0:1]).astype(int) + off  # (G, s)
        y = np.floor(uv[:, 1:2]).astype(int) + off
        X = np.broadcast_to(x[:, None, :], (len(g), s, s)).reshape(len(g), -1)
        Y = np.broadcast_to(y[:, :, None], (len(g), s, s)).reshape(len(g), -1)
        K = self.K
        yn = (Y + sub[1] - K[1, 2]) / K[1, 1]
        d = np.stack([(X + sub[0] - K[0, 2] - K[0, 1] * yn) / K[0, 0], yn, np.ones(X.shape)], -1)
        Ad = d @ A  # A is symmetric
        a = np.sum(Ad * d, axis=-1)
        b = (Ad @ c[:, :, None])[..., 0]
        cc = (c[:, None, :] @ A @ c[:, :, None])[:, 0, 0] - 1.0
        disc = b * b - a * cc[:, None]
        ok = (disc >= 0) & (X >= 0) & (X < wp) & (Y >= 0) & (Y < hp)
        if not ok.any():
            return None
        gi, pi = np.nonzero(ok)
        depth = (b[gi, pi] - np.sqrt(disc[gi, pi])) / a[gi, pi]
        return Y[gi, pi] * wp + X[gi, pi], depth, g[gi], d[gi, pi]


def encode_video(path, frames, size, crf: int = 20, preset: str = "ultrafast") -> int:
    """Encode BGR frames to an H.264 mp4 at 30000/1001 fps; frame k has pts k.

    Parameters
    ----------
    path : str or Path
    frames : iterable of (H, W, 3) uint8 BGR
    size : (W, H), even numbers.

    Returns
    -------
    int, frames written.
    """
    options = {"crf": str(crf), "preset": preset, "bf": "2", "g": "60"}
    with h264_writer(path, size, Fraction(30000, 1001), options) as out:
        for img in frames:
            # BT.601 limited range, as swscale would do, but about twice as fast
            out.write(cv2.cvtColor(img, cv2.COLOR_BGR2YUV_I420), "yuv420p")
    return out.n_written
