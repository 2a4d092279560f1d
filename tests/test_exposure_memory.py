"""A video's darker frames give the lamps that clip in its brighter ones (probe.exposure_memory)."""

from __future__ import annotations

import numpy as np
import pytest

from probelit.core.color import decode_8bit
from probelit.probe.capture import capture_environment
from probelit.probe.exposure_memory import ExposureMemory
from test_probe_capture import _irradiance_error  # (the truth's irradiance over a few normals)

synth = pytest.importorskip("probelit.synth")

CAM = synth.default_camera()
RIG = synth.default_rig()
CLIP = np.full(3, 0.999, np.float32)


@pytest.fixture(scope="module")
def lamp_room():
    """A room with two lamps that clip at auto exposure and still clip at 1/16 of it, and one
    (a low window's glare) that clips only at auto exposure."""
    env = synth.add_lamps(synth.procedural_room_env(256, 128, seed=12),
                          [synth.Lamp([0.3, 0.2, 0.93], [3.0, 2.8, 2.5], 0.05),
                           synth.Lamp([-0.6, 0.5, 0.6], [1.0, 1.0, 1.1], 0.04),
                           synth.Lamp([0.2, -0.95, 0.25], [0.3, 0.3, 0.3], 0.12)])
    return env, synth.auto_exposure(env)


def _frame(env, exp, el, az, seed):
    pose = synth.orbit_pose(0.45, el, az, (0, 0.05, 0))
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=seed, ball_shadow=True, blur_px=0.5)
    return pose, decode_8bit(fr.image_bgr)


@pytest.fixture(scope="module")
def courtyard():
    return courtyard_scene()


def courtyard_scene():
    """The benchmark's recipe on courtyard.exr (its sky clips wide at auto exposure, with the sun
    and an added lamp in it; the paper cannot say how the missing light spreads over it):
    (env, auto exposure)."""
    from conftest import shared_path

    from probelit.core.envmap import read_env, resize_equirect

    import cv2

    env0 = cv2.resize(resize_equirect(read_env(shared_path("hdri", "blender_world", "courtyard.exr")), 128, 64),
                      (512, 256), interpolation=cv2.INTER_LINEAR)
    d = np.array([np.cos(np.radians(50)) * np.cos(1.0), np.cos(np.radians(50)) * np.sin(1.0), np.sin(np.radians(50))])
    env = synth.add_lamps(env0, [synth.Lamp(d, 3.0 * synth.floor_irradiance(env0), np.radians(3.0))])
    return env, synth.auto_exposure(env, RIG.paper_albedo)


def test_a_darker_frame_gives_the_clipped_sky_and_lamp_their_radiance(courtyard):
    """A frame at 1/16 of the exposure, from another view, then one at the exposure: the second
    takes the radiance the first measured where it clips (its exposure measured from the map),
    and its irradiance error falls to a fraction of the frame's alone."""
    env, exp = courtyard
    memory = ExposureMemory()
    pose_d, dark = _frame(env, exp / 16, 50, -40, 1)
    first = capture_environment(dark, CAM, RIG, pose_d, exposure_memory=memory)
    assert first.meta["exposure_memory"]["exposure"] == 1.0  # the reference
    pose, img = _frame(env, exp, 45, 20, 2)
    alone = capture_environment(img, CAM, RIG, pose)
    merged = capture_environment(img, CAM, RIG, pose, exposure_memory=memory)
    fill = merged.meta["exposure_memory"]
    assert fill["exposure"] == pytest.approx(16.0, rel=0.03) and fill["exposure_from"] == "paper"
    assert fill["filled"] > 100
    assert merged.clipped.sum() < 0.5 * alone.clipped.sum()
    err_alone, err_merged = _irradiance_error(alone, env, exp), _irradiance_error(merged, env, exp)
    # (0.066 against 0.158 alone; 0.178 alone while the size prior's power was 2)
    assert err_merged < 0.45 * err_alone


def test_a_fixed_exposure_video_is_unchanged_by_the_memory(lamp_room):
    """At one exposure a texel that clips was never measured over the clip level: the memory
    fills and raises nothing, and the maps are those of the frames alone, to the bit."""
    env, exp = lamp_room
    memory = ExposureMemory()
    for i, (el, az) in enumerate([(50, -40), (45, 20), (40, 70)]):
        pose, img = _frame(env, exp, el, az, 3 + i)
        alone = capture_environment(img, CAM, RIG, pose)
        merged = capture_environment(img, CAM, RIG, pose, exposure_memory=memory)
        fill = merged.meta["exposure_memory"]
        assert fill["filled"] == 0 and fill["raised"] == 0
        assert fill["exposure"] == pytest.approx(1.0, abs=0.01)
        np.testing.assert_array_equal(merged.equirect, alone.equirect)
        np.testing.assert_array_equal(merged.clipped, alone.clipped)


def _map(seed=0, h=32, w=64):
    rng = np.random.default_rng(seed)
    radiance = rng.uniform(0.05, 0.6, (h, w, 3)).astype(np.float32)
    seen = np.ones((h, w), bool)
    seen[:, :4] = False
    radiance[~seen] = 0.0
    return radiance, seen


def _clip(radiance, clip=CLIP):
    clipped_rgb = radiance >= clip
    return np.minimum(radiance, clip), clipped_rgb, clipped_rgb.any(axis=2)


def test_the_exposure_is_measured_from_the_texels_both_saw():
    truth, seen = _map()
    memory = ExposureMemory()
    memory.merge(*_clip(truth), seen, CLIP)
    fill = memory.merge(*_clip(truth * np.float32(2.5)), seen, CLIP)  # a fifth of it clips
    assert fill.exposure == pytest.approx(2.5, rel=1e-4) and fill.ratio_texels >= 100
    few = np.zeros_like(seen)
    few[:5, 10:20] = True  # 50 texels: too few to tell
    assert memory.merge(*_clip(truth), few, CLIP).exposure is None


def test_a_lamp_seen_unclipped_in_a_darker_frame_fills_its_texels():
    truth, seen = _map(1)
    truth[10:13, 30:34] = [40.0, 36.0, 30.0]  # a lamp 40 times the clip level
    memory = ExposureMemory()
    dark = truth / np.float32(128)  # at 1/128 the lamp reads 0.31: unclipped
    memory.merge(*_clip(dark), seen, CLIP, exposure=1.0)
    radiance, clipped_rgb, clipped = _clip(truth)
    fill = memory.merge(radiance, clipped_rgb, clipped, seen, CLIP, exposure=128.0)
    assert fill.filled == 12 and fill.raised == 0 and not clipped.any() and not clipped_rgb.any()
    np.testing.assert_allclose(radiance[10:13, 30:34], truth[10:13, 30:34], rtol=1e-5)
    np.testing.assert_array_equal(radiance[20:], truth[20:])  # the rest is the frame's own


def test_a_lamp_brighter_than_remembered_stays_clipped_and_is_forgotten():
    """A lamp switched up since the darker frame: remembered at 0.1 x 2 = 0.2 where the frame
    clips at 0.999, well under the frame's own sample: stale, dropped, left clipped. Its
    neighbour, flagged for the clipped pixel in its footprint (it reads 0.5, the memory 0.4),
    agrees within the views' blur and takes the larger value, but next to a texel that still
    clips it stays flagged (``ring``: it may be that view's blur of the lamp); with ``ring=0``
    it is filled."""
    truth, seen = _map(2)
    truth *= np.float32(0.8)  # (at twice the exposure the rest stays under the clip level)
    truth[5, 40] = 0.1
    truth[5, 41] = 0.2
    memory = ExposureMemory()
    memory.merge(*_clip(truth), seen, CLIP, exposure=1.0)
    now = truth * np.float32(2.0)
    now[5, 40] = 30.0
    radiance, clipped_rgb, clipped = _clip(now)
    radiance[5, 41] = 0.5
    clipped_rgb[5, 41] = clipped[5, 41] = True
    kept = [a.copy() for a in (radiance, clipped_rgb, clipped)]
    fill = memory.merge(radiance, clipped_rgb, clipped, seen, CLIP, exposure=2.0)
    assert fill.filled == 0 and fill.raised == 1 and fill.dropped == 1
    assert clipped[5, 40] and clipped[5, 41]
    np.testing.assert_array_equal(radiance[5, 40], CLIP)
    np.testing.assert_allclose(radiance[5, 41], 0.5)
    again = memory.merge(*_clip(now), seen, CLIP, exposure=2.0)  # forgotten: not filled again
    assert again.filled == 0 and again.dropped == 0
    no_ring = ExposureMemory(ring=0)
    no_ring.merge(*_clip(truth), seen, CLIP, exposure=1.0)
    fill = no_ring.merge(*kept, seen, CLIP, exposure=2.0)
    assert fill.filled == 1 and fill.dropped == 1 and not kept[2][5, 41] and kept[2][5, 40]


def test_a_lamp_clipped_in_every_exposure_is_raised_to_the_darker_frames_clip_level():
    truth, seen = _map(3)
    truth[20:22, 50:53] = 500.0  # clips even at 1/16
    memory = ExposureMemory()
    memory.merge(*_clip(truth / np.float32(16)), seen, CLIP, exposure=1.0)
    radiance, clipped_rgb, clipped = _clip(truth)
    fill = memory.merge(radiance, clipped_rgb, clipped, seen, CLIP, exposure=16.0)
    assert fill.filled == 0 and fill.raised == 6
    assert clipped[20:22, 50:53].all()  # still a lower bound: the paper's recovery adds the rest
    np.testing.assert_allclose(radiance[20:22, 50:53], 16 * 0.999, rtol=1e-6)


def test_the_memory_is_used_only_while_it_is_recent():
    truth, seen = _map(4)
    truth[8, 20] = 2.0  # 0.25 at 1/8
    memory = ExposureMemory(max_age_frames=3)
    memory.merge(*_clip(truth / np.float32(8)), seen, CLIP, exposure=1.0)
    fills = []
    for _ in range(5):
        r, c_rgb, c = _clip(truth)
        fills.append(memory.merge(r, c_rgb, c, seen, CLIP, exposure=8.0).filled)
    assert fills == [1, 1, 1, 0, 0]


def test_the_exposure_comes_from_the_paper_and_a_change_of_light_starts_again():
    """The paper's brightness gives the exposure, the map's texels check it: a frame at 4x
    with the paper 4x as bright reads 4 from the paper; a lamp switched on makes the paper 8x
    as bright while the map says 4: the room's light changed, and the memory starts again
    from that frame."""
    truth, seen = _map(5)
    truth *= np.float32(0.2)
    memory = ExposureMemory()
    paper = np.array([0.5, 0.45, 0.4])
    first = memory.merge(*_clip(truth), seen, CLIP, paper_E=paper)
    assert (first.exposure, first.exposure_from) == (1.0, "reference")
    same = memory.merge(*_clip(truth * np.float32(4)), seen, CLIP, paper_E=4 * paper)
    assert same.exposure_from == "paper" and same.exposure == pytest.approx(4.0)
    changed = memory.merge(*_clip(truth * np.float32(4)), seen, CLIP, paper_E=8 * paper)
    assert (changed.exposure, changed.exposure_from) == (1.0, "reference")
    again = memory.merge(*_clip(truth * np.float32(8)), seen, CLIP, paper_E=16 * paper)  # twice the new one
    assert again.exposure_from == "paper" and again.exposure == pytest.approx(2.0)


def test_the_lighting_and_its_json_carry_what_the_memory_did(courtyard):
    """Through estimate_lighting (as the video pipeline calls it) the memory fills the second
    frame, and the lighting JSON's lighting_meta says so."""
    import json

    from probelit.lighting.estimate import estimate_lighting
    from probelit.lighting.json_io import lighting_to_dict

    env, exp = courtyard
    memory = ExposureMemory()
    pose_d, dark = _frame(env, exp / 16, 50, -40, 1)
    estimate_lighting(dark, CAM, RIG, pose_d, exposure_memory=memory)
    pose, img = _frame(env, exp, 45, 20, 2)
    lighting = estimate_lighting(img, CAM, RIG, pose, exposure_memory=memory)
    assert lighting.meta["exposure_memory"]["filled"] > 100
    d = json.loads(json.dumps(lighting_to_dict(lighting, pose, None, True, None)))
    assert d["lighting_meta"]["exposure_memory"]["exposure_from"] == "paper"
    assert d["lighting_meta"]["exposure_memory"]["exposure"] == pytest.approx(16.0, rel=0.03)


def test_the_step_from_the_last_frame_tells_a_lamp_switched_on_from_a_longer_exposure():
    """From one frame to the next the two maps' ratio (views a frame apart: the same to a few
    per cent) and the paper's agree where only the exposure changed: the step is the paper's.
    A lamp switched on that adds 30 % to the paper's light (within the reference check's
    factor 1.5) leaves the map's other texels as they were: the memory starts again, and the
    step is the maps' ratio, 1."""
    truth, seen = _map(6)
    truth *= np.float32(0.3)
    memory = ExposureMemory()
    paper = np.array([0.5, 0.45, 0.4])
    first = memory.merge(*_clip(truth), seen, CLIP, paper_E=paper)
    assert first.exposure_step is None
    half = memory.merge(*_clip(truth * np.float32(0.5)), seen, CLIP, paper_E=0.5 * paper)
    assert (half.exposure_from, half.exposure, half.exposure_step) == ("paper", pytest.approx(0.5), pytest.approx(0.5))
    lamp = truth * np.float32(0.5)
    lamp[2:4, 30:34] = 5.0  # a lamp, clipped
    on = memory.merge(*_clip(lamp), seen, CLIP, paper_E=0.65 * paper)
    assert on.exposure_from == "reference" and on.exposure_step == pytest.approx(1.0, abs=1e-3)
    same = memory.merge(*_clip(lamp), seen, CLIP, paper_E=0.65 * paper)
    assert (same.exposure_from, same.exposure, same.exposure_step) == ("paper", pytest.approx(1.0), pytest.approx(1.0))
    # A frame whose paper was not measured: its exposure from the map (which scatters from view
    # to view) gives no step, and the next frame's step is from the last one that had one.
    no_paper = memory.merge(*_clip(lamp * np.float32(1.1)), seen, CLIP)
    assert no_paper.exposure_from == "map" and no_paper.exposure_step is None
    back = memory.merge(*_clip(lamp * np.float32(2)), seen, CLIP, paper_E=1.3 * paper)
    assert back.exposure_from == "paper" and back.exposure_step == pytest.approx(2.0)


def test_the_ring_round_a_lamp_clipped_in_every_exposure_reaches_across_the_maps_seam():
    """A lamp clipped even at 1/16 sits on the map's seam (azimuth +-180 deg: the first and last
    columns are neighbours): the filled texel beside it on the other side of the seam keeps its
    flag, as one beside it on the same side does."""
    truth, seen = _map(7)
    seen[:] = True
    truth[:] = np.float32(0.05)  # (nothing else clips at 16 x)
    truth[10, -1] = 500.0  # the lamp, in the last column
    truth[10, 0] = truth[10, -2] = 8.0  # its glow on both sides: 0.5 at 1/16
    memory = ExposureMemory()
    memory.merge(*_clip(truth / np.float32(16)), seen, CLIP, exposure=1.0)
    radiance, clipped_rgb, clipped = _clip(truth)
    memory.merge(radiance, clipped_rgb, clipped, seen, CLIP, exposure=16.0)
    assert clipped[10, -1] and clipped[10, -2] and clipped[10, 0]
    np.testing.assert_allclose(radiance[10, [0, -2]], 8.0, rtol=1e-5)
