"""Equirectangular (lat-long) environment maps in M (CONVENTIONS.md).

Pixel (col, row) of a W x H map looks along
    theta = pi (row + 0.5) / H        polar angle from +Z; the top row is the zenith
    phi   = 2 pi (col + 0.5) / W - pi azimuth from +X towards +Y
    d     = (sin theta cos phi, sin theta sin phi, cos theta).
Maps are RGB float32 (H, W, 3) in linear camera units.
"""

from __future__ import annotations

import os

import numpy as np

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
import cv2  # noqa: E402


def equirect_directions(width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32 unit directions at the pixel centres."""
    theta = np.pi * (np.arange(height) + 0.5) / height
    phi = 2 * np.pi * (np.arange(width) + 0.5) / width - np.pi
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.cos(phi)[None], st * np.sin(phi)[None], ct), -1)
    return d.astype(np.float32)


def equirect_solid_angles(width: int, height: int) -> np.ndarray:
    """(H, W) float32 solid angle of each pixel in steradians (sums to 4 pi)."""
    edges = np.pi * np.arange(height + 1) / height
    band = (np.cos(edges[:-1]) - np.cos(edges[1:])) * (2 * np.pi / width)
    return np.repeat(band[:, None], width, axis=1).astype(np.float32)


def direction_to_equirect_px(d: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (col, row) pixel coordinates, pixel centres at integers, for directions (..., 3)."""
    d = np.asarray(d, np.float32)
    theta = np.arccos(np.clip(d[..., 2], -1.0, 1.0))
    phi = np.arctan2(d[..., 1], d[..., 0])
    col = (phi + np.pi) * width / (2 * np.pi) - 0.5
    row = theta * height / np.pi - 0.5
    return col.astype(np.float32), row.astype(np.float32)


def sample_equirect(env: np.ndarray, d: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Bilinear look-up of ``env`` (H, W, C) along directions ``d`` (..., 3); wraps in azimuth."""
    h, w = env.shape[:2]
    col, row = direction_to_equirect_px(d, w, h)
    shape = col.shape
    if col.ndim == 2 and max(shape) < 32767:
        col2, row2 = col, row
    else:  # cv2.remap takes maps of at most 32767 per side: fold into rows of 1024
        n = col.size
        pad = (-n) % 1024
        col2 = np.pad(col.ravel(), (0, pad)).reshape(-1, 1024)
        row2 = np.pad(row.ravel(), (0, pad)).reshape(-1, 1024)
    # Pad one column each side so the seam interpolates across; rows clamp at the poles.
    padded = np.concatenate([env[:, -1:], env, env[:, :1]], axis=1).astype(np.float32)
    out = cv2.remap(padded, np.ascontiguousarray(col2 + 1.0), np.ascontiguousarray(row2), interpolation,
                    borderMode=cv2.BORDER_REPLICATE)
    out = out.reshape(-1, *env.shape[2:])[: col.size]
    return out.reshape(*shape, *env.shape[2:])


def resize_equirect(env: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area-average resize (keeps total energy per solid angle). (No copy of a float32 input:
    cv2.resize only reads it.)"""
    return cv2.resize(np.ascontiguousarray(env, np.float32), (width, height), interpolation=cv2.INTER_AREA)


def read_env(path: str | os.PathLike) -> np.ndarray:
    """Read a ``.hdr``/``.exr`` (linear) or 8-bit image (sRGB-decoded) as RGB float32."""
    from probelit.core.color import decode_8bit
    from probelit.core.errors import ProbelitError

    p = os.fspath(path)
    if not os.path.isfile(p):
        raise ProbelitError(f"{p}: no such file")
    img = cv2.imread(p, cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    if img is None:
        raise ProbelitError(f"{p}: not a readable image")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    if img.dtype == np.uint8:
        return decode_8bit(img)
    if img.dtype == np.uint16:
        return np.ascontiguousarray(img[..., ::-1].astype(np.float32) / 65535.0)
    return np.ascontiguousarray(img[..., ::-1].astype(np.float32))


def write_env(path: str | os.PathLike, env_rgb: np.ndarray) -> None:
    """Write RGB float32 as ``.hdr`` or ``.exr`` (by extension), or sRGB 8-bit for png/jpg."""
    from probelit.core.color import encode_8bit
    from probelit.core.errors import ProbelitError

    p = os.fspath(path)
    ext = os.path.splitext(p)[1].lower()
    os.makedirs(os.path.dirname(os.path.abspath(p)), exist_ok=True)
    if ext in (".hdr", ".exr", ".pic"):
        ok = cv2.imwrite(p, np.ascontiguousarray(env_rgb[..., ::-1].astype(np.float32)))
    elif ext in (".png", ".jpg", ".jpeg"):
        ok = cv2.imwrite(p, encode_8bit(env_rgb))
    else:
        raise ProbelitError(f"{p}: unknown environment map format {ext!r} (use .hdr, .exr, .png, .jpg)")
    if not ok:
        raise ProbelitError(f"{p}: could not write")
