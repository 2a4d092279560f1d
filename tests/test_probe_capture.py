"""The per-frame probe update on synthetic frames with exact ground truth (probelit.synth)."""

from __future__ import annotations

import numpy as np
import pytest

from probelit.core.color import decode_8bit
from probelit.core.envmap import equirect_directions, resize_equirect
from probelit.core.types import Pose
from probelit.probe.capture import capture_environment
from probelit.probe.extract import ProbeRejected, locate_probe

synth = pytest.importorskip("probelit.synth")

CAM = synth.default_camera()
RIG = synth.default_rig()
POSE = synth.orbit_pose(0.45, 45, -60, (0, 0.05, 0))
NORMALS = np.array([[0, 0, 1], [0.5, 0, 0.866], [-0.5, 0, 0.866], [0, 0.5, 0.866], [0, -0.5, 0.866],
                    [0.7, 0.7, 0.2], [-0.6, 0.3, 0.74]])


def angle_deg(a, b):
    a = np.asarray(a) / np.linalg.norm(a)
    b = np.asarray(b) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1, 1))))


@pytest.fixture(scope="module")
def room():
    """A room at auto exposure (paper at code 215): only its lamps clip."""
    env = synth.procedural_room_env(256, 128, seed=1)
    exp = synth.auto_exposure(env)
    fr = synth.render_frame(CAM, RIG, POSE, env, exposure=exp, seed=1)
    return env, exp, fr


@pytest.fixture(scope="module")
def lamp_frames():
    """Two frames of rooms with bright lamps that clip at auto exposure."""
    out = []
    for i, (el, az) in enumerate([(40, -70), (55, 30)]):
        env = synth.add_lamps(synth.procedural_room_env(256, 128, seed=10 + i),
                              [synth.Lamp([0.3 - 0.3 * i, 0.2, 0.93], [3.0, 2.8, 2.5], 0.05),
                               synth.Lamp([-0.6, 0.5, 0.6], [1.0, 1.0, 1.1], 0.04)])
        exp = synth.auto_exposure(env)
        pose = synth.orbit_pose(0.45, el, az, (0, 0.05, 0))
        out.append((env, exp, pose, synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=i)))
    return out


def test_locate_probe_matches_projection(room):
    _, _, fr = room
    obs = locate_probe(decode_8bit(fr.image_bgr), CAM, RIG, POSE)
    assert np.linalg.norm(obs.center_px - fr.truth.probe_center_px) < 0.3
    assert obs.radius_px == pytest.approx(fr.truth.probe_radius_px, abs=0.05)
    assert obs.visible_fraction == 1.0
    assert obs.sharpness > 0.3
    # The outline is the true perspective one: every point lies on synth's exact outline curve.
    exact = locate_probe(decode_8bit(fr.image_bgr), CAM, RIG, POSE, refine=False).outline_px
    a = fr.truth.probe_outline_px
    b = np.roll(a, -1, axis=0)
    t = np.clip(np.sum((exact[:, None] - a[None]) * (b - a)[None], -1) / np.sum((b - a) ** 2, -1)[None], 0, 1)
    dist = np.linalg.norm(exact[:, None] - (a[None] + t[..., None] * (b - a)[None]), axis=-1).min(axis=1)
    assert dist.max() < 0.01


def test_edge_refinement_absorbs_pose_error(room):
    _, _, fr = room
    lin = decode_8bit(fr.image_bgr)
    z = POSE.to_camera(RIG.probe.center_m)[2]
    shift = np.array([1.4, -1.1])  # pixels
    bad = Pose(POSE.R, POSE.t + np.array([shift[0] * z / CAM.fx, shift[1] * z / CAM.fy, 0.0]))
    raw = locate_probe(lin, CAM, RIG, bad, refine=False)
    fixed = locate_probe(lin, CAM, RIG, bad, refine=True)
    truth = fr.truth.probe_center_px
    assert np.linalg.norm(raw.center_px - truth) > 1.5
    assert np.linalg.norm(fixed.center_px - truth) < 0.35
    assert np.allclose(fixed.offset_px, -shift, atol=0.35)


def test_edge_search_reaches_a_ball_mounted_millimetres_off(room):
    """A ball some 5 mm off where the rig file says (7 px in this frame, beyond the old 2 px
    search) is found: the search reaches 0.3 of the ball's radius."""
    _, _, fr = room
    lin = decode_8bit(fr.image_bgr)
    z = POSE.to_camera(RIG.probe.center_m)[2]
    shift = np.array([5.6, -4.1])  # pixels
    bad = Pose(POSE.R, POSE.t + np.array([shift[0] * z / CAM.fx, shift[1] * z / CAM.fy, 0.0]))
    obs = locate_probe(lin, CAM, RIG, bad)
    assert np.linalg.norm(obs.center_px - fr.truth.probe_center_px) < 0.35
    assert np.linalg.norm(locate_probe(lin, CAM, RIG, bad, search_px=2.0).center_px - fr.truth.probe_center_px) > 2.0


@pytest.mark.parametrize("compiled", [True, False])
def test_a_lamp_reflected_at_the_rim_of_an_hdr_frame_does_not_move_the_ball(room, compiled):
    """In an HDR frame a lamp's reflection just inside the ball's outline is hundreds of times
    brighter than the rest: the edge search must still fit the outline, not the lamp's edge
    (it reads the luminance clipped at the 8-bit white). Before, such a reflection on a
    holdout map pulled the ball by 1.5 px and the lighting by 6 deg."""
    _, exp, fr = room
    lin = fr.linear_rgb.copy()
    truth = fr.truth.probe_center_px
    r = fr.truth.probe_radius_px
    yy, xx = np.mgrid[0:lin.shape[0], 0:lin.shape[1]]
    for a in (0.6, 2.2):  # two small lamps, 2 px inside the rim
        c = truth + (r - 2.0) * np.array([np.cos(a), np.sin(a)])
        spot = (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= 1.5 ** 2
        lin[spot] = 300.0
    obs = locate_probe(lin, CAM, RIG, POSE, compiled=compiled)
    assert np.linalg.norm(obs.center_px - truth) < 0.3
    assert obs.sharpness > 0.3


def test_unwrap_matches_true_radiance(room):
    env, exp, fr = room
    E = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, POSE, recover_clipped=False)
    truth = resize_equirect(env, 256, 128) * exp
    import cv2

    near_clip = cv2.dilate(((truth * RIG.probe.reflectance).max(-1) > 0.9).astype(np.uint8), np.ones((5, 5), np.uint8))
    good = (E.confidence > 0.5) & ~E.clipped & ~near_clip.astype(bool)
    assert good.mean() > 0.5 and truth[good].mean() > 0.05
    rel = np.abs(E.equirect - truth)[good] / (truth[good] + 0.01)
    assert np.median(rel) < 0.03 and np.percentile(rel, 90) < 0.12
    # Reflectance is divided out: the mean over seen texels matches, not 0.8 of it.
    assert E.equirect[good].mean() == pytest.approx(truth[good].mean(), rel=0.02)
    assert np.all(np.isfinite(E.equirect)) and E.equirect.shape == (128, 256, 3)
    faces = E.meta["cube_faces"]
    assert faces.shape == (6, 64, 64, 3) and np.all(np.isfinite(faces))
    # The blind spot behind the ball and the camera's own reflection carry no confidence.
    d = equirect_directions(256, 128)
    v = E.meta["view_dir_m"]
    assert np.all(E.confidence[d @ -v > np.cos(np.radians(E.meta["blind_spot_deg"] - 1))] == 0)
    assert np.all(E.confidence[d @ v > np.cos(np.radians(7))] == 0)


def test_view_direction_points_at_the_camera():
    v = capture_environment(np.zeros((480, 640, 3), np.float32), CAM, RIG, POSE, recover_clipped=False,
                            check_sharpness=False).meta["view_dir_m"]
    assert angle_deg(v, POSE.camera_center_m - RIG.probe.center_m) < 1e-6


def test_bright_spot_lands_at_its_direction():
    lamp_dir = np.array([0.55, -0.2, 0.81])
    dz = equirect_directions(256, 128)[..., 2:]
    base = np.broadcast_to(0.5 + 0.3 * dz, (128, 256, 3)).astype(np.float32)
    env = synth.add_lamps(base, [synth.Lamp(lamp_dir, [0.5, 0.5, 0.5], 0.03)])
    exp = 0.9 / float(env.max()) / 0.8  # the lamp reads 0.9: nothing clips
    fr = synth.render_frame(CAM, RIG, POSE, env, exposure=exp, seed=2)
    E = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, POSE, recover_clipped=False)
    d = equirect_directions(256, 128)
    excess = np.clip(E.equirect.mean(-1) - resize_equirect(base, 256, 128).mean(-1) * exp, 0, None)
    peak = d[np.unravel_index(np.argmax(excess), excess.shape)]
    near = (d @ peak > np.cos(np.radians(8)))
    centroid = (d[near] * excess[near][:, None]).sum(0)
    assert angle_deg(centroid, lamp_dir) < 1.5


@pytest.mark.parametrize("hdr", [False, True])
def test_a_lamp_just_behind_the_camera_is_seen_past_its_reflection(hdr):
    """Round the direction to the camera the ball shows the camera, which is masked and
    filled; a lamp 4 deg off that direction is kept where it clips. With the whole mask filled,
    the lamp's light went to the mask's edge: 0.2 % of it within 4 deg of the lamp, its
    centroid 4 deg off."""
    pose = synth.orbit_pose(0.45, 50, -110, (0, 0.05, 0))
    d = equirect_directions(256, 128)
    base = np.broadcast_to(0.5 + 0.3 * d[..., 2:], (128, 256, 3)).astype(np.float32)
    v = pose.camera_center_m - RIG.probe.center_m
    v /= np.linalg.norm(v)
    side = np.cross(v, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    d_lamp = np.cos(np.radians(4)) * v + np.sin(np.radians(4)) * side
    env = synth.add_lamps(base, [synth.Lamp(d_lamp, 2.0 * synth.floor_irradiance(base), np.radians(2.5))])
    exp = synth.auto_exposure(env)
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=3)
    E = capture_environment(fr.linear_rgb if hdr else decode_8bit(fr.image_bgr), CAM, RIG, pose)
    from probelit.probe.paper import upward_weights

    w = upward_weights(256, 128)
    excess = w * np.clip(E.equirect - resize_equirect(base, 256, 128) * exp, 0, None).mean(-1)
    lamp_E = w * (resize_equirect(env, 256, 128) - resize_equirect(base, 256, 128)).mean(-1) * exp
    near = d @ d_lamp > np.cos(np.radians(4))
    assert excess[near].sum() > 0.35 * lamp_E.sum()
    around = d @ d_lamp > np.cos(np.radians(15))
    assert angle_deg((d[around] * excess[around][:, None]).sum(0), d_lamp) < 2.0
    # the rest of the camera's reflection stays masked
    assert np.all(E.confidence[(d @ v > np.cos(np.radians(7))) & ~E.clipped] == 0)


def _unit(el_deg: float, az_deg: float) -> np.ndarray:
    el, az = np.radians(el_deg), np.radians(az_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


@pytest.mark.parametrize("sky_el, sky_az, lamp_el, lamp_az, cam_az",
                         [(45, 30, 52.5, 45, -110), (55, 200, 62, 215, 20), (45, -150, 52, -135, 60)])
def test_a_lamp_inside_a_wide_clipped_sky_is_found_by_its_shadow(monkeypatch, sky_el, sky_az, lamp_el, lamp_az,
                                                                   cam_az):
    """A lamp 10 deg inside a clipped sky patch 22 deg in radius (over 1000 clipped texels, one
    region with the lamp): the lamp's shadow lies off the disc round the shadow of the region's
    mean direction, so the point search also reads the paper round the shadows of the region's
    parts, and the strongest light found is the lamp (within 1.2 deg; the NumPy reference
    too). Read from the disc alone it was 5.4, 10.5 and 10.7 deg off."""
    import functools

    import probelit.probe.capture as capture_mod
    from probelit.lighting.estimate import lighting_from_env
    from probelit.probe.paper import ball_shadow_shares

    d = equirect_directions(512, 256)
    env = np.broadcast_to(0.3 + 0.2 * d[..., 2:], (256, 512, 3)).astype(np.float32).copy()
    env[d @ _unit(sky_el, sky_az) > np.cos(np.radians(22))] = 3.5  # reads 1.1-1.2: clipped
    lamp = _unit(lamp_el, lamp_az)
    env = synth.add_lamps(env, [synth.Lamp(lamp, 2.0 * synth.floor_irradiance(env), np.radians(3.0))])
    exp = 0.7 * np.pi / (0.85 * float(np.mean(synth.floor_irradiance(env))))  # the paper reads 0.7
    pose = synth.orbit_pose(0.45, 50, cam_az, (0, 0.05, 0))
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=1, ball_shadow=True)
    img = decode_8bit(fr.image_bgr)
    errors = []
    for search_parts in (8, 0):
        monkeypatch.setattr(capture_mod, "ball_shadow_shares",
                            functools.partial(ball_shadow_shares, search_parts=search_parts))
        E = capture_environment(img, CAM, RIG, pose)
        assert np.count_nonzero(E.clipped[:64]) > 1000
        errors.append(angle_deg(lighting_from_env(E).lights[0].direction, lamp))
    assert errors[0] < 2.0
    assert errors[1] > errors[0]
    monkeypatch.setattr(capture_mod, "ball_shadow_shares", ball_shadow_shares)
    ref = capture_environment(img, CAM, RIG, pose, compiled=False, reuse_maps=False)  # NumPy throughout
    assert angle_deg(lighting_from_env(ref).lights[0].direction, lamp) < 2.0


def test_paper_recovery_halves_irradiance_error(lamp_frames):
    before, after = [], []
    for env, exp, pose, fr in lamp_frames:
        lin = decode_8bit(fr.image_bgr)
        e0 = capture_environment(lin, CAM, RIG, pose, recover_clipped=False)
        e1 = capture_environment(lin, CAM, RIG, pose)
        assert e0.clipped.any() and np.all(e1.meta["energy_scale"] > 2)
        E_floor = fr.truth.irradiance_floor * exp
        assert np.allclose(e1.meta["paper_irradiance"], E_floor, rtol=0.03)
        for n in NORMALS:
            t = synth.irradiance(env, n) * exp
            before.append(np.abs(synth.irradiance(e0.equirect, n) - t).mean() / t.mean())
            after.append(np.abs(synth.irradiance(e1.equirect, n) - t).mean() / t.mean())
        # +Z is matched by construction.
        assert np.allclose(synth.irradiance(e1.equirect, (0, 0, 1)), E_floor, rtol=0.03)
    assert np.mean(after) <= 0.5 * np.mean(before)


def test_blurred_ball_is_rejected(room):
    env, exp, _ = room
    blurred = synth.render_frame(CAM, RIG, POSE, env, exposure=exp, seed=1, supersample=1, blur_px=5.0)
    with pytest.raises(ProbeRejected, match="blurred"):
        locate_probe(decode_8bit(blurred.image_bgr), CAM, RIG, POSE)
    obs = locate_probe(decode_8bit(blurred.image_bgr), CAM, RIG, POSE, check_sharpness=False)
    assert obs.sharpness < 0.1


def test_unusable_balls_are_rejected():
    blank = np.zeros((480, 640, 3), np.float32)
    far = synth.orbit_pose(3.0, 45, -60, (0, 0.05, 0))
    with pytest.raises(ProbeRejected, match="too small"):
        locate_probe(blank, CAM, RIG, far)
    away = Pose.look_at(POSE.camera_center_m, 2 * POSE.camera_center_m - np.array([0, 0.05, 0]))
    with pytest.raises(ProbeRejected, match="behind"):
        locate_probe(blank, CAM, RIG, away)
    c = POSE.to_camera(RIG.probe.center_m)
    u = CAM.fx * c[0] / c[2] + CAM.cx
    edge = Pose(POSE.R, POSE.t + np.array([(CAM.width - 2 - u) * c[2] / CAM.fx, 0, 0]))
    with pytest.raises(ProbeRejected, match="frame edge"):
        locate_probe(blank, CAM, RIG, edge)
    from probelit.core.errors import ProbelitError

    assert issubclass(ProbeRejected, ProbelitError)


def test_distorted_noisy_jpeg_frame():
    """A camera with strong radial distortion, sensor noise and JPEG: same unwrap quality."""
    from probelit.core.types import Camera

    cam = Camera(CAM.K, np.array([-0.28, 0.09, 0.001, -0.0005, 0.0]), CAM.width, CAM.height)
    env = synth.procedural_room_env(256, 128, seed=2)
    exp = synth.auto_exposure(env)
    pose = synth.orbit_pose(0.45, 35, 150, (0, 0.05, 0))
    fr = synth.render_frame(cam, RIG, pose, env, exposure=exp, seed=1, noise_std=0.004, jpeg_quality=85,
                            supersample=1)
    E = capture_environment(decode_8bit(fr.image_bgr), cam, RIG, pose, recover_clipped=False)
    assert np.linalg.norm(E.observation.center_px - fr.truth.probe_center_px) < 0.3
    truth = resize_equirect(env, 256, 128) * exp
    good = (E.confidence > 0.5) & ~E.clipped & ((truth * RIG.probe.reflectance).max(-1) < 0.9)
    rel = np.abs(E.equirect - truth)[good] / (truth[good] + 0.01)
    assert np.median(rel) < 0.05 and np.percentile(rel, 90) < 0.2


def test_map_reuse_gives_the_same_environment(room):
    _, _, fr = room
    lin = decode_8bit(fr.image_bgr)
    a = capture_environment(lin, CAM, RIG, POSE, reuse_maps=False)
    b1 = capture_environment(lin, CAM, RIG, POSE)  # fills the cache
    b2 = capture_environment(lin, CAM, RIG, POSE)  # reuses it
    assert np.array_equal(a.equirect, b2.equirect) and np.array_equal(a.confidence, b2.confidence)
    b2.confidence[:] = 0  # callers own their arrays: the cache is not touched
    assert np.array_equal(capture_environment(lin, CAM, RIG, POSE).confidence, b1.confidence)
    # A different pose must not reuse the maps.
    moved = synth.orbit_pose(0.45, 46, -58, (0, 0.05, 0))
    fr2 = synth.render_frame(CAM, RIG, moved, synth.procedural_room_env(256, 128, seed=1),
                             exposure=fr.truth.exposure, seed=1, supersample=1)
    lin2 = decode_8bit(fr2.image_bgr)
    c = capture_environment(lin2, CAM, RIG, moved)
    assert np.array_equal(c.equirect, capture_environment(lin2, CAM, RIG, moved, reuse_maps=False).equirect)
    assert not np.allclose(c.meta["view_dir_m"], a.meta["view_dir_m"])


def test_recovered_energy_is_shared_between_lamps_by_their_clipped_area():
    """Two clipped lamps: each gets back a share of the missing energy within 2x of its truth
    (the paper measures only the sum; a lamp one or two pixels wide on the ball still marks its
    texels as clipped)."""
    import cv2

    from probelit.core.envmap import equirect_solid_angles

    env = synth.add_lamps(synth.procedural_room_env(256, 128, seed=1), [synth.Lamp([0.3, 0.2, 0.93], [3, 3, 3], 0.05)])
    exp = synth.auto_exposure(env)
    fr = synth.render_frame(CAM, RIG, POSE, env, exposure=exp, seed=1, supersample=1)
    E = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, POSE)
    d = equirect_directions(256, 128)
    w = np.maximum(d[..., 2], 0) * equirect_solid_angles(256, 128)
    clip = ((env * exp * RIG.probe.reflectance).max(-1) > 1).astype(np.uint8)
    n, lab = cv2.connectedComponents(cv2.dilate(clip, np.ones((5, 5), np.uint8)))
    assert n - 1 == 2
    for i in (1, 2):
        m = lab == i
        truth = (w[m][:, None] * env[m] * exp).sum(0).mean()
        got = (w[m][:, None] * E.equirect[m]).sum(0).mean()
        assert 0.5 < got / truth < 2.0


def test_ball_shadow_tells_which_clipped_region_is_the_lamp():
    """A strong lamp and the room's own clipped lamps and window: from one 8-bit frame, the ball's
    shadow on the paper sends the missing energy to the right region, so the strongest light
    found is the strong lamp (a common factor for every clipped texel puts it elsewhere)."""
    from probelit.lighting.estimate import lighting_from_env

    d_lamp = np.array([0.45, -0.35, 0.82])
    d_lamp /= np.linalg.norm(d_lamp)
    room = synth.procedural_room_env(256, 128, seed=2)
    env = synth.add_lamps(room, [synth.Lamp(d_lamp, 3.0 * synth.floor_irradiance(room), np.radians(3))])
    exp = synth.auto_exposure(env)
    # a big window a little over the clip level: many clipped texels, little energy
    d_win = np.array([-0.6, 0.5, 0.62])
    d_win /= np.linalg.norm(d_win)
    omega_win = 2 * np.pi * (1 - np.cos(np.radians(14)))
    env = synth.add_lamps(env, [synth.Lamp(d_win, np.full(3, 1.6 / exp / 0.8 * omega_win), np.radians(14))])
    pose = synth.orbit_pose(0.45, 50, -110, (0, 0.05, 0))
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=3, ball_shadow=True, blur_px=0.5,
                            noise_std=0.002)
    E = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, pose)
    lights = lighting_from_env(E).lights
    assert angle_deg(lights[0].direction, d_lamp) < 3.0
    truth_up = synth.floor_irradiance(env) * exp
    got_up = (np.maximum(equirect_directions(256, 128)[..., 2:], 0)
              * E.equirect * _solid(256, 128)[..., None]).sum((0, 1))
    np.testing.assert_allclose(got_up, truth_up, rtol=0.05)


def _solid(w, h):
    from probelit.core.envmap import equirect_solid_angles

    return equirect_solid_angles(w, h)


def test_a_region_clipped_in_one_channel_does_not_become_a_coloured_lamp():
    """A white lamp clipped in all channels and, beside it, a blue patch clipped only in blue:
    the paper's missing light goes to the lamp (which stays white), the patch's blue at most
    doubles, and the map's +Z irradiance still equals the paper's, per channel."""
    from probelit.probe.paper import recover_clipped_energy, upward_weights

    h, w = 64, 128
    d = equirect_directions(w, h)
    env = np.full((h, w, 3), 0.05, np.float32)
    lamp = d @ np.array([0.0, -0.8, 0.6]) > np.cos(np.radians(6))
    patch = d @ np.array([0.3, -0.76, 0.57]) / np.linalg.norm([0.3, -0.76, 0.57]) > np.cos(np.radians(3))
    patch &= ~lamp
    env[lamp] = 1.0
    env[patch] = (0.4, 0.6, 1.0)
    clipped = np.zeros((h, w, 3), bool)
    clipped[lamp] = True
    clipped[patch, 2] = True
    wts = upward_weights(w, h)
    true = env.copy()
    true[lamp] = 30.0  # what the lamp really was
    paper = (wts[..., None] * true).sum((0, 1))
    out, scale, _ = recover_clipped_energy(env, clipped, paper)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    assert out[patch, 2].max() <= 2.0 + 1e-5 and np.array_equal(out[patch, :2], env[patch, :2])
    lamp_rgb = out[lamp].mean(0)
    assert lamp_rgb.max() / lamp_rgb.min() < 1.1  # white, not yellow


def test_a_broad_region_a_little_over_the_clip_keeps_part_of_the_missing_light():
    """A small lamp far over the clip level and a broad patch of sky 1.6 x over it, neither
    shadow seen: the size prior gives the lamp nearly all the paper's missing light, but the
    patch, which clipped, is over the clip level too: it gets at least a third of the way to
    its true irradiance (with the prior alone it stayed at the clip level), and the map's +Z
    irradiance still equals the paper's."""
    from probelit.probe.paper import recover_clipped_energy

    d = equirect_directions(128, 64)
    lamp = _disc(d, (0.0, -0.6, 0.8), 4.0)
    sky = _disc(d, (0.8, 0.4, 0.44), 25.0) & ~lamp
    clipped = lamp | sky
    env, true, wts, paper = _clipped_scene(clipped, ((lamp, 60.0), (sky, 1.6)))
    out, _, _ = recover_clipped_energy(env, np.repeat(clipped[..., None], 3, axis=2), paper)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    E = lambda a, m: float((wts[m] * a[m][:, 0]).sum())  # noqa: E731
    gained = (E(out, sky) - E(env, sky)) / (E(true, sky) - E(env, sky))
    assert 1 / 3 < gained < 1.2, gained
    assert E(out, lamp) > 0.9 * E(true, lamp)


def test_a_small_patch_does_not_take_an_unseen_lamps_light_for_its_size():
    """A lamp 40 x over the clip level and a patch a quarter its solid angle 1.2 x over it, at
    the same height, dim round both, neither shadow seen: the size prior cannot tell which holds
    the missing light, but a region's size alone no longer decides it. At the power 2 the patch
    took four times the lamp's share (the lamp kept 0.18 of its light); at 1 they share alike
    and the lamp keeps half (0.51), in the kernels and NumPy."""
    from probelit.probe.paper import recover_clipped_energy

    d = equirect_directions(128, 64)
    lamp = _disc(d, (0.0, -0.6, 0.8), 8.0)
    patch = _disc(d, (0.0, 0.6, 0.8), 4.0)
    clipped = lamp | patch
    env, true, wts, paper = _clipped_scene(clipped, ((lamp, 40.0), (patch, 1.2)))
    clipped_rgb = np.repeat(clipped[..., None], 3, axis=2)
    E = lambda a, m: float((wts[m] * a[m][:, 0]).sum())  # noqa: E731
    for compiled in (True, False):
        out, _, _ = recover_clipped_energy(env, clipped_rgb, paper, compiled=compiled)
        assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
        assert E(out, lamp) > 0.45 * E(true, lamp)
        old, _, _ = recover_clipped_energy(env, clipped_rgb, paper, size_prior=2.0, compiled=compiled)
        assert E(old, lamp) < 0.25 * E(true, lamp)  # (the power 2, as it was)


def test_an_unseen_lamp_and_sun_glow_split_by_their_rims():
    """Two clipped regions of the same size and elevation, neither shadow seen: a lamp 40 x
    over the clip level with a sharp edge over a dim surround, and a sun 3 x over it in its own
    glow (the unclipped ring round it at 0.8 of the clip). The size prior alone rates them
    alike and gave each the same factor (the lamp got 0.54 of its light, the sun 10 x
    its excess); the sun's bright rim says it is only a little over the clip level, so the
    lamp gets its light back within 10 % and the sun at most 1.5 x its true excess."""
    from probelit.probe.paper import recover_clipped_energy

    d = equirect_directions(128, 64)
    lamp = _disc(d, (0.5, -0.4, 0.77), 6.0)
    sun = _disc(d, (-0.5, 0.4, 0.77), 6.0)
    glow = _disc(d, (-0.5, 0.4, 0.77), 14.0) & ~sun
    clipped = lamp | sun
    env, true, wts, _ = _clipped_scene(clipped, ((lamp, 40.0), (sun, 3.0)))
    env[glow] = true[glow] = 0.8
    paper = (wts[..., None] * true).sum((0, 1))
    out, _, _ = recover_clipped_energy(env, np.repeat(clipped[..., None], 3, axis=2), paper)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    E = lambda a, m: float((wts[m] * a[m][:, 0]).sum())  # noqa: E731
    assert abs(E(out, lamp) / E(true, lamp) - 1.0) < 0.1, E(out, lamp) / E(true, lamp)
    assert (E(out, sun) - E(env, sun)) / (E(true, sun) - E(env, sun)) < 1.5


def test_a_region_under_two_pixels_deep_does_not_take_the_lamps_light():
    """Two clipped regions at the same elevation, neither shadow seen: a lamp 40 x over the
    clip level, a blob some 6 frame pixels wide, and a speck a pixel wide that barely clipped
    (1.05 x). The size prior alone gave the speck, so much smaller, most of the missing light
    (the lamp got 0.43 of its light, the speck 560 x its own); a source far over the clip clips
    a pixel or more all round itself (the blur), so the speck is barely over: the lamp gets
    its light within 10 % and the speck stays within 3 x of its true irradiance."""
    from probelit.probe.paper import recover_clipped_energy

    h, w = 128, 256
    d = equirect_directions(w, h)
    lamp = _disc(d, (0.6, -0.5, 0.62), 8.0)
    speck = _disc(d, (-0.6, 0.5, 0.62), 1.6)
    clipped = lamp | speck
    env, true, wts, paper = _clipped_scene(clipped, ((lamp, 40.0), (speck, 1.05)))
    density = np.full((h, w), (h / (2 * np.pi)) ** 2, np.float32)  # a frame pixel 2 texels wide
    out, _, _ = recover_clipped_energy(env, np.repeat(clipped[..., None], 3, axis=2), paper, pixel_density=density)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    E = lambda a, m: float((wts[m] * a[m][:, 0]).sum())  # noqa: E731
    assert abs(E(out, lamp) / E(true, lamp) - 1.0) < 0.1, E(out, lamp) / E(true, lamp)
    assert E(out, speck) < 3.0 * E(true, speck), E(out, speck) / E(true, speck)


def test_a_tinted_regions_light_goes_to_its_white_core():
    """A lamp inside a large region of sky clipped in blue only, with a white streak two texels
    wide running 30 degrees from it, no shadow seen: the sky's blue is capped, the rest goes to
    the texels clipped in all three channels, and the deeper of those (the lamp's middle) get
    more than the streak: the lamp gets at least 0.6 of its light (spread over lamp and streak
    alike it got 0.47), and the map's +Z irradiance still equals the paper's."""
    from probelit.probe.paper import recover_clipped_energy, upward_weights

    h, w = 128, 256
    d = equirect_directions(w, h)
    el, az = np.radians(40.0), np.radians(30.0)
    c = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    c2 = np.array([np.cos(el) * np.cos(az + 0.52), np.cos(el) * np.sin(az + 0.52), np.sin(el)])
    lamp = _disc(d, c, 4.0)
    path = c[None] * (1 - np.linspace(0, 1, 80)[:, None]) + c2[None] * np.linspace(0, 1, 80)[:, None]
    path /= np.linalg.norm(path, axis=1, keepdims=True)
    rows = np.clip((np.arccos(path[:, 2]) / np.pi * h).astype(int), 0, h - 2)
    cols = ((np.arctan2(path[:, 1], path[:, 0]) + np.pi) / (2 * np.pi) * w).astype(int) % w
    streak = np.zeros((h, w), bool)
    streak[rows, cols] = streak[rows + 1, cols] = True
    streak &= ~lamp
    sky = _disc(d, c, 14.0)
    for p in path[::10]:
        sky |= _disc(d, p, 8.0)
    sky &= ~lamp & ~streak
    env = np.full((h, w, 3), 0.05, np.float32)
    env[lamp | streak] = 1.0
    env[sky] = (0.5, 0.6, 1.0)
    clipped = np.zeros((h, w, 3), bool)
    clipped[lamp | streak] = True
    clipped[sky, 2] = True
    true = env.copy()
    true[lamp] = 60.0
    wts = upward_weights(w, h)
    paper = (wts[..., None] * true).sum((0, 1))
    out, _, _ = recover_clipped_energy(env, clipped, paper)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    got = float((wts[lamp] * out[lamp][:, 0]).sum() / (wts[lamp] * true[lamp][:, 0]).sum())
    assert got > 0.6, got


@pytest.fixture(scope="module")
def lamp_and_sun():
    """A white lamp high up and a warm low sun, both clipping in one 8-bit frame, the ball's
    shadow from each on the paper: (frame, pose, the two directions, the true map x exposure)."""
    room = synth.procedural_room_env(256, 128, seed=2)
    E0 = synth.floor_irradiance(room)
    d_lamp = np.array([0.45, -0.35, 0.82]) / np.linalg.norm([0.45, -0.35, 0.82])
    d_sun = np.array([-0.7, -0.5, 0.3]) / np.linalg.norm([-0.7, -0.5, 0.3])
    env = synth.add_lamps(room, [synth.Lamp(d_lamp, 3.0 * E0, np.radians(3)),
                                 synth.Lamp(d_sun, np.array([1.0, 0.6, 0.25]) * E0.mean(), np.radians(3))])
    exp = synth.auto_exposure(env)
    pose = synth.orbit_pose(0.45, 50, -110, (0, 0.05, 0))
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=3, ball_shadow=True, blur_px=0.5,
                            noise_std=0.002, supersample=2)
    return fr, pose, (d_lamp, d_sun), resize_equirect(env, 256, 128) * exp


def _light_ratios(E, directions, truth) -> list[np.ndarray]:
    """(3,) recovered / true +Z irradiance per channel within 12 deg of each direction."""
    from probelit.probe.paper import upward_weights

    d = equirect_directions(256, 128)
    w = upward_weights(256, 128)[..., None]
    return [(w[m] * E.equirect[m]).sum(0) / (w[m] * truth[m]).sum(0)
            for m in (d @ direction > np.cos(np.radians(12)) for direction in directions)]


def test_a_warm_sun_and_a_white_lamp_keep_their_colours(lamp_and_sun):
    """A white lamp high up and a warm low sun both clip in one 8-bit frame: the ball's shadow
    on the paper, read per channel, gives each its own colour, so each gets back its own
    irradiance per channel (a common factor per channel made the lamp yellow and the sun
    white: its blue came out 1.8 x too bright, its red 0.7 x)."""
    fr, pose, directions, truth = lamp_and_sun
    E = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, pose)
    lamp, sun = _light_ratios(E, directions, truth)
    np.testing.assert_allclose(lamp, 1.0, rtol=0.05)
    np.testing.assert_allclose(sun, 1.0, rtol=0.15)


def test_the_ball_shadow_is_read_where_the_ball_was_found(lamp_and_sun):
    """The rig file's ball 3 mm off (3-4 px in the frame): the edge search finds the ball, and
    the paper and the ball's shadow are read with the ball there, not where the rig file says
    (there, the sun's shadow is sampled off its umbra: its blue 11-18 % too bright)."""
    import dataclasses

    fr, pose, directions, truth = lamp_and_sun
    for dm in ((0.003, 0.0, 0.0), (-0.0025, 0.0025, 0.0)):
        probe = dataclasses.replace(RIG.probe, center_m=np.asarray(RIG.probe.center_m) + dm)
        E = capture_environment(decode_8bit(fr.image_bgr), CAM, dataclasses.replace(RIG, probe=probe), pose)
        assert np.linalg.norm(E.observation.offset_px) > 2.5
        lamp, sun = _light_ratios(E, directions, truth)
        np.testing.assert_allclose(lamp, 1.0, rtol=0.05)
        np.testing.assert_allclose(sun, 1.0, rtol=0.1)


def _disc(d: np.ndarray, centre, radius_deg: float) -> np.ndarray:
    c = np.asarray(centre, np.float64)
    return d @ (c / np.linalg.norm(c)) > np.cos(np.radians(radius_deg))


def _clipped_scene(clipped: np.ndarray, true_values):
    """A dim map (0.05) whose ``clipped`` (H, W) texels read 1.0, and its truth, where each
    (mask, value) of ``true_values`` was that bright: (map, truth, upward weights, the +Z
    irradiance the paper sees)."""
    from probelit.probe.paper import upward_weights

    h, w = clipped.shape
    env = np.full((h, w, 3), 0.05, np.float32)
    env[clipped] = 1.0
    true = env.copy()
    for mask, value in true_values:
        true[mask] = value
    wts = upward_weights(w, h)
    return env, true, wts, (wts[..., None] * true).sum((0, 1))


def test_split_at_cores_parts_two_blobs_joined_by_a_neck():
    import cv2

    from probelit.probe.paper import _depth, clipped_components, split_at_cores

    m = np.zeros((64, 256), np.uint8)
    cv2.circle(m, (100, 30), 6, 1, -1)
    cv2.circle(m, (122, 30), 6, 1, -1)
    cv2.line(m, (100, 30), (122, 30), 1, 1)  # a neck one texel wide
    cv2.circle(m, (200, 20), 6, 1, -1)  # and a lone disc
    mask = m.astype(bool)
    n, labels = clipped_components(mask)
    assert n == 2
    idx = np.flatnonzero(mask)
    n2, l2 = split_at_cores(n, labels, _depth(mask, idx), idx)
    assert n2 == 3
    assert l2[30, 100] != l2[30, 122] and l2[30, 100] > 0 and l2[30, 122] > 0
    # each blob's texels are in its own part, and the lone disc stays whole
    assert len(np.unique(l2[25:36, 94:107])) <= 2 and len(np.unique(l2[25:36, 116:129])) <= 2
    assert len(np.unique(l2[14:27, 194:207][mask[14:27, 194:207]])) == 1


def _lamp_on_a_broad_sky(neck: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(64 x 256 masks) a broad clipped sky 28 texels deep, and a lamp 4 texels in radius above
    it, joined to it by a neck a texel wide (or, ``neck=False``, sunk into its edge: a bulge):
    (clipped, lamp, sky)."""
    import cv2

    sky = np.zeros((64, 256), bool)
    sky[30:58, 90:150] = True
    m = np.zeros((64, 256), np.uint8)
    cv2.circle(m, (120, 22 if neck else 28), 4, 1, -1)
    if neck:
        cv2.line(m, (120, 26), (120, 30), 1, 1)
    lamp = m.astype(bool) & ~sky
    return sky | lamp, lamp, sky


def test_split_at_cores_parts_a_lamp_from_a_broad_sky():
    """A lamp joined by a neck to a clipped sky three times its depth is not deep enough to be
    one of the sky's cores (0.45 of its depth), but it is a peak of its own: a blob, split off.
    The same lamp sunk into the sky's edge (no neck) stays part of it."""
    from probelit.probe.paper import _depth, clipped_components, split_at_cores

    for neck in (True, False):
        clipped, lamp, sky = _lamp_on_a_broad_sky(neck)
        n, labels = clipped_components(clipped)
        idx = np.flatnonzero(clipped)
        depth = _depth(clipped, idx)
        assert n == 1
        assert split_at_cores(n, labels, depth, idx, blob_dynamic=1e9)[0] == 1  # the cores alone: one
        for compiled in (True, False):
            n2, l2 = split_at_cores(n, labels, depth, idx, compiled=compiled)
            if neck:
                assert n2 == 2 and len(np.unique(l2[lamp])) == 1 and len(np.unique(l2[36:][sky[36:]])) == 1
                assert l2[22, 120] != l2[44, 120]
            else:
                assert n2 == 1


def test_a_lamp_joined_to_a_broad_sky_keeps_its_light():
    """Priors alone (no shadow seen): split off the sky, the lamp gets its light back (within a
    quarter: the sky's texels nearest the lamp's core go with it) and is the strongest light
    found, where it is. As one region the lamp got 7 % of its light and the strongest light was
    25 deg off, in the sky."""
    from probelit.lighting.estimate import lighting_from_env
    from probelit.probe.paper import recover_clipped_energy

    clipped64, lamp64, sky64 = _lamp_on_a_broad_sky()
    pad = np.zeros((64, 256), bool)
    clipped, lamp, sky = (np.concatenate([a, pad]) for a in (clipped64, lamp64, sky64))
    env, true, wts, paper = _clipped_scene(clipped, ((lamp, 40.0), (sky, 1.6)))
    E_lamp = (wts[lamp][:, None] * true[lamp]).sum(0)
    for compiled in (True, False):
        out, _, _ = recover_clipped_energy(env, np.repeat(clipped[..., None], 3, axis=2), paper, compiled=compiled)
        np.testing.assert_allclose((wts[lamp][:, None] * out[lamp]).sum(0), E_lamp, rtol=0.25)
        lights = lighting_from_env(out).lights
        assert angle_deg(lights[0].direction, equirect_directions(256, 128)[22, 120]) < 3.0


def test_a_lamp_merged_with_the_sun_gets_its_own_energy():
    """A strong lamp and a weaker sun 15 degrees apart, both clipped, one connected clipped
    region through a thin neck of glow: it is split at its cores, each part's light looked up
    in the (here ideal) ball shadow, so the lamp gets its own energy and is the strongest light
    found, where it is (as one region both shared one look between them and the light found
    sat between them)."""
    from probelit.lighting.estimate import lighting_from_env
    from probelit.probe.paper import recover_clipped_energy

    h, w = 128, 256
    d = equirect_directions(w, h)
    el, az = np.radians(55.0), np.radians(30.0)
    d_lamp = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    el2 = el - np.radians(15.0)
    d_sun = np.array([np.cos(el2) * np.cos(az), np.cos(el2) * np.sin(az), np.sin(el2)])
    lamp, sun = _disc(d, d_lamp, 5.0), _disc(d, d_sun, 5.0)
    # a neck of glow along the great circle between them, a texel or two wide
    t = np.linspace(0, 1, 60)[:, None]
    path = d_lamp[None] * (1 - t) + d_sun[None] * t
    path /= np.linalg.norm(path, axis=1, keepdims=True)
    neck = np.zeros((h, w), bool)
    rows = np.clip((np.arccos(path[:, 2]) / np.pi * h).astype(int), 0, h - 1)
    cols = ((np.arctan2(path[:, 1], path[:, 0]) + np.pi) / (2 * np.pi) * w).astype(int) % w
    neck[rows, cols] = True
    clipped = lamp | sun | neck
    env, true, wts, paper = _clipped_scene(clipped, ((lamp, 40.0), (sun, 6.0)))
    E_lamp = (wts[lamp][:, None] * true[lamp]).sum(0)
    E_sun = (wts[sun][:, None] * true[sun]).sum(0)

    def shadow_shares(dirs, parts=None):  # an ideal ball shadow: the lights within 4 degrees
        out = []
        for v in dirs:
            s = np.zeros(3)
            for c, e in ((d_lamp, E_lamp), (d_sun, E_sun)):
                if v @ c > np.cos(np.radians(4.0)):
                    s = s + e / paper
            out.append(s)
        return out

    out, _, _ = recover_clipped_energy(env, np.repeat(clipped[..., None], 3, axis=2), paper,
                                       shadow_shares=shadow_shares)
    got_lamp = (wts[lamp][:, None] * out[lamp]).sum(0)
    np.testing.assert_allclose(got_lamp, E_lamp, rtol=0.15)
    lights = lighting_from_env(out).lights
    assert angle_deg(lights[0].direction, d_lamp) < 2.0


def _irradiance_error(E, env, exp) -> float:
    """Mean relative irradiance error of the environment ``E`` over NORMALS against the truth."""
    out = []
    for n in NORMALS:
        t = synth.irradiance(env, n) * exp
        out.append(np.abs(synth.irradiance(E.equirect, n) - t).mean() / t.mean())
    return float(np.mean(out))


def test_a_compressed_frames_clipped_lamps_are_recovered(lamp_frames):
    """Through JPEG a clipped white lamp reads, say, (255, 247, 238): clipped in red only by the
    clip level alone, so the light the paper says is missing has nowhere to go. The frame is
    read as compressed and the lamp's near-clip channels as clipped: the irradiance error stays
    near the uncompressed frame's; read as uncompressed it is several times larger."""
    clean_err, auto_err, plain_err = [], [], []
    for i, (env, exp, pose, _) in enumerate(lamp_frames):
        # (the benchmark's recipe: the ball's shadow on the paper, the optics' blur)
        fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=i, ball_shadow=True, blur_px=0.5)
        jpeg = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=i, ball_shadow=True, blur_px=0.5,
                                  jpeg_quality=85)
        lin = decode_8bit(jpeg.image_bgr)
        clean = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, pose)
        auto = capture_environment(lin, CAM, RIG, pose)
        plain = capture_environment(lin, CAM, RIG, pose, compressed=False)
        assert auto.meta["compressed"] and not clean.meta["compressed"]
        assert auto.meta["near_clip_fraction"] >= 0.6 > clean.meta["near_clip_fraction"]
        clean_err.append(_irradiance_error(clean, env, exp))
        auto_err.append(_irradiance_error(auto, env, exp))
        plain_err.append(_irradiance_error(plain, env, exp))
    assert np.mean(auto_err) < 1.5 * np.mean(clean_err) + 0.01
    assert np.mean(plain_err) > 3 * np.mean(auto_err)


def test_a_videos_compression_is_decided_once_by_its_first_frames():
    from probelit.probe.capture import CompressionVote

    vote = CompressionVote(frames=3)
    vote.add({"compressed": False, "near_clip_fraction": None})  # nothing saturated: no vote
    assert vote.decision is None and vote.votes == []
    for c in (True, False, True):
        vote.add({"compressed": c, "near_clip_fraction": 0.7 if c else 0.5})
    assert vote.decision is True
    vote.add({"compressed": False, "near_clip_fraction": 0.1})  # decided: later frames do not change it
    assert vote.decision is True and len(vote.votes) == 3


def test_a_sensor_that_clips_under_code_255(lamp_frames):
    """A camera whose lamps clip at code 250 (a tone curve's knee, a video's range): the probe
    finds the clip level from the plateau of the ball's brightest pixels and recovers the
    light as from a camera clipping at 255; at the 255 threshold it would see nothing clipped.
    A frame in which nothing clips keeps the 255 threshold."""
    from probelit.core.color import encode_8bit

    for env, exp, pose, fr in lamp_frames:
        bgr = np.minimum(fr.image_bgr, np.uint8(250))
        auto = capture_environment(decode_8bit(bgr), CAM, RIG, pose)
        at255 = capture_environment(decode_8bit(bgr), CAM, RIG, pose, clip_level=0.999)
        full = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, pose)
        assert abs(auto.meta["clip_level"] - float(decode_8bit(np.full((1, 1, 3), 250, np.uint8))[0, 0, 0])) < 1e-6
        assert auto.clipped.any() and not at255.clipped.any()
        errs = [_irradiance_error(E, env, exp) for E in (auto, at255, full)]
        assert errs[0] < 1.5 * errs[2] + 0.02 and errs[1] > 5 * errs[0]
        dim = fr.linear_rgb * np.float32(0.9 / fr.linear_rgb.max())  # nothing over the clip
        dim = capture_environment(decode_8bit(encode_8bit(dim)), CAM, RIG, pose)
        assert dim.meta["clip_level"] >= 0.999 and not dim.clipped.any()


def test_a_videos_sensor_clip_level_is_kept_once_found_twice():
    from probelit.probe.capture import ClipLevelMemory

    mem = ClipLevelMemory()
    mem.add({"clip_level": 0.999})  # clips at 255: nothing to keep
    mem.add({"clip_level": 0.95597})
    assert mem.level is None
    mem.add({"clip_level": 0.999})  # a frame whose lamps were too small to tell
    mem.add({"clip_level": 0.95597})
    assert mem.level == pytest.approx(0.95597)
    mem.add({"clip_level": 0.87})
    assert mem.level == pytest.approx(0.95597)
    long = ClipLevelMemory(window=5)  # a long session whose frames never agree keeps the last few
    for i in range(50):
        long.add({"clip_level": 0.5 + 0.001 * i})
    assert long.level is None and long.seen == pytest.approx([0.545, 0.546, 0.547, 0.548, 0.549])


@pytest.mark.parametrize("compiled", [True, False])
def test_clipped_depth_px_reads_the_frames_clipped_blob_at_each_texels_position(compiled):
    """The depth of a clipped texel is the distance (frame pixels) from its frame position to
    the nearest pixel under the clip level: a 9 x 9 clipped square centred at frame pixel
    (x 30, y 20), its centre 5 steps deep and its edge pixels 1 (OpenCV's 3 x 3 chamfer: 0.955
    px a step), read through a map whose texels fall at known fractional positions, in a ball
    box that does not start at the frame's origin; texels not marked clipped read 0. The kernel
    and NumPy/OpenCV agree."""
    import cv2

    from probelit.probe.capture import BallSampler, clipped_depth_px
    from probelit.probe.unwrap import EquirectMaps

    frame = np.full((48, 64, 3), 0.2, np.float32)
    frame[16:25, 26:35] = (1.0, 1.0, 0.4)  # clipped in red and green: a pixel clips in any channel
    h, w = 8, 16
    xy = np.full((h, w, 2), 5.0, np.float32)
    xy[0, 0] = (30.0, 20.0)  # the square's centre
    xy[0, 1] = (26.0, 20.0)  # its left edge pixel
    xy[0, 2] = (28.5, 20.0)  # half-way between a 3 px and a 4 px deep pixel
    xy[0, 3] = (30.0, 20.0)  # the centre again, but not marked clipped
    xy[1, 0] = (23.0, 20.0)  # 3 px outside the square
    m1, m2 = cv2.convertMaps(xy, None, cv2.CV_16SC2)
    ones = np.ones((h, w), np.float32)
    maps = EquirectMaps(map_xy=xy, valid=ones > 0, cos_gamma=ones, confidence=ones, density_ref=1.0,
                        box_px=(10, 6, 50, 40))
    clipped = np.zeros((h, w), bool)
    clipped[0, :3] = clipped[1, 0] = True
    depth = clipped_depth_px(frame, BallSampler(maps, m1, m2), clipped, 0.999, 4, compiled=compiled)
    assert depth.shape == (4, w)
    np.testing.assert_allclose(depth[0, :3], np.array([5.0, 1.0, 3.5]) * 0.955, atol=1e-4)
    assert depth[0, 3] == 0.0 and depth[1, 0] == 0.0
    assert not depth[2:].any() and not depth[0, 4:].any()


@pytest.mark.parametrize("compiled", [True, False])
def test_a_blobs_light_goes_to_where_the_frame_saw_its_centre(compiled):
    """A region clipped in all three channels whose frame blob is deepest at one end (the
    lamp, 2.5 px deep; shallower away from it): with the texels' depths given, the light the
    paper says is missing lands round the deep end (its irradiance-weighted direction 1.3 deg
    from it; spread evenly over the region, 6.7 deg). A region under 10 deg elevation keeps
    its texels' weights."""
    from probelit.probe.paper import recover_clipped_energy

    h, w = 128, 256
    d = equirect_directions(w, h)
    el, az = np.radians(40.0), np.radians(30.0)
    centre = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    region = _disc(d, centre, 10.0)
    core = region & (d @ np.array([np.cos(el) * np.cos(az + 0.15), np.cos(el) * np.sin(az + 0.15), np.sin(el)])
                     > np.cos(np.radians(3.0)))
    env, true, wts, paper = _clipped_scene(region, ((core, 80.0),))
    # in the frame a blob 2.5 px deep at the lamp, shallower away from it
    core_dir = (d[core] * wts[core][:, None]).sum(0)
    off_deg = np.degrees(np.arccos(np.clip(d @ (core_dir / np.linalg.norm(core_dir)), -1.0, 1.0)))
    depth = np.where(region, np.clip(2.5 - off_deg / 4.0, 0.2, None), 0.0).astype(np.float32)
    clipped = np.repeat(region[..., None], 3, axis=2)

    def added_direction(out):
        a = wts[region] * (out[region][:, 0] - env[region][:, 0])
        v = (d[region] * a[:, None]).sum(0)
        return v / np.linalg.norm(v)

    with_depth, _, _ = recover_clipped_energy(env, clipped, paper, clip_depth_px=depth[: h // 2], compiled=compiled)
    plain, _, _ = recover_clipped_energy(env, clipped, paper, compiled=compiled)
    for out in (with_depth, plain):
        assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    assert angle_deg(added_direction(with_depth), core_dir) < 3.0
    assert angle_deg(added_direction(plain), core_dir) > 5.5
    low_el = np.radians(6.0)
    low = _disc(d, (np.cos(low_el), 0.0, np.sin(low_el)), 4.0) & (d[..., 2] > 0)
    env, true, wts, paper = _clipped_scene(low, ((low, 30.0),))
    clipped = np.repeat(low[..., None], 3, axis=2)
    depth = np.where(low, np.linspace(0.5, 3.0, w)[None, :], 0.0).astype(np.float32)
    with_depth = recover_clipped_energy(env, clipped, paper, clip_depth_px=depth[: h // 2], compiled=compiled)[0]
    np.testing.assert_array_equal(with_depth, recover_clipped_energy(env, clipped, paper, compiled=compiled)[0])


def test_a_lamp_reflected_near_the_rim_is_found_where_it_is():
    """A lamp at 15 deg elevation seen near the ball's rim, in an 8-bit frame: its clipped blob
    is a few frame pixels wide, but the ball's compression spreads it over a wide patch of the
    map whose middle is not the lamp. The strongest light is found within 1.5 deg of the lamp
    (3.5 deg off with the light spread evenly over the patch)."""
    el, az = np.radians(15.0), np.radians(90.0)
    lamp = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    env = synth.add_lamps(synth.procedural_room_env(256, 128, seed=3), [synth.Lamp(lamp, [3.0, 3.0, 3.0],
                                                                                    np.radians(3.0))])
    exp = synth.auto_exposure(env)
    pose = synth.orbit_pose(0.45, 50, -60, (0, 0.05, 0))
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=exp, seed=1, ball_shadow=True, blur_px=0.5)
    E = capture_environment(decode_8bit(fr.image_bgr), CAM, RIG, pose)
    from probelit.lighting.estimate import lighting_from_env

    assert angle_deg(lighting_from_env(E, work_width=128).lights[0].direction, lamp) < 1.5


def _lamp_beside_sky(d: np.ndarray):
    """The two tests' scene geometry on directions ``d``: a 3 deg lamp and a 25 deg sky disc,
    apart (lamp direction, sky direction, lamp mask, sky mask)."""
    lamp_dir = np.array([0.5, -0.3, 0.81])
    sky_dir = np.array([-0.3, 0.4, 0.866])
    return lamp_dir, sky_dir, _disc(d, lamp_dir, 3.0), _disc(d, sky_dir, 25.0)


def test_over_read_shadows_give_way_broad_regions_first():
    """Two clipped regions, both shadows read: a lamp (a 3 deg disc, 60 x the clip level), its
    share read right, and a broad bright sky (25 deg, 2 x), its share read 40 % too high (a
    soft penumbra overlapped by the lamp's shadow reads too dark). Together they claim more
    than the paper says is missing; the sky gives way, so the lamp keeps its light within 5 %
    (scaled down with the sky alike it kept 0.71 of it) and the map's +Z irradiance still
    equals the paper's."""
    from probelit.probe.paper import recover_clipped_energy

    h, w = 128, 256
    d = equirect_directions(w, h)
    lamp_dir, sky_dir, lamp, sky = _lamp_beside_sky(d)
    clipped = lamp | sky
    env, true, wts, paper = _clipped_scene(clipped, ((lamp, 60.0), (sky, 2.0)))
    E = lambda a, m: float((wts[m] * a[m][:, 0]).sum())  # noqa: E731
    true_share = {"lamp": E(true, lamp) / paper[0], "sky": 1.4 * E(true, sky) / paper[0]}

    def shadow_shares(dirs, parts=None, point_search=None):
        near_lamp = dirs @ (lamp_dir / np.linalg.norm(lamp_dir)) > dirs @ (sky_dir / np.linalg.norm(sky_dir))
        return [np.full(3, true_share["lamp" if k else "sky"]) for k in near_lamp]

    out, _, _ = recover_clipped_energy(env, np.repeat(clipped[..., None], 3, axis=2), paper,
                                       shadow_shares=shadow_shares)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    assert abs(E(out, lamp) / E(true, lamp) - 1.0) < 0.05, E(out, lamp) / E(true, lamp)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_measured_sky_counts_its_unclipped_channels(compiled):
    """A blue sky (a 25 deg disc) clipped in blue only, its red and green under the clip level,
    with a white patch in it (8 deg) clipped in all three; its shadow read right. Beside it a
    white lamp (3 deg, 60 x the clip level) whose shadow is not seen. What the sky adds is its
    share less all it shows, its unclipped red and green included: the lamp keeps its colour
    and its light within 5 % in each channel (taking only the sky's clipped channels off its
    share, the sky took its red and green a second time: the lamp kept 0.42 of its red and 0.22
    of its green), with the kernels and without."""
    from probelit.probe.paper import recover_clipped_energy, upward_weights

    h, w = 128, 256
    d = equirect_directions(w, h)
    lamp_dir, sky_dir, lamp, sky = _lamp_beside_sky(d)
    patch = _disc(d, sky_dir, 8.0)
    wts = upward_weights(w, h)
    true = np.full((h, w, 3), 0.05, np.float32)
    true[sky] = (0.6, 0.8, 2.5)
    true[patch] = (1.3, 1.4, 3.0)
    true[lamp] = 60.0
    env = np.minimum(true, 1.0)  # the frame clips at 1.0
    clipped_rgb = true >= 1.0
    paper = (wts[..., None] * true).sum((0, 1))
    E = lambda a, m: (wts[m][:, None] * a[m]).sum(0)  # noqa: E731  (3,) +Z irradiance of a mask
    sky_share = E(true, sky) / paper

    def shadow_shares(dirs, parts=None, point_search=None):
        return [sky_share if k @ (sky_dir / np.linalg.norm(sky_dir)) > 0.9 else None for k in dirs]

    out, _, _ = recover_clipped_energy(env, clipped_rgb, paper, shadow_shares=shadow_shares, compiled=compiled)
    assert np.allclose((wts[..., None] * out).sum((0, 1)), paper, rtol=1e-4)
    kept = E(out, lamp) / E(true, lamp)
    assert np.all(np.abs(kept - 1.0) < 0.05), kept
    assert np.all(np.abs(E(out, sky) / E(true, sky) - 1.0) < 0.05), E(out, sky) / E(true, sky)
