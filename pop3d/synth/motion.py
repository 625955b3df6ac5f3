"""Pigeon-like ground motion, continuous in time.

A behaviour state machine (walk, stand, turn in place, peck bouts) with collision
avoidance (other birds, walls, obstacles) is integrated at 100 Hz; the trunk path
is then resampled on a 400 Hz grid and smoothed. Head bobbing follows the walking
distance: the head holds still in the world for 70 % of each stride and thrusts
forward in the rest. Pecks lower and pitch the head to the floor. Head scanning
and small rolls are smooth noise.

The motion is *defined* as linear interpolation of these scalar tracks on the
400 Hz grid, so poses can be evaluated at any time (mo-cap samples, the true
video exposure times) from one definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .birds import HEAD, TRUNK, TRUNK_HEIGHT
from .rig import ARENA, Arena

__all__ = ["Motion", "simulate_motion", "euler_zyx"]

_DT = 0.01
_FINE = 400.0
_STATES = ("stand", "walk", "turn", "peck")
_P_NEXT = np.array([0.2, 0.45, 0.15, 0.2])
_DURATION = ((0.8, 2.5), (1.5, 4.5), (0.5, 1.2), (1.0, 2.5))
_SCALARS = ("x", "y", "z", "yaw", "pitch", "roll", "hu", "hl", "hh", "hyaw", "hpitch", "hroll")


def euler_zyx(yaw, pitch, roll) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``; positive pitch lowers the +x axis.

    Parameters
    ----------
    yaw, pitch, roll : (...) float, radians.

    Returns
    -------
    (..., 3, 3) float64
    """
    ca, sa = np.cos(yaw), np.sin(yaw)
    cb, sb = np.cos(pitch), np.sin(pitch)
    cc, sc = np.cos(roll), np.sin(roll)
    return np.stack([
        np.stack([ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc], -1),
        np.stack([sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc], -1),
        np.stack([-sb, cb * sc, cb * cc], -1)], -2)


@dataclass
class Motion:
    """Scalar motion tracks of B birds on a fine time grid.

    Attributes
    ----------
    t : (N,) float64
        Grid times, s (mo-cap clock).
    tracks : dict of str -> (N, B) float64
        Trunk position ``x, y, z`` (mm), ``yaw, pitch, roll`` (rad); head offset in
        the heading frame ``hu, hl, hh`` (mm) and head angles relative to the
        heading ``hyaw, hpitch, hroll`` (rad).
    roles : list of str
        (NB,) role of each rigid body.
    pecks : list of (int, float)
        (bird, peck start time) events.
    """

    t: np.ndarray
    tracks: dict
    roles: list
    pecks: list

    @property
    def n_birds(self) -> int:
        """B."""
        return self.tracks["x"].shape[1]

    def sample(self, times) -> dict:
        """Tracks at arbitrary times: dict of (n, B) float64."""
        t = np.asarray(times, dtype=np.float64)
        pos = np.clip((t - self.t[0]) * _FINE, 0, self.t.size - 1)
        i0 = np.minimum(np.floor(pos).astype(np.intp), self.t.size - 2)
        w = (pos - i0)[:, None]
        return {k: v[i0] * (1 - w) + v[i0 + 1] * w for k, v in self.tracks.items()}

    def poses(self, times) -> tuple[np.ndarray, np.ndarray]:
        """True poses of every rigid body (body frame -> world).

        Parameters
        ----------
        times : (n,) float, s.

        Returns
        -------
        R : (n, B, NB, 3, 3) float64
        t : (n, B, NB, 3) float64, world mm.
        """
        s = self.sample(times)
        Rt = euler_zyx(s["yaw"], s["pitch"], s["roll"])
        tt = np.stack([s["x"], s["y"], s["z"]], -1)
        Rh = euler_zyx(s["yaw"] + s["hyaw"], s["hpitch"], s["hroll"])
        heading = euler_zyx(s["yaw"], 0 * s["yaw"], 0 * s["yaw"])
        th = tt + np.einsum("nbij,nbj->nbi", heading, np.stack([s["hu"], s["hl"], s["hh"]], -1))
        Rs, ts, n_extra = [], [], 0
        for role in self.roles:
            if role == TRUNK:
                Rs.append(Rt), ts.append(tt)
            elif role == HEAD:
                Rs.append(Rh), ts.append(th)
            else:
                off = np.array([-70.0 - 40.0 * n_extra, 25.0 * (-1) ** n_extra, -30.0])
                Rs.append(Rt), ts.append(tt + Rt @ off)
                n_extra += 1
        return np.stack(Rs, axis=2), np.stack(ts, axis=2)


def _initial_positions(n, arena, obstacles, rng, margin=400.0, min_gap=450.0):
    pts = []
    for _ in range(20000):
        p = np.array([rng.uniform(arena.x_range[0] + margin, arena.x_range[1] - margin),
                      rng.uniform(arena.y_range[0] + margin, arena.y_range[1] - margin)])
        others = pts + [o[:2] for o in obstacles]
        if all(np.linalg.norm(p - q) >= min_gap for q in others):
            pts.append(p)
            if len(pts) == n:
                return np.array(pts)
    raise RuntimeError(f"cannot place {n} birds in the arena")


def _repulsion(pos, arena, obstacles, r_bird=450.0, r_wall=350.0):
    d = pos[:, None, :] - pos[None, :, :]
    dist = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(dist, np.inf)
    w = np.clip((r_bird - dist) / r_bird, 0, None)
    rep = np.sum(d / dist[..., None] * w[..., None], axis=1)
    for (x, y, r) in obstacles:
        v = pos - [x, y]
        dd = np.linalg.norm(v, axis=-1, keepdims=True)
        rep += v / dd * np.clip((r + 250.0 - dd) / 250.0, 0, None)
    lo = np.array([arena.x_range[0], arena.y_range[0]])
    hi = np.array([arena.x_range[1], arena.y_range[1]])
    rep += np.clip((r_wall - (pos - lo)) / r_wall, 0, None)
    rep -= np.clip((r_wall - (hi - pos)) / r_wall, 0, None)
    return rep, dist


def _new_states(idx, t, state, timer, tgt_speed, tgt_rate, pecks, rng):
    for b in idx:
        s = int(rng.choice(4, p=_P_NEXT))
        lo, hi = _DURATION[s]
        dur = rng.uniform(lo, hi)
        state[b], timer[b] = s, dur
        tgt_speed[b] = (0.0, rng.uniform(150, 320), 30.0, rng.uniform(0, 30))[s]
        tgt_rate[b] = rng.choice([-1, 1]) * rng.uniform(1.5, 3.0) if s == 2 else 0.0
        if s == 3:
            tp = t + rng.uniform(0.1, 0.3)
            while tp < t + dur - 0.35:
                pecks.append((int(b), float(tp)))
                tp += rng.uniform(0.45, 0.75)


def _integrate(n_birds, duration, arena, obstacles, rng):
    n = int(np.ceil(duration / _DT)) + 2
    pos = _initial_positions(n_birds, arena, obstacles, rng)
    yaw = rng.uniform(-np.pi, np.pi, n_birds)
    speed, rate = np.zeros(n_birds), np.zeros(n_birds)
    state, timer = np.zeros(n_birds, int), np.zeros(n_birds)
    tgt_speed, tgt_rate, wander = np.zeros(n_birds), np.zeros(n_birds), np.zeros(n_birds)
    hist = np.zeros((n, n_birds, 4))
    pecks: list = []
    lo = np.array([arena.x_range[0], arena.y_range[0]]) + 150.0
    hi = np.array([arena.x_range[1], arena.y_range[1]]) - 150.0
    for i in range(n):
        expired = np.flatnonzero(timer <= 0)
        if expired.size:
            _new_states(expired, i * _DT, state, timer, tgt_speed, tgt_rate, pecks, rng)
        rep, dist = _repulsion(pos, arena, obstacles)
        head = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        want = head + 2.5 * rep
        steer = np.angle(np.exp(1j * (np.arctan2(want[:, 1], want[:, 0]) - yaw)))
        wander += -wander * _DT / 0.8 + rng.normal(0, 0.6, n_birds) * np.sqrt(_DT)
        moving = state == 1
        cmd_rate = np.where(moving, np.clip(3.0 * steer, -3, 3) + wander, tgt_rate)
        ahead = (dist < 380) & (np.einsum("bd,bjd->bj", head, -(pos[:, None] - pos[None])) > 0)
        cmd_speed = np.where(ahead.any(axis=1), 0.2, 1.0) * tgt_speed
        speed += (cmd_speed - speed) * _DT / 0.25
        rate += (cmd_rate - rate) * _DT / 0.15
        yaw = yaw + rate * _DT
        pos = np.clip(pos + speed[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], -1) * _DT, lo, hi)
        close = dist < 280.0
        if close.any():
            d = pos[:, None] - pos[None]
            push = np.sum(np.where(close[..., None], d / np.maximum(dist, 1)[..., None], 0), axis=1)
            pos = np.clip(pos + push * 2.0, lo, hi)
        timer -= _DT
        hist[i] = np.stack([pos[:, 0], pos[:, 1], yaw, (state == 3).astype(float)], -1)
    return hist, pecks


def _smooth_noise(n, b, sigma, rng):
    z = gaussian_filter1d(rng.normal(size=(n, b)), sigma, axis=0, mode="nearest")
    return z / max(np.std(z), 1e-9)


def simulate_motion(n_birds: int, duration: float, rng: np.random.Generator, roles: list,
                    scales, arena: Arena = ARENA, obstacles=()) -> Motion:
    """Simulate the birds of a session.

    Parameters
    ----------
    n_birds : int
        B (1-10 tested; more fit if the arena allows).
    duration : float
        Seconds of motion from t = 0 (mo-cap clock).
    rng : numpy Generator
    roles : list of str
        Role of each rigid body (:func:`pop3d.synth.birds.body_roles`).
    scales : (B,) float
        Body size factors.
    arena : Arena
    obstacles : sequence of (x, y, radius)
        Floor obstacles to avoid (the sync box), mm.

    Returns
    -------
    Motion
    """
    hist, pecks = _integrate(n_birds, duration, arena, list(obstacles), rng)
    t100 = np.arange(hist.shape[0]) * _DT
    t = np.arange(0.0, t100[-1], 1.0 / _FINE)
    sm = lambda v, s: gaussian_filter1d(v, s, axis=0, mode="nearest")  # noqa: E731
    up = lambda v: np.stack([np.interp(t, t100, v[:, b]) for b in range(n_birds)], -1)  # noqa: E731
    x, y = sm(up(hist[..., 0]), 6), sm(up(hist[..., 1]), 6)
    yaw = sm(up(np.unwrap(hist[..., 2], axis=0)), 6)
    step = np.hypot(np.diff(x, axis=0, prepend=x[:1]), np.diff(y, axis=0, prepend=y[:1]))
    walk = np.clip(sm(step * _FINE, 20) / 200.0, 0, 1)
    stride = 55.0 * np.asarray(scales)
    phi = np.mod(np.cumsum(step, axis=0) / stride, 1.0)
    hold = 0.7
    th = np.clip((phi - hold) / (1 - hold), 0, 1)
    bob = np.where(phi < hold, hold * stride * (0.5 - phi / hold),
                   hold * stride * (-0.5 + th * th * (3 - 2 * th)))
    q = np.clip(sm(up(hist[..., 3]), 40), 0, 1)
    w = np.zeros_like(x)
    for b, tp in pecks:
        m = (t >= tp) & (t < tp + 0.32)
        w[m, b] = np.sin(np.pi * (t[m] - tp) / 0.32) ** 2
    w *= q > 0.05
    s = np.asarray(scales)[None, :]
    tracks = {
        "x": x, "y": y, "yaw": yaw,
        "z": TRUNK_HEIGHT * s - 10 * q - 8 * w + 2 * np.sin(4 * np.pi * phi) * walk,
        "pitch": 0.05 + 0.25 * q + 0.15 * w,
        "roll": 0.05 * np.sin(2 * np.pi * phi) * walk,
        "hu": (95 + bob * walk / s + 25 * q + 30 * w) * s,
        "hl": 3.0 * _smooth_noise(t.size, n_birds, 120, rng),
        "hh": (52 + 3 * np.sin(2 * np.pi * phi) * walk - 40 * q - 120 * w) * s,
        "hyaw": 0.35 * _smooth_noise(t.size, n_birds, 160, rng) * (1 - 0.7 * walk) * (1 - q),
        "hpitch": 0.1 + 0.45 * q + 0.85 * w + 0.05 * _smooth_noise(t.size, n_birds, 100, rng),
        "hroll": 0.06 * _smooth_noise(t.size, n_birds, 140, rng),
    }
    return Motion(t, {k: tracks[k] for k in _SCALARS}, list(roles), pecks)
