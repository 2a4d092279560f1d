"""Recover the energy that clipping takes out of lamps, from the white paper under the marker.

In one 8-bit frame a lamp clips at 1.0 and the ball shows it far too dim. The paper around the
marker is a diffuse reflector of known albedo (``Rig.paper_albedo``) in the floor plane z = 0,
and it is lit by the whole upper hemisphere, lamps included: its radiance gives the true
irradiance ``E_obs = pi L_paper / albedo`` on +Z. The clipped environment predicts
``E_pred = sum L max(d.z, 0) d_omega``; the difference is put back into the clipped texels of
the upper hemisphere, scaled by a common factor per colour channel.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from probelit.core.envmap import equirect_directions, equirect_solid_angles
from probelit.core.types import Camera, Pose, Rig
from probelit.probe.unwrap import project_c


@lru_cache(maxsize=8)
def paper_ring_points_m(marker_size_m: float, inner: float = 0.08, outer: float = 0.30,
                        n: int = 24) -> np.ndarray:
    """(N, 3) sample points on z = 0 in a square ring around the marker's black square: from
    ``inner`` to ``outer`` times the marker size beyond its edge (the white border)."""
    h = marker_size_m / 2
    a = np.linspace(-h * (1 + 2 * outer), h * (1 + 2 * outer), n)
    X, Y = np.meshgrid(a, a)
    m = np.maximum(np.abs(X), np.abs(Y))
    sel = (m >= h + inner * marker_size_m) & (m <= h + outer * marker_size_m)
    pts = np.stack([X[sel], Y[sel], np.zeros(np.count_nonzero(sel))], axis=1)
    pts.setflags(write=False)
    return pts


def _shadowed(points_m: np.ndarray, center_m: np.ndarray, radius_m: float, light_dirs_m: np.ndarray,
              margin: float = 1.3) -> np.ndarray:
    """(N,) bool: the ball (grown by ``margin``) blocks one of the light directions (K, 3)."""
    if light_dirs_m is None or len(light_dirs_m) == 0:
        return np.zeros(len(points_m), bool)
    rel = center_m[None, None, :] - points_m[:, None, :]  # (N, 1, 3)
    L = np.asarray(light_dirs_m, np.float64)[None]  # (1, K, 3)
    t = np.sum(rel * L, axis=-1)  # along the ray to the light
    dist2 = np.sum(rel * rel, axis=-1) - t * t
    return np.any((t > 0) & (dist2 < (margin * radius_m) ** 2), axis=1)


def paper_irradiance(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose, *,
                     ball_center_px: np.ndarray | None = None, ball_radius_px: float | None = None,
                     light_dirs_m: np.ndarray | None = None, clip_level: float = 0.999,
                     inner: float = 0.08, outer: float = 0.30, min_samples: int = 12) -> tuple[np.ndarray | None, int]:
    """Irradiance (3,) on the floor's +Z from the paper's radiance, in linear camera units, and
    the number of paper samples used; (None, n) when fewer than ``min_samples`` are usable.

    Samples avoid the ball's image (``ball_center_px``/``ball_radius_px``), the ball's shadow
    from ``light_dirs_m`` (K, 3), points outside the frame or facing away, and clipped pixels;
    the robust median of the rest is the paper's radiance.
    """
    pts = paper_ring_points_m(float(rig.marker.size_m), float(inner), float(outer))
    pc = pose.to_camera(pts)
    # The camera must see the paper's front (+Z of M faces the camera).
    if pose.camera_center_m[2] <= 0:
        return None, 0
    keep = pc[:, 2] > 1e-6
    keep &= ~_shadowed(pts, rig.probe.center_m, rig.probe.radius_m, light_dirs_m)
    px = project_c(camera, np.where(keep[:, None], pc, 1.0))
    keep &= (px[:, 0] >= 0) & (px[:, 0] <= camera.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= camera.height - 1)
    if ball_center_px is not None and ball_radius_px is not None:
        keep &= np.linalg.norm(px - np.asarray(ball_center_px)[None], axis=1) > 1.3 * ball_radius_px + 2.0
    if np.count_nonzero(keep) < min_samples:
        return None, int(np.count_nonzero(keep))
    ij = np.rint(px[keep]).astype(np.int64)
    vals = np.asarray(frame_linear_rgb)[ij[:, 1], ij[:, 0]].astype(np.float64)
    vals = vals[np.all(vals < clip_level, axis=1)]
    if len(vals) < min_samples:
        return None, len(vals)
    L = np.median(vals, axis=0)
    return np.pi * L / float(rig.paper_albedo), len(vals)


@lru_cache(maxsize=8)
def upward_weights(width: int, height: int) -> np.ndarray:
    """(H, W) float32 max(d.z, 0) d_omega: the irradiance on +Z is sum(weights * L)."""
    d = equirect_directions(width, height)
    wts = (np.maximum(d[..., 2], 0.0) * equirect_solid_angles(width, height)).astype(np.float32)
    wts.setflags(write=False)
    return wts


def recover_clipped_energy(env: np.ndarray, clipped_rgb: np.ndarray, paper_E: np.ndarray, *,
                           clipped_any: np.ndarray | None = None,
                           max_scale: float = 1e4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale the clipped texels of ``env`` (H, W, 3) so that its +Z irradiance equals
    ``paper_E`` (3,).

    ``clipped_rgb`` (H, W, 3) bool marks, per channel, the texels observed at the clip level
    (``clipped_any`` (H, W), their any-channel mask, saves a pass when the caller has it).
    Only texels above the horizon change. Returns the new map, the per-channel factor applied to
    those texels (1 where nothing is missing or nothing is clipped in the upper hemisphere), and
    the irradiance the map predicted before. The factor never lowers a texel: a prediction above
    ``paper_E`` is left as it is.
    """
    h, w = env.shape[:2]
    env = np.ascontiguousarray(env, np.float32)
    wts = upward_weights(w, h)
    E_pred = (wts.reshape(1, -1) @ env.reshape(-1, 3)).astype(np.float64)[0]
    if clipped_any is None:
        clipped_any = clipped_rgb.reshape(-1, 3).any(axis=1).reshape(h, w)
    # Clipped lamps are few texels: work on those only.
    idx = np.flatnonzero(clipped_any & (wts > 0))
    scale = np.ones(3)
    if not len(idx):
        return env, scale, E_pred
    flat = env.reshape(-1, 3)
    part = flat[idx] * clipped_rgb.reshape(-1, 3)[idx]  # per channel: only the clipped channels
    C = (wts.reshape(-1)[idx] @ part).astype(np.float64)
    missing = np.asarray(paper_E, np.float64) - E_pred
    scale = np.where((C > 1e-12) & (missing > 0), 1.0 + missing / np.maximum(C, 1e-12), 1.0)
    scale = np.clip(scale, 1.0, max_scale)
    if np.all(scale == 1.0):
        return env, scale, E_pred
    out = env.copy()
    out.reshape(-1, 3)[idx] += part * (scale - 1.0).astype(np.float32)
    return out, scale, E_pred
