"""Find the mirror ball in a frame from the marker pose, and judge whether it is usable.

The ball's image is the perspective projection of a sphere: the outline is where the tangent
cone from the camera centre touches it (an ellipse for an undistorted camera), and the
projected centre is not the outline's centre. A small search of the centre offset against
image edges absorbs a pixel or two of pose error.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from probelit.core.color import luminance
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, Pose, Rig
from probelit.probe.environment import ProbeObservation
from probelit.probe.robust import median0
from probelit.probe.unwrap import perpendicular_basis, project_c


# The edge search and the sharpness read the luminance clipped at the 8-bit white level (1.0 in
# linear camera units): in an HDR frame a lamp reflected near the ball's rim would otherwise
# give gradients hundreds of times the outline's own and pull the fitted outline onto its edge.
EDGE_WHITE = 1.0


class ProbeRejected(ProbelitError):
    """The ball is not usable in this frame (too small, behind the camera, cut, blurred)."""


@lru_cache(maxsize=4)
def _gauss_taps(sigma: float) -> np.ndarray:
    """The float32 taps cv2.GaussianBlur uses for ``sigma`` on float images (size 8 sigma + 1,
    odd), read-only."""
    k = int(round(sigma * 8 + 1)) | 1
    g = cv2.getGaussianKernel(k, sigma, cv2.CV_32F).ravel()
    g.setflags(write=False)
    return g


@lru_cache(maxsize=8)
def _circle(n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.cos(t)[:, None], np.sin(t)[:, None]


def _tangent_circle(center_c: np.ndarray, radius_m: float) -> tuple:
    """Centre ct (3,), radius rt and in-plane unit vectors e1, e2 (3,) of the circle in C where
    the tangent cone from the camera centre touches the sphere."""
    c = np.asarray(center_c, np.float64)
    D = float(np.sqrt(c @ c))
    a = c / D
    e1, e2 = perpendicular_basis(a)
    # The tangent circle: centre a (D - r^2/D), radius r sqrt(1 - r^2/D^2).
    ct = a * (D - radius_m ** 2 / D)
    rt = radius_m * np.sqrt(max(1.0 - (radius_m / D) ** 2, 0.0))
    return ct, rt, e1, e2


def sphere_outline_c(center_c: np.ndarray, radius_m: float, n: int = 64) -> np.ndarray:
    """(n, 3) points in C where the tangent cone from the camera centre touches the sphere."""
    ct, rt, e1, e2 = _tangent_circle(center_c, radius_m)
    cos_t, sin_t = _circle(n)
    return ct + (rt * cos_t) * e1 + (rt * sin_t) * e2


def sphere_outline_px(camera: Camera, center_c: np.ndarray, radius_m: float, n: int = 64) -> np.ndarray:
    """(n, 2) pixels of the ball's true perspective outline (with the camera's distortion)."""
    return project_c(camera, sphere_outline_c(center_c, radius_m, n))


def _outline_normals(outline: np.ndarray) -> np.ndarray:
    """(n, 2) unit outward normals of a closed polygon (n, 2)."""
    nxt = np.concatenate([outline[1:], outline[:1]])
    prv = np.concatenate([outline[-1:], outline[:-1]])
    tang = nxt - prv
    nrm = np.stack([tang[:, 1], -tang[:, 0]], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
    outward = np.sum(nrm * (outline - outline.mean(axis=0)), axis=1) >= 0
    return np.where(outward[:, None], nrm, -nrm)


def _roi(camera: Camera, outline: np.ndarray, margin: float) -> tuple[int, int, int, int]:
    """Frame region (x0, x1, y0, y1), end exclusive, around ``outline`` (n, 2) px plus
    ``margin`` px, inside the frame."""
    return _roi_of_bounds(camera, outline.min(axis=0).tolist(), outline.max(axis=0).tolist(), margin)


def _roi_of_bounds(camera: Camera, lo: list, hi: list, margin: float) -> tuple[int, int, int, int]:
    """:func:`_roi` of an outline whose smallest and largest (x, y) are ``lo`` and ``hi`` (Python
    floats and min/max: NumPy's scalar calls cost more)."""
    # (clamped to the integer bounds before rounding: the same, and finite where NumPy's was)
    x0 = math.floor(min(max(lo[0] - margin, 0), camera.width - 1))
    x1 = math.ceil(min(max(hi[0] + margin, x0), camera.width - 1)) + 1
    y0 = math.floor(min(max(lo[1] - margin, 0), camera.height - 1))
    y1 = math.ceil(min(max(hi[1] + margin, y0), camera.height - 1)) + 1
    return x0, x1, y0, y1


def _edge_scores(gx: np.ndarray, gy: np.ndarray, outline: np.ndarray, normals: np.ndarray, offs_x: np.ndarray,
                 offs_y: np.ndarray, floor_frac: float, compiled: bool) -> np.ndarray:
    """(len(offs_x), len(offs_y)) edge scores of the outline shifted over the grid: each
    point's |gradient . normal| over its largest on the grid (plus ``floor_frac`` times the
    median largest), averaged over the points. ``compiled``:
    :func:`probelit.probe.kernels.edge_score_grid` (float bilinear samples); False: cv2.remap
    (1/32-pixel weights)."""
    if compiled:
        from probelit.probe.kernels import edge_score_grid

        return edge_score_grid(gx, gy, np.ascontiguousarray(outline, np.float64), np.ascontiguousarray(normals, np.float64),
                               np.asarray(offs_x, np.float64), np.asarray(offs_y, np.float64), float(floor_frac))
    mx, my = len(offs_x), len(offs_y)
    # Sample both gradients at every shifted outline point in one remap: rows = offsets.
    ox = np.repeat(offs_x, my)[:, None]  # (mx*my, 1): x shift varies slowest
    oy = np.tile(offs_y, mx)[:, None]
    mapx = (outline[None, :, 0] + ox).astype(np.float32)
    mapy = (outline[None, :, 1] + oy).astype(np.float32)
    sx = cv2.remap(gx, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    sy = cv2.remap(gy, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    s = np.abs(sx * normals[None, :, 0] + sy * normals[None, :, 1])  # (mx*my, n)
    peak = s.max(axis=0)
    s = s / (peak + floor_frac * np.median(peak) + 1e-12)[None]
    return s.mean(axis=1).reshape(mx, my)  # [ix, iy]


def refine_offset(gray: np.ndarray, outline: np.ndarray, normals: np.ndarray, search_px: float = 2.0,
                  step_px: float = 0.5, compiled: bool = True, gradients: tuple | None = None,
                  floor_frac: float = 0.1) -> np.ndarray:
    """(2,) image shift of the outline that puts it on the ball's edge.

    ``gray`` is the (smoothed) image region the outline coordinates refer to. Each outline
    point scores a shift by its |gradient . normal| there over its own best (plus
    ``floor_frac`` times the median best, so that points on no edge count for little), and the
    shift with the best mean wins: every point votes alike, and a lamp's reflection just
    inside the rim, far stronger than the ball's own edge, does not pull the outline onto it
    (a test: 1.4 px off with the edge strength summed, 0.3 px so; 320 fresh frames of the
    benchmark's recipe, true pose: the largest shift from the true centre 1.28 -> 0.43 px at
    640x480). Shifts within +-``search_px`` are tried 1 px apart (``step_px`` apart up to 2 px;
    every 4th outline point), then ``step_px`` apart round the best, refined to sub-pixel by
    a parabola per axis; a best shift on the search border means the edge is not there, and
    gives (0, 0).
    ``compiled``: the scores by :func:`probelit.probe.kernels.edge_score_grid`; False:
    cv2.remap (1/32-pixel weights). ``gradients``: (gx, gy) of ``gray`` when the caller has
    them (the 3 x 3 Sobel derivatives / 8).
    """
    if gradients is not None:
        gx, gy = gradients
    else:
        gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    coarse = max(step_px, 1.0) if search_px > 2.0 else step_px
    k = int(round(search_px / coarse))
    every = 4 if coarse != step_px and len(outline) >= 32 else 1  # (the coarse pass: every 4th point will do)
    if compiled:  # the steps below in one call
        from probelit.probe.kernels import refine_offset_grid

        return refine_offset_grid(gx, gy, np.ascontiguousarray(outline, np.float64),
                                  np.ascontiguousarray(normals, np.float64), k, float(coarse), float(step_px), every,
                                  float(floor_frac))
    offs = np.arange(-k, k + 1) * coarse
    score = _edge_scores(gx, gy, outline[::every], normals[::every], offs, offs, floor_frac, compiled)
    ix, iy = divmod(int(np.argmax(score)), score.shape[1])  # (np.unravel_index costs more)
    if ix in (0, 2 * k) or iy in (0, 2 * k):
        return np.zeros(2)
    bx, by = offs[ix], offs[iy]
    if coarse != step_px:  # round the coarse best, step_px apart
        f = np.arange(-2, 3) * step_px
        score = _edge_scores(gx, gy, outline, normals, bx + f, by + f, floor_frac, compiled)
        ix, iy = divmod(int(np.argmax(score)), score.shape[1])
        ix, iy = min(max(ix, 1), 3), min(max(iy, 1), 3)  # (the coarse step bounds the best: keep its neighbours)
        bx, by = bx + f[ix], by + f[iy]

    def parabola(sm, s0, sp):
        den = sm - 2 * s0 + sp
        return 0.0 if den >= 0 else float(min(max(0.5 * (sm - sp) / den, -0.5), 0.5))  # (np.clip: slower on scalars)

    dx = parabola(score[ix - 1, iy], score[ix, iy], score[ix + 1, iy])
    dy = parabola(score[ix, iy - 1], score[ix, iy], score[ix, iy + 1])
    return np.array([bx + dx * step_px, by + dy * step_px])


def edge_sharpness(gray: np.ndarray, outline: np.ndarray, normals: np.ndarray, radius_px: float,
                   compiled: bool = True) -> float:
    """Edge sharpness across the outline in [0, 1]: the steepest slope of the intensity profile
    along the outline normal (per pixel) over the step's contrast, median over the half of the
    outline with the most contrast. A step spread by a Gaussian of sigma px gives about
    1 / (2.5 sigma); a crisp edge about 1. 1.0 where no part of the outline has contrast.
    ``compiled``: the profiles by :func:`probelit.probe.kernels.edge_profiles`; False: cv2.remap."""
    w = min(max(0.5 * radius_px, 3.0), 12.0)
    t = np.arange(-w, w + 1e-9, 0.5)
    band = max(2, len(t) // 4)
    if compiled:  # (the profiles and the steps below in one call)
        from probelit.probe.kernels import edge_sharpness_kernel

        return float(edge_sharpness_kernel(gray, np.ascontiguousarray(outline, np.float64),
                                           np.ascontiguousarray(normals, np.float64), t, band))
    else:
        px = (outline[:, None, 0] + t[None, :] * normals[:, None, 0]).astype(np.float32)
        py = (outline[:, None, 1] + t[None, :] * normals[:, None, 1]).astype(np.float32)
        prof = cv2.remap(gray, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)  # (n, m)
        contrast = np.abs(prof[:, -band:].mean(axis=1) - prof[:, :band].mean(axis=1))
        slope = np.abs(np.diff(prof, axis=1)).max(axis=1) / 0.5
        scale = float(np.abs(prof).max()) + 1e-12
    strong = contrast > max(0.05 * scale, median0(contrast))
    if np.count_nonzero(strong) < 4:
        return 1.0
    return float(min(max(median0(slope[strong] / contrast[strong]), 0.0), 1.0))


def locate_probe(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose, *,
                 refine: bool = True, search_px: float | None = None, n_outline: int = 64,
                 min_radius_px: float = 8.0, min_visible_fraction: float = 0.9,
                 min_sharpness: float = 0.12, check_sharpness: bool = True, compiled: bool = True) -> ProbeObservation:
    """Where the ball of ``rig`` is in a frame (H, W, 3) linear RGB, seen by ``camera`` at
    ``pose``; raises :class:`ProbeRejected` if it is too small, behind the camera, cut by the
    frame edge or blurred (thresholds are the keyword arguments). ``refine``: move the outline
    onto the ball's edge in the frame (:func:`refine_offset`), within ``search_px`` (default
    0.3 of the ball's radius, at least 2 px: a ball mounted some 7 mm off where the rig file
    says, or the pose's own error). ``compiled``: the edge search's and sharpness's samples by
    :mod:`probelit.probe.kernels` (False: cv2.remap)."""
    r = float(rig.probe.radius_m)
    c = pose.to_camera(rig.probe.center_m)
    if c[2] <= r * 1.0001 or math.sqrt(c.dot(c)) <= r * 1.7:  # (np.linalg.norm's value, for less)
        raise ProbeRejected(f"mirror ball: behind or too close to the camera (centre depth {c[2]:.3f} m)")
    if compiled and not camera.has_distortion:  # the outline, its points in the frame and its bounds in one call
        from probelit.probe.kernels import outline_in_frame

        ct, rt, e1, e2 = _tangent_circle(c, r)
        outline, inside, lo, hi = outline_in_frame(ct, float(rt), e1, e2, *_circle(n_outline), camera.K, camera.width,
                                                   camera.height)
        bounds = lo.tolist(), hi.tolist()
    else:
        outline = sphere_outline_px(camera, c, r, n_outline)
        inside = ((outline[:, 0] >= 0) & (outline[:, 0] <= camera.width - 1)
                  & (outline[:, 1] >= 0) & (outline[:, 1] <= camera.height - 1))
        bounds = outline.min(axis=0).tolist(), outline.max(axis=0).tolist()
    visible = np.count_nonzero(inside) / len(inside)
    x, y = outline[:, 0], outline[:, 1]
    # Shoelace area; the next vertex by concatenation (what np.roll(., -1) gives, for less).
    x_next, y_next = np.concatenate([x[1:], x[:1]]), np.concatenate([y[1:], y[:1]])
    area = 0.5 * abs(np.dot(x, y_next) - np.dot(y, x_next))
    radius_px = float(np.sqrt(area / np.pi))
    if radius_px < min_radius_px:
        raise ProbeRejected(f"mirror ball: too small in the frame ({radius_px:.1f} px < {min_radius_px:g} px)")
    if visible < min_visible_fraction:
        raise ProbeRejected(f"mirror ball: cut by the frame edge ({100 * visible:.0f}% of its outline visible)")
    if search_px is None:
        search_px = max(2.0, 0.3 * radius_px)
    x0, x1, y0, y1 = _roi_of_bounds(camera, *bounds, max(search_px + 4.0, 10.0))  # (the shifted outline and its taps; as before up to 6 px)
    grads = None
    frame = np.asarray(frame_linear_rgb)
    if compiled and frame.dtype == np.float32 and frame.ndim == 3 and frame.flags.c_contiguous:
        from probelit.probe.kernels import roi_gray_gradients

        gray, gx, gy = roi_gray_gradients(frame, x0, y0, x1, y1, _gauss_taps(0.7), EDGE_WHITE)
        grads = (gx, gy)
    else:
        roi = np.ascontiguousarray(frame[y0:y1, x0:x1], np.float32)
        gray = cv2.GaussianBlur(np.minimum(luminance(roi), np.float32(EDGE_WHITE)), (0, 0), 0.7)
    local = outline - np.array([x0, y0])
    if compiled:
        from probelit.probe.kernels import outline_normals

        normals = outline_normals(np.ascontiguousarray(outline, np.float64))
    else:
        normals = _outline_normals(outline)
    offset = np.zeros(2)
    pts, nrm = local[inside], normals[inside]  # (the points in the frame, selected once)
    if refine:
        offset = refine_offset(gray, pts, nrm, search_px, compiled=compiled, gradients=grads)
        if offset[0] != 0 or offset[1] != 0:
            # Move the centre parallel to the image plane so its projection shifts by ``offset``.
            c = c + c[2] * np.array([offset[0] / camera.fx, offset[1] / camera.fy, 0.0])
            # A shift of a pixel or two leaves the outline's shape as it is (to ~1e-3 px).
            outline = outline + offset
            pts = pts + offset
    sharp = edge_sharpness(gray, pts, nrm, radius_px, compiled=compiled)
    if check_sharpness and sharp < min_sharpness:
        raise ProbeRejected(f"mirror ball: too blurred (edge sharpness {sharp:.2f} < {min_sharpness:g})")
    center_px = project_c(camera, c)
    return ProbeObservation(center_px=center_px, radius_px=radius_px, visible_fraction=visible,
                            sharpness=sharp, outline_px=outline, center_c=c, offset_px=offset)
