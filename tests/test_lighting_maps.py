"""Lighting from equirect maps: SH9, irradiance references, lights, ambient split.

Ground truth: analytic maps (exact SH and irradiance known in closed form), lamps added with
exact energy (synth.add_lamps), and the real HDRIs of ../shared/data/hdri against the brute-force
cosine convolution.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from probelit.core.color import luminance
from probelit.core.envmap import equirect_directions, equirect_solid_angles, read_env, resize_equirect
from probelit.core.sh import sh_basis, sh_irradiance
from probelit.lighting.estimate import lighting_from_env
from probelit.lighting.irradiance import (
    exact_irradiance,
    irradiance_relative_error,
    irradiance_rms_error,
    seed_diffuse_irradiance,
)
from probelit.lighting.lights import median_cut, median_cut_lights, seed_brightest_light
from probelit.lighting.sh import irradiance_sh, light_sh, sh_ambient_from_lights
from probelit.synth import Lamp, add_lamps

W, H = 256, 128
N64 = equirect_directions(64, 32)
W64 = equirect_solid_angles(64, 32)


def _dir(el_deg: float, az_deg: float) -> np.ndarray:
    el, az = np.radians(el_deg), np.radians(az_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def _sky(a=0.3, b=0.2) -> np.ndarray:
    """Radiance a + b z (grey): SH (0,0) = a sqrt(4 pi), (1,0) = b sqrt(4 pi / 3); E = pi a + 2 pi / 3 b n_z."""
    z = equirect_directions(W, H)[..., 2:3]
    return np.repeat(a + b * z, 3, axis=2).astype(np.float32)


def _direct_plus_ambient(lighting, n):
    E = sh_irradiance(lighting.sh_ambient, n)
    for L in lighting.lights:
        E = E + np.maximum(n @ L.direction.astype(np.float32), 0)[..., None] * L.color.astype(np.float32)
    return E


def test_irradiance_sh_of_linear_sky_is_exact():
    sh = irradiance_sh(_sky())
    expect = np.zeros((9, 3))
    expect[0] = 0.3 * np.sqrt(4 * np.pi)
    expect[2] = 0.2 * np.sqrt(4 * np.pi / 3)
    np.testing.assert_allclose(sh, expect, atol=2e-4)
    n = equirect_directions(16, 8)
    E_true = np.pi * 0.3 + 2 * np.pi / 3 * 0.2 * n[..., 2:3]
    np.testing.assert_allclose(sh_irradiance(sh, n), np.broadcast_to(E_true, n.shape), rtol=1e-3)
    np.testing.assert_allclose(exact_irradiance(_sky(), n), np.broadcast_to(E_true, n.shape), rtol=5e-3)


def test_seed_blur_is_exact_for_constant_map():
    env = np.full((H, W, 3), 0.7, np.float32)
    E = seed_diffuse_irradiance(env, N64)
    np.testing.assert_allclose(E, np.pi * 0.7, rtol=1e-4)


def test_sh9_and_seed_irradiance_error_on_real_hdris():
    """Mean relative irradiance error over normals (64 x 32 grid, solid-angle weighted) of SH9,
    the seed's blurred cube map, and ambient SH + median-cut lights, each against the brute-force
    cosine convolution of the same map (128 x 64 directions)."""
    folder = shared_path("hdri")
    paths = sorted(p for p in folder.rglob("*") if p.suffix in (".hdr", ".exr"))
    assert paths
    rows = []
    for p in paths:
        env = read_env(p)
        E = exact_irradiance(env, N64)
        sh = irradiance_sh(env)
        e_sh = irradiance_relative_error(sh_irradiance(sh, N64), E, W64)[0]
        e_seed = irradiance_relative_error(seed_diffuse_irradiance(env, N64), E, W64)[0]
        lighting = lighting_from_env(resize_equirect(env, W, H))
        e_al = irradiance_relative_error(_direct_plus_ambient(lighting, N64), E, W64)[0]
        rms_sh = irradiance_rms_error(sh_irradiance(sh, N64), E, W64)
        rows.append((p.name, e_sh, e_seed, e_al, rms_sh))
    print("\nmean relative irradiance error over normals (per map): SH9, seed blur, ambient SH + lights")
    for name, a, b, c, r in rows:
        print(f"  {name:32s} SH9 {100 * a:5.1f} %   seed {100 * b:6.1f} %   SH+lights {100 * c:5.1f} %"
              f"   (SH9 RMS error / RMS irradiance {100 * r:4.1f} %)")
    sh_err = np.array([r[1] for r in rows])
    seed_err = np.array([r[2] for r in rows])
    al_err = np.array([r[3] for r in rows])
    rms = np.array([r[4] for r in rows])
    print(f"  median: SH9 {100 * np.median(sh_err):.1f} %, seed {100 * np.median(seed_err):.1f} %, "
          f"SH+lights {100 * np.median(al_err):.1f} %; SH9 RMS / RMS {100 * np.median(rms):.1f} %")
    # Measured: SH9 1.7..27 % (median 5.1 %; sun-dominated maps worst), seed 17..100 % (median
    # 26 %), ambient SH + lights 0.9..4.2 % (median 1.6 %).
    assert np.median(sh_err) < 0.07
    assert np.median(rms) < 0.04
    assert np.all(sh_err < 0.35)
    assert np.all(seed_err > sh_err)  # the seed's blur is the worse representation on every map
    assert np.all(al_err < 0.06)
    assert np.median(al_err) < 0.025


def test_median_cut_regions_have_equal_energy_and_tile_the_hemisphere():
    env = add_lamps(_sky(), [Lamp(_dir(40, 30), [5.0, 5.0, 5.0], 0.05)])
    reg = median_cut(env, levels=6)
    # 2^6 boxes, less the single cells on the lamp that cannot be split further.
    assert 48 <= len(reg.boxes) <= 64
    assert len(median_cut(_sky(), levels=6).boxes) == 64
    assert reg.solid_angle.sum() == pytest.approx(2 * np.pi, rel=1e-4)
    area = ((reg.boxes[:, 1] - reg.boxes[:, 0]) * (reg.boxes[:, 3] - reg.boxes[:, 2])).sum()
    assert area == 64 * 16  # the boxes cover the 64 x 16 upper-hemisphere cells once each
    total = luminance(np.asarray(env, np.float32)[: H // 2] * equirect_solid_angles(W, H)[: H // 2, :, None]).sum()
    assert reg.energy.sum() == pytest.approx(total, rel=1e-4)
    # On a smooth map the boxes hold equal energy up to the coarse grid's granularity.
    smooth = median_cut(_sky(), levels=6)
    ratio = smooth.energy / smooth.energy.mean()
    print(f"\nmedian cut of a smooth sky: box energy / mean in [{ratio.min():.2f}, {ratio.max():.2f}]")
    assert np.all((ratio > 0.6) & (ratio < 1.6))


@pytest.mark.parametrize("el,az", [(55.0, 20.0), (25.0, -130.0), (75.0, 170.0), (30.0, 179.5), (86.0, 40.0)])
def test_median_cut_finds_a_lamp(el, az):
    truth = _dir(el, az)
    env = add_lamps(_sky(), [Lamp(truth, [6.0, 5.0, 4.0], 0.04)])
    lights = median_cut_lights(env)
    assert lights
    L = lights[0]
    assert _angle_deg(L.direction, truth) < 1.0
    assert np.linalg.norm(L.direction) == pytest.approx(1.0)
    # Its colour is the lamp's integrated radiance plus the sky inside its region (a few %).
    np.testing.assert_allclose(L.color, [6.0, 5.0, 4.0], rtol=0.12)
    assert abs(np.degrees(L.extent_rad) - np.degrees(0.04)) < 2.0
    assert L.solid_angle == pytest.approx(2 * np.pi * (1 - np.cos(L.extent_rad)))


def test_median_cut_two_lamps_sorted_strongest_first_upper_only():
    a, b, below = _dir(60, 0), _dir(30, 120), _dir(-40, -60)
    env = add_lamps(_sky(), [Lamp(a, 3.0, 0.03), Lamp(b, 8.0, 0.03), Lamp(below, 20.0, 0.03)])
    lights = median_cut_lights(env)
    assert len(lights) >= 2
    assert _angle_deg(lights[0].direction, b) < 1.0
    assert _angle_deg(lights[1].direction, a) < 1.0
    assert all(L.direction[2] > 0 for L in lights)
    lum = [float(luminance(L.color.astype(np.float32))) for L in lights]
    assert lum == sorted(lum, reverse=True)


def test_seed_finds_the_brightest_region():
    truth = _dir(50, 60)
    env = add_lamps(_sky(), [Lamp(truth, 4.0, 0.05)])
    (L,) = seed_brightest_light(env)
    assert _angle_deg(L.direction, truth) < 1.5
    assert 0.5 * 4.0 < luminance(L.color.astype(np.float32)) <= 4.0 * 1.05


def test_sh_ambient_plus_lights_reproduce_the_full_lighting():
    lamp = _dir(45, -30)
    env = add_lamps(_sky(0.2, 0.1), [Lamp(lamp, [8.0, 7.0, 6.0], 0.03)])
    lighting = lighting_from_env(env)
    # The SH identity: ambient + each light's SH = SH of the whole map.
    back = lighting.sh_ambient + sum(light_sh(L.direction, L.color) for L in lighting.lights)
    np.testing.assert_allclose(back, lighting.sh, atol=1e-4)
    np.testing.assert_allclose(sh_ambient_from_lights(lighting.sh, []), lighting.sh)
    # As a renderer uses it: ambient SH irradiance + direct light, against the exact irradiance.
    E = exact_irradiance(env, N64)
    e_split = irradiance_relative_error(_direct_plus_ambient(lighting, N64), E, W64)[0]
    e_sh = irradiance_relative_error(sh_irradiance(lighting.sh, N64), E, W64)[0]
    print(f"\nlamp on a sky: SH9 {100 * e_sh:.1f} %, ambient SH + lights {100 * e_split:.1f} %")
    assert e_split < 0.02
    assert e_split < 0.5 * e_sh
    # A small light's SH is colour x Y(direction).
    np.testing.assert_allclose(light_sh(lamp, [1, 2, 3]), sh_basis(lamp.astype(np.float32))[:, None]
                               * np.array([1, 2, 3]), rtol=1e-5)


def test_lighting_from_env_rejects_bad_maps():
    from probelit.core.errors import ProbelitError

    with pytest.raises(ProbelitError):
        lighting_from_env(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(ProbelitError):
        lighting_from_env(_sky(), method="brightest")
    L = lighting_from_env(_sky(), method="seed")
    assert len(L.lights) == 1 and L.lights[0].direction[2] > 0


@pytest.mark.parametrize("size", [(1024, 512), (200, 100), (128, 64)])
def test_lights_on_maps_of_other_sizes(size):
    w, h = size
    z = equirect_directions(w, h)[..., 2:3]
    truth = _dir(50, -70)
    env = add_lamps(np.repeat(0.3 + 0.2 * z, 3, axis=2).astype(np.float32), [Lamp(truth, 5.0, 0.05)])
    lighting = lighting_from_env(env)
    assert _angle_deg(lighting.lights[0].direction, truth) < 1.0
    np.testing.assert_allclose(lighting.lights[0].color, 5.0, rtol=0.12)
