"""Exact perspective unwrap of a mirror ball seen by a calibrated camera.

Geometry, in the camera frame C (metres): the ball has centre ``c`` and radius ``r``; the camera
sits at the origin. A frame pixel's ray hits the ball at ``p = c + r n`` and reflects about the
normal ``n`` into the direction ``d``; ``R^T d`` is that direction in M.

Forward (pixel -> direction): :func:`pixel_to_direction`.
Inverse (direction -> pixel), used to fill environment maps:
- :func:`direction_to_pixel_exact`, the reference: fixed-point iterations ``n = normalize(d + v)``
  with ``v`` the unit vector from the surface point to the camera, started from ``v`` at the
  centre;
- :func:`direction_to_pixel`, the fast path: in the plane of ``d`` and ``v0`` (the direction from
  the ball's centre to the camera) the solution depends only on the angle ``gamma`` between them
  and on ``r / |c|``, so a table of ``n = a(gamma) d + b(gamma) v0`` built once replaces the
  iterations; equirect maps are computed on a grid ``lowres`` times coarser (the mapping is smooth
  away from the blind spot) and upsampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from probelit.core.envmap import equirect_solid_angles
from probelit.core.types import Camera, Pose, Rig


@dataclass(frozen=True)
class BallView:
    """A mirror ball as one camera sees it: all the unwrap needs.

    ``R`` (3, 3) rotates M into C; ``center_c`` (3,) is the ball centre in C, metres;
    ``reflectance`` (3,) RGB.
    """

    camera: Camera
    R: np.ndarray
    center_c: np.ndarray
    radius_m: float
    reflectance: np.ndarray

    @staticmethod
    def from_pose(camera: Camera, rig: Rig, pose: Pose, center_c: np.ndarray | None = None) -> "BallView":
        """The ball of ``rig`` under ``pose``; ``center_c`` overrides the centre (e.g. refined)."""
        c = pose.to_camera(rig.probe.center_m) if center_c is None else np.asarray(center_c, np.float64)
        return BallView(camera, pose.R, np.asarray(c, np.float64).reshape(3), float(rig.probe.radius_m),
                        np.asarray(rig.probe.reflectance, np.float64))

    # (Worked out once per view: a frame asks for each several times.)
    @cached_property
    def distance_ratio(self) -> float:
        """|c| / r: camera distance in ball radii (infinite for an orthographic view)."""
        return float(_norm(self.center_c) / self.radius_m)

    @cached_property
    def view_dir_c(self) -> np.ndarray:
        """(3,) unit vector from the ball centre towards the camera, in C."""
        return -self.center_c / _norm(self.center_c)

    @cached_property
    def view_dir_m(self) -> np.ndarray:
        """(3,) unit vector from the ball centre towards the camera, in M."""
        return self.R.T @ self.view_dir_c


def _norm(v: np.ndarray):
    """np.linalg.norm(v) of a float vector (its value: sqrt(v . v)), without its per-call cost."""
    return np.sqrt(v.dot(v)) if v.ndim == 1 and v.dtype.kind == "f" else np.linalg.norm(v)


def project_c(camera: Camera, p_c: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) of points ``p_c`` (..., 3) in C (with the camera's distortion)."""
    p = np.asarray(p_c, np.float64)
    shape = p.shape[:-1]
    if not camera.has_distortion and p.ndim == 1:  # one point: Python floats (NumPy's calls cost more)
        K = camera.K
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        return np.array([float(K[0, 0]) * x / z + float(K[0, 1]) * y / z + float(K[0, 2]),
                         float(K[1, 1]) * y / z + float(K[1, 2])])
    if not camera.has_distortion:
        K = camera.K
        z = p[..., 2]
        out = np.empty(shape + (2,))  # (filled in place: np.stack costs more on small arrays)
        out[..., 0] = K[0, 0] * p[..., 0] / z + K[0, 1] * p[..., 1] / z + K[0, 2]
        out[..., 1] = K[1, 1] * p[..., 1] / z + K[1, 2]
        return out
    pts, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.dist)
    return pts.reshape(*shape, 2)


def pixel_rays_c(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    """Unit ray directions (N, 3) in C through pixels (N, 2), undistorting."""
    px = np.asarray(pixels, np.float64).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(px, camera.K, camera.dist).reshape(-1, 2)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def pixel_to_direction(view: BallView, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward unwrap: reflected directions (N, 3) in M for frame pixels (N, 2), and a (N,) bool
    of pixels whose ray hits the ball (direction NaN elsewhere)."""
    ray = pixel_rays_c(view.camera, pixels)
    c, r = view.center_c, view.radius_m
    # Ray x = t ray, |x - c| = r: t^2 - 2 t (ray.c) + |c|^2 - r^2 = 0, nearest root.
    bc = ray @ c
    disc = bc * bc - (c @ c - r * r)
    hit = disc >= 0
    t = bc - np.sqrt(np.where(hit, disc, np.nan))
    n = (t[:, None] * ray - c) / r
    d_c = ray - 2.0 * np.sum(ray * n, axis=1, keepdims=True) * n
    return d_c @ view.R, hit  # rows: R^T d


def direction_to_pixel_exact(view: BallView, d_m: np.ndarray, max_iter: int = 3000,
                             tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference inverse unwrap by fixed-point iteration.

    Returns pixels (..., 2), the ball points (..., 3) in C, and a (...) bool that is False where
    the ball cannot show the direction (behind the ball, as seen from the camera). Convergence
    slows near the outline (grazing rays), hence the generous ``max_iter``; within about two
    degrees of the hidden cone it may stall and report False (always inside the blind spot).
    """
    d_c = np.asarray(d_m, np.float64) @ view.R.T
    shape = d_c.shape
    d_c = d_c.reshape(-1, 3)
    c, r = view.center_c, view.radius_m
    v0 = -c / np.linalg.norm(c)
    n = d_c + v0
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    # Directions beyond pi - asin(r/|c|) from v0 have no reflection point: do not iterate them.
    active = np.flatnonzero(d_c @ v0 > np.cos(max_gamma(view.distance_ratio)))
    for _ in range(max_iter):
        if not len(active):
            break
        p = c + r * n[active]
        v = -p / np.linalg.norm(p, axis=-1, keepdims=True)
        n_new = d_c[active] + v
        n_new /= np.linalg.norm(n_new, axis=-1, keepdims=True)
        step = np.max(np.abs(n_new - n[active]), axis=-1)
        n[active] = n_new
        active = active[step >= tol]
    n = n.reshape(shape)
    d_c = d_c.reshape(shape)
    p = c + r * n
    v = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    # Valid: the point faces the camera and its mirror reflection really sends the ray along d.
    i = -v
    refl = i - 2.0 * np.sum(i * n, axis=-1, keepdims=True) * n
    valid = (np.sum(n * v, axis=-1) > 1e-6) & (np.sum(refl * d_c, axis=-1) > 1.0 - 1e-6)
    return project_c(view.camera, p), p, valid


# --- fast path: a table of the in-plane solution -------------------------------------------

_N_GAMMA = 2049  # samples of gamma over [0, pi]
_N_S = 129  # samples of s = r / |c| over [0, _S_MAX]
_S_MAX = 0.9


@lru_cache(maxsize=1)
def reflection_table() -> np.ndarray:
    """(_N_S, _N_GAMMA, 3) float64: for s = r/|c| and the angle gamma between the reflected
    direction d and v0 (ball centre -> camera), coefficients (a, b) with n = a d + b v0, and the
    fraction q of the outline radius between the ball point and the outline (1 at the centre,
    0 on the outline, as seen from the camera). NaN where the ball cannot show gamma.

    Built by inverting, per s, the monotonic forward map beta (normal angle from v0) -> gamma.
    """
    gam = np.linspace(0.0, np.pi, _N_GAMMA)
    gam[0] = 1e-7  # a and b have finite limits at gamma = 0
    table = np.full((_N_S, _N_GAMMA, 3), np.nan)
    for j, s in enumerate(np.linspace(0.0, _S_MAX, _N_S)):
        beta_t = np.pi / 2 - np.arcsin(s)  # normal angle at the outline (tangent point)
        beta = np.linspace(0.0, beta_t, 8193)
        nx, nz = np.sin(beta), np.cos(beta)
        if s == 0.0:
            ix, iz = np.zeros_like(beta), -np.ones_like(beta)  # orthographic: rays along -v0
        else:
            ix, iz = nx, nz - 1.0 / s  # ray from the camera at (0, 1/s) (ball radius 1)
            norm = np.hypot(ix, iz)
            ix, iz = ix / norm, iz / norm
        dot = ix * nx + iz * nz
        rx, rz = ix - 2 * dot * nx, iz - 2 * dot * nz
        g_fwd = np.arctan2(rx, rz)  # increasing from 0 to pi - asin(s)
        g_fwd = np.maximum.accumulate(g_fwd)
        ok = gam <= g_fwd[-1]
        b_of_g = np.interp(gam[ok], g_fwd, beta)
        a = np.sin(b_of_g) / np.sin(gam[ok])
        b = np.cos(b_of_g) - a * np.cos(gam[ok])
        if s == 0.0:
            q = 1.0 - np.sin(b_of_g)
        else:
            ang = np.arctan2(np.sin(b_of_g), 1.0 / s - np.cos(b_of_g))  # seen from the camera
            q = 1.0 - np.tan(ang) / np.tan(np.arcsin(s))
        table[j, ok] = np.stack([a, b, q], -1)
    return table


def _row_weights(distance_ratio: float) -> tuple[int, float]:
    """The table rows j, j + 1 and the weight w of row j + 1 that :func:`_table_row_planes`
    blends (the rows are linear in s = r / |c|)."""
    s = 0.0 if not math.isfinite(distance_ratio) else 1.0 / distance_ratio
    if s > _S_MAX:
        raise ValueError(f"camera too close to the ball: |c|/r = {distance_ratio:.2f}")
    x = s / _S_MAX * (_N_S - 1)
    j = min(int(x), _N_S - 2)
    return j, x - j


@lru_cache(maxsize=1)
def _table_planes() -> np.ndarray:
    """(3, _N_S, _N_GAMMA) float64, read-only: :func:`reflection_table`'s a, b and q, each
    contiguous along gamma."""
    planes = np.ascontiguousarray(np.moveaxis(reflection_table(), 2, 0))
    planes.setflags(write=False)
    return planes


def _table_row_planes(distance_ratio: float) -> np.ndarray:
    """(3, _N_GAMMA) contiguous rows a, b and q of the reflection table for a camera
    ``distance_ratio`` = |c| / r, blended between its two nearest rows (linear in s) on the
    contiguous planes in one compiled call. (A frame asks for the same row more than once: the
    last one is kept, read-only.)"""
    global _LAST_ROWS
    last = _LAST_ROWS  # (one read: another thread may replace it)
    if last is not None and last[0] == distance_ratio:
        return last[1]
    from probelit.probe.kernels import blend_table_rows

    j, w = _row_weights(distance_ratio)
    rows = blend_table_rows(_table_planes(), j, float(w))
    rows.setflags(write=False)
    _LAST_ROWS = (distance_ratio, rows)
    return rows


_LAST_ROWS: tuple | None = None


def max_gamma(distance_ratio: float) -> float:
    """Largest angle (radians) between a direction the ball shows and v0: pi - asin(r/|c|)."""
    return float(np.pi - np.arcsin(1.0 / distance_ratio)) if math.isfinite(distance_ratio) else np.pi


def rim_gamma(view: BallView, radius_px: float, rim_px: float) -> float:
    """The angle gamma (radians) beyond which the ball point lies within ``rim_px`` pixels of
    the outline (for a ball whose outline radius is ``radius_px``)."""
    from probelit.probe.kernels import last_index_at_least

    i = last_index_at_least(_table_row_planes(view.distance_ratio)[2], float(radius_px), float(rim_px))
    return float(np.pi * i / (_N_GAMMA - 1)) if i >= 0 else 0.0


def direction_to_pixel(view: BallView, d_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fast inverse unwrap through the table: pixels (..., 2) and a (...) bool of directions
    the ball shows. Agrees with :func:`direction_to_pixel_exact` to well under 0.01 px."""
    d_m = np.asarray(d_m, np.float64)
    shape = d_m.shape[:-1]
    x, y, ok = direction_to_pixel_rows(view, d_m.reshape(-1, 3).T)
    return np.stack([x, y], -1).reshape(*shape, 2), ok.reshape(shape)


def direction_to_pixel_rows(view: BallView, d_m_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`direction_to_pixel` on directions given as rows (3, N) (x, y and z rows): pixel
    x (N,), y (N,) and a (N,) bool. Works on contiguous rows, a few NumPy calls on (3, N) or
    (2, N) blocks rather than many on (N,) ones.

    Float32 rows are solved in float32 (about a third faster; pixels agree with the float64
    solution to about 1e-3 px, far below the maps' own interpolation error); anything else in
    float64."""
    d_m_rows = np.asarray(d_m_rows)
    ft = np.float32 if d_m_rows.dtype == np.float32 else np.float64
    D = view.R.astype(ft) @ np.asarray(d_m_rows, ft)  # (3, N) in C
    c, r = view.center_c, view.radius_m
    v0 = -c / np.sqrt(c @ c)
    x = np.arccos(np.clip(v0.astype(ft) @ D, -1.0, 1.0))
    x *= ft((_N_GAMMA - 1) / np.pi)  # continuous table index of gamma
    i0 = np.minimum(x.astype(np.intp), _N_GAMMA - 2)
    f = x - i0
    ab = _table_row_ab(view.distance_ratio).astype(ft, copy=False)  # (2, _N_GAMMA): rows a, b
    lo = ab.take(i0, axis=1)
    hi = ab.take(i0 + 1, axis=1)
    hi -= lo
    hi *= f
    lo += hi  # (2, N) interpolated (a, b)
    a, b = lo
    ok = np.isfinite(a)
    p = D * (ft(r) * a)  # ball point in C: c + r (a d + b v0)
    p += np.multiply.outer((r * v0).astype(ft), b)
    p += c.astype(ft)[:, None]
    cam = view.camera
    if not cam.has_distortion:
        K = cam.K.astype(ft)
        iz = 1.0 / p[2]
        u = (K[0, 0] * p[0] + K[0, 1] * p[1]) * iz + K[0, 2]
        v = (K[1, 1] * iz) * p[1] + K[1, 2]
        return u, v, ok
    px = project_c(cam, p.T)
    return px[:, 0], px[:, 1], ok


def _table_row_ab(distance_ratio: float) -> np.ndarray:
    """(2, _N_GAMMA) contiguous rows a and b of :func:`_table_row_planes`, read-only."""
    return _table_row_planes(distance_ratio)[:2]


# --- equirect maps ----------------------------------------------------------------------------


def perpendicular_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) completing the unit vector ``a`` (3,) to an orthonormal basis."""
    x, y, z = float(a[0]), float(a[1]), float(a[2])
    e1 = np.array([0.0, z, -y]) if abs(x) < 0.9 else np.array([-z, 0.0, x])  # a x e_x or e_y x a
    e1 /= np.sqrt(e1 @ e1)
    e2 = np.array([y * e1[2] - z * e1[1], z * e1[0] - x * e1[2], x * e1[1] - y * e1[0]])  # a x e1
    return e1, e2


def _padded_equirect_directions(w: int, h: int, pad: int) -> np.ndarray:
    """(h + 2 pad, w + 2 pad, 3) directions of an equirect grid extended ``pad`` texels past
    every edge (columns wrap in azimuth, rows continue over the poles)."""
    theta = np.pi * (np.arange(-pad, h + pad) + 0.5) / h
    phi = 2 * np.pi * (np.arange(-pad, w + pad) + 0.5) / w - np.pi
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    return np.stack(np.broadcast_arrays(st * np.cos(phi)[None], st * np.sin(phi)[None], ct), -1)


@dataclass(frozen=True)
class _EquirectGrid:
    """What :func:`equirect_maps` needs of a (width, height, lowres) grid, independent of the
    view (built once per size by :func:`_grid_cache`)."""

    low_shape: tuple[int, int]  # (hp, wp): the low-res grid padded by 2 texels on every side
    low_rows: np.ndarray  # (3, hp * wp) float32 directions of that grid, rows x, y, z
    full_rows: np.ndarray  # (3, H * W) float32 full-res texel directions, rows x, y, z
    full_f32: np.ndarray  # (H, W, 3) float32 the same directions
    omega_low: np.ndarray  # (hl + 2, wl + 2) float64 low-res texel solid angles (edge-padded by 1)


@lru_cache(maxsize=8)
def _grid_cache(width: int, height: int, lowres: int) -> _EquirectGrid:
    """The :class:`_EquirectGrid` of a ``width`` x ``height`` equirect computed ``lowres`` times
    coarser."""
    wl, hl = width // lowres, height // lowres
    d_low = _padded_equirect_directions(wl, hl, 2)
    # float32: the per-frame solve runs in float32 on them (direction_to_pixel_rows)
    low_rows = np.ascontiguousarray(d_low.reshape(-1, 3).T, np.float32)
    full64 = _padded_equirect_directions(width, height, 0).reshape(-1, 3)
    full_rows = np.ascontiguousarray(full64.T, np.float32)
    full_f32 = np.ascontiguousarray(full64.reshape(height, width, 3), np.float32)
    omega_low = np.repeat(equirect_solid_angles(wl, hl)[:, :1], wl, axis=1)
    omega_low = np.pad(omega_low, 1, mode="edge").astype(np.float64)
    grid = _EquirectGrid(d_low.shape[:2], low_rows, full_rows, full_f32, omega_low)
    for a in (grid.low_rows, grid.full_rows, grid.full_f32, grid.omega_low):
        a.setflags(write=False)
    return grid


def equirect_cos_gamma(grid: _EquirectGrid, v_m: np.ndarray) -> np.ndarray:
    """(H, W) float32 cosine of the angle between each texel's direction and the unit vector
    ``v_m`` (3,) in M (one float32 matrix-vector product: faster than outer products here)."""
    return (grid.full_f32 @ np.asarray(v_m, np.float32)).reshape(grid.full_f32.shape[:2])


@dataclass
class EquirectMaps:
    """Where each texel of a W x H equirect (in M) falls in the frame.

    ``map_xy`` (H, W, 2) float32 frame pixels (x, y), a cv2.remap map (``map_x``/``map_y``
    are views of it); ``valid`` (H, W) bool (the ball shows the direction, it lands inside the
    frame, and it passes the caller's cone limits); ``cos_gamma`` (H, W) cosine of the angle to
    the direction towards the camera; ``confidence`` (H, W) float32 in [0, 1], frame pixels per
    steradian relative to ``density_ref``, the density (frame pixels per steradian) at the
    ball's camera-facing point, where the ball is seen best; 0 where not valid. Invalid texels
    map to (-1, -1). ``box_px`` (x0, y0, x1, y1) int: a frame region (end exclusive) that holds
    the bilinear footprint of every valid texel (the ball's image, clipped to the frame).
    """

    map_xy: np.ndarray | None
    valid: np.ndarray
    cos_gamma: np.ndarray
    confidence: np.ndarray
    density_ref: float
    box_px: tuple[int, int, int, int] = (0, 0, 0, 0)
    # (map1, map2) of the sampler when the compiled path computed them with the map, else None
    fixed_point: tuple | None = None
    # (3,) the unit direction (M) that ``cos_gamma`` is measured from, where known
    view_dir_m: np.ndarray | None = None

    @property
    def map_x(self) -> np.ndarray:
        return self.float_map[..., 0]

    @property
    def map_y(self) -> np.ndarray:
        return self.float_map[..., 1]

    @property
    def float_map(self) -> np.ndarray:
        """(H, W, 2) float32: ``map_xy``, or where the maps were built without it, the same
        from the fixed-point form (to 1/32 px), worked out on first use."""
        if self.map_xy is None:
            m1, m2 = self.fixed_point
            xy = m1.astype(np.float32) + np.stack([m2 & 31, m2 >> 5], -1).astype(np.float32) / 32.0
            self.map_xy = np.where(self.valid[..., None], xy, np.float32(-1.0))
        return self.map_xy

    def coverage_px(self) -> np.ndarray:
        """(H, W) frame pixels per texel (where the confidence is below 1)."""
        h, w = self.valid.shape
        return self.confidence * self.density_ref * equirect_solid_angles(w, h)


def equirect_maps(view: BallView, width: int = 256, height: int = 128, lowres: int = 4,
                  exact: bool = False, rim_refine_deg: float = 125.0, max_gamma_deg: float = 180.0,
                  min_gamma_deg: float = 0.0, compiled: bool = True, float_map: bool = True) -> EquirectMaps:
    """Remap maps from the frame to a ``width`` x ``height`` equirect in M.

    The maps are computed on a grid ``lowres`` times coarser than the output (``lowres=1`` or
    ``exact=True`` for the reference solver at every texel) and bilinearly upsampled; where the
    ball compresses the view towards its rim (angle to the camera direction between
    ``rim_refine_deg`` and ``max_gamma_deg``, beyond which the caller masks texels anyway) the
    upsampled map bends too fast to interpolate and those texels are computed at full
    resolution. The density is the Jacobian determinant of the map (frame pixels per steradian).
    Texels closer than ``min_gamma_deg`` to the camera direction or farther than
    ``max_gamma_deg`` are invalid (the caller's masks), with map coordinates -1 (remap reads 0).

    One solver call covers the low-res grid, the density stencil and the rim band together.
    ``compiled``: use the fused kernel (:func:`probelit.probe.kernels.equirect_maps_kernel`)
    where it applies (undistorted camera, ``lowres`` > 1, not ``exact``); False runs this NumPy
    reference. ``float_map`` False: the compiled maps skip the float map (``map_xy`` None; the
    fixed-point form serves remap, and :attr:`EquirectMaps.float_map` rebuilds it on demand).
    """
    k = 1 if (exact or lowres <= 1 or width % lowres or height % lowres) else lowres
    grid = _grid_cache(width, height, k)
    if compiled and k > 1 and not view.camera.has_distortion:
        return _equirect_maps_compiled(view, grid, width, height, k, rim_refine_deg, max_gamma_deg, min_gamma_deg,
                                       float_map)
    hp, wp = grid.low_shape
    n_low = hp * wp
    v0 = view.view_dir_m
    cos_gamma = equirect_cos_gamma(grid, v0)
    c_max = np.float32(np.cos(np.radians(max_gamma_deg)))
    band = np.zeros(0, np.intp)
    if k > 1 and not exact and rim_refine_deg < max_gamma_deg:
        c_rim = np.float32(np.cos(np.radians(rim_refine_deg)))
        band = np.flatnonzero(((cos_gamma < c_rim) & (cos_gamma > c_max)).ravel())
    # A central-difference stencil at the ball's camera-facing point gives the reference
    # density; eps large enough for the float32 solve (pixel steps of ~0.3 px, resolved to
    # 1e-4 relative), small enough for the O(eps^2) truncation (also ~1e-4).
    eps = 1e-2
    e1, e2 = perpendicular_basis(v0)
    stencil = np.stack([v0 + eps * e1, v0 - eps * e1, v0 + eps * e2, v0 - eps * e2], 1).astype(np.float32)
    n_st = stencil.shape[1]
    dirs = np.concatenate([grid.low_rows, stencil, grid.full_rows.take(band, axis=1)], axis=1)
    if exact:
        px, _, ok = direction_to_pixel_exact(view, dirs.T)
        u, v = px[:, 0], px[:, 1]
    else:
        u, v, ok = direction_to_pixel_rows(view, dirs)
    su, sv = u[n_low:n_low + n_st].astype(np.float64), v[n_low:n_low + n_st].astype(np.float64)
    density_ref = float(abs((su[0] - su[1]) * (sv[2] - sv[3]) - (sv[0] - sv[1]) * (su[2] - su[3])) / (4 * eps * eps))
    xy_low, cf_low, lo, hi = _low_res_maps(view.camera, u[:n_low].reshape(hp, wp), v[:n_low].reshape(hp, wp),
                                           ok[:n_low].reshape(hp, wp), grid.omega_low, density_ref)
    if k > 1:
        # Upsample the (w+2, h+2) grid; full-res texel x sits at padded-upsampled x + k.
        # (Two 2-channel resizes: OpenCV resizes 2 channels faster than 1, 3 or 4.)
        size = ((wp - 2) * k, (hp - 2) * k)
        xy = np.ascontiguousarray(cv2.resize(xy_low, size, interpolation=cv2.INTER_LINEAR)[k:k + height, k:k + width])
        cf = np.ascontiguousarray(cv2.resize(cf_low, size, interpolation=cv2.INTER_LINEAR)[k:k + height, k:k + width, 0])
    else:
        xy = np.ascontiguousarray(xy_low[1:-1, 1:-1])
        cf = np.ascontiguousarray(cf_low[1:-1, 1:-1, 0])
    # Upsampled texels are convex combinations of valid low-res ones: their box (lo, hi) bounds them.
    if len(band):
        flat = xy.reshape(-1, 2)
        good = ok[n_low + n_st:] & ~np.isnan(flat[band, 0])  # upsampled invalid stays invalid
        bu, bv = u[n_low + n_st:], v[n_low + n_st:]
        flat[band, 0] = np.where(good, bu, np.nan)
        flat[band, 1] = np.where(good, bv, np.nan)
        if lo is not None and good.any():
            bu, bv = bu[good], bv[good]
            lo = np.minimum(lo, [bu.min(), bv.min()])
            hi = np.maximum(hi, [bu.max(), bv.max()])
    valid = ~np.isnan(xy[..., 0])
    if max_gamma_deg < 180.0:
        valid &= cos_gamma > c_max
    if min_gamma_deg > 0.0:
        valid &= cos_gamma < np.float32(np.cos(np.radians(min_gamma_deg)))
    if not valid.all():
        bad = (~valid).view(np.uint8)
        cv2.copyTo(_constant(height, width, 2, -1.0), bad, xy)  # masked fill; NumPy's is slower
        cv2.copyTo(_constant(height, width, 1, 0.0), bad, cf)
    # cf >= 0 already: the low-res confidence is, and bilinear weights are non-negative.
    return EquirectMaps(xy, valid, cos_gamma, cf, density_ref, _footprint_box(view.camera, lo, hi), view_dir_m=v0)


def gamma_index(cos_gamma: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Continuous reflection-table index (same shape) of gamma for its cosine (any shape;
    float32 in, float32 out: NumPy's vectorised arccos); into ``out`` (same shape) if given."""
    x = np.asarray(cos_gamma).clip(-1.0, 1.0, out=out)  # (the method: np.clip's wrappers cost more)
    x = np.arccos(x, out=x) if isinstance(x, np.ndarray) else np.arccos(x)  # (in place: one temporary, not two)
    x *= x.dtype.type((_N_GAMMA - 1) / np.pi)
    return x


def _kernel_view(view: BallView) -> tuple:
    """The view as the kernels take it: R (3, 3) M -> C, centre c (3,) in C (m), radius (m),
    v0 (3,) unit centre -> camera in C, table rows a, b (2, _N_GAMMA) float64, K (3, 3)."""
    c = np.ascontiguousarray(view.center_c, np.float64)
    v0 = -c / np.sqrt(c @ c)
    ab = _table_row_ab(view.distance_ratio)
    return (np.ascontiguousarray(view.R, np.float64), c, float(view.radius_m), v0, ab,
            np.ascontiguousarray(view.camera.K, np.float64))


def _equirect_maps_compiled(view: BallView, grid: _EquirectGrid, width: int, height: int, k: int,
                            rim_refine_deg: float, max_gamma_deg: float, min_gamma_deg: float,
                            float_map: bool = True) -> EquirectMaps:
    """:func:`equirect_maps` through the fused kernel (same maps to float32 rounding; the
    kernel solves in float64)."""
    from probelit.probe import kernels

    hp, wp = grid.low_shape
    kview = _kernel_view(view)
    R, c, r, v0_c, ab, K = kview
    c_max, c_min, c_rim = _cos32(max_gamma_deg), _cos32(min_gamma_deg), _cos32(rim_refine_deg)
    cam = view.camera
    v0_m = view.view_dir_m.astype(np.float32)
    cos_gamma = equirect_cos_gamma(grid, v0_m)
    # (the kernel works out the density at the camera-facing point too: a central-difference
    # stencil, eps as in the reference below)
    refine_band = rim_refine_deg < max_gamma_deg
    xy, valid, cf, box, m1, m2, density_ref = kernels.equirect_maps_kernel(
        grid.low_rows, gamma_index(v0_m @ grid.low_rows), hp, wp, grid.full_rows,
        _band_gamma_index(cos_gamma, v0_m, rim_refine_deg) if refine_band else _NO_INDEX,
        cos_gamma, height, width, k, grid.omega_low, R, c, r, v0_c, ab, K, cam.width, cam.height,
        np.ascontiguousarray(view.view_dir_m, np.float64), 1e-2, c_max, c_min, c_rim, refine_band,
        max_gamma_deg < 180.0, min_gamma_deg > 0.0, bool(float_map))
    density_ref = float(density_ref)
    lo, hi = (None, None) if np.isnan(box[0]) else (box[:2], box[2:])
    return EquirectMaps(xy if float_map else None, valid, cos_gamma, cf, density_ref, _footprint_box(cam, lo, hi), (m1, m2),
                        view.view_dir_m)


_NO_INDEX = np.zeros(1, np.float32)  # (the kernel reads no gamma index where it refines no band)


def _band_gamma_index(cos_gamma: np.ndarray, v_m: np.ndarray, rim_refine_deg: float) -> np.ndarray:
    """(H * W,) float32 :func:`gamma_index` of ``cos_gamma`` (H, W), the cosines to the unit
    vector ``v_m`` (3,), on the rows that can hold a texel farther than ``rim_refine_deg`` from
    it (the rim band, all the kernel reads of it; the same values there); the other rows are
    not written. A texel's angle to -v_m is at least the difference of their polar angles; a
    degree more for the float32 cosines."""
    h, w = cos_gamma.shape
    theta = math.acos(min(max(-float(v_m[2]), -1.0), 1.0))
    reach = math.radians(180.0 - rim_refine_deg + 1.0)
    r0 = min(max(math.floor((theta - reach) * h / math.pi - 0.5), 0), h)
    r1 = min(max(math.ceil((theta + reach) * h / math.pi - 0.5) + 1, r0), h)
    if r0 == 0 and r1 == h:
        return gamma_index(cos_gamma).reshape(-1)
    out = np.empty(h * w, np.float32)
    gamma_index(cos_gamma.reshape(-1)[r0 * w:r1 * w], out=out[r0 * w:r1 * w])
    return out


@lru_cache(maxsize=64)
def _cos32(deg: float) -> float:
    """cos(deg) rounded to float32, as a Python float (the kernels' cone limits; a few angles
    recur every frame)."""
    return float(np.float32(np.cos(np.radians(deg))))


def _footprint_box(cam: Camera, lo: np.ndarray | None, hi: np.ndarray | None) -> tuple[int, int, int, int]:
    """Frame region (x0, y0, x1, y1), end exclusive, holding the bilinear footprints of pixel
    coordinates between ``lo`` (2,) and ``hi`` (2,); empty for None."""
    if lo is None:
        return (0, 0, 0, 0)
    lx, ly, hx, hy = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])  # (math on floats: cheaper than NumPy's on scalars)
    if not (math.isfinite(lx) and math.isfinite(ly) and math.isfinite(hx) and math.isfinite(hy)):
        return (0, 0, 0, 0)
    x0 = min(max(math.floor(lx), 0), cam.width)
    y0 = min(max(math.floor(ly), 0), cam.height)
    x1 = min(max(math.floor(hx) + 2, x0), cam.width)
    y1 = min(max(math.floor(hy) + 2, y0), cam.height)
    return (x0, y0, x1, y1)


def _low_res_maps(cam: Camera, u: np.ndarray, v: np.ndarray, ok: np.ndarray, omega: np.ndarray,
                  density_ref: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Map (hp - 2, wp - 2, 2) float32 and confidence (hp - 2, wp - 2, 2) float32 (twice) of the
    low-res grid from frame pixels ``u``, ``v`` (hp, wp) of the 2-texel-padded grid and their
    solver validity ``ok`` (hp, wp); ``omega`` (hp - 2, wp - 2) texel solid angles. The
    confidence is the central-difference Jacobian determinant over ``density_ref`` (frame pixels
    per steradian). NaN where the texel or one of its four neighbours is not valid or lands
    outside the frame, so any texel that interpolates one becomes invalid. Also the (2,) min
    and max pixel (x, y) of the valid texels (None if none)."""
    ok = ok & (u >= 0) & (u <= cam.width - 1) & (v >= 0) & (v <= cam.height - 1)
    # Frame pixels per low-res texel: central differences; the padded grid keeps edges exact.
    dux, dvx = u[1:-1, 2:] - u[1:-1, :-2], v[1:-1, 2:] - v[1:-1, :-2]
    duy, dvy = u[2:, 1:-1] - u[:-2, 1:-1], v[2:, 1:-1] - v[:-2, 1:-1]
    det = np.abs(dux * dvy - dvx * duy) * (0.25 / max(density_ref, 1e-12))
    conf = np.minimum(det / omega, 1.0)
    okc = ok[1:-1, 1:-1] & ok[1:-1, 2:] & ok[1:-1, :-2] & ok[2:, 1:-1] & ok[:-2, 1:-1]
    bad = ~okc
    uc, vc = u[1:-1, 1:-1][okc], v[1:-1, 1:-1][okc]
    lo, hi = (np.array([uc.min(), vc.min()]), np.array([uc.max(), vc.max()])) if len(uc) else (None, None)
    xy = np.stack([u[1:-1, 1:-1], v[1:-1, 1:-1]], -1).astype(np.float32)
    xy[bad] = np.nan
    conf = conf.astype(np.float32)
    conf[bad] = np.nan
    return xy, np.repeat(conf[..., None], 2, axis=2), lo, hi  # 2 channels: see the resize


@lru_cache(maxsize=8)
def _constant(h: int, w: int, c: int, value: float) -> np.ndarray:
    a = np.full((h, w, c) if c > 1 else (h, w), value, np.float32)
    a.setflags(write=False)
    return a
