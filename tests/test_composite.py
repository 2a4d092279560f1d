"""Differential compositing: the frame is untouched outside the object and its shadow, the
shadow multiplies the real floor by the ratio, the object layer is blended over."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from probelit.composite import Compositor, pixel_rays
from probelit.core.color import decode_8bit, encode_8bit
from probelit.core.types import Camera, Pose
from probelit.lighting.types import Light, Lighting
from probelit.render.floor_shadow import FloorShadowCaster

pytestmark = pytest.mark.gl

SIDE = 0.06


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def scene():
    camera = Camera.from_fov(320, 240, 60)
    pose = Pose.look_at([0.25, -0.3, 0.3], [0.0, 0.0, 0.02])
    box = trimesh.creation.box((SIDE, SIDE, SIDE))
    box.apply_translation((0, 0, SIDE / 2))
    caster = FloorShadowCaster(resolution=256, ambient_grid=6)
    caster.set_model(box.triangles)
    sh = np.zeros((9, 3))
    sh[0] = 0.25 / np.pi / 0.282095
    shadow = caster.build(Lighting(sh=sh, lights=[Light(unit([0.4, 0.3, 1]), [1.0, 0.9, 0.8], 0.01, 0.05)],
                                   sh_ambient=sh))
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (camera.height, camera.width, 3), dtype=np.uint8)  # every code
    return camera, pose, shadow, frame, Compositor(camera)


def floor_ratio_per_pixel(camera, pose, shadow) -> np.ndarray:
    """(H, W, 3) the ratio at the floor point each pixel sees (1 where it sees no floor)."""
    xy = pixel_rays(camera)
    d = np.concatenate([xy, np.ones(xy.shape[:2] + (1,), np.float32)], -1) @ pose.R  # C -> M
    eye = pose.camera_center_m
    t = -eye[2] / d[..., 2]
    hit = eye[:2] + d[..., :2] * t[..., None]
    r = shadow.sample(hit)
    r[t <= 0] = 1.0
    return r


def test_pixel_rays_round_trip_through_opencv_projection():
    cam = Camera(np.array([[300.0, 0, 161], [0, 310.0, 118], [0, 0, 1]]), np.array([-0.25, 0.08, 0.001, -0.002, 0]),
                 320, 240)
    xy = pixel_rays(cam)
    pts = np.concatenate([xy.reshape(-1, 2), np.ones((xy.shape[0] * xy.shape[1], 1))], 1)
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    u, v = np.meshgrid(np.arange(320), np.arange(240))
    err = np.abs(uv.reshape(240, 320, 2) - np.stack([u, v], -1))
    assert np.percentile(err, 99) < 0.05


def test_outside_object_and_shadow_the_frame_is_bit_exact(scene):
    camera, pose, shadow, frame, comp = scene
    layer = np.zeros((camera.height, camera.width, 4), np.float32)
    layer[20:60, 30:90] = (0.2, 0.3, 0.4, 1.0)
    layer[60, 30:90] = (0.1, 0.15, 0.2, 0.5)  # an anti-aliased edge
    out = comp.composite(frame, pose, layer, shadow)
    untouched = np.all(floor_ratio_per_pixel(camera, pose, shadow) == 1.0, -1) & (layer[..., 3] == 0)
    assert untouched.mean() > 0.5
    assert np.array_equal(out[untouched], frame[untouched])
    # No object, no shadow, no pose: the frame itself.
    assert np.array_equal(comp.composite(frame, pose, None, None), frame)
    assert np.array_equal(comp.composite(frame, None, layer, shadow), frame)


def test_shadow_multiplies_the_real_floor_by_the_ratio(scene):
    camera, pose, shadow, frame, comp = scene
    out = comp.composite(frame, pose, None, shadow)
    ratio = floor_ratio_per_pixel(camera, pose, shadow)
    shaded = np.any(ratio < 0.98, -1)
    assert shaded.sum() > 500
    expected = encode_8bit(decode_8bit(frame) * ratio)
    diff = np.abs(out.astype(int) - expected.astype(int))[shaded]
    # Same floor texture, darker by the ratio; bilinear look-ups differ by a hair.
    assert np.mean(diff <= 1) > 0.99 and diff.max() <= 3
    # The frame's own colour stays: out / in in linear is the ratio, not a grey overlay.
    lin_in, lin_out = decode_8bit(frame)[shaded], decode_8bit(out)[shaded]
    ok = lin_in.min(1) > 0.2
    est = lin_out[ok] / lin_in[ok]
    assert np.median(np.abs(est - ratio[shaded][ok])) < 0.01


def test_umbra_lands_where_the_geometry_projects(scene):
    camera, pose, shadow, frame, comp = scene
    # Under a light of no extent and no ambient the footprint is black, beside it not.
    box = trimesh.creation.box((SIDE, SIDE, SIDE))
    box.apply_translation((0, 0, SIDE / 2))
    caster = FloorShadowCaster(resolution=256, ambient_grid=0)
    caster.set_model(box.triangles)
    s = caster.build(Lighting(sh=np.zeros((9, 3)), lights=[Light([0, 0, 1], [1, 1, 1], 0.0, 0.0)],
                              sh_ambient=np.zeros((9, 3))))
    white = np.full_like(frame, 200)
    out = comp.composite(white, pose, None, s)
    pts = np.array([[0, 0, 0], [SIDE * 0.4, SIDE * 0.4, 0], [SIDE * 0.9, 0, 0], [0, -SIDE * 0.9, 0]], np.float64)
    uv, _ = cv2.projectPoints(pts, pose.rvec, pose.t, camera.K, camera.dist)
    px = np.round(uv.reshape(-1, 2)).astype(int)
    assert np.all(out[px[0, 1], px[0, 0]] == 0) and np.all(out[px[1, 1], px[1, 0]] == 0)
    assert np.all(out[px[2, 1], px[2, 0]] == 200) and np.all(out[px[3, 1], px[3, 0]] == 200)


def test_object_layer_is_blended_premultiplied_over_the_shadowed_frame(scene):
    camera, pose, shadow, frame, comp = scene
    rng = np.random.default_rng(5)
    layer = np.zeros((camera.height, camera.width, 4), np.float32)
    a = rng.random((camera.height, camera.width)).astype(np.float32)
    rgb = rng.random((camera.height, camera.width, 3)).astype(np.float32) * a[..., None]
    layer[100:200, 100:250, :3] = rgb[100:200, 100:250]
    layer[100:200, 100:250, 3] = a[100:200, 100:250]
    out = comp.composite(frame, pose, layer, shadow)
    ratio = floor_ratio_per_pixel(camera, pose, shadow)
    lin = layer[..., :3] + (1 - layer[..., 3:]) * decode_8bit(frame) * ratio
    expected = encode_8bit(lin)
    m = layer[..., 3] > 0
    diff = np.abs(out.astype(int) - expected.astype(int))[m]
    assert np.mean(diff <= 1) > 0.99 and diff.max() <= 3


def test_the_layer_gain_scales_the_object_and_not_the_shadowed_floor(scene):
    """``layer_gain`` (the frame's exposure over the lighting the layer was rendered with)
    multiplies the object's premultiplied radiance; the frame under it and the shadow ratio
    keep theirs."""
    camera, pose, shadow, frame, comp = scene
    rng = np.random.default_rng(6)
    layer = np.zeros((camera.height, camera.width, 4), np.float32)
    a = rng.random((100, 150)).astype(np.float32)
    layer[100:200, 100:250, :3] = 0.5 * rng.random((100, 150, 3)).astype(np.float32) * a[..., None]
    layer[100:200, 100:250, 3] = a
    out = comp.composite(frame, pose, layer, shadow, layer_gain=0.25)
    ratio = floor_ratio_per_pixel(camera, pose, shadow)
    expected = encode_8bit(0.25 * layer[..., :3] + (1 - layer[..., 3:]) * decode_8bit(frame) * ratio)
    diff = np.abs(out.astype(int) - expected.astype(int))
    assert np.mean(diff <= 1) > 0.99 and diff.max() <= 3
    np.testing.assert_array_equal(comp.composite(frame, pose, layer, shadow, layer_gain=1.0),
                                  comp.composite(frame, pose, layer, shadow))


def test_camera_response_lut_decodes_and_encodes(scene):
    camera, pose, shadow, frame, _ = scene
    lut = (np.arange(256) / 255.0) ** 2.2  # a pure-gamma camera
    comp = Compositor(camera, response=np.repeat(lut[:, None], 3, 1))
    out = comp.composite(frame, pose, None, shadow)
    ratio = floor_ratio_per_pixel(camera, pose, shadow)
    untouched = np.all(ratio == 1.0, -1)
    assert np.array_equal(out[untouched], frame[untouched])
    shaded = np.all(ratio < 0.9, -1) & np.all(ratio > 0.3, -1)
    lin = lut[frame[..., ::-1]] * ratio
    expected = np.round(np.clip(lin, 0, 1) ** (1 / 2.2) * 255)[..., ::-1]
    diff = np.abs(out.astype(int) - expected)[shaded]
    assert shaded.sum() > 100 and np.mean(diff <= 1) > 0.98
    comp.release()


def test_with_the_renderer_and_a_distorted_camera():
    """The renderer's ObjectLayer (distorted like the frame) and the shadow (through the same
    distortion) land where OpenCV projects the object."""
    from probelit.render.model import Model
    from probelit.render.renderer import Renderer

    cam = Camera(np.array([[280.0, 0, 160], [0, 280.0, 120], [0, 0, 1]]), np.array([-0.2, 0.05, 0, 0, 0]), 320, 240)
    pose = Pose.look_at([0.18, -0.22, 0.25], [0.0, 0.0, 0.02])
    sphere = trimesh.creation.icosphere(3, 0.025)
    sphere.apply_translation((0, 0, 0.025))
    model = Model.from_trimesh(sphere)
    sh = np.zeros((9, 3))
    sh[0] = 0.3 / np.pi / 0.282095
    lighting = Lighting(sh=sh, lights=[Light([0, 0, 1], [1.0, 1.0, 1.0], 0.001, 0.0)], sh_ambient=sh)
    r = Renderer(cam, msaa=4, shadow_size=256)
    r.set_model(model)
    r.set_lighting(lighting)
    layer = r.render(pose)
    caster = FloorShadowCaster(resolution=256, ambient_grid=6)
    caster.set_model(model)
    shadow = caster.build(lighting)
    comp = Compositor(cam)
    frame = np.full((240, 320, 3), 180, np.uint8)
    out = comp.composite(frame, pose, layer, shadow)
    alpha = layer.read()[..., 3]
    # The sphere's centre and top are object pixels; outside it the floor is untouched
    # except in the shadow.
    (c, top), _ = cv2.projectPoints(np.array([[0, 0, 0.025], [0, 0, 0.049]]), pose.rvec, pose.t, cam.K, cam.dist)
    for p in (c, top):
        x, y = np.round(p.ravel()).astype(int)
        assert alpha[y, x] > 0.99
    ratio = floor_ratio_per_pixel(cam, pose, shadow)
    untouched = np.all(ratio == 1.0, -1) & (alpha == 0)
    assert untouched.mean() > 0.7 and np.array_equal(out[untouched], frame[untouched])
    # The floor right next to the sphere's contact, on the camera's side, is in its shadow.
    towards_cam = unit(np.r_[pose.camera_center_m[:2], 0]) * 0.012
    (q,), _ = cv2.projectPoints(towards_cam[None], pose.rvec, pose.t, cam.K, cam.dist)
    x, y = np.round(q.ravel()).astype(int)
    if alpha[y, x] == 0:
        assert out[y, x, 0] < 150
    comp.release()
    caster.release()
    r.release()


def test_floor_square_partly_behind_the_camera(scene):
    camera, _, shadow, frame, comp = scene
    # Low over the floor inside the shadow's square, looking along it towards -X.
    pose = Pose.look_at([0.05, 0.0, 0.04], [-1.0, 0.0, 0.0])
    out = comp.composite(frame, pose, None, shadow)
    ratio = floor_ratio_per_pixel(camera, pose, shadow)
    untouched = np.all(ratio == 1.0, -1)
    assert np.array_equal(out[untouched], frame[untouched])
    assert np.any(out != frame)  # the shadow in front of the camera is drawn


def test_real_photo_object_on_its_marker_with_a_contact_shadow():
    """A real photo of ArUco markers: a cube on marker 62 under a fixed lighting. The cube
    covers the marker, the paper beside it darkens keeping its colour, the rest is untouched."""
    from pathlib import Path

    from probelit.apps.pipeline import ARPipeline
    from probelit.core.types import MarkerSpec, ProbeSpec, Rig
    from probelit.render.model import Model
    from probelit.tracking.aruco import detect_aruco_markers

    path = (Path(__file__).resolve().parents[1].parent / "shared" / "data" / "markers" / "aruco_opencv"
            / "tutorials" / "aruco_detection" / "images" / "singlemarkersoriginal.jpg")
    if not path.is_file():
        pytest.skip(f"shared test data not found: {path}")
    frame = cv2.imread(str(path))
    h, w = frame.shape[:2]
    cam = Camera.from_fov(w, h, 60)
    size = 0.05
    rig = Rig(MarkerSpec("aruco", "DICT_6X6_250", 62, size), ProbeSpec([0, 0.1, 0.03], 0.02))
    cube = trimesh.creation.box((0.6 * size, 0.6 * size, 0.6 * size))
    cube.apply_translation((0, 0, 0.3 * size))
    sh = np.zeros((9, 3))
    sh[0] = 0.3 / np.pi / 0.282095
    lighting = Lighting(sh=sh, lights=[Light([0, 0, 1], [0.9, 0.9, 0.9], 0.01, 0.05)], sh_ambient=sh)
    pipe = ARPipeline(cam, rig, Model.from_trimesh(cube), lighting=lighting, hold_frames=0)
    out, info = pipe.process(frame)
    assert info.found and info.composited
    corners = dict(detect_aruco_markers(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), "DICT_6X6_250"))[62]
    cx, cy = np.round(corners.mean(0)).astype(int)
    layer_alpha = pipe.renderer.render(info.pose).read()[..., 3]
    assert layer_alpha[cy, cx] > 0.99  # the cube stands on the marker's centre
    # The paper beside the cube, towards the camera, lies in its contact shadow.
    eye = info.pose.camera_center_m
    toward = np.r_[eye[:2], 0.0] / np.linalg.norm(eye[:2]) * (0.3 * size + 0.004)
    (q,), _ = cv2.projectPoints(toward[None], info.pose.rvec, info.pose.t, cam.K, cam.dist)
    x, y = np.round(q.ravel()).astype(int)
    if layer_alpha[y, x] == 0:
        before, after = decode_8bit(frame[y - 1:y + 2, x - 1:x + 2]), decode_8bit(out[y - 1:y + 2, x - 1:x + 2])
        k = after.mean((0, 1)) / before.mean((0, 1))
        expected = pipe.shadow_caster.shadow.sample(toward[None, :2])[0]
        assert np.all(k < 0.95) and np.allclose(k, expected, atol=0.02)  # same factor in R, G, B
    ratio = floor_ratio_per_pixel(cam, info.pose, pipe.shadow_caster.shadow)
    untouched = np.all(ratio == 1.0, -1) & (layer_alpha == 0)
    assert untouched.mean() > 0.6 and np.array_equal(out[untouched], frame[untouched])
    cv2.imwrite("/tmp/probelit_test_real_composite.png", out)
    pipe.release()


def test_a_coverage_layer_is_resolved_while_compositing_as_on_read():
    """aa='coverage' hands the compositor the one-sample shaded pass and the multisampled
    coverage: compositing with it gives the frame that compositing the layer resolved by the
    renderer's own pass gives (to 1 code), with the silhouette anti-aliased."""
    from probelit.render.model import Model
    from probelit.render.renderer import Renderer

    cam = Camera(np.array([[280.0, 0, 160], [0, 280.0, 120], [0, 0, 1]]), np.zeros(5), 320, 240)
    pose = Pose.look_at([0.18, -0.22, 0.25], [0.0, 0.0, 0.02])
    sphere = trimesh.creation.icosphere(3, 0.025)
    sphere.apply_translation((0, 0, 0.025))
    model = Model.from_trimesh(sphere)
    sh = np.zeros((9, 3))
    sh[0] = 0.5 / 0.282095
    r = Renderer(cam, msaa=4, shadow_size=0, aa="coverage")
    r.set_model(model)
    r.set_lighting(Lighting(sh=sh, lights=[]))
    comp = Compositor(cam)
    frame = np.full((240, 320, 3), 40, np.uint8)
    layer = r.render(pose)
    assert layer.coverage is not None
    fused = comp.composite(frame, pose, layer, None)
    resolved = comp.composite(frame, pose, r.render(pose).resolved(), None)
    assert np.abs(fused.astype(int) - resolved).max() <= 1
    alpha = layer.read()[..., 3]  # (resolves it)
    edge = (alpha > 0.05) & (alpha < 0.95)
    assert edge.sum() > 50 and np.any(fused[edge] != fused[alpha > 0.99][0])
    comp.release()
    r.release()
