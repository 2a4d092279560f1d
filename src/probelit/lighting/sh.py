"""SH9 of an equirectangular radiance map, and the SH of the main lights taken out of it.

Basis, order and irradiance factors are core.sh's (CONVENTIONS.md, "Spherical harmonics"); this
module adds the fast projection of whole maps and the ambient split used with direct lights.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from probelit.core.envmap import equirect_directions, equirect_solid_angles
from probelit.core.sh import sh_basis, sh_basis_rows

__all__ = [
    "irradiance_sh",
    "sh_projection_matrix",
    "light_sh",
    "sh_ambient_from_lights",
]


@lru_cache(maxsize=8)
def sh_projection_matrix(width: int, height: int) -> np.ndarray:
    """(9, H*W) float32 matrix Y_lm(d_p) * dω_p for a W x H equirect map.

    Precomputed once per map size, so projecting a map is one (9, N) @ (N, 3) product.
    """
    d = equirect_directions(width, height).reshape(-1, 3)
    w = equirect_solid_angles(width, height).reshape(-1, 1)
    m = np.ascontiguousarray((sh_basis(d) * w).T.astype(np.float32))
    m.setflags(write=False)
    return m


def irradiance_sh(env_equirect: np.ndarray) -> np.ndarray:
    """(9, 3) SH coefficients of the **radiance** in ``env_equirect`` (H, W, 3), linear units.

    The name follows the user's words: these nine coefficients are what the irradiance is
    computed from (core.sh.sh_irradiance). Solid-angle weighted projection, exact for the map's
    pixels.
    """
    env = np.asarray(env_equirect, np.float32)
    h, w = env.shape[:2]
    return sh_projection_matrix(w, h) @ env.reshape(-1, 3)


def light_sh(direction: np.ndarray, color: np.ndarray) -> np.ndarray:
    """(9, 3) SH of a small light: ``color`` (3,) irradiance-at-facing along unit ``direction`` (3,).

    A delta of integrated radiance ``color`` projects to color * Y_lm(direction).
    """
    y = sh_basis(np.asarray(direction, np.float32).reshape(3)).astype(np.float64)
    return y[:, None] * np.asarray(color, np.float64).reshape(1, 3)


def sh_ambient_from_lights(sh: np.ndarray, lights) -> np.ndarray:
    """(9, 3) SH of the environment with each light's energy taken out (``sh`` minus their SH).

    A renderer that adds the lights as direct light and the ambient through SH irradiance then
    counts each light once.
    """
    out = np.asarray(sh, np.float64).copy()
    if len(lights):
        # All lights at once (as light_sh each): (9, K) basis values times (K, 3) colours. (A
        # few lights: the basis by scalar arithmetic, where NumPy's per-call cost would dominate.)
        basis = sh_basis_rows([L.direction for L in lights])
        colors = np.array([np.asarray(L.color, np.float64).reshape(3) for L in lights])
        out -= basis.T @ colors
    return out.astype(np.float32)

