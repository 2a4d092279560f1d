"""Standard light-probe image formats, in and out: mirror ball, angular map, equirect, cross.

Frames. The equirect is CONVENTIONS' map in M. The other formats are pictures taken or laid out
in the *probe image frame* B: x to the image's right, y to the image's top, z out of the image
towards the camera that photographed the ball (so that camera looked along -z). B enters M as

    (x, y, z)_B -> (-z, -x, y)_M        (``B_TO_M``)

so the image's up is +Z (the horizon of a level photo is the equirect's middle row) and what the
camera looked at, -z_B, is +X, the equirect's centre column.

- ``ball``: a mirror-ball photo cropped to the ball (the ball's outline touches the square's
  edges). Orthographic by default (the classic light-probe photo): the pixel at (u, v) in
  [-1, 1]^2 (v up) shows the ball's normal n = (u, v, sqrt(1 - u^2 - v^2)) and the reflected
  direction d = 2 n_z n - (0, 0, 1); its centre shows +z_B (the camera and photographer), the
  outline shows -z_B. ``fov_deg`` < 360 switches to a perspective camera at the distance where
  the outline covers that angle of view (FrostKiwi's ``sphere_fov``): D / r = 1 / sin(pi - fov/2).
- ``angular``: Debevec's angular map, centred on the same direction as the ball (+z_B): radius
  sqrt(u^2 + v^2) in [0, 1] is proportional to the angle from +z_B (1 = 180 degrees).
- ``cross``: vertical cross, 3 x 4 faces of n x n, seen from inside as a person unfolds a box
  (HDRShop layout): row 0 up (+y_B), row 1 left (-x_B), front (-z_B), right (+x_B), row 2 down
  (-y_B), row 3 back (+z_B) turned upside down so that it joins the down face.
- ``equirect``: CONVENTIONS.

The cube faces for rendering (OpenGL order, in M) are in :mod:`probelit.probe.cube`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from probelit.core.envmap import direction_to_equirect_px, equirect_directions
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera
from probelit.probe.fill import fill_holes
from probelit.probe.unwrap import BallView, direction_to_pixel, pixel_to_direction

FORMATS = ("ball", "angular", "cross", "equirect")

# Columns are B's axes expressed in M: M = B_TO_M @ B.
B_TO_M = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# Vertical cross faces: (row, col), centre, right, down, in B.
_CROSS_FACES = (
    ((0, 1), (0, 1, 0), (1, 0, 0), (0, 0, -1)),  # up
    ((1, 0), (-1, 0, 0), (0, 0, -1), (0, -1, 0)),  # left
    ((1, 1), (0, 0, -1), (1, 0, 0), (0, -1, 0)),  # front
    ((1, 2), (1, 0, 0), (0, 0, 1), (0, -1, 0)),  # right
    ((2, 1), (0, -1, 0), (1, 0, 0), (0, 0, 1)),  # down
    ((3, 1), (0, 0, 1), (1, 0, 0), (0, 1, 0)),  # back
)


def _unit_square(w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) in [-1, 1] at pixel centres of a w x h image, v up."""
    u = (np.arange(w) + 0.5) / w * 2.0 - 1.0
    v = 1.0 - (np.arange(h) + 0.5) / h * 2.0
    return np.meshgrid(u, v)


def _to_px(u: np.ndarray, v: np.ndarray, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    return ((u + 1.0) * 0.5 * w - 0.5).astype(np.float32), ((1.0 - v) * 0.5 * h - 0.5).astype(np.float32)


def _perspective_ball(size: int, fov_deg: float) -> BallView:
    """The pinhole camera and ball (radius 1) whose outline fills a size x size photo and
    covers ``fov_deg`` of view."""
    alpha = np.radians(180.0 - fov_deg / 2.0)  # angular radius of the ball seen from the camera
    if not 0 < alpha < np.pi / 2:
        raise ProbelitError(f"--fov {fov_deg:g}: must be between 180 and 360 degrees")
    D = 1.0 / np.sin(alpha)
    f = 0.5 * size / np.tan(alpha)
    K = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1.0]])
    R = np.diag([1.0, -1.0, -1.0]) @ B_TO_M.T  # M -> B -> C (x right, y down, z forward = -z_B)
    return BallView(Camera(K, np.zeros(5), size, size), R, np.array([0.0, 0.0, D]), 1.0, np.ones(3))


def format_directions(fmt: str, width: int, height: int, fov_deg: float = 360.0) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float64 directions in M at the pixel centres of a ``fmt`` image and a (H, W)
    bool of pixels that belong to the format's picture (inside the disc or a face)."""
    if fmt == "equirect":
        return equirect_directions(width, height).astype(np.float64), np.ones((height, width), bool)
    if fmt == "ball" and fov_deg < 360.0:
        view = _perspective_ball(width, fov_deg)
        x, y = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        d, hit = pixel_to_direction(view, np.stack([x.ravel(), y.ravel()], 1))
        d = np.where(hit[:, None], d, 0.0).reshape(height, width, 3)
        return d, hit.reshape(height, width)
    if fmt in ("ball", "angular"):
        u, v = _unit_square(width, height)
        rho = np.hypot(u, v)
        inside = rho <= 1.0
        if fmt == "ball":
            nz = np.sqrt(np.clip(1.0 - rho * rho, 0.0, 1.0))
            d_b = np.stack([2 * nz * u, 2 * nz * v, 2 * nz * nz - 1.0], -1)
        else:
            th = np.pi * np.minimum(rho, 1.0)
            s = np.where(rho > 0, np.sin(th) / np.maximum(rho, 1e-12), np.pi)
            d_b = np.stack([u * s, v * s, np.cos(th)], -1)
        return d_b @ B_TO_M.T, inside
    if fmt == "cross":
        n = width // 3
        if width != 3 * n or height != 4 * n:
            raise ProbelitError(f"cross: a vertical cross is 3 n x 4 n pixels, not {width} x {height}")
        d_b = np.zeros((height, width, 3))
        inside = np.zeros((height, width), bool)
        a = (np.arange(n) + 0.5) / n * 2.0 - 1.0
        A, Bm = np.meshgrid(a, a)
        for (r, c), ctr, right, down in _CROSS_FACES:
            d = np.asarray(ctr, float) + A[..., None] * np.asarray(right, float) + Bm[..., None] * np.asarray(down, float)
            d_b[r * n:(r + 1) * n, c * n:(c + 1) * n] = d / np.linalg.norm(d, axis=-1, keepdims=True)
            inside[r * n:(r + 1) * n, c * n:(c + 1) * n] = True
        return d_b @ B_TO_M.T, inside
    raise ProbelitError(f"unknown probe format {fmt!r} (use one of {', '.join(FORMATS)})")


def format_pixels(fmt: str, d_m: np.ndarray, width: int, height: int,
                  fov_deg: float = 360.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous pixel coordinates (x, y) (...) float32 where a ``fmt`` image of ``width`` x
    ``height`` shows directions ``d_m`` (..., 3) in M, and a (...) bool of directions it shows.
    Equirect x may run half a pixel past the edges (wrap); cross coordinates stay inside faces."""
    d_m = np.asarray(d_m, np.float64)
    if fmt == "equirect":
        x, y = direction_to_equirect_px(d_m, width, height)
        return x, y, np.ones(d_m.shape[:-1], bool)
    d_b = d_m @ B_TO_M  # rows: B_TO_M^T d
    if fmt == "ball" and fov_deg < 360.0:
        view = _perspective_ball(width, fov_deg)
        px, ok = direction_to_pixel(view, d_m)
        return px[..., 0].astype(np.float32), px[..., 1].astype(np.float32), ok
    if fmt == "ball":
        n = d_b + np.array([0.0, 0.0, 1.0])
        norm = np.linalg.norm(n, axis=-1)
        ok = norm > 1e-9
        n = n / np.maximum(norm, 1e-12)[..., None]
        x, y = _to_px(n[..., 0], n[..., 1], width, height)
        return x, y, ok
    if fmt == "angular":
        th = np.arccos(np.clip(d_b[..., 2], -1.0, 1.0))
        s = np.hypot(d_b[..., 0], d_b[..., 1])
        k = np.where(s > 1e-12, th / np.pi / np.maximum(s, 1e-12), 0.0)
        x, y = _to_px(d_b[..., 0] * k, d_b[..., 1] * k, width, height)
        return x, y, np.ones(d_m.shape[:-1], bool)
    if fmt == "cross":
        n = width // 3
        best = np.full(d_b.shape[:-1], -np.inf)
        x = np.zeros(d_b.shape[:-1], np.float32)
        y = np.zeros(d_b.shape[:-1], np.float32)
        for (r, c), ctr, right, down in _CROSS_FACES:
            m = d_b @ np.asarray(ctr, float)
            sel = m > best
            best = np.where(sel, m, best)
            a = (d_b @ np.asarray(right, float)) / np.maximum(m, 1e-12)
            b = (d_b @ np.asarray(down, float)) / np.maximum(m, 1e-12)
            fx = np.clip((a + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0) + c * n
            fy = np.clip((b + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0) + r * n
            x = np.where(sel, fx, x).astype(np.float32)
            y = np.where(sel, fy, y).astype(np.float32)
        return x, y, np.ones(d_m.shape[:-1], bool)
    raise ProbelitError(f"unknown probe format {fmt!r} (use one of {', '.join(FORMATS)})")


def format_shape(fmt: str, size: int) -> tuple[int, int]:
    """(width, height) of a ``fmt`` image whose width is about ``size``."""
    if fmt == "equirect":
        return 2 * (size // 2), size // 2
    if fmt == "cross":
        n = max(size // 3, 1)
        return 3 * n, 4 * n
    return size, size


def _sample(img: np.ndarray, fmt: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples (x.shape..., C) of ``img`` at pixel coordinates x, y (any shape)."""
    if fmt == "equirect":  # pad one column each side so the seam interpolates across
        img = np.concatenate([img[:, -1:], img, img[:, :1]], axis=1)
        x = x + 1.0
    shape = x.shape
    xf, yf = x.reshape(-1).astype(np.float32), y.reshape(-1).astype(np.float32)
    if xf.size and (x.ndim != 2 or max(shape) >= 32767):  # cv2.remap wants 2-D maps < 32767
        cols = 4096
        pad = (-xf.size) % cols
        xf, yf = np.pad(xf, (0, pad)).reshape(-1, cols), np.pad(yf, (0, pad)).reshape(-1, cols)
    else:
        xf, yf = xf.reshape(shape), yf.reshape(shape)
    out = cv2.remap(np.ascontiguousarray(img, np.float32), xf, yf, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = out.reshape(-1, img.shape[2] if img.ndim == 3 else 1)[: int(np.prod(shape))]
    return out.reshape(*shape, -1)


def _prefilter(img: np.ndarray, fmt: str, dst_width: int) -> np.ndarray:
    """Area-shrink a source much larger than the output, so the remap does not alias."""
    h, w = img.shape[:2]
    target = max(dst_width, 16)
    if w <= 2 * target:
        return img
    s = target / w
    tw, th = max(int(round(w * s)), 1), max(int(round(h * s)), 1)
    if fmt == "cross":
        n = max(tw // 3, 1)
        tw, th = 3 * n, 4 * n
    elif fmt == "equirect":
        tw, th = 2 * max(tw // 2, 1), max(tw // 2, 1)
    return cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)


def ball_blind_deg(size_px: int, fov_deg: float = 360.0, rim_px: float = 2.0, min_deg: float = 4.0) -> float:
    """Half-angle (degrees) of the cone behind a ``size_px`` ball photo that is masked and
    filled: the directions the ball cannot show (perspective, ``fov_deg`` < 360) and those its
    outermost ``rim_px`` pixels show, too compressed and mixed with the background."""
    R = size_px / 2.0
    rim = 180.0 - 2.0 * np.degrees(np.arcsin(np.clip(1.0 - rim_px / R, 0.0, 1.0)))
    hidden = 180.0 - fov_deg / 2.0 if fov_deg < 360 else 0.0
    return float(max(min_deg, hidden + rim * fov_deg / 360.0))


def rotation_ypr(yaw_deg: float = 0.0, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """(3, 3) rotation in M that levels a probe photo taken with the camera turned by ``yaw``
    (about the image's up axis), tilted down by ``pitch`` (about its horizontal axis) and rolled
    by ``roll`` (about its view axis), degrees (FrostKiwi's ``world_rotation``). Output direction
    d shows the source's direction ``rotation_ypr(...) @ d``."""
    y, p, r = np.radians([yaw_deg, pitch_deg, roll_deg])
    Ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    R_b = Rz @ Rx @ Ry  # in B
    return B_TO_M @ R_b @ B_TO_M.T


@dataclass(frozen=True)
class _Plan:
    """Everything about a conversion that does not depend on the pixel values (cached)."""

    map1: np.ndarray  # cv2.convertMaps fixed-point maps into the (prefiltered) source
    map2: np.ndarray
    border: int  # cv2 border mode (BORDER_WRAP for an equirect source)
    inside: np.ndarray | None  # (h, w) uint8 of output pixels in the format's picture; None = all
    hole: np.ndarray | None  # (h, w) bool of inside pixels the source does not show; None = none
    hole_dirs: np.ndarray | None  # (N, 3) source directions of the hole pixels (for a non-equirect output)
    window: tuple[int, int, int, int, int] | None = None  # equirect output: fill_window(hole)
    valid_in_window: np.ndarray | None = None  # (r1 - r0, c1 - c0) bool: ~hole in the window
    hole_is_zero: bool = False  # the remap already gives 0 in the hole (maps point outside the source)
    # For the compiled remap (kernels.remap_rgb_kernel): per texel the flat source index of its
    # 2 x 2 block's top-left pixel (h * w,) int32 (-1 in the hole) and fractions x, y (h * w,)
    # float32; None where some texel's block would leave the source.
    blocks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


_OUTSIDE = -16.0  # a map coordinate outside any source image: BORDER_CONSTANT reads 0 there


def _ortho_ball_to_equirect_maps(sw: int, sh: int, w: int, h: int, Rot: np.ndarray,
                                 blind: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remap maps (h, w) float32 from an orthographic ball photo into an equirect, and the
    (h, w) bool of texels it shows outside the blind cone, on 2-D planes (no (h, w, 3) arrays:
    the equirect's directions are outer products of per-row and per-column terms)."""
    theta = (np.pi * (np.arange(h) + 0.5) / h).astype(np.float32)
    phi = (2 * np.pi * (np.arange(w) + 0.5) / w - np.pi).astype(np.float32)
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    sc, ss = (st * np.cos(phi)[None]), (st * np.sin(phi)[None])  # d_M x, y planes; z = ct
    Rb = (B_TO_M.T @ Rot).astype(np.float32)  # M (output) -> B of the source
    xb = Rb[0, 0] * sc + Rb[0, 1] * ss + Rb[0, 2] * ct
    yb = Rb[1, 0] * sc + Rb[1, 1] * ss + Rb[1, 2] * ct
    zb = Rb[2, 0] * sc + Rb[2, 1] * ss + Rb[2, 2] * ct
    # Normal n = normalize(d_B + z_B): |d + z|^2 = 2 + 2 z_B.
    k = 1.0 / np.sqrt(np.maximum(2.0 + 2.0 * zb, 1e-12))
    x = (xb * k + 1.0) * (0.5 * sw) - 0.5
    y = (1.0 - yb * k) * (0.5 * sh) - 0.5
    ok = zb > -np.float32(np.cos(np.radians(blind)))
    return x, y, ok


def _bilinear_blocks(x: np.ndarray, y: np.ndarray, ok: np.ndarray, sw: int,
                     sh: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The :class:`_Plan` ``blocks`` of float maps ``x``, ``y`` (h, w) into an sw x sh source
    where ``ok`` (h, w); None when a texel's 2 x 2 block would leave the source (then cv2.remap's
    border handling is needed). Blocks are clamped to end inside the source, so a coordinate on
    the last row or column gets fraction 1."""
    xo, yo = x[ok], y[ok]
    if len(xo) and not (xo.min() >= 0 and yo.min() >= 0 and xo.max() <= sw - 1 and yo.max() <= sh - 1):
        return None
    x0 = np.clip(np.floor(x), 0, sw - 2).astype(np.int32)
    y0 = np.clip(np.floor(y), 0, sh - 2).astype(np.int32)
    idx = np.where(ok, y0 * sw + x0, -1).astype(np.int32).ravel()
    return idx, (x - x0).astype(np.float32).ravel(), (y - y0).astype(np.float32).ravel()


@lru_cache(maxsize=16)
def _plan(src: str, dst: str, sw: int, sh: int, w: int, h: int, src_fov: float, dst_fov: float,
          rot: bytes, blind: float) -> _Plan:
    Rot = np.frombuffer(rot, np.float64).reshape(3, 3)
    if src == "ball" and dst == "equirect" and src_fov >= 360.0:  # the common case, on 2-D planes
        x, y, ok = _ortho_ball_to_equirect_maps(sw, sh, w, h, Rot, blind)
        hole = None if ok.all() else ~ok
        if hole is not None:
            # Hole texels read a constant 0 from outside the photo: the fill then needs no
            # masked copy to zero them. (Texels outside the blind cone stay more than a pixel
            # inside the ball's outline, so the border mode changes none of them.)
            x[hole], y[hole] = _OUTSIDE, _OUTSIDE
        blocks = _bilinear_blocks(x, y, ok, sw, sh)
        m1, m2 = cv2.convertMaps(x, y, cv2.CV_16SC2)
        return _Plan(m1, m2, cv2.BORDER_CONSTANT, None, hole, None, *_window_of(hole), hole_is_zero=True,
                     blocks=blocks)
    d, inside = format_directions(dst, w, h, dst_fov)
    d = d @ Rot.T  # source directions
    x, y, ok = format_pixels(src, d, sw, sh, src_fov)
    border = cv2.BORDER_REPLICATE
    if src == "equirect":  # columns wrap; rows stay inside (the poles replicate)
        x = np.mod(x, sw).astype(np.float32)
        y = np.clip(y, 0.0, sh - 1.0).astype(np.float32)
        border = cv2.BORDER_WRAP
    if src == "ball":
        back = -(B_TO_M @ np.array([0.0, 0.0, 1.0]))  # straight behind the ball
        ok &= d @ back < np.cos(np.radians(blind))
    m1, m2 = cv2.convertMaps(np.ascontiguousarray(x, np.float32), np.ascontiguousarray(y, np.float32), cv2.CV_16SC2)
    hole = inside & ~ok
    hole = hole if hole.any() else None
    return _Plan(m1, m2, border, None if inside.all() else inside.view(np.uint8), hole,
                 d[hole] if hole is not None and dst != "equirect" else None,
                 *(_window_of(hole) if dst == "equirect" else (None, None)))


def _window_of(hole: np.ndarray | None) -> tuple[tuple[int, int, int, int, int] | None, np.ndarray | None]:
    """A plan's fill window and the valid mask inside it (None, None where there is no hole or
    the whole map is filled)."""
    win = None if hole is None else fill_window(hole)
    if win is None:
        return None, None
    r0, r1, c0, c1, _ = win
    return win, np.ascontiguousarray(~hole[r0:r1, c0:c1])


def fill_window(hole: np.ndarray) -> tuple[int, int, int, int, int] | None:
    """Where :func:`_fill_local` works for a ``hole`` (H, W) bool of an equirect: the window
    (r0, r1, c0, c1) around it, sized to multiples of 4 so the coarse push-pull applies, and its
    lowres factor (4 or 1); None when the hole is wide or crosses the seam (fill the whole map)."""
    h, w = hole.shape
    rows = np.flatnonzero(hole.any(axis=1))
    cols = np.flatnonzero(hole.any(axis=0))
    m = max(8, int(0.5 * max(rows[-1] - rows[0], 1)))
    r0, r1 = max(rows[0] - m, 0), min(rows[-1] + m + 1, h)
    c0, c1 = cols[0] - m, cols[-1] + m + 1
    if c1 - c0 >= w // 2 or c0 < 0 or c1 > w:  # wide or across the seam: the whole map
        return None
    r1 = min(r0 + 4 * -(-(r1 - r0) // 4), h)
    r0 = max(r1 - 4 * -(-(r1 - r0) // 4), 0)
    c1 = min(c0 + 4 * -(-(c1 - c0) // 4), w)
    c0 = max(c1 - 4 * -(-(c1 - c0) // 4), 0)
    k = 4 if ((r1 - r0) % 4 == 0 and (c1 - c0) % 4 == 0) else 1
    return int(r0), int(r1), int(c0), int(c1), k


def _fill_local(out: np.ndarray, hole: np.ndarray, window: tuple[int, int, int, int, int] | None = None,
                valid_in_window: np.ndarray | None = None, hole_is_zero: bool = False) -> np.ndarray:
    """Fill ``hole`` (H, W) of an equirect ``out`` working only on a window around it, sized to
    multiples of 4 so the coarse push-pull applies (the blind spot is small in a big map).
    ``window`` (from :func:`fill_window`) and ``valid_in_window`` (the window's ~hole,
    contiguous) may be given precomputed (a cached plan); ``hole_is_zero``: ``out`` is already
    0 in the hole (saves a masked copy)."""
    h, w = hole.shape
    if window is None:
        window = fill_window(hole)
    if window is None:
        return fill_holes(out, ~hole, lowres=4 if (h % 4 == 0 and w % 4 == 0) else 1, invalid_is_zero=hole_is_zero)
    r0, r1, c0, c1, k = window
    if valid_in_window is None:
        valid_in_window = ~hole[r0:r1, c0:c1]
    win = np.ascontiguousarray(out[r0:r1, c0:c1])  # cv2 would copy a strided view anyway
    out[r0:r1, c0:c1] = fill_holes(win, valid_in_window, lowres=k, wrap=False, invalid_is_zero=hole_is_zero)
    return out


def convert(img: np.ndarray, src: str, dst: str, size: int, *, src_fov_deg: float = 360.0,
            dst_fov_deg: float = 360.0, reflectance=1.0, blind_deg: float | None = None,
            rotation: np.ndarray | None = None, compiled: bool = True) -> np.ndarray:
    """Resample a probe image (H, W, C) float32 from format ``src`` to ``dst`` of width ``size``.

    A ``ball`` source is divided by ``reflectance`` (scalar or RGB) and its blind cone (the
    directions behind the ball that its rim shows too compressed, ``blind_deg``, default from
    :func:`ball_blind_deg`) is masked and filled smoothly from around it; a ``ball`` output is
    multiplied by it. Pixels outside a ball/angular disc are 0. ``rotation`` (3, 3) in M (e.g.
    :func:`rotation_ypr`): output direction d shows the source's ``rotation @ d``. The maps of
    a conversion are cached, so converting more images of the same shapes costs one remap each.
    ``compiled``: an orthographic ball to an RGB equirect is remapped by the compiled kernel
    (:func:`probelit.probe.kernels.remap_rgb_kernel_threads`, on numba's threads; with one,
    ``remap_rgb_kernel``); False: cv2.remap
    (the reference).
    """
    for f in (src, dst):
        if f not in FORMATS:
            raise ProbelitError(f"unknown probe format {f!r} (use one of {', '.join(FORMATS)})")
    img = np.asarray(img, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    w, h = format_shape(dst, size)
    img = _prefilter(img, src, w)
    sh, sw = img.shape[:2]
    nc = img.shape[2]
    refl = np.broadcast_to(np.asarray(reflectance, np.float64), (3,)) if nc == 3 else np.full(nc, np.mean(reflectance))
    blind = (ball_blind_deg(sw, src_fov_deg) if blind_deg is None else float(blind_deg)) if src == "ball" else 0.0
    Rot = np.eye(3) if rotation is None else np.asarray(rotation, np.float64)
    plan = _plan(src, dst, sw, sh, w, h, float(src_fov_deg), float(dst_fov_deg),
                 np.ascontiguousarray(Rot, np.float64).tobytes(), blind)
    if src == "ball" and np.any(refl != 1.0):
        img = _scale_channels(img, 1.0 / refl)
    if compiled and plan.blocks is not None and nc == 3:
        # One fused loop: exact bilinear weights (cv2's are 1/32-pixel steps), hole texels 0.
        import numba

        from probelit.probe.kernels import remap_rgb_kernel, remap_rgb_kernel_threads

        remap = remap_rgb_kernel_threads if numba.get_num_threads() > 1 else remap_rgb_kernel
        out = remap(np.ascontiguousarray(img), *plan.blocks, np.empty((h, w, 3), np.float32))
    else:
        out = cv2.remap(np.ascontiguousarray(img), plan.map1, plan.map2, cv2.INTER_LINEAR, borderMode=plan.border)
    if out.ndim == 2:
        out = out[..., None]
    if plan.hole is not None:
        if dst == "equirect":
            out = _fill_local(out, plan.hole, plan.window, plan.valid_in_window, plan.hole_is_zero)
        else:
            ew = 256
            env = convert(img, src, "equirect", ew, src_fov_deg=src_fov_deg, blind_deg=blind)  # filled
            hx, hy, _ = format_pixels("equirect", plan.hole_dirs, ew, ew // 2)
            out[plan.hole] = _sample(env, "equirect", hx, hy)
    if plan.inside is not None:
        out = cv2.copyTo(out, plan.inside, np.zeros_like(out))
        if out.ndim == 2:
            out = out[..., None]
    if dst == "ball" and np.any(refl != 1.0):
        out = _scale_channels(out, refl)
    return out


def _scale_channels(img: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(H, W, C) float32 times per-channel factors ``k`` (C,)."""
    k = np.asarray(k, np.float64)
    if np.all(k == k[0]):
        return img * np.float32(k[0])
    return cv2.transform(img, np.diag(k).astype(np.float32)) if img.shape[2] == 3 else img * k.astype(np.float32)


def crop_pixels(img: np.ndarray, top: int, bot: int, left: int, right: int) -> np.ndarray:
    """``img`` with ``top``/``bot``/``left``/``right`` pixels cut off its edges (FrostKiwi's
    ``crop``); raises ProbelitError when nothing would remain."""
    h, w = img.shape[:2]
    if min(top, bot, left, right) < 0 or top + bot >= h or left + right >= w:
        raise ProbelitError(f"--crop {top} {bot} {left} {right}: leaves nothing of a {w}x{h} image")
    return img[top:h - bot, left:w - right]


def square_ball(img: np.ndarray) -> np.ndarray:
    """A crop box around the ball stretched to a square (the larger side), area-preserving."""
    h, w = img.shape[:2]
    if h == w:
        return img
    s = max(h, w)
    return cv2.resize(img, (s, s), interpolation=cv2.INTER_LINEAR)
