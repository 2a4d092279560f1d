"""The mirror ball's shadow on the floor: irradiance on the +Z normal with the ball taken out.

At a floor point p the ball hides the directions d with (P - p) . d > 0 whose line passes within
r of the ball's centre P. The shadowed irradiance is E - sum over hidden map directions of
L(d) max(d_z, 0) dOmega. It is evaluated on a square grid of floor points round the ball's
footprint (5 mm by default) and interpolated bilinearly; outside the grid there is no shadow.

To keep it fast the map is split: its brightest pixels (lamps, sun) keep their exact directions,
the rest is area-averaged to a coarse map, so a lamp's shadow is as sharp as the map allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from probelit.core.envmap import resize_equirect
from probelit.core.types import Rig
from probelit.synth.envs import _grid, floor_irradiance
from probelit.synth.scene import remap_points

_LUMA = np.array([0.2126, 0.7152, 0.0722])


@dataclass(frozen=True)
class FloorIrradiance:
    """Irradiance (3,) on the floor's +Z normal, with the ball's shadow on a grid round it."""

    E: np.ndarray  # (3,) unshadowed irradiance
    grid: np.ndarray | None  # (n, n, 3) float32 shadowed irradiance; None: no shadow
    origin_m: np.ndarray  # (2,) floor point of grid[0, 0] (x, y), metres
    step_m: float

    def at(self, xy: np.ndarray) -> np.ndarray:
        """(N, 3) float32 irradiance at floor points ``xy`` (N, 2)."""
        out = np.broadcast_to(self.E.astype(np.float32), (len(xy), 3))
        if self.grid is None or len(xy) == 0:
            return np.array(out)
        gx = ((xy[:, 0] - self.origin_m[0]) / self.step_m).astype(np.float32)
        gy = ((xy[:, 1] - self.origin_m[1]) / self.step_m).astype(np.float32)
        n = self.grid.shape[0]
        inside = (gx >= 0) & (gx <= n - 1) & (gy >= 0) & (gy <= n - 1)
        out = np.array(out)
        idx = np.flatnonzero(inside)
        if len(idx):
            out[idx] = remap_points(self.grid, gx[idx], gy[idx], cv2.BORDER_REPLICATE)
        return out


def _light_samples(env: np.ndarray, n_bright: int, coarse_height: int):
    """Directions (K, 3) and cosine-weighted energies (K, 3) = L max(d_z, 0) dOmega of the upper
    hemisphere: the ``n_bright`` brightest pixels exactly, the rest area-averaged."""
    h, w = env.shape[:2]
    d, omega = _grid(w, h)
    e = np.asarray(env, np.float64)
    weight = e * (np.maximum(d[..., 2], 0.0) * omega)[..., None]
    lum = (weight @ _LUMA).ravel()
    k = min(n_bright, int(np.count_nonzero(lum > 0)))
    bright = np.argpartition(-lum, k - 1)[:k] if k > 0 else np.zeros(0, np.int64)
    dirs = [d.reshape(-1, 3)[bright]]
    wts = [weight.reshape(-1, 3)[bright]]
    rest = e.copy().reshape(-1, 3)
    rest[bright] = 0.0
    small = resize_equirect(rest.reshape(h, w, 3).astype(np.float32), 2 * coarse_height, coarse_height)
    ds, om = _grid(2 * coarse_height, coarse_height)
    ws = small.astype(np.float64) * (np.maximum(ds[..., 2], 0.0) * om)[..., None]
    keep = (ws @ _LUMA).ravel() > 0
    dirs.append(ds.reshape(-1, 3)[keep])
    wts.append(ws.reshape(-1, 3)[keep])
    return np.concatenate(dirs), np.concatenate(wts)


def ball_shadow_irradiance(env: np.ndarray, rig: Rig, half_extent_m: float = 0.35, step_m: float = 0.005,
                           n_bright: int = 512, coarse_height: int = 16) -> FloorIrradiance:
    """The floor's irradiance with the ball's shadow, on a grid of ``step_m`` spacing covering
    ``half_extent_m`` round the ball's footprint (shadows of lights lower than ~8 degrees fall
    partly outside it and are dropped)."""
    E = floor_irradiance(env)
    P = rig.probe.center_m
    r = float(rig.probe.radius_m)
    n = int(round(2 * half_extent_m / step_m)) + 1
    origin = P[:2] - half_extent_m
    gx, gy = np.meshgrid(origin[0] + step_m * np.arange(n), origin[1] + step_m * np.arange(n))
    # Vector from each floor point to the ball's centre, (M, 3).
    to_ball = np.stack([P[0] - gx.ravel(), P[1] - gy.ravel(), np.full(gx.size, P[2])], -1).astype(np.float32)
    dirs, wts = _light_samples(env, n_bright, coarse_height)
    dirs = dirs.astype(np.float32)
    hidden = np.zeros((len(to_ball), 3), np.float64)
    dist2 = np.sum(to_ball * to_ball, axis=1, keepdims=True)
    r2 = np.float32(r * r)
    for i in range(0, len(dirs), 128):
        dd = dirs[i:i + 128]
        along = to_ball @ dd.T  # (M, k)
        occluded = (along > 0) & (dist2 - along * along < r2)
        hidden += occluded.astype(np.float32) @ wts[i:i + 128].astype(np.float32)
    grid = (E[None, :] - hidden).reshape(n, n, 3)
    return FloorIrradiance(E=E, grid=np.maximum(grid, 0.0).astype(np.float32), origin_m=origin, step_m=step_m)


def no_shadow(env: np.ndarray) -> FloorIrradiance:
    """Unshadowed floor irradiance (the ball casts no shadow)."""
    return FloorIrradiance(E=floor_irradiance(env), grid=None, origin_m=np.zeros(2), step_m=1.0)
