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

from probelit.core.envmap import equirect_directions, equirect_solid_angles, resize_equirect
from probelit.probe.cube import direction_to_cube, equirect_to_cube

__all__ = [
    "exact_irradiance",
    "exact_irradiance_map",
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


def sample_cube(cube: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Bilinear look-up (clamped within each face) of ``cube`` (6, n, n, C) along ``d`` (..., 3).

    Faces in the project's one cube order and orientation (probelit.probe.cube).
    """
    n = cube.shape[1]
    flat = np.asarray(d, np.float32).reshape(-1, 3)
    face, col, row = direction_to_cube(flat, n)
    col = np.clip(col, 0.0, n - 1.0).reshape(-1, 1)
    row = (np.clip(row, 0.0, n - 1.0) + face.astype(np.float32) * n).reshape(-1, 1)
    stack = np.ascontiguousarray(cube.reshape(6 * n, n, cube.shape[-1]), np.float32)
    out = cv2.remap(stack, col, row.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(*np.shape(d)[:-1], cube.shape[-1])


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
