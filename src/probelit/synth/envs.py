"""Environment maps made here, lamps added with exact energy, and exposure that fits them.

All maps are CONVENTIONS equirectangular RGB float32 (H, W, 3) in M, linear camera units
(radiance; 1.0 is the sensor's clip level at exposure 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from probelit.core.color import srgb_to_linear
from probelit.core.envmap import direction_to_equirect_px, equirect_directions, equirect_solid_angles
from probelit.core.errors import ProbelitError

_LUMA = np.array([0.2126, 0.7152, 0.0722])


@lru_cache(maxsize=8)
def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Cached (directions (H, W, 3), solid angles (H, W)) of a W x H map, float64."""
    d = equirect_directions(width, height).astype(np.float64)
    w = equirect_solid_angles(width, height).astype(np.float64)
    d.setflags(write=False)
    w.setflags(write=False)
    return d, w


def _check_env(env: np.ndarray, what: str = "env") -> np.ndarray:
    env = np.asarray(env)
    if env.ndim != 3 or env.shape[2] != 3 or env.shape[1] != 2 * env.shape[0]:
        raise ProbelitError(f"{what}: an equirectangular RGB map (H, 2H, 3) is needed, not shape {env.shape}")
    return env


def irradiance(env: np.ndarray, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(3,) float64 irradiance E = sum over the map of L(d) max(d . n, 0) dOmega, for a surface
    with unit normal ``normal`` in M, summed exactly over the map's pixels and solid angles."""
    env = _check_env(env)
    h, w = env.shape[:2]
    d, omega = _grid(w, h)
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    weight = np.maximum(d @ n, 0.0) * omega
    return np.einsum("hw,hwc->c", weight, env.astype(np.float64))


def floor_irradiance(env: np.ndarray) -> np.ndarray:
    """(3,) irradiance on the floor's +Z normal (the E of every Lambertian surface in synth)."""
    return irradiance(env, (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class Lamp:
    """A small bright disc in the environment.

    direction: (3,) unit vector in M from the probe towards the lamp.
    irradiance: (3,) RGB radiance integrated over the disc's solid angle, i.e. the irradiance it
        gives a surface facing it (CONVENTIONS ``color``), linear camera units.
    angular_radius_rad: the disc's angular radius.
    """

    direction: np.ndarray
    irradiance: np.ndarray
    angular_radius_rad: float = 0.03

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, np.float64).reshape(3)
        n = np.linalg.norm(d)
        if not n > 0:
            raise ProbelitError("Lamp: direction must be a non-zero vector")
        object.__setattr__(self, "direction", d / n)
        irr = np.broadcast_to(np.asarray(self.irradiance, np.float64), (3,)).copy()
        object.__setattr__(self, "irradiance", irr)
        if not self.angular_radius_rad > 0:
            raise ProbelitError(f"Lamp: angular_radius_rad must be positive, not {self.angular_radius_rad}")


def lamp_weights(lamp: Lamp, width: int, height: int) -> np.ndarray:
    """(H, W) float64 coverage in [0, 1] of the lamp's disc over the map's pixels.

    The disc's edge is ramped over one pixel row (pi / H) so that it is anti-aliased; a disc
    smaller than a pixel falls on its nearest pixel.
    """
    d, _ = _grid(width, height)
    ang = np.arccos(np.clip(d @ lamp.direction, -1.0, 1.0))
    w = np.clip((lamp.angular_radius_rad - ang) / (np.pi / height) + 0.5, 0.0, 1.0)
    if not np.any(w > 0):
        col, row = direction_to_equirect_px(lamp.direction, width, height)
        w[int(np.clip(np.rint(row), 0, height - 1)), int(np.rint(col)) % width] = 1.0
    return w


def add_lamps(env: np.ndarray, lamps: list[Lamp]) -> np.ndarray:
    """A copy of ``env`` with each lamp's disc added.

    Each disc has constant radiance, set so that the sum over the map of added radiance times
    pixel solid angle equals ``lamp.irradiance`` exactly (to float32 rounding).
    """
    env = _check_env(env)
    out = np.array(env, np.float64)
    h, w = env.shape[:2]
    _, omega = _grid(w, h)
    for lamp in lamps:
        wgt = lamp_weights(lamp, w, h)
        radiance = lamp.irradiance / float(np.sum(wgt * omega))
        out += wgt[..., None] * radiance
    return out.astype(np.float32)


def auto_exposure(env: np.ndarray, paper_albedo: float = 0.85, target_code: float = 215.0) -> float:
    """Exposure at which white paper on the floor reads ``target_code`` (of 255, sRGB) in its
    brightest channel, as a camera's auto-exposure would meter it; lamps then clip."""
    if not 0 < target_code <= 255:
        raise ProbelitError(f"auto_exposure: target_code must be in (0, 255], not {target_code}")
    paper = paper_albedo * floor_irradiance(env) / np.pi
    level = float(np.max(paper))
    if not level > 0:
        raise ProbelitError("auto_exposure: the environment gives the floor no light")
    return float(srgb_to_linear(np.float32(target_code / 255.0))) / level


# ----------------------------------------------------------------------------------------------
# A procedural room


def _box_hit(p0: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Exit point (..., 3) of rays from ``p0`` inside the box [lo, hi] and the face normal
    (..., 3) pointing into the room there."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_axes = np.where(d > 0, (hi - p0) / d, np.where(d < 0, (lo - p0) / d, np.inf))
    axis = np.argmin(t_axes, axis=-1)
    t = np.take_along_axis(t_axes, axis[..., None], -1)
    x = p0 + t * d
    normal = np.zeros_like(d)
    sign = -np.sign(np.take_along_axis(d, axis[..., None], -1))[..., 0]
    np.put_along_axis(normal, axis[..., None], sign[..., None], -1)
    return x, normal, axis


def _lamp_intensity(lamp_pos: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pendant lamp with a shade, intensity 1 straight down: (intensity towards x (...,),
    unit direction lamp -> x (..., 3), distance (...,))."""
    v = x - lamp_pos
    dist = np.linalg.norm(v, axis=-1)
    u = v / np.maximum(dist, 1e-9)[..., None]
    return 0.12 + 0.88 * np.maximum(-u[..., 2], 0.0) ** 1.5, u, dist


def procedural_room_env(width: int = 512, height: int = 256, seed: int = 0) -> np.ndarray:
    """(H, W, 3) float32 radiance of a plausible indoor room seen from the rig on the floor.

    A box room (a few metres, the probe near the floor) with warm white walls, a white ceiling,
    a wooden floor, a window with a bright bluish sky and mullions, and one or two ceiling lamps
    that light the walls (inverse square, shaded downwards) and appear as small discs of
    radiance far above 1.0. The lamps' discs give a seeded 65-80 % of the floor's irradiance;
    the whole map is scaled so that ``auto_exposure`` is about 1.
    """
    if width != 2 * height or height < 8:
        raise ProbelitError(f"procedural_room_env: size must be 2:1 and at least 16x8, not {width}x{height}")
    rng = np.random.default_rng(seed)
    d, omega = _grid(width, height)
    # Room box around the probe (which sits 3.5 cm above the floor at the origin).
    lo = np.array([-rng.uniform(1.5, 3.0), -rng.uniform(1.5, 3.0), -0.035])
    hi = np.array([rng.uniform(1.5, 3.0), rng.uniform(1.5, 3.0), rng.uniform(2.4, 2.9) - 0.035])
    p0 = np.zeros(3)
    x, n, axis = _box_hit(p0, d, lo, hi)
    is_floor = (axis == 2) & (d[..., 2] < 0)
    is_ceiling = (axis == 2) & (d[..., 2] > 0)
    wall_albedo = np.array([0.78, 0.74, 0.66]) * rng.uniform(0.85, 1.05)
    albedo = np.where(is_floor[..., None], [0.36, 0.24, 0.15],
                      np.where(is_ceiling[..., None], [0.80, 0.80, 0.78], wall_albedo))
    # Skirting board: a darker band at the bottom of the walls.
    skirting = (~is_floor) & (~is_ceiling) & (x[..., 2] - lo[2] < 0.09)
    albedo = np.where(skirting[..., None], [0.55, 0.52, 0.48], albedo)

    # Lamps on or just below the ceiling, not straight overhead.
    n_lamps = int(rng.integers(1, 3))
    lamp_pos, lamps_unit = [], []
    for _ in range(n_lamps):
        r = rng.uniform(0.6, 1.4)
        a = rng.uniform(0, 2 * np.pi)
        pos = np.array([np.clip(r * np.cos(a), lo[0] + 0.4, hi[0] - 0.4),
                        np.clip(r * np.sin(a), lo[1] + 0.4, hi[1] - 0.4),
                        hi[2] - rng.uniform(0.0, 0.5)])
        color = np.array([1.0, 0.93, 0.80]) * rng.uniform(0.7, 1.3)  # warm bulbs
        lamp_pos.append((pos, color))
        inten_probe, _, dist = _lamp_intensity(pos, p0)
        lamps_unit.append(Lamp(direction=pos - p0, irradiance=color * inten_probe / dist**2,
                               angular_radius_rad=float(np.arctan(rng.uniform(0.08, 0.14) / dist))))

    # Surfaces lit by the lamps (intensity scale 1) and by a soft ambient (bounce + daylight).
    lamp_lit = np.zeros_like(d)
    for pos, color in lamp_pos:
        inten, u, dist = _lamp_intensity(pos, x)
        cos_in = np.maximum(np.sum(-u * n, axis=-1), 0.0)
        lamp_lit += (inten * cos_in / np.maximum(dist, 0.05) ** 2)[..., None] * color
    lamp_lit *= albedo / np.pi
    height_frac = np.clip((x[..., 2] - lo[2]) / (hi[2] - lo[2]), 0, 1)
    ambient = albedo / np.pi * (0.8 + 0.4 * height_frac[..., None]) * np.array([0.95, 0.98, 1.0])

    # A window on one wall: sky radiance brighter towards its top, with mullions.
    wall_axis = int(rng.integers(0, 2))
    wall_side = hi if rng.random() < 0.5 else lo
    on_wall = (axis == wall_axis) & (np.sign(d[..., wall_axis]) == np.sign(wall_side[wall_axis]))
    other = 1 - wall_axis
    centre = rng.uniform(lo[other] + 0.9, hi[other] - 0.9)
    half_w = rng.uniform(0.45, 0.8)
    z0, z1 = 0.85, min(hi[2] - 0.25, 2.2)
    in_window = on_wall & (np.abs(x[..., other] - centre) < half_w) & (x[..., 2] > z0) & (x[..., 2] < z1)
    mullion = (np.abs(x[..., other] - centre) < 0.025) | (np.abs(x[..., 2] - (z0 + z1) / 2) < 0.025)
    frame = in_window & ((np.abs(x[..., other] - centre) > half_w - 0.04) | (x[..., 2] < z0 + 0.04)
                         | (x[..., 2] > z1 - 0.04) | mullion)
    sky = np.array([0.75, 0.88, 1.1]) * (6.0 + 4.0 * ((x[..., 2] - z0) / (z1 - z0)))[..., None] * 0.25
    window = np.where((in_window & ~frame)[..., None], sky, 0.0)
    ambient = np.where((in_window & ~frame)[..., None], 0.0, ambient)
    lamp_lit = np.where((in_window & ~frame)[..., None], 0.0, lamp_lit)

    discs = add_lamps(np.zeros((height, width, 3), np.float32), lamps_unit).astype(np.float64)
    part_a = lamp_lit + discs  # scales with the lamps
    part_b = ambient + window  # does not

    def lum_e(m):
        return float(floor_irradiance(m) @ _LUMA)

    e_disc, e_a, e_b = lum_e(discs), lum_e(part_a), lum_e(part_b)
    f = float(rng.uniform(0.65, 0.80))
    # lamp share f = s e_disc / (s e_a + e_b)  =>  s = f e_b / (e_disc - f e_a)
    f = min(f, 0.95 * e_disc / e_a)
    s = f * e_b / (e_disc - f * e_a)
    env = s * part_a + part_b
    env *= auto_exposure(env)  # exposure 1.0 meters the paper as auto_exposure does
    return env.astype(np.float32)


def lamp_share(env: np.ndarray, threshold: float = 1.0, exposure: float = 1.0) -> float:
    """Fraction of the floor's (luminance) irradiance that comes from pixels that clip, i.e.
    whose radiance times ``exposure`` exceeds ``threshold`` in any channel."""
    env = _check_env(env)
    clipped = np.max(env, axis=-1) * exposure > threshold
    total = float(floor_irradiance(env) @ _LUMA)
    return float(floor_irradiance(np.where(clipped[..., None], env, 0.0)) @ _LUMA) / total
