"""Cube maps of the environment in M: the one face order and orientation used everywhere.

Faces follow OpenGL's cube-map convention (OpenGL 4.6, table 8.19) applied to directions in
the marker frame M, so a renderer uploads face ``k`` as ``GL_TEXTURE_CUBE_MAP_POSITIVE_X + k``
(moderngl ``TextureCube``: the six faces concatenated in this order, each face's rows in array
order) and samples it with ``texture(cube, d_M)`` directly:

    k  face  major axis  sc    tc
    0  +X    x           -z    -y
    1  -X    x           +z    -y
    2  +Y    y           +x    +z
    3  -Y    y           +x    -z
    4  +Z    z           +x    -y
    5  -Z    z           -x    -y

with s = (sc / |ma| + 1) / 2 and t = (tc / |ma| + 1) / 2. An (6, n, n, C) array ``faces`` holds
texel (col, row) = (s n - 0.5, t n - 0.5) at ``faces[k, row, col]``.

(The vertical cross *file* format, a picture for people, is laid out in
:mod:`probelit.probe.formats`.)
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from probelit.core.envmap import direction_to_equirect_px, equirect_directions

FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

# Per face: (major axis index, major sign, sc axis, sc sign, tc axis, tc sign).
_FACE_AXES = (
    (0, +1, 2, -1, 1, -1),
    (0, -1, 2, +1, 1, -1),
    (1, +1, 0, +1, 2, +1),
    (1, -1, 0, +1, 2, -1),
    (2, +1, 0, +1, 1, -1),
    (2, -1, 0, -1, 1, -1),
)


def cube_directions(n: int) -> np.ndarray:
    """(6, n, n, 3) float32 unit directions in M at the texel centres of each face."""
    st = (np.arange(n, dtype=np.float64) + 0.5) / n * 2.0 - 1.0  # sc/|ma| (cols), tc/|ma| (rows)
    sc, tc = np.meshgrid(st, st)  # (n, n): [row, col]
    out = np.zeros((6, n, n, 3))
    for k, (ma, ms, sa, ss, ta, ts) in enumerate(_FACE_AXES):
        out[k, ..., ma] = ms
        out[k, ..., sa] = ss * sc
        out[k, ..., ta] = ts * tc
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out.astype(np.float32)


def direction_to_cube(d: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face index (...) int, continuous (col, row) texel coordinates (pixel centres at integers)
    on an n x n face, for unit directions ``d`` (..., 3) in M."""
    d = np.asarray(d, np.float64)
    a = np.abs(d)
    major = np.argmax(a, axis=-1)
    sign = np.take_along_axis(d, major[..., None], -1)[..., 0] >= 0
    face = 2 * major + (~sign).astype(np.int64)
    col = np.empty(d.shape[:-1])
    row = np.empty(d.shape[:-1])
    for k, (ma, ms, sa, ss, ta, ts) in enumerate(_FACE_AXES):
        sel = face == k
        m = a[sel][:, ma]
        col[sel] = (ss * d[sel][:, sa] / m + 1.0) * 0.5 * n - 0.5
        row[sel] = (ts * d[sel][:, ta] / m + 1.0) * 0.5 * n - 0.5
    return face, col.astype(np.float32), row.astype(np.float32)


def cube_solid_angles(n: int) -> np.ndarray:
    """(6, n, n) float32 solid angle of each texel (sums to 4 pi), exact per texel."""
    e = np.linspace(-1.0, 1.0, n + 1)
    X, Y = np.meshgrid(e, e)
    # Solid angle of the rectangle [0,x]x[0,y] on the plane z=1 is atan(xy / sqrt(1+x^2+y^2)).
    F = np.arctan2(X * Y, np.sqrt(1.0 + X * X + Y * Y))
    w = F[1:, 1:] - F[:-1, 1:] - F[1:, :-1] + F[:-1, :-1]
    return np.broadcast_to(w, (6, n, n)).astype(np.float32).copy()


@lru_cache(maxsize=16)
def _equirect_to_cube_maps(n: int, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """remap maps (6n, n) into an equirect (its columns wrap: BORDER_WRAP), in cv2's fixed-point
    form (CV_16SC2 + interpolation table indices): what a remap converts float maps to on
    every call, done once."""
    col, row = direction_to_equirect_px(cube_directions(n), width, height)
    mx = np.ascontiguousarray(col.reshape(6 * n, n), np.float32)
    my = np.ascontiguousarray(row.reshape(6 * n, n), np.float32)
    return cv2.convertMaps(mx, my, cv2.CV_16SC2)


@lru_cache(maxsize=16)
def _cube_taps(n: int, width: int, height: int) -> tuple | None:
    """:func:`_equirect_to_cube_maps` as :func:`probelit.probe.kernels.remap_wrap_rgb_taps`
    takes it: (offs, m1, m2, edges), read-only (None where an offset would not fit 32 bits)."""
    if 3 * width * height >= 2 ** 32:
        return None
    m1, m2 = _equirect_to_cube_maps(n, width, height)
    m1, m2 = np.ascontiguousarray(m1.reshape(-1, 2)), np.ascontiguousarray(m2.reshape(-1))
    sx, sy = m1[:, 0].astype(np.int64), m1[:, 1].astype(np.int64)
    inner = (sx >= 0) & (sy >= 0) & (sx < width - 1) & (sy < height - 1)
    offs = np.where(inner, (sy * width + sx) * 3, 0).astype(np.uint32)
    edges = np.flatnonzero(~inner).astype(np.int64)
    taps = (offs, m1, m2, edges)
    for a in taps:
        a.setflags(write=False)
    return taps


def equirect_to_cube(env: np.ndarray, n: int = 64, compiled: bool = True) -> np.ndarray:
    """(6, n, n, C) cube faces (order and orientation above) resampled bilinearly from an
    equirect (H, W, C) in M. Down-sizing beyond 2x should be area-resized first by the caller.
    ``compiled``: for (H, W, 3) maps, the kernel :func:`probelit.probe.kernels.remap_wrap_rgb_taps`
    on the footprints worked out once (:func:`_cube_taps`; ``remap_wrap_rgb`` for a map too large
    for 32-bit offsets), cv2.remap's samples to the bit, for less; False: cv2.remap."""
    h, w = env.shape[:2]
    m1, m2 = _equirect_to_cube_maps(n, w, h)
    src = np.ascontiguousarray(env, np.float32)
    if compiled and src.ndim == 3 and src.shape[2] == 3:
        from probelit.probe.kernels import remap_weights, remap_wrap_rgb, remap_wrap_rgb_taps

        taps = _cube_taps(n, w, h)
        if taps is not None:  # (the map's footprints as flat offsets, worked out once)
            return remap_wrap_rgb_taps(src, *taps, remap_weights()).reshape(6, n, n, 3)
        return remap_wrap_rgb(src, m1.reshape(-1, 2), m2.reshape(-1), remap_weights()).reshape(6, n, n, 3)
    # Rows never leave [-0.5, H - 0.5] for cube directions, so wrapping only matters at the seam.
    out = cv2.remap(src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(6, n, n, *env.shape[2:])


def cube_to_equirect(faces: np.ndarray, width: int = 256, height: int = 128) -> np.ndarray:
    """(H, W, C) equirect resampled bilinearly from cube faces (6, n, n, C); texel coordinates
    are clamped inside each face so no face bleeds into another's memory."""
    n = faces.shape[1]
    face, col, row = direction_to_cube(equirect_directions(width, height), n)
    col = np.clip(col, 0.0, n - 1.0)
    row = np.clip(row, 0.0, n - 1.0) + face.astype(np.float32) * n
    stack = np.ascontiguousarray(faces.reshape(6 * n, n, *faces.shape[3:]), np.float32)
    return cv2.remap(stack, col, row.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
