"""Recover the energy that clipping takes out of lamps, from the white paper under the marker.

In one 8-bit frame a lamp clips at 1.0 and the ball shows it far too dim. The paper around the
marker is a diffuse reflector of known albedo (``Rig.paper_albedo``) in the floor plane z = 0,
and it is lit by the whole upper hemisphere, lamps included: its radiance gives the true
irradiance ``E_obs = pi L_paper / albedo`` on +Z. The clipped environment predicts
``E_pred = sum L max(d.z, 0) d_omega``; the difference is put back into the clipped texels of
the upper hemisphere. How it splits between several clipped regions (a lamp, a window, the
sky) is read off the ball's own shadow on the paper where it can be seen (a light's share of the
floor's irradiance is how dark the ball's shadow from it is, per channel, less the known sky the
ball hides along with it), else from a size prior (small regions are lamps, far over the clip
level; large ones windows or sky, a little over it). A clipped region with several cores (a
lamp whose glow runs into the sun's, a lamp joined to a broad bright sky) is split into one
region per core first.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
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
    return _hidden_by_ball(rel, np.asarray(light_dirs_m, np.float64), margin * radius_m).any(axis=1)


def paper_irradiance(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose, *,
                     ball_center_px: np.ndarray | None = None, ball_radius_px: float | None = None,
                     light_dirs_m: np.ndarray | None = None, clip_level: float = 0.999,
                     inner: float = 0.08, outer: float = 0.30, min_samples: int = 12,
                     compiled: bool = True) -> tuple[np.ndarray | None, int]:
    """Irradiance (3,) on the floor's +Z from the paper's radiance, in linear camera units, and
    the number of paper samples used; (None, n) when fewer than ``min_samples`` are usable.

    Samples avoid the ball's image (``ball_center_px``/``ball_radius_px``), the ball's shadow
    from ``light_dirs_m`` (K, 3), points outside the frame or facing away, and clipped pixels;
    the robust median of the rest is the paper's radiance. ``compiled``: the samples by
    :func:`probelit.probe.recovery_kernels.paper_samples` where the camera has no distortion.
    """
    pts = paper_ring_points_m(float(rig.marker.size_m), float(inner), float(outer))
    # The camera must see the paper's front (+Z of M faces the camera).
    if pose.camera_center_m[2] <= 0:
        return None, 0
    if compiled and not camera.has_distortion:
        from probelit.probe.recovery_kernels import paper_samples

        dirs = np.zeros((0, 3)) if light_dirs_m is None else np.ascontiguousarray(light_dirs_m, np.float64).reshape(-1, 3)
        ball_min = -1.0 if ball_center_px is None or ball_radius_px is None else 1.3 * ball_radius_px + 2.0
        bc = (0.0, 0.0) if ball_center_px is None else ball_center_px
        vals, n_in = paper_samples(pts, np.asarray(rig.probe.center_m, np.float64), float(rig.probe.radius_m), 1.3,
                                   dirs, pose.R, pose.t, camera.K, camera.width, camera.height, float(bc[0]),
                                   float(bc[1]), float(ball_min), np.asarray(frame_linear_rgb, np.float32),
                                   float(clip_level))
        if n_in < min_samples:
            return None, int(n_in)
        if len(vals) < min_samples:
            return None, len(vals)
        return np.pi * median0(vals) / float(rig.paper_albedo), len(vals)
    pc = pose.to_camera(pts)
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
# sparser offsets round the shadows of a wide region's parts, read for the point search only
_PART_UV = np.stack(np.meshgrid(np.linspace(-0.7, 0.7, 5), np.linspace(-0.7, 0.7, 5)), -1).reshape(-1, 2)
_PART_UV = np.ascontiguousarray(_PART_UV[np.sum(_PART_UV**2, 1) <= 0.7**2 + 1e-9])
# no parts (directions, weights, light of each): each light a point along its direction
_NO_PARTS = (np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))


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


@lru_cache(maxsize=4)
def _coarse_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Read-only (N, 3) directions and (N,) max(d.z, 0) d_omega of the upper-hemisphere texels
    of a ``width`` x ``height`` equirect map (N = width * height / 2)."""
    d = equirect_directions(width, height)[: height // 2].reshape(-1, 3).astype(np.float64)
    w = upward_weights(width, height)[: height // 2].reshape(-1).astype(np.float64)
    d.setflags(write=False)
    w.setflags(write=False)
    return d, w


def hidden_irradiance(known_upper: np.ndarray, directions_m: np.ndarray, distances_m: np.ndarray,
                      radius_m: float, compiled: bool = True) -> np.ndarray:
    """(J, 3) irradiance on the floor's +Z that the ball hides from J floor points, each seen
    along ``directions_m`` (J, 3) unit from the point towards the ball's centre at
    ``distances_m`` (J,) metres, coming from the upper half ``known_upper`` (h/2, w, 3) of an
    equirect map (a coarse one, e.g. 64 x 32: the ball hides a cone tens of degrees wide).

    The ball hides a cone of half-angle asin(r / D) round the direction to its centre.
    ``compiled``: :func:`probelit.probe.recovery_kernels.hidden_known_irradiance`."""
    known, dirs, wts = _known_texels(known_upper)
    if compiled:
        from probelit.probe.recovery_kernels import hidden_known_irradiance

        return hidden_known_irradiance(known, dirs, wts, np.ascontiguousarray(directions_m, np.float64),
                                       np.ascontiguousarray(distances_m, np.float64), float(radius_m))
    L = np.asarray(known_upper, np.float64).reshape(-1, 3) * wts[:, None]  # (N, 3)
    cos_half = np.sqrt(np.clip(1.0 - (radius_m / np.maximum(distances_m, radius_m)) ** 2, 0.0, 1.0))
    inside = (np.asarray(directions_m, np.float64) @ dirs.T) > cos_half[:, None]  # (J, N)
    return inside.astype(np.float64) @ L


def _hidden_by_ball(rel: np.ndarray, directions: np.ndarray, radius_m: float) -> np.ndarray:
    """(N, P) float64 1 where the ball (centre at ``rel`` (N, 3) from each of N floor points,
    radius ``radius_m``) hides the unit direction (P, 3) from the point, else 0."""
    t = rel @ directions.T  # (N, P) along each direction
    dist2 = np.sum(rel * rel, axis=1, keepdims=True) - t * t
    return ((t > 0) & (dist2 < radius_m * radius_m)).astype(np.float64)


def _nnls3(A: np.ndarray, B: np.ndarray, compiled: bool = True) -> np.ndarray:
    """(J, 3) non-negative least-squares solutions of A x = B[:, c] (A (N, J), B (N, 3)).

    Where the unconstrained least-squares solution of a channel is non-negative it is the NNLS
    solution; that is the common case here (each light darkens its own shadow), and one small
    solve for the three channels costs far less than an NNLS call. Other channels go to NNLS.
    ``compiled``: :func:`probelit.probe.recovery_kernels.nonneg_least_squares3` (the same solutions;
    scipy's NNLS is the reference)."""
    if compiled:
        from probelit.probe.recovery_kernels import nonneg_least_squares3

        return nonneg_least_squares3(np.ascontiguousarray(A, np.float64), np.ascontiguousarray(B, np.float64))
    J = A.shape[1]
    G = A.T @ A
    x = np.linalg.solve(G + 1e-9 * max(float(np.trace(G)) / J, 1e-12) * np.eye(J), A.T @ B)  # (J, 3)
    bad = np.flatnonzero((x < 0).any(0))
    if len(bad):
        from scipy.optimize import nnls

        for ch in bad.tolist():
            x[:, ch] = nnls(A, B[:, ch])[0]
    return x


def ball_shadow_shares(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose,
                       directions_m: np.ndarray, open_radiance: np.ndarray, *,
                       ball_center_px: np.ndarray | None = None, ball_radius_px: float | None = None,
                       known_upper: np.ndarray | None = None, sources: tuple | None = None,
                       min_elevation_deg: float = 12.0, reach_m: float = 0.08,
                       min_samples: int = 2, ball_margin: float = 1.15, point_search: dict | None = None,
                       min_point_share: float = 0.4, search_parts: int = 8, search_min_texels: int = 250,
                       search_min_share: float = 0.3,
                       compiled: bool = True) -> list[np.ndarray | None]:
    """Shares of the floor's irradiance, per channel, from lights along K unit directions
    (K, 3) in M, read off the mirror ball's own shadow on the paper: a list of K (3,) shares,
    None where not seen.

    A small light behind the ball puts the paper inside the ball's shadow (an ellipse round the
    point where the line from the ball's centre along -direction meets z = 0) in the dark by
    exactly that light's share: share = 1 - L_shadow / L_open, per channel (so a warm sun and a
    white lamp keep their colours), with ``open_radiance`` (3,) the unshadowed paper. Samples
    must lie on the paper near the ball (within ``reach_m`` of its foot), off the marker's black
    square, in the frame and not behind the ball's image; a light's share is read from
    ``min_samples`` of them or more (2: a shadow that only peeks out from behind the ball's
    image still tells its light's share: with 4, 3 of 160 fresh 8-bit frames left it to the
    priors and missed the SH target, and none did better; with 1, one more frame is mended and
    two others broken). "Not behind the ball's image": over ``ball_margin`` ball radii and a
    pixel from its centre (1.15; at 1.05 the ball's blurred rim darkens the samples, 15 frames
    of 360 fewer meet both targets; at 1.25, 7 fewer).

    The ball hides more than the light: seen from its shadow it covers a cone some 30 degrees
    wide round the light, whose sky or walls darken the shadow too. Where ``known_upper``
    (h/2, w, 3: the upper half of a coarse equirect map of the radiance outside the lights
    looked up, e.g. the unclipped texels) is given, what it puts into each shadow is taken off
    before the shares are read.

    A clipped region is not a point: a window or an overcast sky spreads over tens of degrees
    and the ball hides only part of it from a point of the paper. ``sources`` = (directions
    (P, 3), weights (P,), look (P,) int in 0..K-1) describes each looked-up light as P point
    parts (e.g. its clipped texels gathered into coarse cells, weighted by the share of its
    floor light each is thought to hold); a sample's darkness then counts the hidden fraction
    of each light's weight (without it, each light is a point along its direction).

    All K shadow discs' samples (K, S) are transformed and projected in one call each (a
    frame's clipped regions are looked up together: per-call overhead dominates the work), and
    the shares are fitted jointly, so that overlapping shadows are not counted twice.
    ``point_search`` (a dict: "dirs" (T, 3), "idx" (T,), "region" (T,) of the clipped texels,
    "regions" (K,) the region of each direction, "width" of the map), where given: where in its
    region the strongest light seen is (:func:`_locate_point`: a lamp inside a larger clipped
    patch); where it is located and its own shadow gives at least ``min_point_share`` of its
    region's share, the shares are those of the fit with its column added, and
    point_search["result"] is (k, texels (M,) where it is, its share of direction k's light);
    else None. Where that region has ``search_min_texels`` clipped texels or more (a sky, a
    window: 0.1 sr and up at 256 x 128), its lamp's shadow may fall off the disc round the
    region's mean direction's shadow, so the search (and the fit with the located column) first
    reads the paper round the shadows of the region's ``search_parts`` largest parts as well
    (of ``sources``; 0: off), and the discs alone, as for a smaller region, where that leaves it
    unsure or its point gives under ``search_min_share`` of the region's light (0.3: a wide
    region's sky holds more of it than a panel round a lamp). On 400 fresh and benchmark frames
    (8-bit and HDR), 6 more meet the light-direction target (a courtyard lamp inside 0.7 sr of
    clipped sky: 25 -> 0.3 deg) and 3 more both targets, none fewer; from 200 texels a benchmark
    frame's light moves 1.7 -> 2.2 deg at 1280x720, from 400 two fresh frames are not mended.
    About 0.1 ms on such frames. 250 (was 300, once the update had the time to spare): the six
    tuning and checking sets unchanged; in the fresh draws three 8-bit lights closer (lebombo
    #2 5.3 -> 0.9 deg), one HDR light 0.56 -> 0.69 deg; +0.03 ms on their timing scenes.
    ``compiled``: the samples by :func:`probelit.probe.recovery_kernels.shadow_disc_samples` where the
    camera has no distortion (the same samples).
    """
    K = len(directions_m)
    out: list[np.ndarray | None] = [None] * K
    L_open = np.asarray(open_radiance, np.float64).reshape(3)
    d = np.asarray(directions_m, np.float64).reshape(K, 3)
    look = np.flatnonzero(d[:, 2] >= _sin_deg(min_elevation_deg))
    lo = L_open.tolist()  # (Python scalars: tiny NumPy reductions cost microseconds each)
    if len(look) == 0 or not (lo[0] > 0 and lo[1] > 0 and lo[2] > 0):
        return out
    d = d[look]  # (J, 3) directions high enough to cast a shadow near the ball
    r = float(rig.probe.radius_m)
    disc = {"frame_linear_rgb": frame_linear_rgb, "camera": camera, "rig": rig, "pose": pose, "L_open": L_open,
            "reach_m": reach_m, "ball_center_px": ball_center_px, "ball_radius_px": ball_radius_px,
            "ball_margin": ball_margin, "known_upper": known_upper, "compiled": compiled}
    rel, darkness, counts = _shadow_samples(d, _DISC_UV, **disc)
    seen_j = [j for j, c in enumerate(counts.tolist()) if c >= min_samples]
    if not seen_j:
        return out
    # Shadows of lights a few tens of degrees apart overlap: a sample may sit in several. Its
    # darkness is the sum of the shares of the lights the ball hides from it, so the shares
    # come from one non-negative least-squares fit over all samples (A[s, j]: sample s lies in
    # the shadow of direction j), per channel.
    if sources is None:
        src_d, src_w, j_of = _NO_PARTS
    else:
        src_d = np.ascontiguousarray(sources[0], np.float64)
        src_w = np.ascontiguousarray(sources[1], np.float64)
        j_of = np.asarray(sources[2], np.int64)  # (P,) column of each part, -1: too low
        if len(look) < K:  # (else each look is its own column)
            slot = np.full(K, -1, np.int64)
            slot[look] = np.arange(len(look))
            j_of = slot[j_of]
    A = _shadow_design(rel, d, r, src_d, src_w, j_of, compiled)  # (N, J)
    shares = _nnls3(A, darkness, compiled)  # (J, 3)
    if point_search is not None:
        point_search["result"] = None
        lum_w = _LUM_W
        # the strongest light seen
        j = int(seen_j[np.argmax((shares if len(seen_j) == len(d) else shares[seen_j]) @ lum_w)])
        cand, region = point_search["dirs"], int(point_search["regions"][look[j]])

        def located(A_s: np.ndarray, dark_s: np.ndarray, rel_s: np.ndarray, min_share: float = min_point_share):
            """(set, shares with the point, its share) where the search locates the light
            and the point gives at least ``min_share`` of the region's light, else None."""
            found = _locate_point(A_s, dark_s @ lum_w, rel_s, r, cand, point_search["idx"],
                                  point_search["region"], region, int(point_search["width"]), compiled=compiled)
            if found is None:
                return None
            # the shares again with the located light's own shadow as a column of its
            # own (the region's share is both columns'): with the region's light where
            # it is, the other regions' columns no longer take up what the region
            # alone could not explain
            S, best = found
            h = _shadow_design(rel_s, cand[best][None].astype(np.float64), r, *_NO_PARTS, compiled)  # (N, 1)
            x2 = _nnls3(np.concatenate([A_s, h], axis=1), dark_s, compiled)  # (J + 1, 3)
            both = x2[:-1].copy()
            both[j] += x2[-1]
            alpha = float(x2[-1] @ lum_w) / max(float(both[j] @ lum_w), 1e-12)
            return (S, both, alpha) if alpha >= min_share else None  # (else: as it was)

        got = None
        mine = j_of == j
        if search_parts > 0 and np.count_nonzero(mine) >= 2 and np.count_nonzero(
                point_search["region"] == region) >= search_min_texels:
            # A wide region's lamp may cast its shadow off the region's own (round its mean
            # direction's shadow, where the discs lie): the search reads the paper round
            # the shadows of the region's largest parts as well (and where that leaves it
            # unsure, the discs alone, as for a smaller region).
            parts = src_d[mine][np.argsort(-src_w[mine], kind="stable")[:search_parts]]
            parts = np.ascontiguousarray(parts[parts[:, 2] >= _sin_deg(min_elevation_deg)])
            if len(parts):
                rel2, dark2, _ = _shadow_samples(parts, _PART_UV, **disc)
                if len(rel2):
                    got = located(np.concatenate([A, _shadow_design(rel2, d, r, src_d, src_w, j_of, compiled)]),
                                  np.concatenate([darkness, dark2]), np.concatenate([rel, rel2]), search_min_share)
        if got is None:
            got = located(A, darkness, rel)
        if got is not None:
            S, shares, alpha = got
            point_search["result"] = (int(look[j]), S, float(min(alpha, 1.0)))
    shares = shares.clip(0.0, 1.0)  # (np.clip's own method: without its wrappers)
    for j in seen_j:
        out[int(look[j])] = shares[j]
    return out


_LUM_W = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 luminance weights, float64
_LUM_W.setflags(write=False)


@lru_cache(maxsize=8)
def _sin_deg(deg: float) -> float:
    """np.sin(np.radians(deg)) as a Python float (NumPy's own sine: the same bits as before)."""
    return float(np.sin(np.radians(deg)))


def _shadow_samples(d: np.ndarray, uv: np.ndarray, *, frame_linear_rgb, camera: Camera, rig: Rig, pose: Pose,
                    L_open: np.ndarray, reach_m: float, ball_center_px, ball_radius_px, ball_margin: float,
                    known_upper, compiled: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper samples at offsets ``uv`` (S, 2) (ball radii) inside the ball's shadow of each
    unit direction ``d`` (J, 3) (as :func:`ball_shadow_shares` keeps them): (N, 3) from each
    sample to the ball's centre, (N, 3) its darkness (the share of the floor's light the ball
    hides there, less what ``known_upper`` puts into that shadow, in [0, 1]) and the count per
    direction (J,), direction by direction."""
    c, r = rig.probe.center_m, float(rig.probe.radius_m)
    half = rig.marker.size_m / 2 + 0.004
    if compiled and not camera.has_distortion:
        # one kernel for the samples, the known sky in their shadows and the darkness (the
        # NumPy steps below, each a call of a few microseconds on tens of samples)
        from probelit.probe.recovery_kernels import shadow_sample_darkness

        ball_min = -1.0 if ball_center_px is None or ball_radius_px is None else ball_margin * ball_radius_px + 1.0
        bc = (0.0, 0.0) if ball_center_px is None else ball_center_px
        known, k_dirs, k_wts = _NO_KNOWN if known_upper is None else _known_texels(known_upper)
        return shadow_sample_darkness(d, np.asarray(c, np.float64), r, uv, half, reach_m, pose.R, pose.t, camera.K,
                                      camera.width, camera.height, float(bc[0]), float(bc[1]), float(ball_min),
                                      np.asarray(frame_linear_rgb, np.float32), L_open, known, k_dirs, k_wts,
                                      float(rig.paper_albedo) / np.pi)
    reach = c[2] / d[:, 2]  # (J,) from each shadow's centre to the ball's centre, metres
    kept, rgb, counts = _shadow_disc_samples(frame_linear_rgb, camera, pose, d, c, r, reach, half, reach_m,
                                             ball_center_px, ball_radius_px, ball_margin, uv)
    darkness = 1.0 - rgb / L_open  # (N, 3) the share of the floor's light the ball hides there
    if known_upper is not None and len(kept):
        hidden = hidden_irradiance(known_upper, d, reach, r, compiled=compiled)  # (J, 3) of it, from the known map
        disc = np.repeat(np.arange(len(d)), counts)  # (N,) each sample's own shadow disc
        darkness -= hidden[disc] * (float(rig.paper_albedo) / np.pi) / L_open[None]  # E_open = pi L_open / albedo
    return np.ascontiguousarray(c[None] - kept), np.clip(darkness, 0.0, 1.0), counts


_NO_KNOWN = (np.zeros((0, 3), np.float32), np.zeros((0, 3)), np.zeros(0))  # no known sky (shadow_sample_darkness)


def _known_texels(known_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) float32 texels of the coarse upper map ``known_upper`` (h/2, w, 3), their (N, 3)
    directions and (N,) max(d.z, 0) dω (as :func:`hidden_irradiance` reads them)."""
    hh, w = known_upper.shape[:2]
    dirs, wts = _coarse_grid(w, 2 * hh)
    return np.ascontiguousarray(known_upper, np.float32).reshape(-1, 3), dirs, wts


def _shadow_design(rel: np.ndarray, d: np.ndarray, radius_m: float, src_d: np.ndarray, src_w: np.ndarray,
                   j_of: np.ndarray, compiled: bool) -> np.ndarray:
    """(N, J) the hidden fraction of each light (unit directions ``d`` (J, 3)) from each sample
    (``rel`` (N, 3) to the ball's centre): a point along its direction, or where parts
    (``src_d`` (P, 3), weights ``src_w`` (P,), light ``j_of`` (P,), -1: none) describe it, the
    hidden share of its parts' weight. ``compiled``:
    :func:`probelit.probe.recovery_kernels.shadow_design`."""
    if compiled:
        from probelit.probe.recovery_kernels import shadow_design

        return shadow_design(np.ascontiguousarray(rel), np.ascontiguousarray(d, np.float64), radius_m, src_d, src_w,
                             j_of)
    if len(src_d) == 0:
        return _hidden_by_ball(rel, d, radius_m)
    ok = j_of >= 0
    Wp = np.zeros((int(ok.sum()), len(d)))  # (P, J) each part's share of its light's weight
    Wp[np.arange(int(ok.sum())), j_of[ok]] = src_w[ok]
    Wp /= np.maximum(Wp.sum(0, keepdims=True), 1e-30)
    return _hidden_by_ball(rel, src_d[ok], radius_m) @ Wp


def _locate_point(A: np.ndarray, b: np.ndarray, rel: np.ndarray, radius_m: float, dirs: np.ndarray,
                  tex_idx: np.ndarray, tex_region: np.ndarray, region: int, width: int, *,
                  max_residual: float = 0.5, tolerance: float = 0.25, max_spread_deg: float = 4.0,
                  stride: int = 2, compiled: bool = True) -> tuple[np.ndarray, int] | None:
    """Where in a clipped region its light is, from the ball's shadow: a lamp inside a larger
    clipped patch (a ceiling panel) with no neck between them is one region, and spreading the
    region's light over all of it puts the light off the lamp.

    ``A`` (N, J) the shadow design of the lights looked up, ``b`` (N,) the samples' darkness,
    ``rel`` (N, 3) from each sample to the ball's centre; the candidates: the clipped texels
    (unit directions ``dirs`` (T, 3), flat indices ``tex_idx`` (T,) of a map ``width`` wide)
    whose ``tex_region`` (T,) is ``region``, the region of one column of A. Each candidate
    adds a point light's shadow (a column) to the model, fitted by least squares. The light is
    located where that explains the shadows far better than the regions alone (residual under
    ``max_residual`` of theirs) and only there: the candidates within ``tolerance`` of the best
    residual must lie within ``max_spread_deg`` of their mean direction (a compact lamp, or
    samples that cannot tell, give a wide set: nothing is located). The candidates on every
    ``stride``-th row and column are tried first, then the others round the best where that
    passes; the set is of the candidates tried. Returns (the set, the best candidate), as
    indices into the texels, or None. ``compiled``:
    :func:`probelit.probe.recovery_kernels.locate_point` (the same result).
    """
    if compiled:
        from probelit.probe.recovery_kernels import locate_point

        best, S = locate_point(A, b, rel, float(radius_m), dirs, tex_idx, tex_region, int(region), int(width),
                               int(stride), float(max_residual), float(tolerance), float(max_spread_deg))
        return None if best < 0 else (S, int(best))
    mine = np.flatnonzero(tex_region == region)
    cand, cand_idx = dirs[mine], tex_idx[mine]
    N, J = A.shape
    if N <= J + 1 or len(cand) == 0:
        return None
    G = A.T @ A
    G = G + 1e-9 * max(float(np.trace(G)) / J, 1e-12) * np.eye(J)
    x = np.linalg.solve(G, A.T @ b)
    r0 = b - A @ x
    R0 = float(r0 @ r0)
    if R0 <= 1e-12:
        return None

    def residuals(q: np.ndarray) -> np.ndarray:  # (len(q),) with each candidate's column added
        H = _hidden_by_ball(rel, cand[q], radius_m)  # (N, M) each candidate's point shadow
        AtH = A.T @ H
        hh = H.sum(0) - np.sum(AtH * np.linalg.solve(G, AtH), axis=0)  # |h - A G^-1 A^T h|^2
        hr = H.T @ r0
        ok = (hh > 1e-9 * N) & (hr > 0)
        return np.where(ok, R0 - np.where(ok, hr * hr / np.maximum(hh, 1e-300), 0.0), np.inf)

    def spread_ok(S: np.ndarray, limit_deg: float) -> bool:  # the set lies within limit_deg of its mean
        m = cand[S].sum(0)
        m /= max(float(np.linalg.norm(m)), 1e-12)
        return float((cand[S] @ m).min()) >= np.cos(np.radians(limit_deg))

    res = np.full(len(cand), np.inf)
    tried = ((cand_idx // width) % stride == 0) & ((cand_idx % width) % stride == 0)
    if not tried.any():
        tried[:] = True
    res[tried] = residuals(np.flatnonzero(tried))
    step = stride * 2 * np.pi / width  # the tried candidates' spacing, radians
    for stage in (0, 1):
        best = int(np.argmin(res))
        if stage == 1 and not res[best] <= max_residual * R0:
            return None
        S = np.flatnonzero(res <= res[best] + tolerance * res[best])
        # (the sparse candidates' set is judged half a stride wider: the best may lie between them)
        if not spread_ok(S, max_spread_deg + (0.5 * np.degrees(step) if stage == 0 else 0.0)):
            return None
        if stage == 0:  # the other candidates round the best
            near = np.flatnonzero(~tried & (cand @ cand[best] >= np.cos(1.5 * step)))
            tried[near] = True
            res[near] = residuals(near)
    return mine[S], int(mine[best])


def _shadow_disc_samples(frame_linear_rgb, camera: Camera, pose: Pose, d: np.ndarray, c: np.ndarray, r: float,
                         reach: np.ndarray, half: float, reach_m: float, ball_center_px, ball_radius_px,
                         ball_margin: float = 1.15, uv: np.ndarray | None = None):
    """NumPy :func:`probelit.probe.recovery_kernels.shadow_disc_samples` (any camera): kept sample
    points (N, 3) in M, their frame RGB (N, 3) float64 and the count per direction (J,), the
    samples at offsets ``uv`` (S, 2) (default: the shadow discs' own)."""
    centre = c[None] - d * reach[:, None]  # (J, 3) shadow centres on z = 0
    horiz = d[:, :2] / np.maximum(np.linalg.norm(d[:, :2], axis=1, keepdims=True), 1e-9)
    a = np.stack([horiz[:, 0], horiz[:, 1], np.zeros(len(d))], 1)  # (J, 3) along the shadow's long axis
    b = np.stack([-horiz[:, 1], horiz[:, 0], np.zeros(len(d))], 1)  # (J, 3) across it
    # (J, S, 3) samples inside each shadow ellipse (stretched by 1 / d.z along a)
    uv = _DISC_UV if uv is None else uv
    u, v = uv[None, :, :1], uv[None, :, 1:]  # (1, S, 1) offsets in radii
    pts = centre[:, None] + r * (u * a[:, None] / d[:, None, 2:3] + v * b[:, None])
    keep = ~((np.abs(pts[..., 0]) < half) & (np.abs(pts[..., 1]) < half))  # off the black square
    keep &= np.linalg.norm(pts[..., :2] - c[:2], axis=-1) < reach_m
    pc = pose.to_camera(pts)
    keep &= pc[..., 2] > 1e-6
    px = project_c(camera, np.where(keep[..., None], pc, 1.0))  # (J, S, 2)
    keep &= (px[..., 0] >= 0) & (px[..., 0] <= camera.width - 1) & (px[..., 1] >= 0) & (px[..., 1] <= camera.height - 1)
    if ball_center_px is not None and ball_radius_px is not None:
        keep &= np.linalg.norm(px - np.asarray(ball_center_px), axis=-1) > ball_margin * ball_radius_px + 1.0
    counts = keep.sum(1)
    ij = np.rint(px[keep]).astype(np.int64)  # (N, 2) kept samples, direction by direction
    rgb = np.asarray(frame_linear_rgb)[ij[:, 1], ij[:, 0]].astype(np.float64)  # (N, 3)
    return pts[keep], rgb, counts


def _move_partial_gain(gain: np.ndarray, full: np.ndarray, Wt: np.ndarray, lab: np.ndarray, n: int,
                       partial_max_gain: float, max_scale: float) -> np.ndarray:
    """Cap the gains (N, 3) of the texels clipped in one or two channels only (``full`` (N,)
    False) at ``partial_max_gain`` and give what that takes off, per channel, to the texels of
    the same region clipped in all three (its core: a warm lamp's rim clips in red only), by a
    common factor on their gains; to every fully clipped texel where a region has none.

    ``Wt`` (N, 3): +Z irradiance per unit gain, ``lab`` (N,) region 0..n-1 of each texel."""
    gain = gain.copy()
    pi, fi = np.flatnonzero(~full), np.flatnonzero(full)
    lp, lf = lab.take(pi), lab.take(fi)

    def per_region(lab_sub: np.ndarray, v: np.ndarray) -> np.ndarray:  # (M, 3) -> (n, 3) sums
        return np.stack([np.bincount(lab_sub, v[:, ch], minlength=n) for ch in range(3)], 1)

    Wp, gp = Wt.take(pi, axis=0), gain.take(pi, axis=0)
    capped = np.minimum(gp, partial_max_gain)
    gain[pi] = capped
    short = np.maximum(per_region(lp, Wp * (gp - capped)), 0.0)  # (n, 3) what the cap took off each region
    Wf, gf = Wt.take(fi, axis=0), gain.take(fi, axis=0)
    cap_full, plain_full = per_region(lf, Wf * gf), per_region(lf, Wf)
    more = np.where(cap_full > 1e-12, short / np.maximum(cap_full, 1e-12), 0.0)  # (n, 3)
    flat = np.where((cap_full <= 1e-12) & (plain_full > 1e-12), short / np.maximum(plain_full, 1e-12), 0.0)
    # regions with no fully clipped texel: theirs goes to all fully clipped texels
    orphan = np.where(plain_full > 1e-12, 0.0, short).sum(0)  # (3,)
    gf = gf * (1.0 + more[lf]) + flat[lf]
    if np.any(orphan > 0):
        cap_all, plain_all = (Wf * gf).sum(0), Wf.sum(0)
        gf = gf * (1.0 + np.where(cap_all > 1e-12, orphan / np.maximum(cap_all, 1e-12), 0.0))[None] + \
            np.where((cap_all <= 1e-12) & (plain_all > 1e-12), orphan / np.maximum(plain_all, 1e-12), 0.0)[None]
    gain[fi] = np.minimum(gf, max_scale - 1.0)
    return gain


def _region_parts(idx: np.ndarray, width: int, dirs: np.ndarray, weight: np.ndarray, lab: np.ndarray,
                  looks: np.ndarray, cell: int = 8, compiled: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The looked-up regions as point parts for :func:`ball_shadow_shares`: their texels
    (flat indices ``idx`` (N,) of a map ``width`` wide, directions (N, 3), weights (N,), region
    ``lab`` (N,)) gathered into ``cell`` x ``cell`` texel cells. Returns (P, 3) unit
    weighted-mean directions, (P,) summed weights and (P,) the index into ``looks`` of each
    (``compiled``: :func:`probelit.probe.recovery_kernels.region_cell_parts`, the same parts)."""
    if compiled:
        from probelit.probe.recovery_kernels import looked_up_parts

        return looked_up_parts(idx, int(width), dirs, np.asarray(weight, np.float64), lab,
                               np.asarray(looks, np.int64), int(cell))
    slot = np.full(int(lab.max()) + 1, -1, np.int64)
    slot[looks] = np.arange(len(looks))
    j = slot[lab]
    sel = np.flatnonzero(j >= 0)
    cw = width // cell
    J = len(looks)
    key = ((idx[sel] // width) // cell * cw + (idx[sel] % width) // cell) * J + j[sel]
    wt = np.maximum(weight[sel].astype(np.float64), 1e-12)
    bins = int(key.max()) + 1  # (cells x looks: a bincount over them is cheaper than np.unique)
    wsum = np.bincount(key, wt, minlength=bins)
    used = np.flatnonzero(wsum > 0)
    sums = np.stack([np.bincount(key, wt * dirs[sel, i], minlength=bins)[used] for i in range(3)], 1)
    return (sums / np.maximum(np.linalg.norm(sums, axis=1, keepdims=True), 1e-12), wsum[used], used % J)


def _depth(mask: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(N,) float32 distance (texels, cv2.distanceTransform L2) of each texel of a bool mask
    (h, W), given by its flat indices ``idx`` (N,, ascending), from the nearest texel outside
    it; computed on the band of rows that holds the mask (a row either side)."""
    w = mask.shape[1]
    r0, r1 = max(int(idx[0]) // w - 1, 0), min(int(idx[-1]) // w + 2, mask.shape[0])
    band = cv2.distanceTransform(mask[r0:r1].view(np.uint8), cv2.DIST_L2, 3)
    return band.reshape(-1).take(idx - r0 * w)


_CORE_FRACTION, _MIN_CORE = 0.45, 1.5  # a region's cores: see split_at_cores
_BLOB_DYNAMIC, _BLOB_NECK = 1.5, 0.5  # a blob's peak over its neck (texels), and its neck over its peak


def _blob_cores(labels: np.ndarray, idx: np.ndarray, depth: np.ndarray, reach: np.ndarray, core_fraction: float,
                min_core: float, dynamic: float, neck: float) -> np.ndarray:
    """(N,) bool: the clipped texels (flat ``idx``, ascending; ``depth`` their distances to the
    unclipped, ``reach`` (n + 1,) each region's largest) in a blob's core, as the kernel
    :func:`probelit.probe.recovery_kernels.blob_cores` marks them: a texel p under its region's
    core level and at least ``min_core`` deep whose part above min(``neck`` x its depth, its
    depth - ``dynamic``) (a region of its own, :func:`clipped_components`) holds nothing deeper
    (ties: the first in raster order) is a blob's peak and that part its core; the deepest
    first, leaving out one that holds a core already taken."""
    h, w = labels.shape
    lab_s = labels.reshape(-1).take(idx)
    thr = np.maximum(np.float32(core_fraction) * reach[lab_s], np.float32(min_core))
    out = np.zeros(len(idx), bool)
    dense = np.zeros(h * w, np.float32)
    dense[idx] = depth
    # the local peaks (cv2.dilate: the seam's neighbours are not looked at, so this is a
    # superset of the peaks; the others fail the test below)
    peaks = dense.reshape(h, w) >= cv2.dilate(dense.reshape(h, w), np.ones((3, 3), np.uint8))
    cand = np.flatnonzero((depth >= max(min_core, dynamic + 0.955)) & (depth < thr) & peaks.reshape(-1)[idx])
    for t in cand[np.argsort(-depth[cand], kind="stable")]:
        p, d_p = idx[t], depth[t]
        level = min(np.float32(neck) * d_p, d_p - np.float32(dynamic))
        _, parts = clipped_components((dense > level).reshape(h, w))
        mine = np.flatnonzero(parts.reshape(-1)[idx] == parts.reshape(-1)[p])
        deeper = (depth[mine] > d_p) | ((depth[mine] == d_p) & (idx[mine] < p))
        if not deeper.any() and not out[mine].any():
            out[mine] = True
    return out


def split_at_cores(n: int, labels: np.ndarray, dt_s: np.ndarray, idx: np.ndarray, *,
                   core_fraction: float = _CORE_FRACTION, min_core: float = _MIN_CORE,
                   blob_dynamic: float = _BLOB_DYNAMIC, blob_neck: float = _BLOB_NECK,
                   cores: np.ndarray | None = None, compiled: bool = True) -> tuple[int, np.ndarray]:
    """Split clipped regions that have several cores: a lamp whose glow runs into the sun's is
    one connected region on the map but two blobs joined by a thin neck.

    ``labels`` (h, W) int32 the n regions of a clipped mask (0 = none,
    :func:`clipped_components`), ``idx`` (N,) the clipped texels' flat indices (ascending),
    ``dt_s`` (N,) their distances (texels) to the nearest unclipped texel (:func:`_depth`).
    A region's cores are its connected parts at least ``core_fraction`` of its largest
    distance to the unclipped (and ``min_core`` texels) away from it, and its blobs' cores: a
    lamp joined by a neck to a region three times its depth (a broad bright sky) is under the
    region's core level but is a peak of its own, at least ``blob_dynamic`` texels over its neck
    and its neck at most ``blob_neck`` of its depth (:func:`_blob_cores`). A region with two or
    more cores is split, each texel going to its nearest core (cv2's labelled distance
    transform). (0.45 rather than 0.5: on 320 frames of 20 maps with fresh lamp and pose draws,
    8-bit and HDR, 4 more met both targets, none fewer; 0.3 split glows off their lamps. The
    blobs: one fresh frame's lamp merged with the sky, SH error 51 -> 4.1 %.) Returns
    the new (count, labels), regions numbered 1..count: the unsplit ones in their order, then
    the split parts in their cores' raster order (the input itself when nothing splits, most
    frames). ``compiled``: the cores and the new labels by the kernels
    :func:`probelit.probe.recovery_kernels.region_cores` (with ``blob_cores``) and
    ``assign_to_cores`` (the same labels); ``cores``: the cores as
    :func:`~probelit.probe.recovery_kernels.clipped_regions` found them (its last return, with
    the same parameters), not found again.
    """
    if compiled:
        from probelit.probe import recovery_kernels as kernels

        if cores is not None and cores.shape == labels.shape:
            nc, core, core_labels, region_of_core, split, r0, r1, c0, c1 = kernels.cores_in_regions(
                labels, n, idx, cores)
        else:
            nc, core, core_labels, region_of_core, split, r0, r1, c0, c1 = kernels.region_cores(
                labels, n, idx, dt_s, float(core_fraction), float(min_core), float(blob_dynamic), float(blob_neck))
        if nc < 2 or r1 == 0:
            return n, labels
        _, near = cv2.distanceTransformWithLabels((~core[r0:r1, c0:c1]).view(np.uint8), cv2.DIST_L2, 3,
                                                  labelType=cv2.DIST_LABEL_PIXEL)
        return kernels.assign_to_cores(labels, n, idx, core_labels, nc, region_of_core, split, near, r0, c0)
    lab_s = labels.reshape(-1).take(idx)
    reach = np.zeros(n + 1, np.float32)
    np.maximum.at(reach, lab_s, dt_s)  # (n + 1,) each region's depth
    is_core = dt_s >= np.maximum(np.float32(core_fraction) * reach[lab_s], np.float32(min_core))
    is_core |= _blob_cores(labels, idx, dt_s, reach, core_fraction, min_core, blob_dynamic, blob_neck)
    core_idx = idx[is_core]
    if len(core_idx) < 2:
        return n, labels
    core = np.zeros(labels.shape, bool)
    core.reshape(-1)[core_idx] = True
    nc, cl = clipped_components(core)  # joined across the seam, as the regions are
    if nc < 2:
        return n, labels
    cl_at = cl.reshape(-1).take(core_idx)
    rank = np.zeros(nc + 1, np.int64)  # the cores renumbered in raster order of their first texel
    rank[1 + np.argsort(np.unique(cl_at, return_index=True)[1])] = np.arange(1, nc + 1)
    cl_at = rank[cl_at]
    region_of_core = np.zeros(nc + 1, np.int64)
    region_of_core[cl_at] = lab_s[is_core]
    split = np.bincount(region_of_core[1:], minlength=n + 1) >= 2  # (n + 1,) regions with 2+ cores
    if not split[1:].any():
        return n, labels
    # each texel of a split region goes to its nearest core, found on the band of rows that
    # holds the split regions: cv2 labels each texel with its nearest core texel (per-pixel
    # labels: a third of the time of its own component labelling, the same nearest texels),
    # mapped to that texel's core
    h, width = labels.shape
    mv = np.flatnonzero(split[lab_s])
    rows, cols = idx[mv] // width, idx[mv] % width
    r0, r1 = max(int(rows.min()) - 1, 0), min(int(rows.max()) + 2, h)
    c0, c1 = max(int(cols.min()) - 1, 0), min(int(cols.max()) + 2, width)  # (the whole width across the seam)
    _, near = cv2.distanceTransformWithLabels((~core[r0:r1, c0:c1]).view(np.uint8), cv2.DIST_L2, 3,
                                              labelType=cv2.DIST_LABEL_PIXEL)
    cr, cc = core_idx // width, core_idx % width
    inside = (cr >= r0) & (cr < r1) & (cc >= c0) & (cc < c1)
    ours = np.zeros(int(near.max()) + 1, np.int64)
    ours[near[cr[inside] - r0, cc[inside] - c0]] = cl_at[inside]
    nearest = ours[near[rows - r0, cols - c0]]  # (M,) core id 1..nc
    new = lab_s.copy()
    ok = region_of_core[nearest] == lab_s[mv]  # (a core of its own region)
    new[mv[ok]] = n + nearest[ok]
    lut = np.zeros(n + nc + 1, np.int32)
    used = np.flatnonzero(np.bincount(new, minlength=n + nc + 1))
    lut[used] = np.arange(1, len(used) + 1)
    out = np.zeros_like(labels)
    out.reshape(-1)[idx] = lut[new]
    return len(used), out


def recover_clipped_energy(env: np.ndarray, clipped_rgb: np.ndarray, paper_E: np.ndarray, *,
                           clipped_any: np.ndarray | None = None, size_prior: float = 1.0, fit_power: float = 2.0,
                           min_region_sr: float = 0.01, shadow_shares=None,
                           max_scale: float = 1e5, partial_max_gain: float = 1.0,
                           pixel_density: np.ndarray | None = None, split_cores: bool = True,
                           locate_in_regions: bool = False, min_excess: float = 0.3, glow_prior: float = 2.0,
                           thin_prior: float = 4.0, thin_px: float = 2.0, core_power: float = 2.0,
                           compiled: bool = True, shadow_memory=None, clip_depth_px: np.ndarray | None = None,
                           in_place: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Put the energy that clipping took back into the clipped texels of ``env`` (H, W, 3), so
    that its +Z irradiance equals ``paper_E`` (3,).

    ``clipped_rgb`` (H, W, 3) bool marks, per channel, the texels observed at the clip level
    (``clipped_any`` (H, W), their any-channel mask, saves a pass when the caller has it).
    Only texels above the horizon change, and a texel is never lowered.

    The paper gives the total that is missing, one number per channel; how it splits between
    several clipped regions (a lamp, a window, the sky) is decided per region c, per channel.
    Regions are the connected clipped parts of the map, split where one has several cores
    (``split_cores``, :func:`split_at_cores`: a lamp whose glow runs into the sun's);
    - measured, where ``shadow_shares(directions (K, 3), parts) -> K shares ((3,) or scalar)
      or None`` (e.g. the ball's shadow on the paper, :func:`ball_shadow_shares`; ``parts``
      describes each looked-up region as coarse point parts, see its ``sources``) says what
      share of the floor's irradiance the light in each looked-up region gives (less all the
      region shows, its unclipped channels too, is what it adds); what the measured regions
      leave goes to the others. (Ignored when no looked-up shadow is even
      half as dark as its region's clipped texels alone make it, or every region was looked
      up and together they explain less than a tenth of what is missing: then the shadows were
      not where they should be. Where the measured regions add up to more than is missing, the
      broad ones give way first: :func:`_fit_measured_to_paper`, by solid angle ** ``fit_power``.)
      ``pixel_density`` (H, W) frame pixels per steradian, where given, places each region's
      light at its core for that shadow model (deeper than a frame pixel from the unclipped:
      the blur widens a clipped blob by about a pixel all round);
    - otherwise by a size prior: small regions are lamps or the sun, far over the clip level,
      large ones windows or sky, a little over it. Region c is raised in proportion to
      (omega_ref / omega_c) ** ``size_prior`` (regions under ``min_region_sr`` count as that
      size), times its mean d_z squared (a horizon region would need an absurd radiance),
      so that at the default 1 the regions share by their brightness and height whatever their
      size, and a small one is raised the more per texel (at 2, as before, the smallest took
      nearly all: on 220 8-bit frames the 90th percentile of the SH error 10.2 -> 8.4 %),
      sharing what the measured regions leave, after each got ``min_excess`` (0.3) of its
      clipped irradiance: it clipped, so it is over the clip level, and a broad region a
      little over it would otherwise get next to nothing (on the 20 benchmark and held-out
      maps, 8-bit: mean SH error 4.57 -> 4.49 % at 640x480, 3.73 -> 3.65 % at 1280x720).
      Where two or more regions share that rest, a region clipped in all three channels whose
      unclipped rim reads near the clip level is the top of a smooth glow (a sun's aureole, a
      bright sky) and only a little over it, while a lamp's rim is its dark surround: its
      prior is times (1 - rim / clip) ** ``glow_prior`` (:func:`_glow_factors`, kernel
      ``recovery_kernels.glow_factors``; 0: off). And, with ``pixel_density``, a region with
      texels clipped in all three channels but under ``thin_px`` frame pixels deep barely
      clipped (the camera's blur spreads a source far over the clip level a pixel or more
      beyond itself all round): times (depth / ``thin_px``) ** ``thin_prior``
      (:func:`_thin_factors`, kernel ``recovery_kernels.thin_factors``; 0: off).
    A texel clipped in one or two channels only, the others under the clip level, is only a
    little over it (a bright sky, a tinted wall): its clipped channels are raised by at most
    ``partial_max_gain`` (x 2 by default), and what that leaves of a channel goes to the
    texels clipped in all three, so that the lamp keeps its colour instead of a blue or yellow
    blob appearing beside it.
    Within a region its extra goes to its texels in proportion to what they show, except in a
    region the prior decided (no shadow measured) whose texels are mostly clipped in one or two
    channels only (under 60 % in all three: a tinted sky, a night's city lights): its light is
    in its cores clipped in all three, and there the texels deeper from the unclipped get more,
    as depth ** ``core_power`` (:func:`_core_weighted_part`, kernel
    ``recovery_kernels.core_weighted_part``; 0: off).
    And where ``clip_depth_px`` (the map's upper rows or more, frame pixels, see
    :func:`probelit.probe.capture.clipped_depth_px`) says how deep in the frame's clipped blob
    each texel lies, a region mostly clipped in all three channels, measured or not, holds its
    light where the frame saw the blob's centre: its white texels' weights go as
    min(depth, 2 px) ** 2 (:func:`_blob_centre_weighted_part`; not for regions under 10 deg
    elevation on the mean, whose light moved lower would need an absurd radiance).
    One factor per channel then makes the map's +Z irradiance match the paper exactly.

    ``locate_in_regions``: ``shadow_shares`` takes a ``point_search`` dict (as
    :func:`ball_shadow_shares`); where it locates the strongest measured region's light in a part
    of it, that part is a region of its own with that light's share of the region's.

    ``shadow_memory``: a :class:`probelit.probe.shadow_memory.ShadowMemory` of the frames
    before (a video): the regions measured here are remembered, and a region left unmeasured
    (its shadow hidden behind the ball's image, or not looked up) takes the shares remembered
    inside it, as if measured.

    Returns the new map, the mean factor applied to the clipped texels per channel (1 where
    nothing is missing or nothing is clipped in the upper hemisphere), and the irradiance the
    map predicted before. ``compiled``: the per-texel sums and gains by the kernels
    :func:`probelit.probe.recovery_kernels.clipped_texel_stats` and ``apply_clipped_gains`` (the same
    result to rounding; False: NumPy). ``in_place``: raise the texels of ``env`` itself (a
    contiguous float32 map the caller owns) instead of a copy.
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
    if shadow_memory is not None:
        shadow_memory.last_recalled = 0
    missing = np.asarray(paper_E, np.float64) - E_pred
    if not upper.any() or all(m <= 0 for m in missing.tolist()):
        return env, scale, E_pred
    from probelit.probe import recovery_kernels as kernels

    if compiled:
        n, labels, idx, depth, has_split, cores = kernels.clipped_regions(upper, _CORE_FRACTION, _MIN_CORE,
                                                                          _BLOB_DYNAMIC, _BLOB_NECK)
        if split_cores and has_split:
            n, labels = split_at_cores(n, labels, depth, idx, cores=cores, compiled=True)
    else:
        n, labels = clipped_components(upper)
        idx = np.flatnonzero(upper)  # (N,) flat texel indices (np.take below: cheaper than [idx])
        depth = _depth(upper, idx)  # (N,) texels to the unclipped
        if split_cores:
            n, labels = split_at_cores(n, labels, depth, idx, compiled=False)
    lab = labels.reshape(-1).take(idx) - 1
    grid_dirs, grid_sa = _map_grid(w, h)
    texel_stats = kernels.clipped_texel_stats if compiled else _clipped_texel_stats
    part, wflat, _sa, full, tex_dirs, part_irr3, obs_irr3, omega, cos_sum, dir_sums = texel_stats(
        env.reshape(-1, 3), clipped_rgb.reshape(-1, 3), idx, lab, n, wts.reshape(-1), grid_sa, grid_dirs)
    # Where in its region a texel's light is, for the shadow model: the frame's blur (about a
    # pixel) widens a clipped blob by a pixel all round, so a lamp's light sits at its blob's
    # core, deeper than a pixel from the unclipped; a window's fills its interior evenly.
    # Profile: depth (texels from the unclipped) in frame pixels, at most 1.
    if pixel_density is not None and compiled and depth.dtype == np.float32:
        pixel_texels, profile, part_weight = kernels.clipped_profile(np.asarray(pixel_density).reshape(-1), idx,
                                                                     depth, wflat, h)
    elif pixel_density is not None:
        px_sr = np.maximum(np.asarray(pixel_density).reshape(-1).take(idx).astype(np.float64), 1e-3)  # (taken first)
        pixel_texels = 1.0 / np.sqrt(px_sr) / (np.pi / h)  # one frame pixel's width, in map texels
        profile = np.clip((depth - 0.5) / pixel_texels, 1e-3, 1.0)
        part_weight = wflat * profile
    else:
        profile = np.ones(len(idx))
        part_weight = wflat * profile
    part_irr = luminance(part_irr3.astype(np.float32)).astype(np.float64)
    prior = (max(omega.min(), min_region_sr) / np.maximum(omega, min_region_sr)) ** float(size_prior)
    # ...and high regions over low ones: light near the horizon gives the floor little, so a
    # horizon region made to carry the missing floor light would need an absurd radiance.
    mean_cos = cos_sum / np.maximum(omega, 1e-12)
    prior = prior * mean_cos ** 2
    prior_irr = prior * part_irr
    paper3 = np.asarray(paper_E, np.float64).reshape(3)
    missing3 = np.maximum(missing, 0.0)
    missing_lum = float(luminance(missing3.astype(np.float32)))
    # extra: the +Z irradiance each region is to add, per channel (a region's own colour: a warm
    # sun and a white lamp clip alike, but their shadows and the paper tell them apart)
    extra = np.full((n, 3), np.nan)
    seen: list[bool] = []
    point_search = None
    if shadow_shares is not None:
        looks = np.argsort(-omega)[:8]  # the largest regions, at most 8 looks
        if compiled:
            dvecs = kernels.unit_rows(dir_sums, looks)
        else:
            dvecs = (dir_sums / np.maximum(np.linalg.norm(dir_sums, axis=1, keepdims=True), 1e-12))[looks]  # (<= 8, 3)
        parts = _region_parts(idx, w, tex_dirs, part_weight, lab, looks, compiled=compiled)
        if locate_in_regions:  # candidates: the clipped texels, of region looks[k] for look k
            point_search = {"dirs": tex_dirs, "idx": idx, "region": lab, "regions": looks, "width": w}
            shares = shadow_shares(dvecs, parts, point_search=point_search)
        else:
            shares = shadow_shares(dvecs, parts)
        got = [(c, share) for c, share in zip(looks.tolist(), shares) if share is not None]
        if got:
            cs = np.array([c for c, _ in got])
            # (m, 3) the floor's light from each, per channel (a share is (3,) or a scalar;
            # ball_shadow_shares gives (3,) float64 arrays, stacked as they are)
            lit = np.array([share if type(share) is np.ndarray and share.shape == (3,) and share.dtype == np.float64
                            else np.broadcast_to(np.asarray(share, np.float64), (3,)) for _, share in got]) * paper3
            # (what a region's light adds is its share less all it shows: a blue-clipped sky's
            # red and green texels are in its shadow too, though not among the texels raised)
            extra[cs] = np.maximum(lit - obs_irr3[cs], 0.0)
            seen = (luminance(lit.astype(np.float32)) >= 0.5 * part_irr[cs]).tolist()
    measured = np.isfinite(extra[:, 0])
    if measured.any() and (not any(seen) or (
            measured.all() and float(luminance(extra.sum(0).astype(np.float32))) < 0.1 * missing_lum)):
        # A region gives the floor at least what its clipped texels show: when no looked-up
        # shadow is even half that dark, or every region was looked up and together they
        # explain next to nothing, the shadows were not where they should be (off the paper,
        # the pose, the ball): use the prior. (Otherwise a faint shadow is a measurement: with
        # a region left unmeasured, it says that one carries the missing light.)
        extra[:] = np.nan
        measured[:] = False
    if shadow_memory is not None:
        _use_shadow_memory(shadow_memory, extra, measured, obs_irr3, paper3, missing3, E_pred, idx, lab, tex_dirs,
                           dir_sums, omega, w, h)
    if np.count_nonzero(measured) >= 2:
        _fit_measured_to_paper(extra, measured, missing3, omega, float(fit_power))
    rest = np.maximum(missing3 - extra[measured].sum(0), 0.0)  # (3,) what the others share
    if (~measured).any():
        p = prior_irr[~measured]
        if glow_prior > 0 and np.count_nonzero(~measured) >= 2:  # (one alone takes the whole rest)
            if compiled:
                glow = kernels.glow_factors(idx, lab, depth, upper, env[:hu], part, full, n, float(glow_prior),
                                            *_GLOW_WHITE)
            else:
                glow = _glow_factors(env[:hu], upper, labels, n, lab, part, full, float(glow_prior))
            p = p * glow[~measured]
            if thin_prior > 0 and pixel_density is not None:
                thin_of = kernels.thin_factors if compiled else _thin_factors
                p = p * thin_of(depth, lab, pixel_texels, full, n, float(thin_prior), float(thin_px))[~measured]
        # Each gets at least min_excess of what its clipped texels show (it clipped: its true
        # radiance is over the clip level), as far as the rest reaches; the prior splits the rest.
        floor = min_excess * part_irr3[~measured]  # (m, 3)
        floor *= np.minimum(1.0, rest / np.maximum(floor.sum(0), 1e-12))[None]
        extra[~measured] = floor + (rest - floor.sum(0))[None] * (p / max(p.sum(), 1e-12))[:, None]
    if point_search is not None and point_search.get("result") is not None:
        k, S, alpha = point_search["result"]
        c = int(looks[k])
        if measured[c]:
            # the region's light located at S (see _locate_point): S becomes a region of its own
            # and takes the point's share of the region's light plus its own part of the rest
            lab = lab.copy()
            lab[S] = n
            irr_S = (wflat.take(S)[:, None] * part.take(S, axis=0)).sum(0)  # (3,)
            frac = (irr_S / np.maximum(part_irr3[c], 1e-12)).clip(0.0, 1.0)
            extra_S = extra[c] * (alpha + (1.0 - alpha) * frac)
            extra = np.concatenate([extra, extra_S[None]])
            extra[c] = extra[c] - extra_S
            part_irr3 = np.concatenate([part_irr3, irr_S[None]])
            part_irr3[c] = part_irr3[c] - irr_S
            mean_cos = np.append(mean_cos, mean_cos[c])
            n += 1
    if core_power > 0 and not measured.all():
        unmeasured = np.zeros(n, bool)  # (n: with a located point's region, measured)
        unmeasured[: len(measured)] = ~measured
        core_of = kernels.core_weighted_part if compiled else _core_weighted_part
        part = core_of(part, wflat, full, depth, lab, unmeasured, _GLOW_WHITE[0], float(core_power))
    if clip_depth_px is not None:
        depth_px = np.asarray(clip_depth_px, np.float32).reshape(-1).take(idx)
        if compiled:
            part = kernels.blob_centre_weighted_part(part, wflat, full, depth_px, lab, mean_cos, _GLOW_WHITE[0],
                                                     _BLOB_CENTRE_PX, _BLOB_CENTRE_MIN_DZ)
        else:
            part = _blob_centre_weighted_part(part, wflat, full, depth_px, lab, mean_cos)
    g = extra / np.maximum(part_irr3, 1e-12)  # (n, 3) per-region factor on its clipped texels (minus one)
    out = env if in_place else env.copy()
    apply_gains = kernels.apply_clipped_gains if compiled else _apply_clipped_gains
    scale = apply_gains(out.reshape(-1, 3), idx, lab, part, wflat, full, np.ascontiguousarray(g),
                        np.asarray(missing, np.float64), float(max_scale), float(partial_max_gain))
    return out, scale, E_pred


def _fit_measured_to_paper(extra: np.ndarray, measured: np.ndarray, missing3: np.ndarray, omega: np.ndarray,
                           power: float) -> None:
    """Where the measured regions' extra (``extra`` (n, 3), rows ``measured`` (n,) bool) adds up
    to more than the paper says is missing (``missing3`` (3,)), per channel, cut the excess from
    them in proportion to their extra times their solid angle (``omega`` (n,)) ** ``power``, in
    place: a broad region's shadow is a soft penumbra that others' shadows overlap, and reads
    too dark, a lamp's is sharp. (Before, the gains' one factor per channel scaled every region
    down alike: the benchmark's adams at 640x480, its lamp's share read right at 0.641 of the
    floor's light and its sky's parts at 0.39 for 0.31 true, ended with the lamp at 0.58; SH
    error 5.02 -> 4.02 %, and on 260 8-bit frames two more meet both targets, none fewer.)"""
    em = extra[measured]
    over = np.maximum(em.sum(0) - missing3, 0.0)
    if not (over > 0).any():
        return
    share = em * (omega[measured] ** power)[:, None]
    share /= np.maximum(share.sum(0, keepdims=True), 1e-30)
    extra[measured] = em - np.minimum(em, share * over[None])


def _use_shadow_memory(memory, extra: np.ndarray, measured: np.ndarray, obs_irr3: np.ndarray,
                       paper3: np.ndarray, missing3: np.ndarray, E_pred: np.ndarray, idx: np.ndarray, lab: np.ndarray,
                       tex_dirs: np.ndarray, dir_sums: np.ndarray, omega: np.ndarray, w: int, h: int) -> None:
    """:func:`recover_clipped_energy`'s use of a ShadowMemory, in place on ``extra`` (n, 3)
    and ``measured`` (n,): this frame's measured regions are remembered (each by its texel
    nearest its mean direction, with its share of the paper's light), and the unmeasured ones
    that hold remembered shares take them, all of them together at most what this frame
    leaves missing. ``memory.last_recalled``: how many did."""
    lum = lambda v: float(luminance(np.asarray(v, np.float32)))
    memory.begin_frame(lum(paper3) / max(lum(E_pred), 1e-12))
    recalled = memory.recall(idx, lab, omega, w, h)
    cs = np.flatnonzero(measured)
    # Where every region was measured, their shares must add up to what the paper says is
    # missing; where they are far off (a lamp and a sky clipped as one region, its shadow read
    # as the sky's), this frame's shadows are not worth keeping.
    off = abs(lum(extra[cs].sum(0)) / max(lum(missing3), 1e-12) - 1.0)
    consistent = bool((~measured).any()) or off <= _MEMORY_CONSISTENCY
    if len(cs) and consistent:
        dirs = dir_sums / np.maximum(np.linalg.norm(dir_sums, axis=1, keepdims=True), 1e-12)
        near = np.einsum("ij,ij->i", tex_dirs, dirs[lab])  # (N,) each texel's cosine to its region's mean
        reps = []
        for c in cs.tolist():
            mine = np.flatnonzero(lab == c)
            reps.append(tex_dirs[mine[np.argmax(near[mine])]])
        shares = (extra[cs] + obs_irr3[cs]) / np.maximum(paper3, 1e-12)[None]
        memory.remember(np.array(reps), shares, cs, idx, lab, omega, w, h)
    fill = np.flatnonzero(~measured & np.isfinite(recalled[:, 0]))
    if len(fill):
        add = np.maximum(recalled[fill] * paper3[None] - obs_irr3[fill], 0.0)  # (m, 3)
        rest = np.maximum(missing3 - extra[measured].sum(0), 0.0)  # (3,) what this frame leaves
        over = lum(add.sum(0)) / max(lum(rest), 1e-12)
        extra[fill] = add / max(over, 1.0)  # (the paper says how much is missing in all)
    measured[fill] = True
    memory.last_recalled = len(fill)


_MEMORY_CONSISTENCY = 0.3  # a frame whose regions were all measured is remembered if they add up to within 30 %
_GLOW_WHITE = (0.6, 0.9)  # the fractions of a region's texels clipped in all three channels over which
# its rim factor goes from not applying to applying in full (see _glow_factors)


def _glow_factors(env_upper: np.ndarray, upper: np.ndarray, labels: np.ndarray, n: int, lab: np.ndarray,
                  part: np.ndarray, full: np.ndarray, power: float, white_from: float = _GLOW_WHITE[0],
                  white_to: float = _GLOW_WHITE[1]) -> np.ndarray:
    """(n,) factors on the size prior of the n clipped regions, from how bright their rims are.

    A clipped region's rim (its unclipped 8-neighbours on ``env_upper`` (h, W, 3), the upper
    rows; ``upper`` (h, W) the clipped mask, ``labels`` (h, W) its regions 1..n) tells how its
    radiance falls off: near the clip level, the region is the top of a smooth profile (a
    sun's aureole, bright sky), a little over the clip; a lamp's edge is sharp, its rim its
    dark surround. The factor is (1 - rim / clip) ** ``power``, the rim's mean max-channel
    radiance over the clip level (the largest value of the clipped channels ``part`` (N, 3)
    of the texels of regions ``lab`` (N,) 0..n-1, ``full`` (N,) clipped in all three); the rim
    level is at most 0.95 and 0 where a region has none. It applies in full to regions
    whose texels clipped in all three channels (a fraction of ``white_to`` or more) and not at
    all under ``white_from``: a tinted region (clipped in one or two channels, the city lights
    of a night sky) is capped otherwise (``partial_max_gain``), and its rim says less.
    (The 20 benchmark and held-out maps, 8-bit: immenstadter, whose two regions' shadows are
    hidden, 7.6 -> 2.8 % SH error at 640x480 and 5.5 -> 0.8 % at 1280x720; none worse.)
    """
    clip = float(part.max())  # (the fully clipped texels' value: a partly clipped channel reads no more)
    near = cv2.dilate(np.ascontiguousarray(labels[: upper.shape[0]], np.float32), np.ones((3, 3), np.uint8))
    rim = (~upper) & (near > 0)  # unclipped texels next to a region (the largest label where two meet)
    of = near[rim].astype(np.int64) - 1
    level = np.bincount(of, env_upper[rim].max(axis=1), minlength=n)[:n]
    count = np.bincount(of, minlength=n)[:n]
    level = np.clip(level / np.maximum(count, 1) / max(clip, 1e-12), 0.0, 0.95)  # (no rim: 0, factor 1)
    size, white = _region_white_counts(lab, full, n)
    white = white / np.maximum(size, 1)
    weight = np.clip((white - white_from) / (white_to - white_from), 0.0, 1.0)
    return (1.0 - level) ** (power * weight)


_BLOB_CENTRE_PX = 2.0  # texels this deep in the frame's clipped blob (frame pixels) or deeper weigh alike
_BLOB_CENTRE_MIN_DZ = 0.17  # sin 10 deg: regions lower than this on the mean keep their texels' weights


def _blob_centre_weighted_part(part: np.ndarray, wflat: np.ndarray, full: np.ndarray, depth_px: np.ndarray,
                               lab: np.ndarray, mean_dz: np.ndarray) -> np.ndarray:
    """``part`` (N, 3), the clipped channels' radiance of the clipped texels the gains scale,
    re-weighted inside the regions whose texels are mostly (at least ``_GLOW_WHITE[0]``)
    clipped in all three channels (``full`` (N,)) and whose mean d_z (``mean_dz`` (n,)) is at
    least ``_BLOB_CENTRE_MIN_DZ``: their white texels' weights go as min(``depth_px``,
    ``_BLOB_CENTRE_PX``) ** 2, with ``depth_px`` (N,) how deep in the frame's clipped blob the
    texel lies, scaled so that each region's +Z irradiance per unit gain (``wflat`` (N,) times
    the channel) stays its own, per channel. A lamp far over the clip level clips a blob a
    pixel or two wider than itself all round (the blur); where one frame pixel spans many
    texels that edge covers most of the region's texels, and the light spread evenly over them
    sat off the lamp (the strongest light 3.4-4.0 deg off on interior's fresh draws). A window
    or a sky deeper than 2 px all round stays even inside. Over 260 8-bit frames (the
    benchmark's, all maps' first draw, the fresh and a checking draw) both targets on 185 ->
    189, the strongest light within its target on 243 -> 248 (docs/lighting.md). Kernel twin:
    ``recovery_kernels.blob_centre_weighted_part``."""
    m = len(mean_dz)
    size, white = _region_white_counts(lab, full, m)
    sel = (white >= _GLOW_WHITE[0] * size) & (white > 0) & (mean_dz >= _BLOB_CENTRE_MIN_DZ)
    if not sel.any():
        return part
    on = np.flatnonzero(sel[lab] & full)
    li = lab.take(on)
    q = (np.minimum(np.maximum(depth_px.take(on).astype(np.float64), 1e-3), _BLOB_CENTRE_PX) ** 2)[:, None]
    pl = wflat.take(on)[:, None] * part.take(on, axis=0)  # (K, 3) the white texels' +Z irradiance per unit gain
    bins = (3 * li[:, None] + np.arange(3)).reshape(-1)  # one bincount for the three channels
    num = np.bincount(bins, pl.reshape(-1), minlength=3 * m).reshape(m, 3)
    den = np.bincount(bins, (pl * q).reshape(-1), minlength=3 * m).reshape(m, 3)
    out = part.copy()
    out[on] *= q * (num / np.maximum(den, 1e-30))[li]
    return out


def _region_white_counts(lab: np.ndarray, full: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n,) texels and (n,) texels clipped in all three channels (``full`` (N,) bool) of each
    of the n regions ``lab`` (N,) 0..n-1 (kernel twin: ``recovery_kernels._region_white_counts``)."""
    return np.bincount(lab, minlength=n)[:n], np.bincount(lab[full], minlength=n)[:n]


def _thin_factors(depth: np.ndarray, lab: np.ndarray, pixel_texels: np.ndarray, full: np.ndarray, n: int,
                  power: float, min_px: float) -> np.ndarray:
    """(n,) factors on the size prior of the n clipped regions, from how deep they are.

    The camera's blur spreads a source's light about a pixel beyond it: one far over the clip
    level clips a blob that reaches a pixel or more beyond the source all round, so a region
    whose deepest texel (``depth`` (N,) texels to the unclipped, less half a texel) lies under
    ``min_px`` frame pixels (``pixel_texels`` (N,) a pixel's width in texels there) from the
    unclipped barely clipped: (deepest / ``min_px``) ** ``power``, at least 0.05 ** ``power``.
    Only regions with a texel clipped in all three channels (``full`` (N,)); one clipped in
    one or two channels only is capped (``partial_max_gain``) and hands its light on anyway.
    ``lab`` (N,) the texels' regions 0..n-1. (On the 20 benchmark and held-out maps, 8-bit:
    night at 640x480, whose small horizon regions took the light of the large ones, 13.6 ->
    6.7 % SH error; no other map moves.)
    """
    deepest = np.zeros(n)
    np.maximum.at(deepest, lab, (np.asarray(depth, np.float64) - 0.5) / pixel_texels)
    white = _region_white_counts(lab, full, n)[1] > 0
    return np.where(white, np.clip(deepest / min_px, 0.05, 1.0) ** power, 1.0)


def _core_weighted_part(part: np.ndarray, wflat: np.ndarray, full: np.ndarray, depth: np.ndarray, lab: np.ndarray,
                        unmeasured: np.ndarray, white_below: float, power: float) -> np.ndarray:
    """``part`` (N, 3), the clipped channels' radiance of the clipped texels, the gains scale,
    re-weighted inside the regions whose light the prior placed (``unmeasured`` (m,) bool, per
    region 0..m-1 of ``lab`` (N,)) and whose texels clipped in all three channels (``full``
    (N,)) are some but under ``white_below`` of theirs: a tinted region, whose light is in its
    white cores (its one- and two-channel texels are capped, ``partial_max_gain``). Its white
    texels' weights go as ``depth`` (N,, texels to the unclipped) ** ``power`` (the blur's
    profile: the deeper, the brighter), scaled so that their +Z irradiance per unit gain
    (``wflat`` (N,) times the mean channel) stays the region's. Returns ``part`` itself where no
    region is re-weighted. (On the 20 benchmark and held-out maps, 8-bit: night, whose horizon
    regions are city lights a few texels wide in regions tens of degrees wide, 6.7 -> 4.8 % SH
    error at 640x480 and 7.0 -> 6.2 % at 1280x720; no other map moves by over 0.1 point.)
    """
    m = len(unmeasured)
    size, white = _region_white_counts(lab, full, m)
    sel = unmeasured & (white > 0) & (white < white_below * size)
    if not sel.any():
        return part
    on = sel[lab] & full
    q = np.where(on, np.maximum(np.asarray(depth, np.float64), 1e-3) ** power, 1.0)
    pl = wflat * (part[:, 0] + part[:, 1] + part[:, 2]) / 3.0
    num = np.bincount(lab, pl * on, minlength=m)[:m]
    den = np.bincount(lab, pl * q * on, minlength=m)[:m]
    f = np.where(on, q * (num / np.maximum(den, 1e-30))[lab], 1.0)
    return part * f[:, None]


def _clipped_texel_stats(env, clipped_rgb, idx, lab, n, wts, sa_grid, dirs_grid):
    """NumPy :func:`probelit.probe.recovery_kernels.clipped_texel_stats` (same arguments, same
    results to rounding)."""
    # (N, 3) the clipped channels of the clipped texels (0 in the channels that did not clip)
    crgb = clipped_rgb.take(idx, axis=0)
    seen = env.take(idx, axis=0).astype(np.float64)
    part = seen * crgb
    wflat = wts.take(idx).astype(np.float64)
    sa = sa_grid.take(idx)
    tex_dirs = dirs_grid.take(idx, axis=0)
    # (n, 3) +Z irradiance of each region's clipped channels as observed, and of all its channels
    lab3 = (lab[:, None] * 3 + np.arange(3)).reshape(-1)  # (N * 3,) region and channel, for one bincount
    part_irr3 = np.bincount(lab3, (wflat[:, None] * part).reshape(-1), minlength=3 * n).reshape(n, 3)
    obs_irr3 = np.bincount(lab3, (wflat[:, None] * seen).reshape(-1), minlength=3 * n).reshape(n, 3)
    omega = np.bincount(lab, sa, minlength=n)
    cos_sum = np.bincount(lab, wflat, minlength=n)
    dir_sums = np.stack([np.bincount(lab, tex_dirs[:, i] * sa, minlength=n) for i in range(3)], 1)
    return part, wflat, sa, crgb.all(axis=1), tex_dirs, part_irr3, obs_irr3, omega, cos_sum, dir_sums


def _apply_clipped_gains(out, idx, lab, part, wflat, full, g, missing, max_scale, partial_max_gain) -> np.ndarray:
    """NumPy :func:`probelit.probe.recovery_kernels.apply_clipped_gains`: raises the clipped
    texels ``idx`` of ``out`` (H*W, 3) in place; returns the mean factor per channel (3,)."""
    n = g.shape[0]
    g_t = g[lab]  # (N, 3) per texel
    C = np.einsum("t,tc,tc->c", wflat, g_t, part)  # irradiance a unit k adds, per channel
    C_plain = wflat @ part
    k = np.where((C > 1e-12) & (missing > 0), missing / np.maximum(C, 1e-12), 0.0)
    gain = np.minimum(g_t * k[None, :], max_scale - 1.0)  # per texel and channel
    if full.any() and not full.all():
        gain = _move_partial_gain(gain, full, wflat[:, None] * part, lab, n, partial_max_gain, max_scale)
        C = np.einsum("tc,tc->c", wflat[:, None] * part, gain)
        k = np.ones(3)  # C now holds what the gains add; the scale below reads it per channel
    out[idx] += (part * gain).astype(np.float32)
    return np.where(C_plain > 1e-12, 1.0 + k * C / np.maximum(C_plain, 1e-12), 1.0)
