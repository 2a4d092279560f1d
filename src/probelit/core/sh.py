"""Nine-coefficient real spherical harmonics of radiance (CONVENTIONS.md).

Order (0,0), (1,-1), (1,0), (1,1), (2,-2), (2,-1), (2,0), (2,1), (2,2);
Y00 = 0.282095, Y1-1 = 0.488603 y, Y10 = 0.488603 z, Y11 = 0.488603 x,
Y2-2 = 1.092548 xy, Y2-1 = 1.092548 yz, Y20 = 0.315392 (3z^2 - 1), Y21 = 1.092548 xz,
Y22 = 0.546274 (x^2 - y^2). Irradiance E(n) = sum_lm A_l L_lm Y_lm(n), A = (pi, 2pi/3, pi/4).
"""

from __future__ import annotations

import numpy as np

# Cosine-lobe convolution factor per coefficient (Ramamoorthi & Hanrahan 2001).
SH_BAND_FACTORS = np.array([np.pi] + [2 * np.pi / 3] * 3 + [np.pi / 4] * 5, np.float32)


def sh_basis(d: np.ndarray) -> np.ndarray:
    """(..., 9) basis values for unit directions ``d`` (..., 3)."""
    d = np.asarray(d, np.float32)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([np.full_like(x, 0.282095), *_basis_terms(x, y, z)], axis=-1)


def sh_basis_rows(directions) -> np.ndarray:
    """(K, 9) float64 basis values of a few unit directions (a sequence of (3,)), by scalar
    arithmetic: for a handful of lights, NumPy's per-call cost would be most of the work."""
    out = np.empty((len(directions), 9))
    for i, d in enumerate(directions):
        x, y, z = np.asarray(d, np.float32).reshape(3).tolist()  # Python floats, as float(v) gives
        out[i] = (0.282095, *_basis_terms(x, y, z))
    return out


def _basis_terms(x, y, z) -> tuple:
    """Basis values 1..8 (all but the constant) of direction components (scalars or arrays)."""
    return (0.488603 * y, 0.488603 * z, 0.488603 * x, 1.092548 * x * y, 1.092548 * y * z,
            0.315392 * (3 * z * z - 1), 1.092548 * x * z, 0.546274 * (x * x - y * y))


def project_sh(radiance: np.ndarray, directions: np.ndarray, solid_angles: np.ndarray) -> np.ndarray:
    """(9, 3) SH coefficients of radiance samples (N.., 3) at ``directions`` with solid-angle weights."""
    Y = sh_basis(directions).reshape(-1, 9)
    w = np.asarray(solid_angles, np.float32).reshape(-1, 1)
    return (Y * w).T @ np.asarray(radiance, np.float32).reshape(-1, 3)


def sh_radiance(coeffs: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Radiance (..., 3) reconstructed along ``d`` (..., 3)."""
    return sh_basis(d) @ np.asarray(coeffs, np.float32)


def sh_irradiance(coeffs: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Irradiance (..., 3) at a surface with unit normal ``n`` (..., 3)."""
    return sh_basis(n) @ (np.asarray(coeffs, np.float32) * SH_BAND_FACTORS[:, None])
