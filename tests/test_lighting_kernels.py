"""The compiled median cut gives the reference's boxes, on real HDRIs and a lamp map."""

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
            assert np.array_equal(ref.energy, fast.energy)
        assert len(median_cut_lights(env)) >= 1


def test_compiled_median_cut_on_a_flat_map_splits_evenly():
    env = np.ones((64, 128, 3), np.float32)
    ref, fast = median_cut(env, 4, compiled=False), median_cut(env, 4)
    assert np.array_equal(ref.boxes, fast.boxes) and len(fast.boxes) == 16
    kernels.warm_up()
    assert kernels.median_cut_boxes.signatures
