"""Marker balls integrated over the pixel area (the renderer's one fidelity exception to one ray per pixel).

A real sensor integrates the light that falls on a pixel's area. The renderer casts one ray per pixel
centre, which is right for surfaces many pixels across but not for the 8 mm marker balls, 1-3 px across
at 1280x720: with one ray, a ball's pixels switch on and off as it moves and its centroid moves in
steps. Every pixel a ball's patch covers is therefore sampled by ``SUB x SUB`` rays on a regular grid
over the pixel's area; a ray sees the ball when it hits it in front of the surface the pixel's centre
ray sees (the bird under the ball, the floor, ...), and the pixel's colour is the mean of its rays'
colours (the ball's shade where a ray sees it, the centre ray's colour elsewhere). Pixels no ray of a
ball reaches keep their one-ray colour, so a frame's bytes change only at markers.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SUB", "sub_offsets", "composite"]

SUB = 4  #: rays per pixel side on a ball's patch (16 per pixel)


def sub_offsets(n: int | None = None) -> np.ndarray:
    """(n*n, 2) px offsets (x, y) of a regular grid over a pixel's area, around its centre (n: :data:`SUB`)."""
    n = SUB if n is None else n
    g = (np.arange(n) + 0.5) / n - 0.5
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)


def _under_depth(lin, dep, at) -> np.ndarray:
    """(len(at),) depth of the centre-ray surface at canvas pixels ``at`` (inf where none: background)."""
    out = np.full(at.shape, np.inf)
    if lin.size == 0:
        return out
    o = np.argsort(lin, kind="stable")
    sl, sd = lin[o], dep[o]
    pos = np.minimum(np.searchsorted(sl, at), sl.size - 1)
    found = sl[pos] == at
    out[found] = sd[pos[found]]
    return out


def composite(flat, lin, dep, samples, shade, n_sub: int):
    """Blend the ball samples into the canvas.

    Parameters
    ----------
    flat : (P, 3) uint8 pinhole canvas, already holding the centre-ray colours (changed in place).
    lin, dep : (n,) canvas pixels the centre rays hit (balls excluded) and their depth mm.
    samples : (pixel (m,), sub-ray (m,), depth mm (m,), primitive (m,), ray (m, 3)): every ray of a ball
        patch that hits a ball.
    shade : callable (pixels, depth, primitive, ray) -> (m, 3) uint8 colours.
    n_sub : rays per pixel.

    Returns
    -------
    (pixels (k,), primitive (k,)): the canvas pixels changed and a ball each was changed by.
    """
    pix, sub, sdep, prim, ray = samples
    order = np.argsort(sdep, kind="stable")
    first = order[np.unique(pix[order] * n_sub + sub[order], return_index=True)[1]]  # nearest ball per ray
    pix, sdep, prim, ray = pix[first], sdep[first], prim[first], ray[first]
    seen = sdep < _under_depth(lin, dep, pix)
    pix, sdep, prim, ray = pix[seen], sdep[seen], prim[seen], ray[seen]
    if pix.size == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    col = shade(pix, sdep, prim, ray).astype(np.float64)
    out, inv, count = np.unique(pix, return_inverse=True, return_counts=True)
    total = np.zeros((out.size, 3))
    np.add.at(total, inv, col)
    total += (n_sub - count)[:, None] * flat[out].astype(np.float64)
    flat[out] = np.clip(total / n_sub + 0.5, 0, 255).astype(np.uint8)
    return out, prim[np.unique(inv, return_index=True)[1]]
