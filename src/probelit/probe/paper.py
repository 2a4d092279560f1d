"""Recover the energy that clipping takes out of lamps, from the white paper under the marker.

In one 8-bit frame a lamp clips at 1.0 and the ball shows it far too dim. The paper around the
marker is a diffuse reflector of known albedo (``Rig.paper_albedo``) in the floor plane z = 0,
and it is lit by the whole upper hemisphere, lamps included: its radiance gives the true
irradiance ``E_obs = pi L_paper / albedo`` on +Z. The clipped environment predicts
``E_pred = sum L max(d.z, 0) d_omega``; the difference is put back into the clipped texels of
the upper hemisphere. How it splits between several clipped regions (a lamp, a window, the
sky) is read off the ball's own shadow on the paper where it can be seen (a light's share of the
floor's irradiance is how dark the ball's shadow from it is), else from a size prior (small
regions are lamps, far over the clip level; large ones windows or sky, a little over it).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from probelit.core.color import luminance
from probelit.core.envmap import equirect_directions, equirect_solid_angles
from probelit.core.types import Camera, Pose, Rig
from probelit.probe.robust import median0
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
    rel = np.asarray(center_m, np.float64)[None] - points_m  # (N, 3) point -> ball centre
    t = rel @ np.asarray(light_dirs_m, np.float64).T  # (N, K) along the ray to each light
    dist2 = (rel * rel).sum(1)[:, None] - t * t  # (N, K) squared distance of the centre from the ray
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
    L = median0(vals)
    return np.pi * L / float(rig.paper_albedo), len(vals)


@lru_cache(maxsize=8)
def _map_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Read-only flat (H*W, 3) directions and (H*W,) solid angles of an equirect map."""
    d = equirect_directions(width, height).reshape(-1, 3)
    sa = equirect_solid_angles(width, height).reshape(-1).astype(np.float64)
    d.setflags(write=False)
    sa.setflags(write=False)
    return d, sa


_DISC_UV = np.stack(np.meshgrid(np.linspace(-0.7, 0.7, 7), np.linspace(-0.7, 0.7, 7)), -1).reshape(-1, 2)
_DISC_UV = _DISC_UV[np.sum(_DISC_UV**2, 1) <= 0.7**2]  # sample offsets inside the shadow, in radii


@lru_cache(maxsize=8)
def upward_weights(width: int, height: int) -> np.ndarray:
    """(H, W) float32 max(d.z, 0) d_omega: the irradiance on +Z is sum(weights * L)."""
    d = equirect_directions(width, height)
    wts = (np.maximum(d[..., 2], 0.0) * equirect_solid_angles(width, height)).astype(np.float32)
    wts.setflags(write=False)
    return wts


@lru_cache(maxsize=8)
def _upper_row_count(width: int, height: int) -> int:
    """Number of leading rows of :func:`upward_weights` that are > 0 (those above the horizon)."""
    return int(np.count_nonzero(upward_weights(width, height)[:, 0] > 0))


def clipped_components(clipped_any: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected regions of a clipped mask on an equirect map, joined across the azimuth seam.

    Returns (count, labels (H, W) int32 with 0 = not clipped, 1..count the regions).
    """
    import cv2

    n, labels = cv2.connectedComponents(clipped_any.astype(np.uint8), connectivity=8)
    if n <= 2:
        return n - 1, labels
    # The first and last columns are neighbours: union the labels that meet there.
    parent = np.arange(n)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    left, right = labels[:, 0], labels[:, -1]
    both = (left > 0) & (right > 0)
    if not both.any():  # nothing meets across the seam (most frames): the labels stand
        return n - 1, labels
    for a, b in set(zip(left[both].tolist(), right[both].tolist())):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(i) for i in range(n)])
    # Renumber the roots 0, 1, 2, ... in order (as np.unique's inverse; each root is its own root).
    compact = np.cumsum(roots == np.arange(n)) - 1
    return int(compact[-1]), compact[roots][labels].astype(np.int32)


def ball_shadow_shares(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose,
                       directions_m: np.ndarray, open_radiance: np.ndarray, *,
                       ball_center_px: np.ndarray | None = None, ball_radius_px: float | None = None,
                       min_elevation_deg: float = 12.0, reach_m: float = 0.08,
                       min_samples: int = 4) -> list[float | None]:
    """Shares of the floor's irradiance from lights along K unit directions (K, 3) in M, read
    off the mirror ball's own shadow on the paper: a list of K shares, None where not seen.

    A small light behind the ball puts the paper inside the ball's shadow (an ellipse round the
    point where the line from the ball's centre along -direction meets z = 0) in the dark by
    exactly that light's share: share = 1 - L_shadow / L_open, with ``open_radiance`` (3,) the
    unshadowed paper. Samples must lie on the paper near the ball (within ``reach_m`` of its
    foot), off the marker's black square, in the frame and not behind the ball's image.

    All K shadow discs' samples (K, S) are transformed and projected in one call each (a
    frame's clipped regions are looked up together: per-call overhead dominates the work), and
    the shares are fitted jointly, so that overlapping shadows are not counted twice.
    """
    K = len(directions_m)
    out: list[float | None] = [None] * K
    L_open = float(luminance(np.asarray(open_radiance, np.float32)))
    d = np.asarray(directions_m, np.float64).reshape(K, 3)
    look = np.flatnonzero(d[:, 2] >= np.sin(np.radians(min_elevation_deg)))
    if len(look) == 0 or L_open <= 0:
        return out
    d = d[look]  # (J, 3) directions high enough to cast a shadow near the ball
    c, r = rig.probe.center_m, float(rig.probe.radius_m)
    centre = c[None] - d * (c[2] / d[:, 2:3])  # (J, 3) shadow centres on z = 0
    horiz = d[:, :2] / np.maximum(np.linalg.norm(d[:, :2], axis=1, keepdims=True), 1e-9)
    a = np.stack([horiz[:, 0], horiz[:, 1], np.zeros(len(d))], 1)  # (J, 3) along the shadow's long axis
    b = np.stack([-horiz[:, 1], horiz[:, 0], np.zeros(len(d))], 1)  # (J, 3) across it
    # (J, S, 3) samples inside each shadow ellipse (stretched by 1 / d.z along a)
    u, v = _DISC_UV[None, :, :1], _DISC_UV[None, :, 1:]  # (1, S, 1) offsets in radii
    pts = centre[:, None] + r * (u * a[:, None] / d[:, None, 2:3] + v * b[:, None])
    half = rig.marker.size_m / 2 + 0.004
    keep = ~((np.abs(pts[..., 0]) < half) & (np.abs(pts[..., 1]) < half))  # off the black square
    keep &= np.linalg.norm(pts[..., :2] - c[:2], axis=-1) < reach_m
    pc = pose.to_camera(pts)
    keep &= pc[..., 2] > 1e-6
    px = project_c(camera, np.where(keep[..., None], pc, 1.0))  # (J, S, 2)
    keep &= (px[..., 0] >= 0) & (px[..., 0] <= camera.width - 1) & (px[..., 1] >= 0) & (px[..., 1] <= camera.height - 1)
    if ball_center_px is not None and ball_radius_px is not None:
        keep &= np.linalg.norm(px - np.asarray(ball_center_px), axis=-1) > 1.15 * ball_radius_px + 1.0
    counts = keep.sum(1)
    if not (counts >= min_samples).any():
        return out
    ij = np.rint(px[keep]).astype(np.int64)  # (N, 2) kept samples, direction by direction
    lum = luminance(np.asarray(frame_linear_rgb)[ij[:, 1], ij[:, 0]].astype(np.float32))  # (N,) float32
    darkness = np.clip(1.0 - lum.astype(np.float64) / L_open, 0.0, 1.0)
    # Shadows of lights a few tens of degrees apart overlap: a sample may sit in several. Its
    # darkness is the sum of the shares of the lights the ball hides from it, so the shares
    # come from one non-negative least-squares fit over all samples (A[s, j]: sample s lies in
    # the shadow of direction j).
    from scipy.optimize import nnls

    rel = c[None] - pts[keep]  # (N, 3) from each sample to the ball's centre
    t = rel @ d.T  # (N, J) along each direction
    dist2 = np.sum(rel * rel, axis=1, keepdims=True) - t * t
    A = ((t > 0) & (dist2 < r * r)).astype(np.float64)
    shares, _ = nnls(A, darkness)
    for j, k in enumerate(look.tolist()):
        if counts[j] >= min_samples:
            out[k] = float(np.clip(shares[j], 0.0, 1.0))
    return out


def _region_directions(dirs: np.ndarray, sa: np.ndarray, lab: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) unit solid-angle-weighted mean directions of n regions, from texel directions
    ``dirs`` (N, 3), solid angles ``sa`` (N,) and region labels ``lab`` (N,) in 0..n-1 (one
    bincount per axis rather than a mask per region)."""
    sums = np.stack([np.bincount(lab, dirs[:, i] * sa, minlength=n) for i in range(3)], 1)
    return sums / np.maximum(np.linalg.norm(sums, axis=1, keepdims=True), 1e-12)


def recover_clipped_energy(env: np.ndarray, clipped_rgb: np.ndarray, paper_E: np.ndarray, *,
                           clipped_any: np.ndarray | None = None, size_prior: float = 2.0,
                           min_region_sr: float = 0.01, shadow_shares=None,
                           max_scale: float = 1e5, partial_max_gain: float = 1.0
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Put the energy that clipping took back into the clipped texels of ``env`` (H, W, 3), so
    that its +Z irradiance equals ``paper_E`` (3,).

    ``clipped_rgb`` (H, W, 3) bool marks, per channel, the texels observed at the clip level
    (``clipped_any`` (H, W), their any-channel mask, saves a pass when the caller has it).
    Only texels above the horizon change, and a texel is never lowered.

    The paper gives the total that is missing, one number per channel; how it splits between
    several clipped regions (a lamp, a window, the sky) is decided per connected region c:
    - measured, where ``shadow_shares(directions (K, 3)) -> K shares or None`` (e.g. the
      ball's shadow on the paper, :func:`ball_shadow_shares`) says what share of the floor's
      irradiance the light in each looked-up region's direction gives (ignored when together
      they explain less than a tenth of what is missing: then the shadows were not seen);
      what the measured regions leave goes to the others;
    - otherwise by a size prior: small regions are lamps or the sun, far over the clip level,
      large ones windows or sky, a little over it. Region c is raised in proportion to
      (omega_ref / omega_c) ** ``size_prior`` (regions under ``min_region_sr`` count as that
      size), times its mean d_z squared (a horizon region would need an absurd radiance),
      sharing what the measured regions leave.
    A texel clipped in one or two channels only, the others under the clip level, is only a
    little over it (a bright sky, a tinted wall): its clipped channels are raised by at most
    ``partial_max_gain`` (x 2 by default), and what that leaves of a channel goes to the
    texels clipped in all three, so that the lamp keeps its colour instead of a blue or yellow
    blob appearing beside it.
    One factor per channel then makes the map's +Z irradiance match the paper exactly.

    Returns the new map, the mean factor applied to the clipped texels per channel (1 where
    nothing is missing or nothing is clipped in the upper hemisphere), and the irradiance the
    map predicted before.
    """
    h, w = env.shape[:2]
    env = np.ascontiguousarray(env, np.float32)
    wts = upward_weights(w, h)
    # Only the rows above the horizon (a prefix: d.z falls with the row) carry weight; working
    # on them alone halves the work and leaves the flat texel indices unchanged.
    hu = _upper_row_count(w, h)
    E_pred = (wts[:hu].reshape(1, -1) @ env[:hu].reshape(-1, 3)).astype(np.float64)[0]
    if clipped_any is None:
        clipped_any = clipped_rgb[:hu].reshape(-1, 3).any(axis=1).reshape(hu, w)
    upper = np.ascontiguousarray(clipped_any[:hu])  # (hu, W) bool clipped above the horizon
    scale = np.ones(3)
    missing = np.asarray(paper_E, np.float64) - E_pred
    if not upper.any() or np.all(missing <= 0):
        return env, scale, E_pred
    n, labels = clipped_components(upper)
    idx = np.flatnonzero(upper)  # (N,) flat texel indices (np.take below: cheaper than [idx])
    lab = labels.reshape(-1).take(idx) - 1
    grid_dirs, grid_sa = _map_grid(w, h)
    sa = grid_sa.take(idx)
    wflat = wts.reshape(-1).take(idx).astype(np.float64)
    # (N, 3) the clipped channels of the clipped texels (0 in the channels that did not clip)
    part = (env.reshape(-1, 3).take(idx, axis=0) * clipped_rgb.reshape(-1, 3).take(idx, axis=0)).astype(np.float64)
    part_irr = np.bincount(lab, wflat * luminance(part.astype(np.float32)), minlength=n)
    omega = np.bincount(lab, sa, minlength=n)
    # extra: the +Z irradiance (luminance) each region is to add
    prior = (max(omega.min(), min_region_sr) / np.maximum(omega, min_region_sr)) ** float(size_prior)
    # ...and high regions over low ones: light near the horizon gives the floor little, so a
    # horizon region made to carry the missing floor light would need an absurd radiance.
    mean_cos = np.bincount(lab, wflat, minlength=n) / np.maximum(omega, 1e-12)
    prior = prior * mean_cos ** 2
    prior_irr = prior * part_irr
    missing_lum = float(luminance(np.maximum(missing, 0).astype(np.float32)))
    E_lum = float(luminance(np.asarray(paper_E, np.float32)))
    extra = np.full(n, np.nan)
    if shadow_shares is not None:
        looks = np.argsort(-omega)[:8]  # the largest regions, at most 8 looks
        dvecs = _region_directions(grid_dirs.take(idx, axis=0), sa, lab, n)[looks]  # (<= 8, 3)
        shares = shadow_shares(dvecs)
        for c, share in zip(looks.tolist(), shares):
            if share is not None:
                extra[c] = max(share * E_lum - part_irr[c], 0.0)
    if np.nansum(extra) < 0.1 * missing_lum:
        # the measured shadows explain next to nothing: they were not seen, use the prior
        extra[:] = np.nan
    measured = np.isfinite(extra)
    rest = max(missing_lum - float(np.nansum(extra)), 0.0)
    if (~measured).any():
        p = prior_irr[~measured]
        extra[~measured] = rest * p / max(p.sum(), 1e-12)
    g = extra / np.maximum(part_irr, 1e-12)  # per-region factor on its clipped texels (minus one)
    g_t = g[lab]  # per texel
    Wk = wflat * g_t
    C = Wk @ part  # irradiance a unit k adds, per channel
    C_plain = wflat @ part
    k = np.where((C > 1e-12) & (missing > 0), missing / np.maximum(C, 1e-12), 0.0)
    gain = np.minimum(g_t[:, None] * k[None, :], max_scale - 1.0)  # per texel and channel
    full = clipped_rgb.reshape(-1, 3).take(idx, axis=0).all(axis=1)
    if full.any() and not full.all():
        gain[~full] = np.minimum(gain[~full], partial_max_gain)
        Wt = wflat[:, None] * part  # (N, 3) irradiance per unit gain, per texel and channel
        short = missing - (Wt * gain).sum(0)
        cap_full = (Wt[full] * gain[full]).sum(0)
        plain_full = Wt[full].sum(0)
        more = np.where((short > 0) & (cap_full > 1e-12), short / np.maximum(cap_full, 1e-12), 0.0)
        flat = np.where((short > 0) & (cap_full <= 1e-12) & (plain_full > 1e-12),
                        short / np.maximum(plain_full, 1e-12), 0.0)  # no gain there yet: an even one
        gain[full] = np.minimum(gain[full] * (1.0 + more[None, :]) + flat[None, :], max_scale - 1.0)
        C = (Wt * gain).sum(0)
        k = np.ones(3)  # C now holds what the gains add; the scale below reads it per channel
    out = env.copy()
    out.reshape(-1, 3)[idx] += (part * gain).astype(np.float32)
    scale = np.where(C_plain > 1e-12, 1.0 + k * C / np.maximum(C_plain, 1e-12), 1.0)
    return out, scale, E_pred
