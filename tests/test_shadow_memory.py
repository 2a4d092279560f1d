"""ShadowMemory: shares of the floor's light measured from the ball's shadow on one frame, used
on the frames where that shadow hides behind the ball's image."""

from __future__ import annotations

import numpy as np
import pytest

from probelit.core.envmap import equirect_directions
from probelit.probe.paper import recover_clipped_energy, upward_weights
from probelit.probe.shadow_memory import ShadowMemory

W, H = 256, 128
DIRS = equirect_directions(W, H)


def _unit(el_deg, az_deg):
    el, az = np.radians(el_deg), np.radians(az_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _disc(d, radius_deg):
    return DIRS @ d > np.cos(np.radians(radius_deg))


def test_a_share_is_recalled_where_its_direction_falls_on_a_region():
    lamp, other = _unit(50, 30), _unit(40, -120)
    m1, m2 = _disc(lamp, 5), _disc(other, 4)
    idx = np.flatnonzero((m1 | m2).reshape(-1))
    lab = np.where(m1.reshape(-1)[idx], 0, 1)
    omega = np.array([0.024, 0.015])
    mem = ShadowMemory()
    mem.begin_frame(4.0)
    mem.remember(np.array([lamp]), np.array([[0.6, 0.55, 0.5]]), np.array([0]), idx, lab, omega, W, H)
    # next frame: the lamp's region a texel's width off (a new view), the regions numbered the other way
    mem.begin_frame(4.3)  # the paper over the clipped map within 20 %
    shifted = _disc(_unit(50.7, 30.7), 5)
    idx2 = np.flatnonzero((shifted | m2).reshape(-1))
    lab2 = np.where(shifted.reshape(-1)[idx2], 1, 0)
    got = mem.recall(idx2, lab2, omega[::-1], W, H)
    assert np.all(np.isnan(got[0])) and np.allclose(got[1], [0.6, 0.55, 0.5])
    # another region size (more than 2 x): not the same light
    assert np.all(np.isnan(mem.recall(idx2, lab2, np.array([0.015, 0.1]), W, H)))
    # a lamp switched on: the paper's light over the clipped map's moves by more than 20 %
    mem.begin_frame(6.0)
    assert np.all(np.isnan(mem.recall(idx2, lab2, omega[::-1], W, H)))
    # measured again: a running mean, not a second entry
    mem.begin_frame(4.0)
    mem.remember(np.array([_unit(50.2, 30.2)]), np.array([[0.4, 0.35, 0.3]]), np.array([1]), idx2, lab2,
                 omega[::-1], W, H)
    assert len(mem) == 1
    assert np.allclose(mem.recall(idx2, lab2, omega[::-1], W, H)[1], [0.5, 0.45, 0.4])


def test_entries_expire():
    d = _unit(60, 0)
    m = _disc(d, 5)
    idx = np.flatnonzero(m.reshape(-1))
    lab = np.zeros(len(idx), np.int64)
    mem = ShadowMemory(max_age_frames=3)
    mem.begin_frame(1.0)
    mem.remember(np.array([d]), np.array([[0.5, 0.5, 0.5]]), np.array([0]), idx, lab, np.array([0.02]), W, H)
    for _ in range(3):
        mem.begin_frame(1.0)
        assert np.isfinite(mem.recall(idx, lab, np.array([0.02]), W, H)).all()
    mem.begin_frame(1.0)
    assert len(mem) == 0


def _two_lamp_map():
    """Two small clipped lamps above the horizon in a dim room, read at the clip level (1.0)."""
    env = np.broadcast_to(0.05 + 0.05 * DIRS[..., 2:], (H, W, 3)).astype(np.float32).copy()
    a, b = _disc(_unit(55, 20), 4), _disc(_unit(50, -100), 4)
    env[a | b] = 1.0
    clipped = np.broadcast_to((a | b)[..., None], (H, W, 3)).copy()
    return env, clipped, a, b


@pytest.mark.parametrize("compiled", [True, False])
def test_lamps_whose_shadows_are_hidden_take_the_shares_measured_before(compiled):
    """Frame 1 measures both lamps' shares of the paper's light (0.6 and 0.1; the room gives
    the rest); on frame 2 both shadows are hidden behind the ball's image: alone, the priors
    split what is missing between the two alike-looking lamps; with the memory of frame 1,
    each gets its share back."""
    env, clipped, a, b = _two_lamp_map()
    wz = upward_weights(W, H)
    room = (wz[..., None] * np.where(clipped, 0.0, env)).reshape(-1, 3).sum(0)
    paper = room / 0.3  # the lamps give 0.7 of the floor's light
    A, B = _unit(55, 20), _unit(50, -100)

    def shares_frame1(dirs, parts, point_search=None):
        return [0.6 if d @ A > 0.99 else 0.1 if d @ B > 0.99 else None for d in dirs]

    def shares_frame2(dirs, parts, point_search=None):
        return [None for _ in dirs]

    def lamp_share(out, m):
        return float((out.mean(-1) * wz)[m].sum()) / float(paper.mean())

    mem = ShadowMemory()
    out1, _, _ = recover_clipped_energy(env, clipped, paper, shadow_shares=shares_frame1, compiled=compiled,
                                        shadow_memory=mem)
    assert mem.last_recalled == 0 and len(mem) == 2
    assert lamp_share(out1, a) == pytest.approx(0.6, rel=0.02)
    alone, _, _ = recover_clipped_energy(env, clipped, paper, shadow_shares=shares_frame2, compiled=compiled)
    recalled, _, _ = recover_clipped_energy(env, clipped, paper, shadow_shares=shares_frame2, compiled=compiled,
                                            shadow_memory=mem)
    assert mem.last_recalled == 2
    assert lamp_share(recalled, a) == pytest.approx(0.6, rel=0.02)
    assert lamp_share(recalled, b) == pytest.approx(0.1, rel=0.05)
    assert abs(lamp_share(alone, a) - 0.6) > 0.1  # (what the memory mends)


def test_an_orbit_view_with_the_lamp_behind_the_camera(tmp_path):
    """A real room (empty_warehouse) with a lamp added as the benchmark adds them, seen from two
    views 30 deg apart on an orbit: from the second the lamp stands behind the camera and its
    shadow behind the ball's image, and its share goes to the room's windows by the priors
    (SH error 18 % alone); with the first view's measurement it is back under 5 %."""
    import cv2

    from probelit.core.color import decode_8bit, luminance
    from probelit.core.envmap import equirect_solid_angles, read_env, resize_equirect
    from probelit.core.sh import sh_irradiance
    from probelit.lighting.estimate import estimate_lighting, lighting_from_env
    from probelit.lighting.sh import irradiance_sh
    from probelit.probe.capture import capture_environment

    synth = pytest.importorskip("probelit.synth")
    from conftest import shared_path

    path = shared_path("hdri", "polyhaven_1k", "empty_warehouse_01_1k.hdr")
    # as benchmarks/bench_lighting.make_scene: the map low-passed, a lamp three times the floor's light
    env0 = cv2.resize(resize_equirect(read_env(path), 128, 64), (512, 256), interpolation=cv2.INTER_LINEAR)
    lamp = np.array([0.10400725, -0.83854227, 0.53481713])
    irr = 3.0 * synth.floor_irradiance(env0)
    own = lighting_from_env(resize_equirect(env0, 256, 128)).lights[0]
    irr *= max(1.0, 2.0 * float(luminance(own.color.astype(np.float32))) / float(luminance(irr.astype(np.float32))))
    env = synth.add_lamps(env0, [synth.Lamp(lamp, irr, np.radians(3.0))])
    cam, rig = synth.default_camera(), synth.default_rig()
    exposure = synth.auto_exposure(env, rig.paper_albedo)
    truth = resize_equirect(env, 256, 128) * np.float32(exposure)
    up, up_sr = equirect_directions(64, 32)[:16], equirect_solid_angles(64, 32)[:16, :, None]

    def sh_error(e):  # as the benchmark's: relative RMSE of the SH irradiance over upward normals
        est = np.where((e.confidence <= 0)[..., None], truth, e.equirect)
        a, t = sh_irradiance(irradiance_sh(est), up), sh_irradiance(irradiance_sh(truth), up)
        return float(np.sqrt(np.sum(up_sr * (a - t) ** 2) / np.sum(up_sr * t ** 2)))

    mem = ShadowMemory()
    errors = []
    for el, az in [(53.66, -120.0), (55.0, -90.0)]:  # the benchmark orbit's views 2 and 3 of 12
        pose = synth.orbit_pose(0.45, el, az)
        fr = synth.render_frame(cam, rig, pose, env, exposure=exposure, noise_std=0.002, supersample=3,
                                ball_shadow=True, blur_px=0.5, seed=3)
        img = decode_8bit(fr.image_bgr)
        alone = capture_environment(img, cam, rig, pose)
        lit = estimate_lighting(img, cam, rig, pose, shadow_memory=mem)  # (the memory through the lighting stage)
        errors.append((sh_error(alone), sh_error(lit.env), lit.meta["shadow_recalled"]))
    (first_alone, first_mem, _), (second_alone, second_mem, recalled) = errors
    assert first_alone < 0.05 and first_mem == pytest.approx(first_alone)
    assert recalled >= 1
    assert second_alone > 0.10
    assert second_mem < 0.05
