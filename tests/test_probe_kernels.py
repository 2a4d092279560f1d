"""Compiled probe kernels against their NumPy/OpenCV references, on synthetic frames of a room
with a clipped lamp (the per-frame update) and on a mirror-ball photo (the offline unwrap)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probelit.core.color import decode_8bit
from probelit.core.envmap import equirect_directions
from probelit.probe import kernels, recovery_kernels
from probelit.probe.capture import BallSampler, _taps_of_fraction_index, blind_spot_deg, capture_environment
from probelit.probe.extract import locate_probe
from probelit.probe.formats import convert, format_directions
from probelit.probe.unwrap import BallView, equirect_maps
from probelit.synth import clipped_lamp_views, default_camera, default_rig


@pytest.fixture(scope="module")
def frames():
    """Three 640 x 480 8-bit frames (linear RGB, pose) of a room with a lamp that clips."""
    cam, rig = default_camera(), default_rig()
    return cam, rig, [(decode_8bit(fr.image_bgr), fr.truth.pose) for fr in clipped_lamp_views(3, camera=cam, rig=rig)]


def _maps_pair(cam, rig, lin, pose):
    obs = locate_probe(lin, cam, rig, pose)
    view = BallView.from_pose(cam, rig, pose, center_c=obs.center_c)
    blind = blind_spot_deg(view, obs.radius_px)
    kw = dict(max_gamma_deg=180.0 - blind, min_gamma_deg=8.0)
    return equirect_maps(view, 256, 128, 4, compiled=False, **kw), equirect_maps(view, 256, 128, 4, **kw)


def test_compiled_maps_match_the_reference(frames):
    cam, rig, fr = frames
    for lin, pose in fr:
        ref, fast = _maps_pair(cam, rig, lin, pose)
        assert np.array_equal(ref.valid, fast.valid)
        v = ref.valid
        # float64 solve in the kernel vs float32 in the reference: far below a pixel
        assert np.abs(ref.map_xy - fast.map_xy)[v].max() < 1e-3
        assert np.abs(ref.confidence - fast.confidence).max() < 2e-3
        assert np.array_equal(ref.cos_gamma, fast.cos_gamma)
        assert abs(ref.density_ref / fast.density_ref - 1.0) < 1e-3
        assert ref.box_px == fast.box_px
        assert np.all(fast.map_xy[~v] == -1.0) and np.all(fast.confidence[~v] == 0)


def test_compiled_maps_carry_cv2_fixed_point_form(frames):
    cam, rig, fr = frames
    _, fast = _maps_pair(cam, rig, *fr[0])
    m1, m2 = cv2.convertMaps(fast.map_xy, None, cv2.CV_16SC2)
    f1, f2 = fast.fixed_point
    assert np.array_equal(m1, f1) and np.array_equal(m2, f2)
    s = BallSampler.from_maps(fast)
    assert s.map1 is f1 and s.map2 is f2
    assert np.array_equal(np.repeat(_taps_of_fraction_index().take(m2)[..., None], 3, axis=2), s.taps)
    assert s.taps[~fast.valid].max() == 1  # invalid: fraction 0, the top-left pixel only
    # without the float map: the same fixed-point maps, and the float map rebuilt from them
    lin, pose = fr[0]
    obs = locate_probe(lin, cam, rig, pose)
    view = BallView.from_pose(cam, rig, pose, center_c=obs.center_c)
    kw = dict(max_gamma_deg=180.0 - blind_spot_deg(view, obs.radius_px), min_gamma_deg=8.0)
    lean = equirect_maps(view, 256, 128, 4, float_map=False, **kw)
    assert lean.map_xy is None
    assert all(np.array_equal(a, b) for a, b in zip(lean.fixed_point, fast.fixed_point))
    v = fast.valid
    assert np.abs(lean.float_map - fast.map_xy)[v].max() <= 1 / 64 + 1e-6
    assert np.all(lean.float_map[~v] == -1.0)


def test_compiled_capture_matches_the_reference(frames):
    """Same ball observation: the observed texels agree to the maps' rounding (a 1/32 px step
    of the fixed-point maps on a lamp's edge moves a texel by a few per cent), the clipped
    energy to 1 %; the holes are filled by two different push-pull pyramids (2 x 2 box and
    bilinear in the kernel, Gaussian in OpenCV's), which agree to a few per cent."""
    cam, rig, fr = frames
    for lin, pose in fr:
        obs = locate_probe(lin, cam, rig, pose, compiled=False)
        ref = capture_environment(lin, cam, rig, pose, compiled=False, reuse_maps=False, observation=obs)
        fast = capture_environment(lin, cam, rig, pose, reuse_maps=False, observation=obs)
        assert np.array_equal(ref.clipped, fast.clipped)
        scale = float(np.median(ref.equirect))
        err = np.abs(ref.equirect - fast.equirect)
        seen = (ref.confidence > 0) & ~ref.clipped
        assert err[seen].mean() < 1e-3 * scale
        assert np.percentile(err[seen], 99) < 2e-2 * scale
        assert np.allclose(ref.meta["energy_scale"], fast.meta["energy_scale"], rtol=1e-2)
        lamp = ref.clipped
        assert np.median(err[lamp] / ref.equirect[lamp]) < 2e-3
        holes = ref.confidence <= 0
        assert err[holes].mean() < 0.1 * scale
        assert np.abs(ref.confidence - fast.confidence).max() < 2e-3


def test_compiled_ball_location_matches_the_reference(frames):
    """The edge search and sharpness on float bilinear samples (kernel) against cv2.remap's
    1/32-pixel ones: the same offset to 0.02 px, the same sharpness to 0.03."""
    cam, rig, fr = frames
    for lin, pose in fr:
        ref = locate_probe(lin, cam, rig, pose, compiled=False)
        fast = locate_probe(lin, cam, rig, pose)
        assert np.abs(ref.offset_px - fast.offset_px).max() < 0.02
        assert abs(ref.sharpness - fast.sharpness) < 0.03
        assert np.abs(ref.center_px - fast.center_px).max() < 0.02
        # blurred: both see it
        blurred = cv2.GaussianBlur(lin, (0, 0), 3.0)
        a = locate_probe(blurred, cam, rig, pose, check_sharpness=False, compiled=False).sharpness
        b = locate_probe(blurred, cam, rig, pose, check_sharpness=False).sharpness
        assert b < 0.6 * fast.sharpness and abs(a - b) < 0.03


def test_compiled_ball_samples_equal_cv2_remap_to_the_bit(frames):
    """The fused sampling kernel against cv2.remap of the frame (then scaled) and the reference
    path's clipped flags: the same samples to the bit, the same flags; also on footprints that
    cross the frame's edge or lie outside it (cv2's BORDER_CONSTANT taps)."""
    from probelit.probe.capture import sample_ball
    from probelit.probe.kernels import remap_weights

    cam, rig, fr = frames
    scale = np.array([1.25, 1.1, 1.4])
    for lin, pose in fr:
        _, fast = _maps_pair(cam, rig, lin, pose)
        s = BallSampler.from_maps(fast)
        rad, crgb, cany = sample_ball(lin, s, scale, 0.999)
        ref = cv2.remap(lin, s.map1, s.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        ref[fast.valid] *= scale.astype(np.float32)
        assert np.array_equal(rad, ref)
        _, crgb_ref, cany_ref = sample_ball(lin, s, scale, 0.999, compiled=False)
        assert np.array_equal(crgb, crgb_ref) and np.array_equal(cany, cany_ref) and cany.any()
    # random footprints over a small frame, edges and outside included
    rng = np.random.default_rng(3)
    frame = rng.random((20, 30, 3)).astype(np.float32)
    frame[5:8, 10:14] = 1.0  # clipped
    h, w = 40, 50
    m1 = np.stack([rng.integers(-3, 33, (h, w)), rng.integers(-3, 23, (h, w))], -1).astype(np.int16)
    m2 = rng.integers(0, 1024, (h, w)).astype(np.uint16)
    m2[::3] &= 31 << 5  # x fraction 0
    m2[::4] &= 31  # y fraction 0
    box = np.array([0, 0, 30, 20], np.int64)
    rad, crgb, cany = kernels.sample_and_clip_flags(frame, box, m1, m2, remap_weights(), 0.999, scale)
    ref = cv2.remap(frame, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    inside = (m1[..., 0] >= 0) & (m1[..., 1] >= 0)
    ref[inside] *= scale.astype(np.float32)
    assert np.array_equal(rad, ref) and (~inside).any()
    # the flags: the clipped channels of the footprint's pixels with non-zero weight (footprints
    # in the box, as the maps' are; -1: invalid)
    m1 = np.where(m1 > 0, np.minimum(m1, np.array([29, 19], np.int16)), np.int16(-1))
    rad, crgb, cany = kernels.sample_and_clip_flags(frame, box, m1, m2, remap_weights(), 0.999, scale)
    inside = (m1[..., 0] >= 0) & (m1[..., 1] >= 0)
    fx, fy = (m2 & 31) > 0, (m2 >> 5) > 0
    pad = np.zeros((24, 34, 3), bool)
    pad[:20, :30] = frame >= np.float32(0.999)
    x, y = np.clip(m1[..., 0], 0, None), np.clip(m1[..., 1], 0, None)
    want = pad[y, x] | (pad[y, x + 1] & fx[..., None]) | (pad[y + 1, x] & fy[..., None]) \
        | (pad[y + 1, x + 1] & (fx & fy)[..., None])
    want &= inside[..., None]
    assert np.array_equal(crgb, want) and np.array_equal(cany, want.any(-1)) and cany.any()


def test_edge_score_grid_samples_each_shifted_point_as_sample_clamped():
    """The edge search's scores, with each shifted point's taps worked out once per axis, are
    the per-point normalised means of :func:`_sample_clamped`'s samples, cell by cell (points
    off the image included; x and y shifts apart)."""
    from numba import njit

    sample = kernels._sample_clamped

    @njit
    def per_cell(gx, gy, outline, normals, offs_x, offs_y):  # one cell at a time, one sample at a time
        mx, my, n = offs_x.shape[0], offs_y.shape[0], outline.shape[0]
        s = np.zeros((mx, my, n))
        for ix in range(mx):
            for iy in range(my):
                for i in range(n):
                    x, y = outline[i, 0] + offs_x[ix], outline[i, 1] + offs_y[iy]
                    s[ix, iy, i] = abs(sample(gx, x, y) * normals[i, 0] + sample(gy, x, y) * normals[i, 1])
        return s

    rng = np.random.default_rng(5)
    for n in (12, 64):
        gx, gy = rng.normal(size=(2, 30, 40)).astype(np.float32)
        outline = np.stack([rng.uniform(-2, 42, n), rng.uniform(-2, 32, n)], 1)
        normals = rng.normal(size=(n, 2))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        offs_x, offs_y = np.arange(-4, 5) * 0.5, np.arange(-2, 3) * 0.5 + 0.3
        s = per_cell(gx, gy, outline, normals, offs_x, offs_y)
        peak = s.max(axis=(0, 1))
        want = (s / (peak + 0.1 * np.median(peak) + 1e-12)).mean(-1)
        assert np.allclose(kernels.edge_score_grid(gx, gy, outline, normals, offs_x, offs_y, 0.1), want,
                           rtol=1e-12, atol=0)


def test_edge_search_is_not_pulled_by_a_bright_reflection_at_the_rim():
    """A lamp reflected just inside the ball's rim makes an edge far stronger than the ball's
    own (here 30 x its contrast, over a sixth of the outline, 1.5 px inside): with every
    outline point voting alike the outline stays within 0.4 px of the ball's edge (summed
    edge strength, the old search, moves it 1.4 px onto the reflection), compiled and NumPy
    alike, and a shifted outline still comes back."""
    from probelit.probe.extract import _outline_normals, refine_offset

    h, w, R, c = 120, 120, 30.0, np.array([60.0, 60.0])
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    rr = np.hypot(xx - c[0], yy - c[1])
    ang = np.arctan2(yy - c[1], xx - c[0])
    img = np.where(rr < R, 0.3, 0.5)  # the ball against the paper
    streak = (rr < R - 1.5) & (rr > R - 4.5) & (np.abs(ang) < np.pi / 6)
    img = np.where(streak, 6.0, img)  # the lamp's reflection (clipped edges are not used: linear here)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.7)
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    outline = np.stack([c[0] + R * np.cos(t), c[1] + R * np.sin(t)], 1)
    normals = _outline_normals(outline)
    for compiled in (True, False):
        off = refine_offset(img, outline, normals, search_px=4.0, compiled=compiled)
        assert np.linalg.norm(off) < 0.4, (compiled, off)
        summed = refine_offset(img, outline, normals, search_px=4.0, compiled=compiled, floor_frac=1e9)
        assert np.linalg.norm(summed) > 1.0  # (a floor that large: every point counts by its edge strength)
        assert np.linalg.norm(refine_offset(img, outline + (2.6, -1.7), normals, search_px=4.0, compiled=compiled)
                              - (-2.6, 1.7)) < 0.4


def test_compiled_fill_matches_the_reference_pyramid():
    """Kernel fill (box pyramid) against OpenCV's Gaussian pyramid on a smooth field with a
    blind cone and a hole across the seam: both close to the field, and to each other."""
    from probelit.probe.fill import fill_holes

    h, w = 128, 256
    d = equirect_directions(w, h)
    img = np.stack([0.5 + 0.3 * d[..., 2], 0.4 + 0.2 * d[..., 0], 0.3 + 0.1 * d[..., 1]], -1).astype(np.float32)
    axis = np.array([0.3, -0.9, 0.3]) / np.linalg.norm([0.3, -0.9, 0.3])
    valid = d @ axis < np.cos(np.radians(25))
    valid[:, :6] = valid[:, -6:] = False
    fast, ref = fill_holes(img, valid), fill_holes(img, valid, compiled=False)
    assert np.array_equal(fast[valid], img[valid])
    hole = ~valid
    assert np.abs(fast - img)[hole].max() < 0.06 and np.abs(ref - img)[hole].max() < 0.06
    assert np.abs(fast - ref)[hole].mean() < 0.01


def test_compiled_unwrap_matches_cv2_remap():
    d, inside = format_directions("ball", 512, 512)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    photo = np.where(inside[..., None], np.stack([0.5 + 0.3 * x, 0.4 + 0.2 * y * z, 0.3 + 0.2 * z], -1), 0.0)
    photo = photo.astype(np.float32)
    ref = convert(photo, "ball", "equirect", 1024, compiled=False)
    fast = convert(photo, "ball", "equirect", 1024)
    assert fast.shape == ref.shape == (512, 1024, 3)
    # cv2 interpolates with 1/32-pixel weights, the kernel exactly: differences of that order.
    assert np.abs(fast - ref).max() < 5e-3 and np.abs(fast - ref).mean() < 1e-4
    dirs = equirect_directions(1024, 512)
    truth = np.stack([0.5 + 0.3 * dirs[..., 0], 0.4 + 0.2 * dirs[..., 1] * dirs[..., 2], 0.3 + 0.2 * dirs[..., 2]], -1)
    front = dirs[..., 0] > -0.5  # the side the ball shows well ((x, y, z)_B -> (-z, -x, y)_M)
    assert np.abs(fast - truth)[front].mean() <= np.abs(ref - truth)[front].mean() * 1.02


def test_warm_up_compiles_every_kernel():
    kernels.warm_up()
    for f in (kernels.equirect_maps_kernel, kernels.reference_density,
              kernels.remap_rgb_kernel_threads):
        assert f.signatures


@pytest.mark.parametrize("size", [(256, 128, 64), (32, 16, 16), (64, 32, 8)])
def test_compiled_cube_faces_equal_cv2_remap_to_the_bit(size):
    """The cube faces' kernel against cv2.remap (BORDER_WRAP) of the same fixed-point maps, on
    maps small enough that footprints cross the seam and the poles' rows (which wrap too)."""
    from probelit.probe.cube import equirect_to_cube

    w, h, n = size
    rng = np.random.default_rng(5)
    env = (rng.random((h, w, 3)) * 4.0).astype(np.float32)
    env[h // 3, : w // 4] = 1e4  # a bright lamp
    env[0, 0, 1] = -0.25  # a negative value (an HDR merge's noise)
    assert np.array_equal(equirect_to_cube(env, n), equirect_to_cube(env, n, compiled=False))


def test_threaded_remap_equals_the_single_thread_kernel_to_the_bit():
    rng = np.random.default_rng(4)
    src = rng.random((40, 50, 3)).astype(np.float32)
    n = 3 * 4096 + 17  # chunks of 4096 texels, the last one partial
    idx = rng.integers(-1, 39 * 50 - 2, n).astype(np.int32)
    idx[(idx % 50) == 49] = -1  # a block's right column must lie inside the row
    fx, fy = rng.random(n).astype(np.float32), rng.random(n).astype(np.float32)
    one = kernels.remap_rgb_kernel(src, idx, fx, fy, np.empty((n, 1, 3), np.float32))
    many = kernels.remap_rgb_kernel_threads(src, idx, fx, fy, np.empty((n, 1, 3), np.float32))
    assert np.array_equal(one, many) and np.all(one[idx < 0] == 0)


def test_compiled_clipped_energy_recovery_matches_numpy(frames):
    """The recovery's per-texel sums and gains (kernels) against NumPy, on the frames' own
    maps with clipped lamps and partly clipped rims: the same map and factors to rounding."""
    from probelit.probe.paper import recover_clipped_energy, upward_weights

    cam, rig, fr = frames
    for lin, pose in fr:
        env = capture_environment(lin, cam, rig, pose, recover_clipped=False, reuse_maps=False)
        clipped_rgb = np.zeros(env.equirect.shape, bool)
        clipped_rgb[env.clipped] = True
        clipped_rgb[..., 2] &= ~np.roll(env.clipped, 3, axis=1)  # some texels clipped in red and green only
        E_map = np.einsum("hw,hwc->c", upward_weights(256, 128), env.equirect)  # +Z irradiance
        E = np.array([3.0, 2.8, 2.5]) * E_map  # most of the light is missing
        a, sa, pa = recover_clipped_energy(env.equirect, clipped_rgb, E, compiled=False)
        b, sb, pb = recover_clipped_energy(env.equirect, clipped_rgb, E)
        assert np.array_equal(pa, pb)
        assert np.allclose(sa, sb, rtol=1e-9)
        assert np.abs(a - b).max() <= 1e-5 * np.abs(a).max()
        assert (~clipped_rgb.all(-1) & clipped_rgb.any(-1)).any() and np.abs(a - env.equirect).max() > 0


def test_compiled_shadow_samples_give_the_reference_shares(frames):
    """The ball-shadow samples (kernel) against NumPy's: the same shares, for directions that
    cast a shadow on the paper and for some that do not."""
    from probelit.probe.paper import ball_shadow_shares

    cam, rig, fr = frames
    dirs = np.array([[0.3, 0.2, 0.93], [-0.5, 0.1, 0.86], [0.1, -0.6, 0.79], [0.9, 0.0, 0.1]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    n_seen = 0
    for lin, pose in fr:
        obs = locate_probe(lin, cam, rig, pose)
        kw = dict(ball_center_px=obs.center_px, ball_radius_px=obs.radius_px)
        open_L = np.full(3, float(np.percentile(lin, 90)))
        known = np.random.default_rng(1).random((16, 64, 3)).astype(np.float32) * 0.02
        parts = (np.concatenate([dirs, dirs + 0.05]) / np.linalg.norm(np.concatenate([dirs, dirs + 0.05]), axis=1,
                                                                     keepdims=True),
                 np.arange(1.0, 9.0), np.array([0, 1, 2, 3, 0, 1, 2, 3]))
        for extra in (dict(), dict(known_upper=known, sources=parts)):
            ref = ball_shadow_shares(lin, cam, rig, pose, dirs, open_L, compiled=False, **kw, **extra)
            fast = ball_shadow_shares(lin, cam, rig, pose, dirs, open_L, **kw, **extra)
            for a, b in zip(ref, fast):
                assert (a is None) == (b is None)
                if a is not None:
                    n_seen += 1
                    assert np.allclose(a, b, atol=1e-9)
    assert n_seen > 0


def test_compiled_region_parts_match_numpy():
    from probelit.probe.paper import _region_parts

    rng = np.random.default_rng(3)
    w = 256
    idx = np.sort(rng.choice(64 * w, 900, replace=False))
    dirs = rng.normal(size=(900, 3)).astype(np.float32)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    weight = rng.random(900)
    lab = rng.integers(0, 6, 900).astype(np.int32)
    looks = np.array([4, 1, 2])
    ref = _region_parts(idx, w, dirs, weight, lab, looks, compiled=False)
    fast = _region_parts(idx, w, dirs, weight, lab, looks)
    assert len(ref[0]) == len(fast[0]) > 10
    for a, b in zip(ref, fast):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12)


def test_compiled_light_directions_match_opencv():
    """Clipped blobs (kernel flood fill) against cv2's area resize and connected components:
    blobs of distinct sizes (one across a cell edge, one touching another diagonally) in
    noise, more blobs than lights kept; on dense random masks the largest blobs agree (the
    numbering of equal-sized ones is each labeller's own)."""
    from probelit.probe.capture import light_directions

    rng = np.random.default_rng(5)
    mask = rng.random((128, 256)) < 0.01
    for i, (y, x) in enumerate([(4, 8), (8, 60), (20, 100), (6, 150), (30, 200), (40, 20), (44, 120), (12, 230),
                                (50, 70), (36, 170)]):
        mask[y:y + 4 + 2 * i, x:x + 6 + 3 * i] = True
    ref = light_directions(mask, compiled=False)
    fast = light_directions(mask)
    assert ref.shape == fast.shape == (8, 3)
    assert np.allclose(ref, fast, atol=1e-9)
    for p in (0.3, 0.5):
        mask = rng.random((128, 256)) < p
        mask[10:30, 40:70] = True
        assert np.allclose(light_directions(mask, compiled=False)[:1], light_directions(mask)[:1], atol=1e-9)
    assert light_directions(np.zeros((128, 256), bool)).shape == (0, 3)


def test_compiled_paper_samples_give_the_reference_irradiance(frames):
    """The paper's irradiance from the kernel's samples against NumPy's, with and without the
    ball's shadows to avoid and with a clip level that drops some samples."""
    from probelit.probe.paper import paper_irradiance

    cam, rig, fr = frames
    dirs = np.array([[0.3, 0.2, 0.93], [-0.5, 0.1, 0.86]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for lin, pose in fr:
        obs = locate_probe(lin, cam, rig, pose)
        for kw in (dict(), dict(light_dirs_m=dirs, ball_center_px=obs.center_px, ball_radius_px=obs.radius_px),
                   dict(light_dirs_m=dirs, clip_level=float(np.percentile(lin, 60)))):
            E_ref, n_ref = paper_irradiance(lin, cam, rig, pose, compiled=False, **kw)
            E, n = paper_irradiance(lin, cam, rig, pose, **kw)
            assert n == n_ref
            assert (E is None) == (E_ref is None)
            if E is not None:
                assert np.allclose(E, E_ref, rtol=1e-12)


def test_unclipped_block_means_match_an_area_resize():
    rng = np.random.default_rng(2)
    env = rng.random((128, 256, 3)).astype(np.float32)
    clipped = rng.random((128, 256)) < 0.2
    known = env[:64].copy()
    known[clipped[:64]] = 0.0
    ref = cv2.resize(known, (64, 16), interpolation=cv2.INTER_AREA)
    assert np.allclose(recovery_kernels.unclipped_block_means(env, clipped, 64, 4), ref, atol=1e-6)


def _blob_masks(rng, thresholds, sigma: float, each: int = 1) -> list[np.ndarray]:
    """(64, 256) clipped masks of random blobs (blurred noise over each threshold, ``each``
    per threshold), each with a block across the map's seam."""
    masks = []
    for p in thresholds:
        for _ in range(each):
            m = cv2.GaussianBlur(rng.random((64, 256)), (0, 0), sigma) > p
            m[20:30, :5] = m[20:30, -5:] = True  # across the seam
            masks.append(m)
    return masks


def _two_blobs_and_a_neck() -> np.ndarray:
    """(64, 256) mask: two blobs joined by a thin neck (one region with two cores)."""
    neck = np.zeros((64, 256), bool)
    neck[10:22, 20:32] = neck[12:20, 50:62] = True
    neck[15:17, 32:50] = True
    return neck


def test_compiled_clipped_regions_match_opencv():
    """Regions, depths and the split decision (kernel) against clipped_components, cv2's
    distance transform and split_at_cores: random blobs, one across the seam, and two blobs
    joined by a neck (split) or not (one blob)."""
    from probelit.probe.paper import _depth, clipped_components, split_at_cores

    masks = _blob_masks(np.random.default_rng(4), (0.55, 0.65), 2.0)
    neck = _two_blobs_and_a_neck()
    masks += [neck, neck.copy()]
    masks[-1][15:17, 32:50] = False
    masks[-1][10:22, 20:62] = True  # one wide blob: no second core
    for m in masks:
        n_ref, lab_ref = clipped_components(m)
        idx_ref = np.flatnonzero(m)
        depth_ref = _depth(m, idx_ref)
        n_split, _ = split_at_cores(n_ref, lab_ref, depth_ref, idx_ref, core_fraction=0.5)
        n, lab, idx, depth, has_split, cores = recovery_kernels.clipped_regions(m, 0.5, 1.5, 1.5, 0.5)
        assert n == n_ref and np.array_equal(idx, idx_ref)
        assert np.abs(depth - depth_ref).max() < 1e-5
        # the same partition, whatever the numbering
        pairs = set(zip(lab.reshape(-1)[idx].tolist(), lab_ref.reshape(-1)[idx].tolist()))
        assert len(pairs) == n
        assert has_split == (n_split > n_ref)
    assert recovery_kernels.clipped_regions(neck, 0.5, 1.5, 1.5, 0.5)[4] and not recovery_kernels.clipped_regions(masks[-1], 0.5, 1.5, 1.5, 0.5)[4]


def test_compiled_split_at_cores_matches_numpy():
    """split_at_cores' kernels (the cores, then each texel to its nearest core) against its
    NumPy and OpenCV reference: the same count and the same labels, numbering included, on
    random blobs (several of which split, one across the seam), two blobs joined by a neck and
    a lamp joined to a broad sky; and the same again from the cores clipped_regions found."""
    from probelit.probe.paper import split_at_cores

    masks = _blob_masks(np.random.default_rng(11), (0.5, 0.53, 0.56, 0.6), 2.5, each=3)
    neck = _two_blobs_and_a_neck()
    masks.append(neck)
    lamp_on_sky = np.zeros((64, 256), bool)  # a lamp joined to a broad sky: a blob's core
    lamp_on_sky[30:58, 90:150] = lamp_on_sky[18:27, 116:125] = True
    lamp_on_sky[27:30, 120] = True
    masks.append(lamp_on_sky)
    n_split = 0
    for m in masks:
        n, lab, idx, depth, has_split, cores = recovery_kernels.clipped_regions(m, 0.45, 1.5, 1.5, 0.5)
        n_ref, lab_ref = split_at_cores(n, lab, depth, idx, compiled=False)
        n_k, lab_k = split_at_cores(n, lab, depth, idx, compiled=True)
        assert n_k == n_ref and np.array_equal(lab_k, lab_ref)
        assert has_split == (n_ref > n)
        if has_split:  # with the cores clipped_regions found (not found again): the same
            n_c, lab_c = split_at_cores(n, lab, depth, idx, cores=cores)
            assert n_c == n_ref and np.array_equal(lab_c, lab_ref)
        n_split += n_ref > n
    assert n_split >= 9  # (most of the masks split somewhere: the comparison is not vacuous)
    n, lab, idx, depth, _, _ = recovery_kernels.clipped_regions(neck, 0.5, 1.5, 1.5, 0.5)
    n_k, lab_k = split_at_cores(n, lab, depth, idx)
    assert (n, n_k) == (1, 2) and lab_k[16, 25] != lab_k[16, 55]


def test_compiled_nonnegative_least_squares_matches_scipy():
    """Three-channel NNLS (kernel: normal equations, then Lawson-Hanson where a channel goes
    negative) against scipy's nnls, on random sparse designs, some with an empty column."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(0)
    n_active = 0
    for trial in range(200):
        N, J = int(rng.integers(20, 200)), int(rng.integers(1, 8))
        A = (rng.random((N, J)) < 0.3) * rng.random((N, J))
        if trial % 5 == 0:
            A[:, 0] = 0.0
        B = A @ rng.normal(size=(J, 3)) + 0.05 * rng.normal(size=(N, 3))
        ref = np.stack([nnls(A, B[:, c])[0] for c in range(3)], 1)
        fast = recovery_kernels.nonneg_least_squares3(A, B)
        assert np.all(fast >= 0)
        for c in range(3):  # the same optimum (a zero column leaves its entry free: compare residuals)
            assert np.linalg.norm(A @ fast[:, c] - B[:, c]) <= np.linalg.norm(A @ ref[:, c] - B[:, c]) + 1e-9
        if A.any(0).all():
            assert np.abs(fast - ref).max() < 1e-6
        n_active += int((ref == 0).any())
    assert n_active > 50  # the constrained case was exercised


def test_warm_up_compiles_every_kernel_a_lighting_update_uses(frames):
    """After the pipeline's warm-up, a lighting update compiles nothing more: a live session's
    first frame does not stall on numba."""
    from probelit.apps.pipeline import warm_up_kernels
    from probelit.lighting import kernels as lighting_kernels
    from probelit.lighting.estimate import lighting_from_env

    def signatures():
        return {(m.__name__, n): len(getattr(m, n).signatures) for m in (kernels, recovery_kernels, lighting_kernels)
                for n in dir(m) if hasattr(getattr(m, n), "signatures")}

    warm_up_kernels()
    before = signatures()
    cam, rig, fr = frames
    for lin, pose in fr:
        lighting_from_env(capture_environment(lin, cam, rig, pose, reuse_maps=False), work_width=128)
    after = signatures()
    assert {k: v for k, v in after.items() if before.get(k) != v} == {}


def _panel_with_lamp_shadow(lamp_share: float, seed: int = 0):
    """Paper samples round the ball's shadow from a clipped region 11 degrees wide (a ceiling
    panel) with, 7 degrees from its centre, a 3 degree lamp that gives ``lamp_share`` of the
    floor's light (the panel a little): their darkness, exact from the ball's geometry, plus
    noise, and the region as one column (its texels' mean hidden fraction, as
    ball_shadow_shares models a region). Returns (A, b, rel, radius, dirs, idx, region of
    each texel, the lamp's direction)."""
    from probelit.probe.paper import _hidden_by_ball, upward_weights
    from probelit.synth import default_rig

    rig = default_rig()
    c, r = np.asarray(rig.probe.center_m, np.float64), float(rig.probe.radius_m)
    w, h = 256, 128
    d = equirect_directions(w, h).reshape(-1, 3).astype(np.float64)
    wts = upward_weights(w, h).reshape(-1).astype(np.float64)
    el, az = np.radians(50.0), np.radians(-40.0)
    d_panel = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    el_l = el - np.radians(7.0)
    d_lamp = np.array([np.cos(el_l) * np.cos(az), np.cos(el_l) * np.sin(az), np.sin(el_l)])
    panel = np.flatnonzero(d @ d_panel > np.cos(np.radians(11.0)))
    lamp = np.flatnonzero(d @ d_lamp > np.cos(np.radians(3.0)))
    other = np.flatnonzero(d @ (d_panel * np.array([-1, -1, 1])) > np.cos(np.radians(6.0)))  # a region elsewhere
    # paper samples on a grid round the shadow of the panel's centre
    foot = c - d_panel * (c[2] / d_panel[2])
    g = np.linspace(-0.05, 0.05, 11)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + foot[:2]
    pts = np.concatenate([pts, np.zeros((len(pts), 1))], 1)
    rel = c[None] - pts
    Hp = _hidden_by_ball(rel, d[panel], r)
    col = Hp @ wts[panel] / wts[panel].sum()  # the region's model: its light spread over it
    b = (1.0 - lamp_share) * 0.1 * col + lamp_share * (_hidden_by_ball(rel, d[lamp], r) @ wts[lamp]) / wts[lamp].sum()
    b += np.random.default_rng(seed).normal(0.0, 0.01, len(b))
    texels = np.concatenate([panel, other])
    region = np.concatenate([np.zeros(len(panel), np.int32), np.ones(len(other), np.int32)])
    return (np.ascontiguousarray(col[:, None]), b, rel, r, d[texels].astype(np.float32), texels.astype(np.int64),
            region, d_lamp)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_ball_shadow_locates_a_lamp_inside_a_clipped_panel(seed):
    """A lamp inside a larger clipped region, no neck between: a point light's shadow explains
    the samples far better than the region's light spread over it, so the lamp is located (to
    within 2 degrees, its set of candidates within 4); a region whose light is spread over it
    as its model says is left alone. The kernel gives the NumPy result."""
    from probelit.probe.paper import _locate_point

    A, b, rel, r, dirs, idx, region, d_lamp = _panel_with_lamp_shadow(0.8, seed)
    found = [_locate_point(A, b, rel, r, dirs, idx, region, 0, 256, compiled=c) for c in (True, False)]
    assert found[0] is not None and found[1] is not None
    assert found[0][1] == found[1][1] and np.array_equal(found[0][0], found[1][0])
    S, best = found[0]
    assert np.all(region[S] == 0)
    assert np.degrees(np.arccos(np.clip(dirs[best] @ d_lamp, -1, 1))) < 2.0
    assert np.degrees(np.arccos(np.clip(dirs[S] @ d_lamp, -1, 1))).max() < 6.0
    A, b, rel, r, dirs, idx, region, _ = _panel_with_lamp_shadow(0.0, seed)
    assert _locate_point(A, b, rel, r, dirs, idx, region, 0, 256, compiled=True) is None
    assert _locate_point(A, b, rel, r, dirs, idx, region, 0, 256, compiled=False) is None


def test_compiled_glow_factors_match_numpy():
    """The size prior's rim factors (kernel) against NumPy's (cv2.dilate of the labels), on
    clipped regions of several sizes and tints: at the map's top row and both side edges, two
    regions a texel apart (a rim texel next to both counts for the larger label), one clipped
    in one channel only, one whose rim is bright: the same factors to rounding."""
    from probelit.probe import recovery_kernels
    from probelit.probe.paper import _depth, _glow_factors, clipped_components

    rng = np.random.default_rng(7)
    h, w = 64, 256
    env = (0.2 + 0.6 * rng.random((h, w, 3))).astype(np.float32)
    crgb = np.zeros((h, w, 3), bool)
    for r0, r1, c0, c1, ch in ((0, 3, 0, 5, (0, 1, 2)), (10, 16, 250, 256, (0, 1, 2)), (20, 26, 40, 48, (0, 1, 2)),
                               (20, 26, 49, 55, (0, 1, 2)), (40, 44, 100, 104, (2,)), (50, 60, 150, 170, (0, 1, 2))):
        for c in ch:
            crgb[r0:r1, c0:c1, c] = True
            env[r0:r1, c0:c1, c] = 1.25
    env[49:61, 149:171] = np.maximum(env[49:61, 149:171], 1.1)  # a bright glow round the last one
    env[50:60, 150:170] = 1.25
    upper = crgb.any(-1)
    n, labels = clipped_components(upper)
    idx = np.flatnonzero(upper)
    lab = (labels.reshape(-1).take(idx) - 1).astype(np.int32)
    part = (env.reshape(-1, 3).take(idx, axis=0) * crgb.reshape(-1, 3).take(idx, axis=0)).astype(np.float64)
    full = crgb.reshape(-1, 3).take(idx, axis=0).all(1)
    for power in (1.0, 2.0):
        ref = _glow_factors(env, upper, labels, n, lab, part, full, power)
        got = recovery_kernels.glow_factors(idx, lab, _depth(upper, idx), upper, env, part, full, n, power, 0.6, 0.9)
        np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert n == 6 and ref.min() < 0.1 and ref.max() == 1.0  # (the glow's region, the one-channel one)


def test_compiled_thin_factors_match_numpy():
    """The size prior's depth factors (kernel) against NumPy's: regions deep and shallow, one
    with no texel clipped in all three channels (left at 1): the same factors."""
    from probelit.probe import recovery_kernels
    from probelit.probe.paper import _thin_factors

    rng = np.random.default_rng(3)
    N, n = 500, 5
    lab = rng.integers(0, n, N).astype(np.int32)
    depth = rng.random(N).astype(np.float32) * np.array([1.0, 3.0, 6.0, 9.0, 4.0], np.float32)[lab]
    pixel_texels = 1.0 + rng.random(N)
    full = rng.random(N) < 0.7
    full[lab == 4] = False
    for power in (1.0, 4.0):
        ref = _thin_factors(depth, lab, pixel_texels, full, n, power, 2.0)
        got = recovery_kernels.thin_factors(depth, lab, pixel_texels, full, n, power, 2.0)
        np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert ref[4] == 1.0 and ref[0] < 0.05 and ref[3] == 1.0


def test_compiled_core_weights_match_numpy():
    """The tinted unmeasured regions' core weights (kernel) against NumPy's: one region
    re-weighted, one mostly white (left), one measured (left), one with no white texel; and
    none re-weighted (both give back ``part`` itself)."""
    from probelit.probe import recovery_kernels
    from probelit.probe.paper import _core_weighted_part

    rng = np.random.default_rng(5)
    N, m = 400, 4
    lab = rng.integers(0, m, N).astype(np.int32)
    full = rng.random(N) < np.array([0.3, 0.9, 0.3, 0.0])[lab]
    part = np.where(full[:, None], 1.25, rng.random((N, 3)) * (rng.random((N, 3)) < 0.5) * 1.25)
    wflat = rng.random(N) * 1e-3
    depth = (rng.random(N) * 5).astype(np.float32)
    unmeasured = np.array([True, True, False, True])
    ref = _core_weighted_part(part, wflat, full, depth, lab, unmeasured, 0.6, 2.0)
    got = recovery_kernels.core_weighted_part(part, wflat, full, depth, lab, unmeasured, 0.6, 2.0)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    changed = np.flatnonzero(np.any(ref != part, axis=1))
    assert len(changed) and np.all(lab[changed] == 0) and np.all(full[changed])
    on = (lab == 0) & full
    np.testing.assert_allclose((wflat[on] * ref[on].mean(1)).sum(), (wflat[on] * part[on].mean(1)).sum(), rtol=1e-12)
    none = np.zeros(m, bool)
    assert _core_weighted_part(part, wflat, full, depth, lab, none, 0.6, 2.0) is part
    assert recovery_kernels.core_weighted_part(part, wflat, full, depth, lab, none, 0.6, 2.0) is part


def _refine_steps(gx, gy, outline, normals, search_px, step_px=0.5, floor_frac=0.1):
    """refine_offset's steps after the gradients, in Python around edge_score_grid (as its
    compiled path ran them before refine_offset_grid took them over)."""
    coarse = max(step_px, 1.0) if search_px > 2.0 else step_px
    k = int(round(search_px / coarse))
    offs = np.arange(-k, k + 1) * coarse
    every = 4 if coarse != step_px and len(outline) >= 32 else 1

    def scores(o, n, ox, oy):
        return kernels.edge_score_grid(gx, gy, np.ascontiguousarray(o, np.float64), np.ascontiguousarray(n, np.float64),
                                       np.asarray(ox, np.float64), np.asarray(oy, np.float64), floor_frac)

    score = scores(outline[::every], normals[::every], offs, offs)
    ix, iy = divmod(int(np.argmax(score)), score.shape[1])
    if ix in (0, 2 * k) or iy in (0, 2 * k):
        return np.zeros(2)
    bx, by = offs[ix], offs[iy]
    if coarse != step_px:
        f = np.arange(-2, 3) * step_px
        score = scores(outline, normals, bx + f, by + f)
        ix, iy = divmod(int(np.argmax(score)), score.shape[1])
        ix, iy = min(max(ix, 1), 3), min(max(iy, 1), 3)
        bx, by = bx + f[ix], by + f[iy]

    def parabola(sm, s0, sp):
        den = sm - 2 * s0 + sp
        return 0.0 if den >= 0 else float(min(max(0.5 * (sm - sp) / den, -0.5), 0.5))

    dx = parabola(score[ix - 1, iy], score[ix, iy], score[ix + 1, iy])
    dy = parabola(score[ix, iy - 1], score[ix, iy], score[ix, iy + 1])
    return np.array([bx + dx * step_px, by + dy * step_px])


def _sharpness_steps(gray, outline, normals, radius_px):
    """edge_sharpness' steps in Python around edge_profiles (its compiled path before
    edge_sharpness_kernel)."""
    from probelit.probe.robust import median0

    w = min(max(0.5 * radius_px, 3.0), 12.0)
    t = np.arange(-w, w + 1e-9, 0.5)
    band = max(2, len(t) // 4)
    contrast, slope, peak = kernels.edge_profiles(gray, outline, normals, t, band)
    strong = contrast > max(0.05 * (peak + 1e-12), median0(contrast))
    if np.count_nonzero(strong) < 4:
        return 1.0
    return float(min(max(median0(slope[strong] / contrast[strong]), 0.0), 1.0))


def test_fused_ball_location_kernels_equal_their_steps_to_the_bit(frames):
    """The outline, edge search and sharpness kernels against the NumPy steps they fuse (the
    outline, inside and bounds; refine_offset's and edge_sharpness' steps around the score and
    profile kernels): the same numbers to the bit, on frames, shifted outlines and a blur."""
    from probelit.probe.extract import _circle, _gauss_taps, _tangent_circle, edge_sharpness, refine_offset, sphere_outline_px

    cam, rig, fr = frames
    for lin, pose in fr:
        c = pose.to_camera(rig.probe.center_m)
        r = float(rig.probe.radius_m)
        ref = sphere_outline_px(cam, c, r, 64)
        ct, rt, e1, e2 = _tangent_circle(c, r)
        out, inside, lo, hi = kernels.outline_in_frame(ct, float(rt), e1, e2, *_circle(64), cam.K, cam.width, cam.height)
        assert np.array_equal(out, ref) and np.array_equal(lo, ref.min(axis=0)) and np.array_equal(hi, ref.max(axis=0))
        assert np.array_equal(inside, (ref[:, 0] >= 0) & (ref[:, 0] <= cam.width - 1) & (ref[:, 1] >= 0)
                              & (ref[:, 1] <= cam.height - 1))
        x0, y0 = int(ref[:, 0].min()) - 12, int(ref[:, 1].min()) - 12
        x1, y1 = int(ref[:, 0].max()) + 13, int(ref[:, 1].max()) + 13
        for img in (lin, cv2.GaussianBlur(lin, (0, 0), 2.0)):
            gray, gx, gy = kernels.roi_gray_gradients(np.ascontiguousarray(img), x0, y0, x1, y1, _gauss_taps(0.7), 1.0)
            normals = kernels.outline_normals(ref)
            for shift in ((0.0, 0.0), (1.3, -0.8), (-2.6, 1.7)):
                local = ref - (x0, y0) + shift
                for search_px in (2.0, 5.5):
                    fast = refine_offset(gray, local, normals, search_px, gradients=(gx, gy))
                    assert np.array_equal(fast, _refine_steps(gx, gy, local, normals, search_px))
                assert edge_sharpness(gray, local, normals, 20.0) == _sharpness_steps(gray, local, normals, 20.0)


def test_cube_taps_kernel_equals_the_fixed_point_kernel_to_the_bit():
    from probelit.probe.cube import _cube_taps, _equirect_to_cube_maps

    rng = np.random.default_rng(6)
    for w, h, n in ((256, 128, 64), (32, 16, 16)):
        env = (rng.random((h, w, 3)) * 4.0).astype(np.float32)
        m1, m2 = _equirect_to_cube_maps(n, w, h)
        ref = kernels.remap_wrap_rgb(env, m1.reshape(-1, 2), m2.reshape(-1), kernels.remap_weights())
        fast = kernels.remap_wrap_rgb_taps(env, *_cube_taps(n, w, h), kernels.remap_weights())
        assert np.array_equal(fast.view(np.uint32), ref.view(np.uint32))


def test_compressed_frames_saturation_counts_and_samples_match_the_reference(frames):
    """A compressed frame's clipped lamp (channels a few codes under the clip level): the
    counts of saturated and near-clip pixels and the repaired samples and flags, compiled
    against NumPy."""
    from probelit.probe.capture import NEAR_CLIP, sample_ball, saturation_counts

    cam, rig, fr = frames
    rng = np.random.default_rng(5)
    scale = np.array([1.25, 1.1, 1.4])
    for lin, pose in fr:
        _, fast = _maps_pair(cam, rig, lin, pose)
        s = BallSampler.from_maps(fast)
        jpeg = lin.copy()
        sat = jpeg.max(-1) >= 0.999
        jpeg[sat] = np.where(jpeg[sat] >= 0.999, 1.0 - rng.random((np.count_nonzero(sat), 3)) * 0.15, jpeg[sat])
        jpeg[sat, 0] = 1.0
        box = fast.box_px
        a = saturation_counts(jpeg, box, 0.999)
        b = saturation_counts(jpeg, box, 0.999, compiled=False)
        assert a[0] == b[0] > 0 and a[1] == b[1] > 0 and a[2] == b[2] == 1.0
        for near in (None, NEAR_CLIP):
            rad, crgb, cany = sample_ball(jpeg, s, scale, 0.999, near_level=near)
            rad_r, crgb_r, cany_r = sample_ball(jpeg, s, scale, 0.999, compiled=False, near_level=near)
            assert np.allclose(rad, rad_r, rtol=1e-6, atol=1e-7)
            assert np.array_equal(crgb, crgb_r) and np.array_equal(cany, cany_r)
        # repaired: a texel clipped in red is clipped in the channels its pixels had near the clip
        _, crgb0, _ = sample_ball(jpeg, s, scale, 0.999)
        assert crgb.sum() > crgb0.sum() and np.array_equal(crgb0 & crgb, crgb0)
