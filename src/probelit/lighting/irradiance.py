"""Diffuse irradiance from an equirect radiance map: the exact reference and the seed's blur.

- :func:`exact_irradiance`: brute force E(n) = sum_d L(d) max(n.d, 0) dω over a downsampled map,
  as one matrix product; the reference that SH9 and the seed are measured against.
- :func:`seed_diffuse_irradiance`: the original system's diffuse map, kept as the ``seed``
  representation: the reflection cube map with each face blurred by a big Gaussian (about the
  cosine lobe's angular spread), looked up along the normal, times pi.
- :func:`irradiance_relative_error`: the figure we report (mean relative error over normals).
"""

from __future__ import annotations

import numpy as np

import cv2

from probelit.core.envmap import (
    equirect_directions,
    equirect_solid_angles,
    resize_equirect,
    sample_equirect,
)

__all__ = [
    "exact_irradiance",
    "exact_irradiance_map",
    "equirect_to_cube",
    "cube_directions",
    "sample_cube",
    "seed_diffuse_cube",
    "seed_diffuse_irradiance",
    "irradiance_relative_error",
    "irradiance_rms_error",
]


def exact_irradiance(env_equirect: np.ndarray, normals: np.ndarray, *, src_width: int = 128,
                     src_height: int = 64, chunk: int = 1024) -> np.ndarray:
    """Cosine-convolved irradiance (..., 3) at unit ``normals`` (..., 3), brute force.

    The map (H, W, 3) is area-averaged to ``src_width`` x ``src_height`` (energy per solid angle
    kept), then E(n) = sum_d L(d) max(n.d, 0) dω is one (N, D) @ (D, 3) product per chunk.
    """
    src = resize_equirect(np.asarray(env_equirect, np.float32), src_width, src_height)
    d = equirect_directions(src_width, src_height).reshape(-1, 3)
    w = equirect_solid_angles(src_width, src_height).reshape(-1, 1)
    Lw = (src.reshape(-1, 3) * w).astype(np.float32)  # radiance x solid angle, (D, 3)
    n = np.asarray(normals, np.float32)
    flat = n.reshape(-1, 3)
    out = np.empty((flat.shape[0], 3), np.float32)
    for i in range(0, flat.shape[0], chunk):
        cos = np.maximum(flat[i:i + chunk] @ d.T, 0.0)
        out[i:i + chunk] = cos @ Lw
    return out.reshape(*n.shape[:-1], 3)


def exact_irradiance_map(env_equirect: np.ndarray, width: int = 64, height: int = 32,
                         **kw) -> np.ndarray:
    """(height, width, 3) exact irradiance for normals at the pixel centres of an equirect grid."""
    return exact_irradiance(env_equirect, equirect_directions(width, height), **kw)


# Cube map faces in M, OpenGL order and orientation: +X, -X, +Y, -Y, +Z, -Z. For face pixel
# (row i, col j) of an n x n face, a = 2 (j + 0.5) / n - 1 and b = 2 (i + 0.5) / n - 1.
def _face_dirs(a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    one = np.ones_like(a)
    return [
        np.stack([one, -b, -a], -1),
        np.stack([-one, -b, a], -1),
        np.stack([a, one, b], -1),
        np.stack([a, -one, -b], -1),
        np.stack([a, -b, one], -1),
        np.stack([-a, -b, -one], -1),
    ]


def cube_directions(size: int) -> np.ndarray:
    """(6, n, n, 3) float32 unit directions at the face pixel centres (faces +X -X +Y -Y +Z -Z)."""
    c = 2 * (np.arange(size) + 0.5) / size - 1
    a, b = np.meshgrid(c, c)
    d = np.stack(_face_dirs(a, b)).astype(np.float32)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def equirect_to_cube(env_equirect: np.ndarray, size: int = 64) -> np.ndarray:
    """(6, n, n, 3) cube map sampled bilinearly from an equirect map (H, W, 3)."""
    return sample_equirect(np.asarray(env_equirect, np.float32), cube_directions(size))


def _direction_to_cube(d: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face index, continuous column and row (pixel centres at integers) for directions (N, 3)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    face = np.where((ax >= ay) & (ax >= az), np.where(x > 0, 0, 1),
                    np.where(ay >= az, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    m = np.choose(face // 2, [ax, ay, az])
    m = np.maximum(m, 1e-12)
    # Invert _face_dirs: (a, b) per face from the direction divided by its major component.
    a = np.choose(face, [-z / m, z / m, x / m, x / m, x / m, -x / m])
    b = np.choose(face, [-y / m, -y / m, z / m, -z / m, -y / m, -y / m])
    col = (a + 1) * size / 2 - 0.5
    row = (b + 1) * size / 2 - 0.5
    return face, col, row


def sample_cube(cube: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Bilinear look-up (clamped within each face) of ``cube`` (6, n, n, C) along ``d`` (..., 3)."""
    n = cube.shape[1]
    flat = np.asarray(d, np.float32).reshape(-1, 3)
    face, col, row = _direction_to_cube(flat, n)
    col = np.clip(col, 0, n - 1)
    row = np.clip(row, 0, n - 1)
    c0 = np.minimum(np.floor(col).astype(int), n - 2)
    r0 = np.minimum(np.floor(row).astype(int), n - 2)
    fc, fr = (col - c0)[:, None], (row - r0)[:, None]
    v = (cube[face, r0, c0] * (1 - fc) * (1 - fr) + cube[face, r0, c0 + 1] * fc * (1 - fr)
         + cube[face, r0 + 1, c0] * (1 - fc) * fr + cube[face, r0 + 1, c0 + 1] * fc * fr)
    return v.reshape(*np.shape(d)[:-1], cube.shape[-1]).astype(np.float32)


def seed_diffuse_cube(env_equirect: np.ndarray, size: int = 32, blur_deg: float = 35.0) -> np.ndarray:
    """(6, n, n, 3) the seed's diffuse map: each cube face Gaussian-blurred on its own.

    ``blur_deg`` is the Gaussian's sigma as an angle (a face spans 90 degrees); 35 degrees is
    about the per-axis spread of the cosine lobe (RMS angle 49 degrees) and gave the seed its
    smallest error on the real HDRIs (20..35 tried). The faces are blurred independently with
    replicated borders, as a cube-map blur on the GPU did: cheap, and wrong across the seams.
    """
    # Area-average first so a small sun is neither missed nor over-counted by point sampling.
    small = resize_equirect(np.asarray(env_equirect, np.float32), 4 * size, 2 * size)
    cube = equirect_to_cube(small, size)
    sigma = blur_deg / 90.0 * size
    return np.stack([cv2.GaussianBlur(f, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
                     for f in cube])


def seed_diffuse_irradiance(env_equirect: np.ndarray, normals: np.ndarray, *, size: int = 32,
                            blur_deg: float = 35.0) -> np.ndarray:
    """Irradiance (..., 3) by the seed's method: pi x the blurred cube map along the normal.

    For a constant environment L this gives pi L, the exact irradiance.
    """
    return np.pi * sample_cube(seed_diffuse_cube(env_equirect, size, blur_deg), normals)


def irradiance_relative_error(estimate: np.ndarray, reference: np.ndarray,
                              weights: np.ndarray | None = None) -> tuple[float, float]:
    """(mean, max) over normals of |E_est - E_ref| / |E_ref| (RGB Euclidean norms per normal).

    ``estimate``/``reference`` are (..., 3); ``weights`` (...) e.g. solid angles of the normals'
    grid (default uniform). Normals with no light at all are left out.
    """
    est = np.asarray(estimate, np.float64).reshape(-1, 3)
    ref = np.asarray(reference, np.float64).reshape(-1, 3)
    w = np.ones(len(ref)) if weights is None else np.asarray(weights, np.float64).ravel()
    nref = np.linalg.norm(ref, axis=1)
    ok = nref > 1e-9 * max(nref.max(), 1e-30)
    rel = np.linalg.norm(est - ref, axis=1)[ok] / nref[ok]
    return float(np.sum(rel * w[ok]) / np.sum(w[ok])), float(rel.max())


def irradiance_rms_error(estimate: np.ndarray, reference: np.ndarray,
                         weights: np.ndarray | None = None) -> float:
    """sqrt(sum w |E_est - E_ref|^2 / sum w |E_ref|^2): the error relative to the overall level
    (dark-side normals count for little), closer to how Ramamoorthi & Hanrahan state theirs."""
    est = np.asarray(estimate, np.float64).reshape(-1, 3)
    ref = np.asarray(reference, np.float64).reshape(-1, 3)
    w = np.ones(len(ref)) if weights is None else np.asarray(weights, np.float64).ravel()
    return float(np.sqrt(np.sum(w[:, None] * (est - ref) ** 2) / max(np.sum(w[:, None] * ref ** 2), 1e-300)))
