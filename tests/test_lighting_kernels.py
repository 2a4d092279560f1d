"""The compiled median cut and light merging give the reference's boxes and lights, on real HDRIs
with and without added lamps."""

from __future__ import annotations

import numpy as np

from probelit.core.envmap import read_env, resize_equirect
from probelit.lighting import kernels
from probelit.lighting.lights import median_cut, median_cut_lights


def _maps(shared_data):
    paths = sorted(p for p in (shared_data / "hdri").rglob("*") if p.suffix in (".hdr", ".exr"))[::5][:6]
    return [resize_equirect(read_env(p), 128, 64) for p in paths]


def test_compiled_median_cut_gives_the_reference_boxes(shared_data):
    maps = _maps(shared_data)
    assert maps
    for env in maps:
        for levels in (3, 6):
            ref = median_cut(env, levels, compiled=False)
            fast = median_cut(env, levels)
            assert np.array_equal(ref.boxes, fast.boxes)
            assert np.allclose(ref.energy, fast.energy, rtol=1e-6)  # float32 sums, another order
        assert len(median_cut_lights(env)) >= 1


def test_compiled_median_cut_on_a_flat_map_splits_evenly():
    env = np.ones((64, 128, 3), np.float32)
    ref, fast = median_cut(env, 4, compiled=False), median_cut(env, 4)
    assert np.array_equal(ref.boxes, fast.boxes) and len(fast.boxes) == 16
    kernels.warm_up()
    assert kernels.median_cut_regions.signatures and kernels.kept_light_sums.signatures


def _lamp_maps(shared_data):
    """Real maps with two or three small lamps added a few tens of degrees apart (so seeds are
    joined) and the maps as they are."""
    from probelit.synth import Lamp, add_lamps

    out = []
    for i, env in enumerate(_maps(shared_data)):
        out.append(env)
        unit = lambda v: np.asarray(v, float) / np.linalg.norm(v)  # noqa: E731
        lamps = [Lamp(unit((np.cos(a), np.sin(a), 0.8)), np.array([40.0, 35.0, 30.0]), np.radians(3.0))
                 for a in (0.3 * i, 0.3 * i + 0.35)]
        if i % 2:
            lamps.append(Lamp(unit((-0.5, 0.2, 0.5)), np.array([20.0, 20.0, 25.0]), np.radians(6.0)))
        out.append(add_lamps(env, lamps))
    return out


def test_compiled_light_merging_gives_the_reference_lights(shared_data):
    for env in _lamp_maps(shared_data):
        ref = median_cut_lights(env, compiled=False)
        fast = median_cut_lights(env)
        assert len(ref) == len(fast) >= 1
        for a, b in zip(ref, fast):
            assert np.allclose(a.direction, b.direction, atol=1e-6)
            assert np.allclose(a.color, b.color, rtol=1e-6)
            assert abs(a.extent_rad - b.extent_rad) < 1e-6


def test_fused_median_cut_lights_match_the_kernels_one_by_one(shared_data):
    """The one-kernel path of median_cut_lights (no regions given) against the kernels called one
    by one (the regions given): the same lights to the bit, on 2 x 2 and 4 x 4 coarse cells."""
    from probelit.core.envmap import resize_equirect

    for env in _lamp_maps(shared_data):
        for width in (128, 256):
            m = resize_equirect(env, width, width // 2)
            fused = median_cut_lights(m)
            apart = median_cut_lights(m, regions=median_cut(m))
            assert len(fused) == len(apart) >= 1
            for a, b in zip(fused, apart):
                assert np.array_equal(a.direction, b.direction) and np.array_equal(a.color, b.color)
                assert a.solid_angle == b.solid_angle and a.extent_rad == b.extent_rad


def test_compiled_map_check_agrees_with_the_reference():
    """The one-pass check that a map needs cleaning (NaN, inf, negative) against the reference's
    sum and min, and a map that needs it cleaned the same way either way."""
    from probelit.lighting.estimate import _needs_cleaning, lighting_from_env

    rng = np.random.default_rng(2)
    base = rng.random((32, 64, 3)).astype(np.float32)
    cases = [base, np.zeros_like(base), -np.zeros_like(base)]
    for bad in (np.nan, np.inf, -np.inf, -1e-6):
        m = base.copy()
        m[5, 7, 1] = bad
        cases.append(m)
    for m in cases:
        want = _needs_cleaning(m, compiled=False)
        assert _needs_cleaning(m) == want == (not kernels.finite_nonnegative(m))
    assert [_needs_cleaning(m) for m in cases] == [False] * 3 + [True] * 4
    dirty = cases[3].copy()
    dirty[1, 2] = -5.0
    L = lighting_from_env(dirty)
    clean = np.maximum(np.nan_to_num(dirty, nan=0.0, posinf=0.0, neginf=0.0), 0.0)
    assert np.array_equal(L.sh, lighting_from_env(clean).sh) and np.array_equal(L.env.equirect, clean)


def test_half_size_check_and_resize_equal_cv2_and_the_check():
    """The one-pass half-size area resize and map check against cv2.resize (INTER_AREA) and
    finite_nonnegative, on a map with a lamp, and with NaN, inf and negative values."""
    import cv2

    rng = np.random.default_rng(3)
    base = (rng.random((64, 128, 3)) ** 6 * 300.0).astype(np.float32)
    base[10:13, 40:44] = 5e4
    cases = [base, -np.zeros_like(base)]
    for bad in (np.nan, np.inf, -1e-6):
        m = base.copy()
        m[33, 71, 2] = bad
        cases.append(m)
    for m in cases:
        small, ok = kernels.half_area_checked(m)
        assert np.array_equal(small, cv2.resize(m, (64, 32), interpolation=cv2.INTER_AREA), equal_nan=True)
        assert ok == kernels.finite_nonnegative(m)
