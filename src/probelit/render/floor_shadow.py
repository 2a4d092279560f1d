"""Soft contact shadows on the real floor (z = 0), as a ratio of floor irradiance.

As in the original system: each main light is an area light made of jittered point lights;
for each of them the model is flattened onto the floor by the planar shadow projection
(p' = p - d p_z / d_z, d the unit direction towards the light) and drawn from above into a
floor texture. The room's ambient light (the SH with the lights taken out) is blocked the
same way, from cosine-distributed directions over the upper hemisphere weighted by its
radiance, so contact areas darken under diffuse light too. Every sample adds the irradiance
it would give the floor to the texels the model covers; a separable Gaussian blur whose width
follows the lights' size and the object's height smooths the sampling; the result is

    ratio = (E_ambient_visible + sum_i E_i visible_i) / (E_ambient + sum_i E_i)

per RGB channel, 1 where nothing is in the way. :mod:`probelit.composite` multiplies the real
floor pixels by it (differential rendering).

GL: all samples are one instanced draw into two float textures (main lights, ambient) with
additive blending; each instance has its own depth, decreasing, under depth test LESS, so a
texel counts each sample once however many triangles overlap there. Models above a triangle
budget cast through a quadric-decimated copy. :class:`FloorShadowCaster` caches the result
and can spread a rebuild over frames.

Floor texture layout: a square region ``rect_m = (x0, y0, x1, y1)`` of the plane z = 0 in M,
``resolution`` x ``resolution`` texels; texel (col, row) covers x0 + (col + [0, 1]) texel_m,
y0 + (row + [0, 1]) texel_m (row 0 at y0, i.e. GL's first row in memory).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import moderngl
import numpy as np

from probelit.core.sh import sh_irradiance, sh_radiance
from probelit.lighting.types import Lighting
from probelit.render.context import gl_context, program
from probelit.render.env_gpu import light_extent_rad

E_Z = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- sampling (NumPy)

def concentric_disk(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shirley-Chiu map of the unit square (u, v in [0, 1]) onto the unit disc: returns
    (r, phi), radius in [0, 1] and angle in radians; keeps strata compact."""
    a, b = 2 * np.asarray(u, np.float64) - 1, 2 * np.asarray(v, np.float64) - 1
    r = np.where(np.abs(a) > np.abs(b), a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(np.abs(a) > np.abs(b), (np.pi / 4) * (b / a), np.pi / 2 - (np.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return np.abs(r), np.where(r < 0, phi + np.pi, phi)


def _jittered_grid(k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(k*k,) u and v: one uniform jittered sample in each cell of a k x k grid on [0, 1]^2."""
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    u = (i.ravel() + rng.random(k * k)) / k
    v = (j.ravel() + rng.random(k * k)) / k
    return u, v


def _tangent_frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to unit ``d`` (3,) and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(d, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(d, t1)


def area_light_samples(direction: np.ndarray, extent_rad: float, grid: int,
                       rng: np.random.Generator) -> np.ndarray:
    """(grid*grid, 3) unit directions of jittered point lights over a disc of angular radius
    ``extent_rad`` around ``direction`` (M), one per cell of a grid x grid stratification of the
    disc (concentric map: cells in radius/angle, i.e. elevation/azimuth about the light).
    A light of zero extent gives a single direction."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    if extent_rad <= 1e-6 or grid <= 1:
        return d[None]
    u, v = _jittered_grid(grid, rng)
    r, phi = concentric_disk(u, v)
    ang = extent_rad * r  # angular distance from the light's centre
    t1, t2 = _tangent_frame(d)
    off = np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2
    out = np.cos(ang)[:, None] * d + np.sin(ang)[:, None] * off
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def area_light_rim(direction: np.ndarray, extent_rad: float, min_elevation_deg: float,
                   n: int = 32) -> np.ndarray:
    """(<= n + 1, 3) the centre and n rim directions of a disc light of angular radius
    ``extent_rad`` (rim a little outside, so that the polygon holds the disc), those above
    ``min_elevation_deg``."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    if extent_rad <= 1e-6:
        out = d[None]
    else:
        t1, t2 = _tangent_frame(d)
        phi = 2 * np.pi * np.arange(n) / n
        ang = extent_rad / np.cos(np.pi / n)
        rim = np.cos(ang) * d + np.sin(ang) * (np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2)
        out = np.vstack([d, rim])
    return out[out[:, 2] > np.sin(np.radians(min_elevation_deg))]


def hemisphere_samples(grid: int, rng: np.random.Generator) -> np.ndarray:
    """(grid*grid, 3) cosine-distributed unit directions over z > 0 (Malley: jittered strata
    on the disc lifted to the hemisphere), each standing for pi / N of cosine-weighted solid
    angle."""
    u, v = _jittered_grid(grid, rng)
    r, phi = concentric_disk(u, v)
    x, y = r * np.cos(phi), r * np.sin(phi)
    z = np.sqrt(np.clip(1 - x * x - y * y, 1e-6, 1.0))
    d = np.stack([x, y, z], 1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def subtexel_jitter(sizes) -> np.ndarray:
    """(sum(sizes), 2) offsets in texels, in (-0.5, 0.5), for consecutive groups of samples
    (one group per light, its jittered point lights): an R2 sequence along each group, less
    the group's mean, so that summed the group's casts are a box-filtered edge (anti-aliased)
    while its shadow's centroid stays put (a single sample is not moved at all)."""
    out = []
    for n in sizes:
        k = np.arange(int(n))[:, None]
        j = np.mod(0.5 + k * np.array([0.7548776662, 0.5698402910]), 1.0) - 0.5
        out.append(j - j.mean(0) if n else j)
    return np.concatenate(out) if out else np.zeros((0, 2))


@dataclass
class ShadowSamples:
    """The point lights that cast, and the floor's unshadowed irradiance.

    ``directions`` (N, 3) unit in M, ``weights`` (N, 3) the floor irradiance each gives
    (camera units), ``kind`` (N,) 0 = main light, 1 = ambient; ``total`` (3,) the floor's
    irradiance without the object (all lights, cast or not, plus the ambient);
    ``sigma_lights_m`` / ``sigma_ambient_m`` the blur widths in metres; ``group_sizes``
    how many consecutive samples each light (then the ambient) has.
    """

    directions: np.ndarray
    weights: np.ndarray
    kind: np.ndarray
    total: np.ndarray
    sigma_lights_m: float = 0.0
    sigma_ambient_m: float = 0.0
    group_sizes: tuple[int, ...] = ()


def shadow_samples(lighting: Lighting, object_height_m: float, *, light_grid: int = 5,
                   ambient_grid: int = 8, max_lights: int = 3, min_elevation_deg: float = 5.0,
                   ambient_min_elevation_deg: float = 20.0, seed: int = 0) -> ShadowSamples:
    """Jittered point lights for the main lights and ambient directions for the SH ambient.

    Each light i gives the floor E_i = colour * d_z, split evenly over its samples
    (each sample's own d_z); the ambient's samples share E_ambient = SH irradiance on +Z in
    proportion to their radiance. Light samples lower than ``min_elevation_deg``, ambient ones
    lower than ``ambient_min_elevation_deg``, and lights beyond ``max_lights`` keep their
    irradiance in ``total`` but do not cast: their shadows would be long and faint (a light's
    irradiance goes as sin(elevation); cosine-distributed ambient directions below elevation e
    carry sin^2(e) of the ambient, 12 % at 20 deg).
    ``object_height_m`` sets the blur: the floor distance between neighbouring samples' shadows
    of a point at that height.
    """
    rng = np.random.default_rng(seed)
    sin_min = np.sin(np.radians(min_elevation_deg))
    dirs, weights, kinds = [], [], []
    total = np.zeros(3)
    sig_num, sig_den = 0.0, 0.0
    for i, light in enumerate(lighting.lights):
        color = np.clip(np.asarray(light.color, np.float64), 0, None)
        ext = light_extent_rad(light)  # as the self-shadows: from the solid angle when not given
        d = area_light_samples(light.direction, ext, light_grid, rng)
        w = color[None] * np.clip(d[:, 2:3], 0, None) / len(d)
        total += w.sum(0)
        cast = d[:, 2] > sin_min
        if i >= max_lights or not cast.any():
            continue
        dirs.append(d[cast])
        weights.append(w[cast])
        kinds.append(np.zeros(int(cast.sum())))
        # Neighbouring samples are 2 ext / grid apart; at elevation el a height h moves on the
        # floor by h / sin^2(el) per radian. Half that spacing smooths the steps away.
        el_sin = max(float(np.asarray(light.direction)[2] / np.linalg.norm(light.direction)), sin_min)
        spacing = 2 * ext / max(light_grid, 1) if len(d) > 1 else 0.0
        e = float(w[cast].sum())
        sig_num += e * 0.5 * object_height_m * spacing / el_sin**2
        sig_den += e
    sh_amb = lighting.sh_ambient if lighting.sh_ambient is not None else lighting.sh
    e_amb = np.clip(sh_irradiance(np.asarray(sh_amb, np.float32), E_Z), 0, None).astype(np.float64)
    sigma_amb = 0.0
    if ambient_grid > 0 and e_amb.max() > 0:
        d = hemisphere_samples(ambient_grid, rng)
        L = np.clip(sh_radiance(np.asarray(sh_amb, np.float32), d), 0, None).astype(np.float64)
        s = L.sum(0)
        # Share E_ambient in proportion to radiance (cosine is in the sampling density).
        w = np.where(s > 0, L / np.where(s > 0, s, 1), 1.0 / len(d)) * e_amb[None]
        total += e_amb
        # Grazing directions would throw long streaks, each one sample's worth of darkness,
        # far from the object: they keep their irradiance in `total` but do not cast.
        cast = d[:, 2] > np.sin(np.radians(ambient_min_elevation_deg))
        dirs.append(d[cast])
        weights.append(w[cast])
        kinds.append(np.ones(int(cast.sum())))
        # Strata are about (pi / 2) / grid radians apart; half the floor distance that moves a
        # point at that height smooths the copies of the shadow into one.
        sigma_amb = 0.5 * object_height_m * (np.pi / 2) / ambient_grid
    else:
        total += e_amb
    sigma_l = sig_num / sig_den if sig_den > 0 else 0.0
    if not dirs:
        return ShadowSamples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), total, sigma_l, sigma_amb)
    return ShadowSamples(np.concatenate(dirs), np.concatenate(weights), np.concatenate(kinds), total,
                         float(min(sigma_l, 0.25 * object_height_m)), float(sigma_amb),
                         tuple(len(k) for k in kinds))


def _hull_2d(q: np.ndarray) -> np.ndarray:
    """The vertices of the 2-D convex hull of points (N, 2) (all of them when degenerate)."""
    try:
        from scipy.spatial import ConvexHull

        return q[ConvexHull(q).vertices]
    except Exception:  # collinear or too few points
        return q


def shadow_rect(points_m: np.ndarray, directions: np.ndarray, pad_m: float,
                max_reach_m: float | None = None) -> np.ndarray:
    """(4,) square x0, y0, x1, y1 in M holding the planar shadows of ``points_m`` (P, 3) along
    every direction (N, 3), and the points' own footprint, padded by ``pad_m``.

    ``max_reach_m`` limits how far past the footprint the shadows may reach (grazing
    directions throw long, faint shadows that would waste the texture's resolution); what
    falls outside the square is simply not shadowed.
    """
    P = np.asarray(points_m, np.float64)
    z = np.clip(P[:, 2], 0, None)
    foot_lo, foot_hi = P[:, :2].min(0), P[:, :2].max(0)
    lo, hi = foot_lo.copy(), foot_hi.copy()
    if len(directions):
        D = np.asarray(directions, np.float64)
        for axis in (0, 1):
            # x' = x - (d_x / d_z) z depends on (x, z) only: its extremes lie on their 2-D hull.
            q = _hull_2d(np.c_[P[:, axis], z])
            proj = q[None, :, 0] - (D[:, axis] / D[:, 2])[:, None] * q[None, :, 1]
            lo[axis], hi[axis] = min(lo[axis], proj.min()), max(hi[axis], proj.max())
    if max_reach_m is not None:
        lo, hi = np.maximum(lo, foot_lo - max_reach_m), np.minimum(hi, foot_hi + max_reach_m)
    lo, hi = lo - pad_m, hi + pad_m
    c, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3)
    return np.array([c[0] - half, c[1] - half, c[0] + half, c[1] + half])


def simplify_triangles(triangles_m: np.ndarray, max_triangles: int) -> np.ndarray:
    """(T', 3, 3) float32: ``triangles_m`` (T, 3, 3) reduced to about ``max_triangles`` by
    quadric decimation (fast-simplification through trimesh), after merging shared vertices;
    returned unchanged when small enough or when the decimation is unavailable or fails."""
    if len(triangles_m) <= max_triangles:
        return triangles_m
    import trimesh

    try:
        mesh = trimesh.Trimesh(triangles_m.reshape(-1, 3), np.arange(len(triangles_m) * 3).reshape(-1, 3),
                               process=True)
        small = mesh.simplify_quadric_decimation(face_count=int(max_triangles))
    except Exception:  # no fast_simplification, or a mesh it cannot handle: cast them all
        return triangles_m
    if len(small.faces) == 0:
        return triangles_m
    return np.ascontiguousarray(np.asarray(small.triangles, np.float32))


BLUR_MAX_PAIRS = 48  # as MAX_PAIRS in floor_shadow_blur_fs.glsl: radius up to 96 texels


def gaussian_pairs(sigma_px: float, max_pairs: int = BLUR_MAX_PAIRS) -> tuple[float, list[float], list[float]]:
    """A normalised Gaussian of ``sigma_px`` texels (radius 3 sigma) as (centre weight,
    offsets, weights) of tap pairs: taps i and i + 1 become one bilinear fetch at their
    weighted mean offset. sigma below 0.3 texels gives the identity (1, [], [])."""
    if sigma_px < 0.3:
        return 1.0, [], []
    radius = int(min(np.ceil(3 * sigma_px), 2 * max_pairs))
    sigma_px = min(sigma_px, radius / 3.0)
    i = np.arange(radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (i / sigma_px) ** 2)
    w /= w[0] + 2 * w[1:].sum()
    if radius % 2:  # pad to an even number of side taps
        w = np.r_[w, 0.0]
        i = np.r_[i, radius + 1]
    a, b = w[1::2], w[2::2]
    ia, ib = i[1::2], i[2::2]
    pw = a + b
    off = np.where(pw > 0, (ia * a + ib * b) / np.where(pw > 0, pw, 1), ia)
    return float(w[0]), off.tolist(), pw.tolist()


# --------------------------------------------------------------------------- result

@dataclass
class FloorShadow:
    """The ratio of floor irradiance with / without the object over a square of z = 0.

    ``texture``: moderngl RGBA32F texture, ratio in RGB (1 = unshadowed), layout as in the
    module docstring; valid until the caster that made it has rebuilt twice more.
    ``rect_m``: (4,) x0, y0, x1, y1 in M, metres.
    """

    texture: moderngl.Texture
    rect_m: np.ndarray
    n_samples: int = 0
    sigma_px: tuple[float, float] = (0.0, 0.0)  # blur of the light and ambient parts, texels
    _ratio: np.ndarray | None = field(default=None, repr=False)
    _active: tuple | None = field(default=None, repr=False)
    _cells: dict = field(default_factory=dict, repr=False)

    @property
    def resolution(self) -> int:
        return int(self.texture.width)

    @property
    def texel_m(self) -> float:
        return float(self.rect_m[2] - self.rect_m[0]) / self.resolution

    def read(self) -> np.ndarray:
        """(res, res, 3) float32 ratio, row 0 at y0 (rows go +Y, columns +X)."""
        if self._ratio is None:
            n = self.resolution
            a = np.frombuffer(self.texture.read(), np.float32).reshape(n, n, 4)
            self._ratio = np.ascontiguousarray(a[..., :3])
        return self._ratio

    @property
    def active_rect_m(self) -> np.ndarray | None:
        """(4,) x0, y0, x1, y1 in M of the part of :attr:`rect_m` where the bilinear ratio can
        differ from 1 (the texels != 1, padded by the filter footprint and one texel more);
        None when the whole ratio is 1. Outside it every look-up gives exactly 1, so the
        compositor need not shade there. From one read-back of the texture, cached."""
        if self._active is None:
            a = self.read()
            n, t = self.resolution, self.texel_m
            m = np.any(a != 1.0, axis=2)
            rows, cols = np.any(m, axis=1), np.any(m, axis=0)
            if not rows.any():
                self._active = (None,)
            else:
                r0, r1 = np.argmax(rows), n - 1 - np.argmax(rows[::-1])
                c0, c1 = np.argmax(cols), n - 1 - np.argmax(cols[::-1])
                # texel c is read by bilinear look-ups at u in (c - 1.5, c + 1.5) texels
                u0, u1 = max(c0 - 2.5, 0.0), min(c1 + 3.5, float(n))
                v0, v1 = max(r0 - 2.5, 0.0), min(r1 + 3.5, float(n))
                x0, y0 = float(self.rect_m[0]), float(self.rect_m[1])
                self._active = (np.array([x0 + u0 * t, y0 + v0 * t, x0 + u1 * t, y0 + v1 * t]),)
        return self._active[0]

    def active_cells_m(self, cell_texels: int = 8) -> np.ndarray:
        """(K, 4) x0, y0, x1, y1 in M of rectangles of :attr:`rect_m` (runs of square cells of
        ``cell_texels`` texels along +X) that hold every floor point whose bilinear ratio can
        differ from 1: the texels != 1 dilated by the filter footprint (2 texels). Empty when
        the whole ratio is 1. Tighter than :attr:`active_rect_m` where the shadow is not a
        filled square (ambient light from low directions spreads it thinly); cached."""
        if cell_texels not in self._cells:
            n, c, t = self.resolution, int(cell_texels), self.texel_m
            m = np.any(self.read() != 1.0, axis=2)
            k = -(-n // c)
            dil = np.zeros((k * c, k * c), np.uint8)
            # texel (i, j) is read by look-ups within 1.5 texels of its centre: dilate by 2
            dil[:n, :n] = cv2.dilate(m.view(np.uint8), np.ones((5, 5), np.uint8))
            cells = dil.reshape(k, c, k, c).any(axis=(1, 3))  # [row (y), column (x)]
            rects = []
            x0, y0 = float(self.rect_m[0]), float(self.rect_m[1])
            for r in np.flatnonzero(cells.any(axis=1)):
                row = np.r_[False, cells[r], False].astype(np.int8)
                edges = np.flatnonzero(np.diff(row))
                for a, b in zip(edges[::2], edges[1::2]):  # runs [a, b) of active cells
                    rects.append((x0 + a * c * t, y0 + r * c * t,
                                  x0 + min(b * c, n) * t, y0 + min((r + 1) * c, n) * t))
            self._cells[cell_texels] = np.array(rects, np.float64).reshape(-1, 4)
        return self._cells[cell_texels]

    def texel_centers_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(res,) x and (res,) y of the texel centres in M, metres."""
        n, t = self.resolution, self.texel_m
        return self.rect_m[0] + (np.arange(n) + 0.5) * t, self.rect_m[1] + (np.arange(n) + 0.5) * t

    def sample(self, points_xy_m: np.ndarray) -> np.ndarray:
        """Bilinear ratio (..., 3) at floor points (..., 2) in M; 1 outside the rectangle
        (as the compositor's texture look-up, clamped to the edge inside it)."""
        p = np.asarray(points_xy_m, np.float64)
        shape = p.shape[:-1]
        p = p.reshape(-1, 2)
        n = self.resolution
        col = (p[:, 0] - self.rect_m[0]) / self.texel_m - 0.5
        row = (p[:, 1] - self.rect_m[1]) / self.texel_m - 0.5
        inside = (col >= -0.5) & (col <= n - 0.5) & (row >= -0.5) & (row <= n - 0.5)
        c = np.clip(col, 0, n - 1)
        r = np.clip(row, 0, n - 1)
        c0, r0 = np.minimum(c.astype(int), n - 2), np.minimum(r.astype(int), n - 2)
        fc, fr = (c - c0)[:, None], (r - r0)[:, None]
        a = self.read()
        out = ((1 - fr) * ((1 - fc) * a[r0, c0] + fc * a[r0, c0 + 1])
               + fr * ((1 - fc) * a[r0 + 1, c0] + fc * a[r0 + 1, c0 + 1]))
        out[~inside] = 1.0
        return out.astype(np.float32).reshape(*shape, 3)


# --------------------------------------------------------------------------- GL caster

def _lighting_key(lighting: Lighting, max_lights: int) -> dict:
    sh_amb = lighting.sh_ambient if lighting.sh_ambient is not None else lighting.sh
    return {
        "dirs": [np.asarray(l.direction, np.float64) / np.linalg.norm(l.direction) for l in lighting.lights[:max_lights]],
        "colors": [np.asarray(l.color, np.float64) for l in lighting.lights[:max_lights]],
        "extents": [float(l.extent_rad) for l in lighting.lights[:max_lights]],
        "ambient": np.clip(sh_irradiance(np.asarray(sh_amb, np.float32), E_Z), 0, None).astype(np.float64),
        "others": np.sum([np.asarray(l.color) * max(l.direction[2], 0) for l in lighting.lights[max_lights:]] or [np.zeros(3)], 0),
    }


def _rel_change(a: np.ndarray, b: np.ndarray, scale: float) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b))) / max(scale, 1e-9)


class FloorShadowCaster:
    """Builds :class:`FloorShadow` s for one model on the shared GL context, with a cache.

    ``light_grid`` k gives k*k jittered point lights per main light (5 -> 25, 8 -> 64);
    ``ambient_grid`` g gives g*g ambient directions; ``resolution`` the floor texture's side.
    The floor square holds the lights' shadows up to ``light_reach`` object heights past the
    footprint and all of the ambient occlusion (ambient directions above
    ``ambient_min_elevation_deg``).
    ``lights_per_frame``: None rebuilds in one go; a number spreads a rebuild over frames, that
    many samples per :meth:`update`, showing the previous shadow until the new one is done.
    ``direction_tol_deg`` / ``color_tol`` (relative) / ``placement_tol_m``: changes smaller than
    these reuse the cached shadow. ``max_triangles``: models with more cast through a simplified
    copy of about that many (None: always the full model).
    """

    def __init__(self, ctx: moderngl.Context | None = None, *, light_grid: int = 5, ambient_grid: int = 8,
                 resolution: int = 384, max_lights: int = 3, min_elevation_deg: float = 5.0,
                 ambient_min_elevation_deg: float = 20.0, light_reach: float = 6.0,
                 lights_per_frame: int | None = None, direction_tol_deg: float = 1.0, color_tol: float = 0.05, placement_tol_m: float = 1e-3, max_triangles: int | None = 4000,
                 seed: int = 0) -> None:
        self.ctx = ctx or gl_context()
        self.light_grid, self.ambient_grid = int(light_grid), int(ambient_grid)
        self.resolution, self.max_lights = int(resolution), int(max_lights)
        self.min_elevation_deg = float(min_elevation_deg)
        self.ambient_min_elevation_deg = float(ambient_min_elevation_deg)
        self.light_reach = float(light_reach)
        self.lights_per_frame = lights_per_frame
        self.direction_tol_deg, self.color_tol, self.placement_tol_m = direction_tol_deg, color_tol, placement_tol_m
        self.seed = seed
        self.max_triangles = max_triangles
        ctx = self.ctx
        n = self.resolution
        self._cast = program(ctx, "floor_shadow_cast_vs.glsl", "floor_shadow_cast_fs.glsl")
        self._blur = program(ctx, "floor_shadow_quad_vs.glsl", "floor_shadow_blur_fs.glsl")
        self._combine = program(ctx, "floor_shadow_quad_vs.glsl", "floor_shadow_combine_fs.glsl")
        self._quad_blur = ctx.vertex_array(self._blur, [])
        self._quad_combine = ctx.vertex_array(self._combine, [])

        def tex() -> moderngl.Texture:
            t = ctx.texture((n, n), 4, dtype="f4")
            t.filter = (moderngl.LINEAR, moderngl.LINEAR)  # the blur's paired taps
            t.repeat_x = t.repeat_y = False
            return t

        self._acc_l, self._acc_a, self._tmp, self._blur_l, self._blur_a = (tex() for _ in range(5))
        self._depth = ctx.depth_texture((n, n))
        self._fbo_acc = ctx.framebuffer([self._acc_l, self._acc_a], self._depth)
        self._fbo_tmp = ctx.framebuffer([self._tmp])
        self._fbo_bl = ctx.framebuffer([self._blur_l])
        self._fbo_ba = ctx.framebuffer([self._blur_a])
        self._ratio_tex = []
        for _ in range(2):  # front and back: the shown shadow is not drawn over while rebuilding
            t = ctx.texture((n, n), 4, dtype="f4")
            t.filter = (moderngl.LINEAR, moderngl.LINEAR)
            t.repeat_x = t.repeat_y = False
            self._ratio_tex.append(t)
        self._fbo_ratio = [ctx.framebuffer([t]) for t in self._ratio_tex]
        self._front = 0
        self._vbo = None
        self._vao = None
        self._inst = None
        self._triangles: np.ndarray | None = None  # what casts (maybe simplified)
        self._source: np.ndarray | None = None  # as given
        self._hull: np.ndarray | None = None
        self._height = 0.0
        self._model_version = 0
        self.shadow: FloorShadow | None = None
        self._shadow_key = None  # (lighting key, model version) of self.shadow
        self._job = None  # progressive rebuild in flight
        self.rebuilds = 0  # completed rebuilds (for tests and info records)

    # ---- model
    def set_model(self, model_or_triangles) -> None:
        """The shadow caster: a Model (anything with ``triangles_m()``) or (T, 3, 3) corners in M.

        Models above ``max_triangles`` cast through a simplified copy (quadric decimation):
        the shadow is blurred anyway, and its cost goes with the triangles drawn per sample.
        """
        tri = model_or_triangles.triangles_m() if hasattr(model_or_triangles, "triangles_m") else model_or_triangles
        tri = np.ascontiguousarray(np.asarray(tri, np.float32).reshape(-1, 3, 3))
        if (self._source is not None and tri.shape == self._source.shape
                and np.abs(tri - self._source).max(initial=0) <= self.placement_tol_m):
            return
        self._source = tri
        tri = simplify_triangles(tri, self.max_triangles) if self.max_triangles else tri
        self._triangles = tri
        pts = self._source.reshape(-1, 3).astype(np.float64)  # bounds of the model as given
        try:
            from scipy.spatial import ConvexHull

            self._hull = pts[ConvexHull(pts).vertices]
        except Exception:  # flat or degenerate model: every vertex bounds the shadow
            self._hull = np.unique(pts, axis=0)
        self._height = float(max(pts[:, 2].max(), 0.0)) if len(pts) else 0.0
        if self._vbo is not None:
            self._vbo.release()
        self._vbo = self.ctx.buffer(tri.tobytes())
        self._vao = None
        self._model_version += 1
        self._job = None

    # ---- building
    def _make_job(self, lighting: Lighting) -> dict:
        s = shadow_samples(lighting, 0.5 * self._height, light_grid=self.light_grid,
                           ambient_grid=self.ambient_grid, max_lights=self.max_lights,
                           min_elevation_deg=self.min_elevation_deg,
                           ambient_min_elevation_deg=self.ambient_min_elevation_deg, seed=self.seed)
        pad = 3.0 * max(s.sigma_lights_m, s.sigma_ambient_m)
        h = max(self._height, 1e-3)

        # Main lights' shadows (reach limited for grazing lights): the directions over a disc
        # light map to a convex region of the floor (gnomonic projection), bounded by the rim's.
        rim = [area_light_rim(L.direction, L.extent_rad, self.min_elevation_deg)
               for L in lighting.lights[:self.max_lights]]
        rim = np.concatenate(rim) if rim else np.zeros((0, 3))
        a = shadow_rect(self._hull, rim, pad + 0.02 * h, self.light_reach * h)
        # The ambient's directions above its cut throw each point's shadow within a disc of
        # radius z / tan(cut) around it.
        lo, hi = a[:2], a[2:]
        if np.any(s.kind == 1):
            reach = np.clip(self._hull[:, 2], 0, None)[:, None] / np.tan(np.radians(self.ambient_min_elevation_deg))
            lo = np.minimum(lo, (self._hull[:, :2] - reach).min(0) - pad)
            hi = np.maximum(hi, (self._hull[:, :2] + reach).max(0) + pad)
        # The union as a square, two texels more all round (the blur reads zero there).
        half = float((hi - lo).max()) / 2
        half *= self.resolution / (self.resolution - 4.0)
        c = (lo + hi) / 2
        rect = np.array([c[0] - half, c[1] - half, c[0] + half, c[1] + half])
        n = len(s.directions)
        # One window depth per instance, decreasing, so that with depth test LESS each
        # instance writes a texel at most once (overlapping triangles would count twice).
        depth = 1.0 - (np.arange(n) + 1.0) / (n + 2.0)
        jitter = subtexel_jitter(s.group_sizes or (n,))
        inst = np.concatenate([s.directions, s.weights, s.kind[:, None], depth[:, None], jitter], 1).astype(np.float32)
        return {"samples": s, "rect": rect, "inst": inst, "done": 0,
                "key": (_lighting_key(lighting, self.max_lights), self._model_version)}

    def _draw_instances(self, job: dict, first: int, count: int) -> None:
        ctx = self.ctx
        inst = job["inst"][first:first + count]
        if len(inst) == 0 or self._vbo is None or len(self._triangles) == 0:
            return
        if self._inst is None or self._inst.size < inst.nbytes:
            if self._inst is not None:
                self._inst.release()
            self._inst = ctx.buffer(reserve=max(inst.nbytes, 4096))
            self._vao = None
        self._inst.write(inst.tobytes())
        if self._vao is None:
            self._vao = ctx.vertex_array(self._cast, [
                (self._vbo, "3f", "in_pos"),
                (self._inst, "3f 3f 1f 1f 2f /i", "in_dir", "in_weight", "in_kind", "in_depth", "in_jitter"),
            ])
        self._cast["u_rect"].value = tuple(float(v) for v in job["rect"])
        self._cast["u_texel_ndc"].value = 2.0 / self.resolution
        self._fbo_acc.use()
        ctx.enable_only(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.depth_func = "<"
        ctx.blend_equation = moderngl.FUNC_ADD
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        self._vao.render(moderngl.TRIANGLES, vertices=len(self._triangles) * 3, instances=len(inst))
        ctx.enable_only(moderngl.NOTHING)
        ctx.blend_func = moderngl.DEFAULT_BLENDING

    def _blur_into(self, src: moderngl.Texture, fbo: moderngl.Framebuffer, sigma_px: float) -> None:
        """Separable Gaussian of ``sigma_px`` texels from ``src`` into ``fbo`` (a copy when
        there is nothing to smooth)."""
        ctx = self.ctx
        ctx.enable_only(moderngl.NOTHING)
        w0, offsets, weights = gaussian_pairs(sigma_px, BLUR_MAX_PAIRS)
        passes = [(src, fbo, (1.0, 0.0))] if not offsets else [(src, self._fbo_tmp, (1.0, 0.0)),
                                                                (self._tmp, fbo, (0.0, 1.0))]
        pad = BLUR_MAX_PAIRS - len(offsets)
        self._blur["u_w0"].value = w0
        self._blur["u_pairs"].value = len(offsets)
        self._blur["u_offset"].value = list(offsets) + [0.0] * pad
        self._blur["u_weight"].value = list(weights) + [0.0] * pad
        self._blur["u_src"].value = 0
        ctx.clear_samplers(0, 1)  # a sampler object left bound would override the texture's filter
        for tex, out, step in passes:
            out.use()
            tex.use(0)
            self._blur["u_step"].value = step
            self._quad_blur.render(moderngl.TRIANGLES, vertices=3)

    def _finish(self, job: dict) -> FloorShadow:
        s, rect = job["samples"], job["rect"]
        texel = (rect[2] - rect[0]) / self.resolution
        sig = (s.sigma_lights_m / texel, s.sigma_ambient_m / texel)
        self._blur_into(self._acc_l, self._fbo_bl, sig[0])
        self._blur_into(self._acc_a, self._fbo_ba, sig[1])
        back = 1 - self._front
        self._fbo_ratio[back].use()
        self._blur_l.use(0)
        self._blur_a.use(1)
        self.ctx.clear_samplers(0, 2)
        self._combine["u_lights"].value = 0
        self._combine["u_ambient"].value = 1
        self._combine["u_total"].value = tuple(float(v) for v in s.total)
        self._quad_combine.render(moderngl.TRIANGLES, vertices=3)
        self._front = back
        self.rebuilds += 1
        self.shadow = FloorShadow(self._ratio_tex[back], rect.copy(), len(s.directions), sig)
        self._shadow_key = job["key"]
        return self.shadow

    def _start(self, job: dict) -> None:
        self._fbo_acc.use()
        self._fbo_acc.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._job = job

    def build(self, lighting: Lighting) -> FloorShadow:
        """A full rebuild now (all samples in one draw)."""
        if self._triangles is None:
            raise ValueError("FloorShadowCaster.build: set_model first")
        job = self._make_job(lighting)
        self._start(job)
        self._draw_instances(job, 0, len(job["inst"]))
        self._job = None
        return self._finish(job)

    def _same(self, key_a, key_b) -> bool:
        if key_a is None or key_b is None or key_a[1] != key_b[1]:
            return False
        a, b = key_a[0], key_b[0]
        if len(a["dirs"]) != len(b["dirs"]):
            return False
        cos_tol = np.cos(np.radians(self.direction_tol_deg))
        for da, db, ca, cb, ea, eb in zip(a["dirs"], b["dirs"], a["colors"], b["colors"], a["extents"], b["extents"]):
            if float(da @ db) < cos_tol or _rel_change(ca, cb, np.linalg.norm(cb)) > self.color_tol:
                return False
            if abs(ea - eb) > np.radians(self.direction_tol_deg):
                return False
        scale = np.linalg.norm(b["ambient"]) + sum(np.linalg.norm(c) for c in b["colors"])
        return (_rel_change(a["ambient"], b["ambient"], scale) <= self.color_tol
                and _rel_change(a["others"], b["others"], scale) <= self.color_tol)

    def update(self, lighting: Lighting) -> FloorShadow:
        """The shadow for ``lighting``: the cached one while lights and model stay within the
        tolerances; otherwise a rebuild (whole, or ``lights_per_frame`` samples per call with
        the previous shadow shown until the new one is complete)."""
        if self._triangles is None:
            raise ValueError("FloorShadowCaster.update: set_model first")
        key = (_lighting_key(lighting, self.max_lights), self._model_version)
        if self._job is not None:  # progressive rebuild in flight: carry on with it
            job = self._job
            step = int(self.lights_per_frame or len(job["inst"]))
            self._draw_instances(job, job["done"], step)
            job["done"] += step
            if job["done"] >= len(job["inst"]):
                self._job = None
                return self._finish(job)
            return self.shadow
        if self.shadow is not None and self._same(key, self._shadow_key):
            return self.shadow
        if self.shadow is None or self.lights_per_frame is None or key[1] != self._shadow_key[1]:
            return self.build(lighting)
        self._start(self._make_job(lighting))
        return self.update(lighting)

    def release(self) -> None:
        for obj in [self._vbo, self._inst, self._fbo_acc, self._fbo_tmp, self._fbo_bl, self._fbo_ba,
                    *self._fbo_ratio, self._acc_l, self._acc_a, self._tmp, self._blur_l, self._blur_a,
                    self._depth, *self._ratio_tex]:
            if obj is not None:
                obj.release()
