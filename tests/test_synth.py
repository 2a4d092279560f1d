"""probelit.synth: the synthetic capture checked against analytic ground truth."""

from __future__ import annotations

import types
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from probelit.core.color import decode_8bit, encode_8bit
from probelit.core.envmap import equirect_directions, equirect_solid_angles, read_env
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, Pose
from probelit.synth import (DEFAULT_CAMERA_FILE, DEFAULT_RIG_FILE, Lamp, SynthFrame, add_lamps, auto_exposure,
                            default_camera, default_rig, floor_irradiance, light_switch_sequence, orbit_pose,
                            orbit_sequence, procedural_room_env, random_pose, render_frame, rig_in_view,
                            static_sequence)
from probelit.synth.envs import lamp_share
from probelit.synth.scene import SURFACE_FLOOR, SURFACE_INK, SURFACE_PAPER, INK_ALBEDO
from probelit.synth.measure import edge_refined_corners

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ARUCO = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                cv2.aruco.DetectorParameters())


@pytest.fixture(scope="module")
def room():
    return procedural_room_env(512, 256, seed=0)


def constant_env(rgb, height=128):
    return np.broadcast_to(np.asarray(rgb, np.float32), (height, 2 * height, 3)).copy()


def detect(image_bgr):
    """(4, 2) corners of marker 7 found by OpenCV's ArUco detector (SUBPIX), or None."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = det.detectMarkers(image_bgr)
    if ids is None or 7 not in ids.ravel():
        return None
    return corners[list(ids.ravel()).index(7)][0].astype(np.float64)


# ----------------------------------------------------------------------------------------------
# Defaults


def test_default_rig_matches_shipped_file():
    rig = default_rig()
    doc = yaml.safe_load(DEFAULT_RIG_FILE.read_text())
    assert doc["marker"] == {"family": "aruco", "dictionary": "DICT_4X4_50", "id": 7, "size": 0.10}
    assert rig.marker.family == "aruco" and rig.marker.dictionary == "DICT_4X4_50" and rig.marker.id == 7
    assert rig.marker.size_m == doc["marker"]["size"]
    np.testing.assert_allclose(rig.probe.center_m, doc["probe"]["center"])
    assert rig.probe.radius_m == doc["probe"]["radius"]
    np.testing.assert_allclose(rig.probe.reflectance, [0.8] * 3)
    try:
        from probelit.io.rig_file import load_rig
    except ImportError:
        return  # the rig loader is written elsewhere; the YAML keys are checked above
    loaded = load_rig(DEFAULT_RIG_FILE)
    assert loaded.marker.dictionary == rig.marker.dictionary and loaded.marker.id == rig.marker.id
    assert loaded.marker.size_m == rig.marker.size_m and loaded.probe.radius_m == rig.probe.radius_m
    np.testing.assert_allclose(loaded.probe.center_m, rig.probe.center_m)
    np.testing.assert_allclose(loaded.probe.reflectance, rig.probe.reflectance)


def test_default_camera_matches_shipped_file():
    cam = default_camera()
    fs = cv2.FileStorage(str(DEFAULT_CAMERA_FILE), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    assert int(fs.getNode("image_width").real()) == 640 and int(fs.getNode("image_height").real()) == 480
    fs.release()
    np.testing.assert_allclose(cam.K, K)
    hfov = 2 * np.degrees(np.arctan(cam.width / 2 / cam.fx))
    assert 55 < hfov < 65
    assert 0 < abs(cam.cx - (cam.width - 1) / 2) < 10 and not cam.has_distortion
    half = default_camera(320, 240)
    assert half.width == 320 and abs(half.fx - cam.fx / 2) < 1e-9
    try:
        from probelit.io.camera_file import load_camera
    except ImportError:
        return  # the camera loader is written elsewhere
    loaded = load_camera(DEFAULT_CAMERA_FILE)
    np.testing.assert_allclose(loaded.K, cam.K)
    assert (loaded.width, loaded.height) == (640, 480) and not loaded.has_distortion


# ----------------------------------------------------------------------------------------------
# Geometry


def test_marker_corners_found_where_truth_says(room):
    rng = np.random.default_rng(3)
    cam, rig = default_camera(), default_rig()
    for i in range(3):
        pose = random_pose(rng)
        f = render_frame(cam, rig, pose, room, exposure=auto_exposure(room), seed=i)
        found = detect(f.image_bgr)
        assert found is not None, f"marker not found in frame {i}"
        # ArUco's own corners carry its detector's bias (sRGB edges) but the order is OpenCV's.
        assert np.abs(found - f.truth.corners_px).max() < 1.0
        E = f.truth.irradiance_floor[1] * f.truth.exposure / np.pi
        refined = edge_refined_corners(np.ascontiguousarray(decode_8bit(f.image_bgr)[..., 1]), found,
                                       INK_ALBEDO * E, rig.paper_albedo * E)
        err = np.linalg.norm(refined - f.truth.corners_px, axis=1)
        assert err.max() < 0.3, err


def test_marker_printed_the_right_way_round():
    """Looking straight down with +Y up in the image, the marker image appears unrotated."""
    cam, rig = default_camera(), default_rig()
    pose = Pose.look_at([0, 0, 0.35], [0, 0, 0], up_m=(0, 1, 0))
    f = render_frame(cam, rig, pose, constant_env(1.0), supersample=1)
    c = f.truth.corners_px
    assert c[0, 0] < c[1, 0] and c[0, 1] < c[3, 1]  # top-left is left of top-right and above bottom-left
    cells = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 7, 6, 1) < 128
    x0, y0 = c[0]
    step = (c[1, 0] - c[0, 0]) / 6
    centres = (np.arange(6) + 0.5) * step
    for r in range(6):
        for k in range(6):
            px, py = int(round(x0 + centres[k])), int(round(y0 + centres[r]))
            assert (f.truth.surface[py, px] == SURFACE_INK) == cells[r, k]


def test_distorted_camera_maps_rays_exactly():
    cam0 = default_camera()
    cam = Camera(cam0.K, np.array([-0.25, 0.08, 0.001, -0.0015, 0.0]), cam0.width, cam0.height)
    rig = default_rig()
    pose = orbit_pose(0.42, 55, -110, target_m=(0.04, 0.02, 0.0))
    f = render_frame(cam, rig, pose, constant_env(0.8), supersample=2)
    proj, _ = cv2.projectPoints(np.array([[-0.05, 0.05, 0.0]]), pose.rvec, pose.t, cam.K, cam.dist)
    np.testing.assert_allclose(f.truth.corners_px[0], proj.ravel(), atol=1e-9)
    # Undistorting the frame must give the undistorted camera's view: refine corners there.
    und = cv2.undistort(f.linear_rgb[..., 1], cam.K, cam.dist)
    truth0 = render_frame(cam0, rig, pose, constant_env(0.8), supersample=1).truth.corners_px
    assert np.abs(truth0 - f.truth.corners_px).max() > 2.0  # the distortion is not negligible
    refined = edge_refined_corners(np.ascontiguousarray(und), truth0, INK_ALBEDO * 0.8, rig.paper_albedo * 0.8)
    assert np.linalg.norm(refined - truth0, axis=1).max() < 0.3


def test_distorted_rays_reproject_to_their_pixels():
    from probelit.synth.capture import pixel_rays

    cam0 = default_camera()
    cam = Camera(cam0.K, np.array([-0.3, 0.12, 0.002, -0.001, -0.02]), cam0.width, cam0.height)
    pose = orbit_pose(0.42, 55, -110)
    rng = np.random.default_rng(0)
    xs = rng.uniform(0, cam.width - 1, 2000).astype(np.float32)
    ys = rng.uniform(0, cam.height - 1, 2000).astype(np.float32)
    for c in (cam0, cam):
        d = pixel_rays(c, pose, xs, ys).astype(np.float64)
        X = pose.camera_center_m + 0.5 * d  # points along the rays, in M
        px = cv2.projectPoints(X.reshape(-1, 1, 3), pose.rvec, pose.t, c.K, c.dist)[0].reshape(-1, 2)
        assert np.abs(px - np.stack([xs, ys], -1)).max() < 1e-3


def test_ball_truth_and_mask():
    cam, rig = default_camera(), default_rig()
    pose = orbit_pose(0.45, 50, -100)
    f = render_frame(cam, rig, pose, constant_env(0.5), supersample=1)
    mask = f.truth.ball_mask
    r_eq = np.sqrt(mask.sum() / np.pi)
    assert abs(r_eq - f.truth.probe_radius_px) < 0.5
    # The projected centre lies inside the outline, slightly off its centroid (perspective).
    cy, cx = np.argwhere(mask).mean(axis=0)
    assert np.hypot(cx - f.truth.probe_center_px[0], cy - f.truth.probe_center_px[1]) < 3.0
    # Constant environment: the ball shows reflectance x L everywhere on it.
    assert mask.sum() > 500
    np.testing.assert_allclose(f.linear_rgb[mask], np.full((mask.sum(), 3), 0.8 * 0.5), rtol=1e-5)


def _mirror_point(eye, centre, radius, light_dir, iters=60):
    """The point on the sphere that mirrors ``light_dir`` towards ``eye`` (fixed-point iteration)."""
    n = light_dir + (eye - centre) / np.linalg.norm(eye - centre)
    n /= np.linalg.norm(n)
    for _ in range(iters):
        X = centre + radius * n
        v = (eye - X) / np.linalg.norm(eye - X)  # towards the camera
        n = (v + light_dir) / np.linalg.norm(v + light_dir)
    return centre + radius * n


def test_ball_reflects_the_right_direction():
    cam, rig = default_camera(), default_rig()
    pose = orbit_pose(0.40, 45, -80)
    eye = pose.camera_center_m
    towards_cam = (eye - rig.probe.center_m) / np.linalg.norm(eye - rig.probe.center_m)
    for light in (np.array([0.0, 0.0, 1.0]), towards_cam + np.array([0.5, 0.2, 0.6])):
        light = light / np.linalg.norm(light)
        env = constant_env([0.05, 0.05, 0.05], 256)
        d = equirect_directions(512, 256)
        patch = np.arccos(np.clip(d @ light, -1, 1)) < np.radians(6)
        env[patch] = [0.05, 2.0, 0.05]
        f = render_frame(cam, rig, pose, env, supersample=2)
        g = f.linear_rgb[..., 1] - f.linear_rgb[..., 0]
        g = np.where(f.truth.ball_mask, g, 0)
        ys, xs = np.mgrid[0:cam.height, 0:cam.width]
        centroid = np.array([(g * xs).sum(), (g * ys).sum()]) / g.sum()
        X = _mirror_point(eye, rig.probe.center_m, rig.probe.radius_m, light)
        expect, _ = cv2.projectPoints(X[None], pose.rvec, pose.t, cam.K, cam.dist)
        assert np.linalg.norm(centroid - expect.ravel()) < 1.0
        # The patch's centre pixel shows reflectance x patch radiance.
        px = np.rint(expect.ravel()).astype(int)
        np.testing.assert_allclose(f.linear_rgb[px[1], px[0]], 0.8 * np.array([0.05, 2.0, 0.05]), rtol=0.02)


# ----------------------------------------------------------------------------------------------
# Radiometry


def test_paper_ink_and_floor_levels_under_constant_radiance():
    L = np.array([0.3, 0.5, 0.7])
    cam, rig = default_camera(), default_rig()
    f = render_frame(cam, rig, orbit_pose(0.45, 60, -90), constant_env(L), exposure=1.3, floor_albedo=0.35)
    E = f.truth.irradiance_floor
    np.testing.assert_allclose(E, np.pi * L, rtol=2e-4)  # exact hemisphere sum of the map's pixels
    s = f.truth.surface
    # Interior pixels only (eroded), so that no sub-pixel ray crosses an edge.
    def interior(label):
        return cv2.erode((s == label).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    paper, ink = f.linear_rgb[interior(SURFACE_PAPER)], f.linear_rgb[interior(SURFACE_INK)]
    assert len(paper) > 1000 and len(ink) > 1000
    np.testing.assert_allclose(paper, np.broadcast_to(1.3 * 0.85 * L, paper.shape), rtol=3e-4)
    np.testing.assert_allclose(ink, np.broadcast_to(1.3 * INK_ALBEDO * L, ink.shape), rtol=3e-4)
    floor = interior(SURFACE_FLOOR)
    np.testing.assert_allclose(f.linear_rgb[floor], 1.3 * f.truth.albedo[floor] * E / np.pi, rtol=1e-4)
    mean_luma = (f.truth.albedo[floor] @ [0.2126, 0.7152, 0.0722]).mean()
    assert abs(mean_luma - 0.35) < 0.05  # the wood's mean albedo is the asked one, mildly textured
    assert 0.02 < (f.truth.albedo[floor][:, 1]).std() / f.truth.albedo[floor][:, 1].mean() < 0.3


def test_clipping_and_srgb_encoding():
    cam, rig = default_camera(320, 240), default_rig()
    pose = orbit_pose(0.45, 60, -90)
    env = constant_env(0.5)
    for exposure in (0.9, 3.0):
        f = render_frame(cam, rig, pose, env, exposure=exposure)
        np.testing.assert_array_equal(f.image_bgr, encode_8bit(np.clip(f.linear_rgb, 0, 1)))
        paper = cv2.erode((f.truth.surface == SURFACE_PAPER).astype(np.uint8), np.ones((5, 5))).astype(bool)
        level = exposure * 0.85 * 0.5
        assert np.allclose(f.linear_rgb[paper], level, rtol=1e-4)  # unclipped, even above 1
        expect_code = 255 if level >= 1 else int(255 * (1.055 * level ** (1 / 2.4) - 0.055) + 0.5)
        assert np.all(f.image_bgr[paper] == expect_code)


def test_noise_blur_and_jpeg():
    cam, rig = default_camera(320, 240), default_rig()
    pose = orbit_pose(0.45, 60, -90)
    env = constant_env(0.5)
    clean = render_frame(cam, rig, pose, env)
    noisy = render_frame(cam, rig, pose, env, noise_std=0.02, seed=1)
    paper = cv2.erode((clean.truth.surface == SURFACE_PAPER).astype(np.uint8), np.ones((5, 5))).astype(bool)
    resid = decode_8bit(noisy.image_bgr)[paper] - noisy.linear_rgb[paper]
    assert abs(resid.std() - 0.02) < 0.003  # noise_std is in linear camera units
    blurred = render_frame(cam, rig, pose, env, blur_px=1.5)
    assert blurred.linear_rgb[..., 1].std() < clean.linear_rgb[..., 1].std()
    np.testing.assert_allclose(blurred.linear_rgb.mean(), clean.linear_rgb.mean(), rtol=0.01)
    jpg = render_frame(cam, rig, pose, env, jpeg_quality=70)
    diff = np.abs(jpg.image_bgr.astype(int) - clean.image_bgr.astype(int))
    assert 0 < diff.mean() < 4


def test_bad_inputs_raise_probelit_error():
    cam, rig = default_camera(160, 120), default_rig()
    with pytest.raises(ProbelitError):
        render_frame(cam, rig, orbit_pose(0.4, 50, 0), np.zeros((10, 10, 3)))
    with pytest.raises(ProbelitError):
        render_frame(cam, rig, Pose.look_at([0, 0, -0.3], [0, 0, 0]), constant_env(1.0, 16))
    with pytest.raises(ProbelitError):
        render_frame(cam, rig, orbit_pose(0.4, 50, 0), constant_env(1.0, 16), supersample=0)


# ----------------------------------------------------------------------------------------------
# Environments


def test_add_lamps_adds_exact_irradiance():
    h, w = 128, 256
    omega = equirect_solid_angles(w, h).astype(np.float64)
    base = constant_env(0.2, h)
    for radius in (0.08, 0.002):  # a disc, and one far smaller than a pixel
        lamp = Lamp(direction=[0.3, -0.5, 0.8], irradiance=[5.0, 4.0, 3.0], angular_radius_rad=radius)
        out = add_lamps(base, [lamp])
        added = out.astype(np.float64) - base
        np.testing.assert_allclose(np.einsum("hw,hwc->c", omega, added), [5.0, 4.0, 3.0], rtol=1e-5)
        d = equirect_directions(w, h).astype(np.float64)
        centroid = np.einsum("hw,hwk->k", added[..., 0] * omega, d)
        centroid /= np.linalg.norm(centroid)
        assert np.degrees(np.arccos(centroid @ lamp.direction)) < 1.0
        # A distant lamp lights the floor by its irradiance times the cosine of its zenith angle.
        np.testing.assert_allclose(floor_irradiance(out) - floor_irradiance(base),
                                   lamp.irradiance * lamp.direction[2], rtol=0.02)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_procedural_room_lamps_clip_and_carry_most_light(seed):
    env = procedural_room_env(256, 128, seed=seed)
    assert env.shape == (128, 256, 3) and env.dtype == np.float32 and np.all(env >= 0)
    exposure = auto_exposure(env)
    assert abs(exposure - 1.0) < 1e-6
    assert env.max() * exposure > 20  # lamps far above the clip level
    share = lamp_share(env, exposure=exposure)
    assert 0.6 <= share <= 0.85, share
    # The room itself (walls, ceiling) does not clip at that exposure, except the lamps and window.
    d = equirect_directions(256, 128)
    walls = (np.abs(d[..., 2]) < 0.3)
    assert np.median(env[walls].max(axis=1)) < 0.8


def test_room_frame_looks_like_a_real_exposure(room):
    cam, rig = default_camera(), default_rig()
    f = render_frame(cam, rig, orbit_pose(0.45, 55, -100), room, exposure=auto_exposure(room))
    paper = cv2.erode((f.truth.surface == SURFACE_PAPER).astype(np.uint8), np.ones((5, 5))).astype(bool)
    codes = f.image_bgr[paper].max(axis=1)
    assert 200 <= np.median(codes) <= 230
    assert np.any(f.image_bgr[f.truth.ball_mask] == 255)  # lamps clip on the ball
    assert detect(f.image_bgr) is not None


# ----------------------------------------------------------------------------------------------
# Poses and sequences


def test_random_pose_keeps_rig_in_view():
    rng = np.random.default_rng(0)
    cam, rig = default_camera(), default_rig()
    for _ in range(20):
        pose = random_pose(rng)
        assert rig_in_view(cam, rig, pose)
        eye = pose.camera_center_m
        dist = np.linalg.norm(eye[:2] - rig.probe.center_m[:2] * 0.35)
        assert 0.3 < np.linalg.norm(eye) < 0.66
        elev = np.degrees(np.arctan2(eye[2], dist))
        assert 25 < elev < 75
        assert np.allclose(pose.R @ pose.R.T, np.eye(3), atol=1e-9)


def test_sequences_are_lazy_and_consistent(room):
    cam = default_camera(320, 240)
    gen = orbit_sequence(4, room, camera=cam, supersample=1)
    assert isinstance(gen, types.GeneratorType)
    frames = list(gen)
    assert all(isinstance(f, SynthFrame) for f in frames)
    eyes = np.array([f.truth.pose.camera_center_m for f in frames])
    steps = np.linalg.norm(np.diff(eyes, axis=0), axis=1)
    assert np.all(steps > 0.005) and np.all(steps < 0.2)
    pose = frames[0].truth.pose
    stat = list(static_sequence(2, pose, room, camera=cam, supersample=1, noise_std=0.01))
    assert np.allclose(stat[0].truth.pose.t, stat[1].truth.pose.t)
    assert not np.array_equal(stat[0].image_bgr, stat[1].image_bgr)  # noise differs
    sw = list(light_switch_sequence(3, 2, pose, room, camera=cam, supersample=1))
    assert sw[0].truth.env is sw[1].truth.env
    assert np.all(sw[2].truth.irradiance_floor > 1.5 * sw[1].truth.irradiance_floor)
    assert sw[2].truth.exposure == sw[0].truth.exposure
    paper = sw[0].truth.surface == SURFACE_PAPER
    assert sw[2].linear_rgb[paper].mean() > 1.5 * sw[1].linear_rgb[paper].mean()


# ----------------------------------------------------------------------------------------------
# A real HDRI


def test_real_hdri_frame():
    path = DATA / "hdri" / "polyhaven_1k" / "st_fagans_interior_1k.hdr"
    if not path.exists():
        pytest.skip(f"real HDRI not available at {path}")
    env = read_env(path)
    cam, rig = default_camera(), default_rig()
    f = render_frame(cam, rig, orbit_pose(0.45, 50, -100), env, exposure=auto_exposure(env))
    assert np.isfinite(f.linear_rgb).all()
    assert detect(f.image_bgr) is not None
    E = f.truth.irradiance_floor
    paper = cv2.erode((f.truth.surface == SURFACE_PAPER).astype(np.uint8), np.ones((5, 5))).astype(bool)
    np.testing.assert_allclose(f.linear_rgb[paper].mean(axis=0, dtype=np.float64),
                               f.truth.exposure * 0.85 * E / np.pi, rtol=1e-4)


# ----------------------------------------------------------------------------------------------
# The ball's shadow (optional)


def test_ball_shadow_matches_the_analytic_cone():
    """Under constant radiance L a floor point at distance D from the ball's centre loses
    L pi sin^2(a) cos(zenith of the ball), sin a = r / D: shade = 1 - (r / D)^2 (h / D)."""
    from probelit.synth.shadow import ball_shadow_irradiance

    rig = default_rig()
    P, r = rig.probe.center_m, rig.probe.radius_m
    light = ball_shadow_irradiance(constant_env(1.0), rig)
    rho = np.array([0.0, 0.01, 0.02, 0.04, 0.08, 0.2])
    xy = np.stack([P[0] + rho * 0.6, P[1] + rho * 0.8], -1)
    D = np.hypot(rho, P[2])
    expect = 1 - (r / D) ** 2 * (P[2] / D)
    np.testing.assert_allclose(light.at(xy)[:, 1] / np.pi, expect, atol=0.03)
    np.testing.assert_allclose(light.at(np.array([[1.0, 1.0]]))[0], np.pi * np.ones(3), rtol=1e-3)  # off the grid

    cam = default_camera(320, 240)
    pose = orbit_pose(0.4, 60, -90)
    f = render_frame(cam, rig, pose, constant_env(0.5), ball_shadow=True)
    paper = cv2.erode((f.truth.surface == SURFACE_PAPER).astype(np.uint8), np.ones((5, 5))).astype(bool)
    dark = paper & (f.truth.shade < 0.9)
    assert dark.sum() > 20
    np.testing.assert_allclose(f.linear_rgb[dark][:, 1], 0.85 * 0.5 * f.truth.shade[dark], rtol=1e-3)
    lit = paper & (f.truth.shade == 1.0)
    np.testing.assert_allclose(f.linear_rgb[lit][:, 1], np.full(lit.sum(), 0.85 * 0.5), rtol=1e-4)


# ----------------------------------------------------------------------------------------------
# Other marker families


def test_apriltag_marker_is_found():
    from probelit.core.types import MarkerSpec, Rig

    base = default_rig()
    rig = Rig(MarkerSpec("apriltag", "DICT_APRILTAG_36h11", 3, 0.08), base.probe)
    f = render_frame(default_camera(), rig, orbit_pose(0.42, 60, -90), constant_env(0.6))
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11),
                                  cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(f.image_bgr)
    assert ids is not None and list(ids.ravel()) == [3]
    assert np.abs(corners[0][0] - f.truth.corners_px).max() < 1.0


def test_artoolkit_marker_is_found():
    patt = DATA / "markers" / "artoolkit" / "patt.hiro"
    if not patt.exists():
        pytest.skip(f"ARToolKit template not available at {patt}")
    artoolkit = pytest.importorskip("probelit.tracking.artoolkit")
    from probelit.core.types import MarkerSpec, Rig

    rig = Rig(MarkerSpec("artoolkit", None, None, 0.08, patt), default_rig().probe)
    f = render_frame(default_camera(), rig, orbit_pose(0.42, 60, -90), constant_env(0.6))
    quad, confidence = artoolkit.detect_artoolkit_marker(f.image_bgr, artoolkit.read_pattern(patt))
    assert confidence > 0.7
    assert np.abs(quad - f.truth.corners_px).max() < 0.5  # same corner order: the template's top-left first


# ----------------------------------------------------------------------------------------------
# Anti-aliasing and determinism


def test_supersampling_gives_the_ball_its_exact_area():
    """Over white paper, the pixel coverage of a dark ball sums to the area of its exact
    perspective outline (to 0.5 %); without supersampling the rim is hard."""
    from probelit.core.types import ProbeSpec, Rig

    base = default_rig()
    rig = Rig(base.marker, ProbeSpec(base.probe.center_m, base.probe.radius_m, reflectance=0.1))
    cam = default_camera(320, 240)
    pose = orbit_pose(0.30, 60, -90, target_m=(0.0, 0.08, 0.0))
    f = render_frame(cam, rig, pose, constant_env(1.0), supersample=3)
    ring = cv2.dilate(f.truth.ball_mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert np.all(f.truth.surface[ring & ~f.truth.ball_mask] == SURFACE_PAPER)
    coverage = (0.85 - f.linear_rgb[ring][:, 1]) / (0.85 - 0.1)
    outline = f.truth.probe_outline_px
    x, y = outline[:, 0], outline[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert abs(coverage.sum() / area - 1) < 0.005
    partial = (coverage > 0.05) & (coverage < 0.95)
    assert partial.sum() > 0.5 * 2 * np.pi * f.truth.probe_radius_px  # an anti-aliased rim
    hard = render_frame(cam, rig, pose, constant_env(1.0), supersample=1)
    hc = (0.85 - hard.linear_rgb[ring][:, 1]) / (0.85 - 0.1)
    assert np.all((hc < 1e-4) | (hc > 1 - 1e-4))


def test_same_seed_same_frame():
    cam, rig = default_camera(160, 120), default_rig()
    pose = orbit_pose(0.45, 55, -100)
    env = procedural_room_env(128, 64, seed=1)
    a = render_frame(cam, rig, pose, env, noise_std=0.01, seed=5)
    b = render_frame(cam, rig, pose, env, noise_std=0.01, seed=5)
    c = render_frame(cam, rig, pose, env, noise_std=0.01, seed=6, floor_seed=5)
    np.testing.assert_array_equal(a.image_bgr, b.image_bgr)
    np.testing.assert_array_equal(a.linear_rgb, b.linear_rgb)
    assert not np.array_equal(a.image_bgr, c.image_bgr)
    np.testing.assert_allclose(a.linear_rgb.mean(), c.linear_rgb.mean(), rtol=0.01)  # same scene, other jitter


def test_paper_holds_the_marker_and_the_ball_footprint():
    from probelit.synth.scene import paper_for_rig

    rig = default_rig()
    paper = paper_for_rig(rig)
    np.testing.assert_allclose(sorted(2 * paper.half_size_m), [0.210, 0.297])
    s = rig.marker.size_m / 2 + 0.01  # the marker with a white margin
    a = np.linspace(0, 2 * np.pi, 64)
    footprint = rig.probe.center_m[:2] + rig.probe.radius_m * np.stack([np.cos(a), np.sin(a)], -1)
    pts = np.vstack([[[-s, -s], [s, -s], [s, s], [-s, s]], footprint])
    assert np.all(paper.contains(pts))
