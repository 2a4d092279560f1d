"""The conventions of CONVENTIONS.md, stated once in probelit.core, checked once here."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from probelit.core.color import decode_8bit, encode_8bit, linear_to_srgb, srgb_to_linear
from probelit.core.envmap import (direction_to_equirect_px, equirect_directions,
                                  equirect_solid_angles, sample_equirect)
from probelit.core.frames import marker_object_points, model_to_marker
from probelit.core.sh import project_sh, sh_basis, sh_irradiance
from probelit.core.types import Camera, Pose


def test_equirect_layout_matches_conventions():
    W, H = 64, 32
    d = equirect_directions(W, H)
    # top row looks at the zenith, bottom row at the nadir
    assert d[0, :, 2].min() > 0.99 and d[-1, :, 2].max() < -0.99
    # theta = pi (row + 0.5) / H, phi = 2 pi (col + 0.5) / W - pi
    row, col = 10, 50
    theta = np.pi * (row + 0.5) / H
    phi = 2 * np.pi * (col + 0.5) / W - np.pi
    expect = [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    np.testing.assert_allclose(d[row, col], expect, atol=1e-6)
    # the middle column (phi ~ 0) of the horizon row looks along +X, a quarter further along +Y
    np.testing.assert_allclose(d[H // 2, W // 2], [1, 0, 0], atol=0.1)
    np.testing.assert_allclose(d[H // 2, 3 * W // 4], [0, 1, 0], atol=0.1)


def test_solid_angles_sum_to_sphere():
    assert equirect_solid_angles(128, 64).sum() == pytest.approx(4 * np.pi, rel=1e-5)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, np.pi - 0.05), st.floats(-np.pi + 0.01, np.pi - 0.01))
def test_direction_to_pixel_inverts_pixel_to_direction(theta, phi):
    W, H = 256, 128
    d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    col, row = direction_to_equirect_px(d, W, H)
    assert float(row) == pytest.approx(theta * H / np.pi - 0.5, abs=1e-3)
    assert float(col) == pytest.approx((phi + np.pi) * W / (2 * np.pi) - 0.5, abs=1e-3)


def test_sample_equirect_returns_the_texel_along_its_direction():
    rng = np.random.default_rng(0)
    env = rng.random((32, 64, 3)).astype(np.float32)
    d = equirect_directions(64, 32)
    np.testing.assert_allclose(sample_equirect(env, d), env, atol=1e-5)


def test_sh_basis_is_orthonormal():
    W, H = 512, 256
    d = equirect_directions(W, H).reshape(-1, 3)
    w = equirect_solid_angles(W, H).reshape(-1)
    Y = sh_basis(d)
    gram = (Y * w[:, None]).T @ Y
    np.testing.assert_allclose(gram, np.eye(9), atol=2e-3)


def test_sh_irradiance_of_constant_and_of_a_cosine_lobe():
    W, H = 512, 256
    d = equirect_directions(W, H)
    w = equirect_solid_angles(W, H)
    # constant radiance L gives E = pi L for any normal
    L = np.full((H, W, 3), 0.7, np.float32)
    E = sh_irradiance(project_sh(L, d, w), np.array([[0, 0, 1.0], [1.0, 0, 0]]))
    np.testing.assert_allclose(E, np.pi * 0.7, rtol=2e-3)
    # radiance max(z, 0): E(+Z) = integral of cos^2 over the hemisphere = 2 pi / 3 (SH9 is exact
    # to ~1 % for this clamped-cosine lobe)
    L = np.repeat(np.maximum(d[..., 2:3], 0), 3, axis=2)
    E = sh_irradiance(project_sh(L, d, w), np.array([0, 0, 1.0]))
    np.testing.assert_allclose(E, 2 * np.pi / 3, rtol=0.02)


def test_srgb_round_trip_and_8bit_decoding():
    v = np.linspace(0, 1, 101, dtype=np.float32)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(v)), v, atol=1e-5)
    assert srgb_to_linear(np.float32(1.0)) == pytest.approx(1.0)
    frame = np.zeros((1, 2, 3), np.uint8)
    frame[0, 0] = (0, 0, 255)  # BGR red at the clip level
    frame[0, 1] = (188, 188, 188)
    lin = decode_8bit(frame)
    np.testing.assert_allclose(lin[0, 0], [1, 0, 0], atol=1e-6)
    assert lin[0, 1, 0] == pytest.approx(0.5, abs=0.01)  # sRGB 188 is about half the clip level
    np.testing.assert_array_equal(encode_8bit(lin), frame)


def test_marker_corners_project_in_aruco_order():
    # camera straight above the marker, image-up along +Y: TL corner lands top-left in the image
    pose = Pose.look_at([0, 0, 0.5], [0, 0, 0], up_m=[0, 1, 0])
    cam = Camera.from_fov(640, 480, 60)
    px, _ = cv2.projectPoints(marker_object_points(0.1), pose.rvec, pose.t, cam.K, cam.dist)
    px = px.reshape(4, 2)
    tl, tr, br, bl = px
    assert tl[0] < tr[0] and tl[1] < bl[1]  # TL left of TR, above BL
    assert br[0] > bl[0] and br[1] > tr[1]
    np.testing.assert_allclose(px.mean(0), [cam.cx, cam.cy], atol=1e-6)


def test_pose_look_at_and_inverse():
    pose = Pose.look_at([0.3, -0.2, 0.4], [0, 0, 0])
    np.testing.assert_allclose(pose.camera_center_m, [0.3, -0.2, 0.4], atol=1e-12)
    np.testing.assert_allclose(pose.to_camera(np.zeros(3))[:2], 0, atol=1e-12)
    assert pose.to_camera(np.zeros(3))[2] > 0
    np.testing.assert_allclose(pose.matrix @ pose.inverse_matrix(), np.eye(4), atol=1e-12)
    # the floor's up direction points up in the image (negative camera y)
    assert (pose.R @ np.array([0, 0, 1.0]))[1] < 0


def test_camera_scaling_keeps_pixel_centres():
    cam = Camera(np.array([[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]]), np.zeros(5), 640, 480)
    half = cam.scaled_to(320, 240)
    assert half.fx == 250 and half.cx == pytest.approx(159.5) and half.cy == pytest.approx(119.5)


def test_gltf_y_up_enters_marker_frame_as_z_up():
    T = model_to_marker("y")
    np.testing.assert_allclose(T[:3, :3] @ [0, 1, 0], [0, 0, 1])  # +Y up becomes +Z
    np.testing.assert_allclose(T[:3, :3] @ [1, 2, 3], [1, -3, 2])  # (x, y, z) -> (x, -z, y)
    T = model_to_marker("z", scale=2, yaw_deg=90, offset_m=(0.1, 0, 0))
    np.testing.assert_allclose(T @ [1, 0, 0, 1], [0.1, 2, 0, 1], atol=1e-12)


def test_sample_equirect_takes_long_flat_direction_lists():
    rng = np.random.default_rng(1)
    env = rng.random((16, 32, 3)).astype(np.float32)
    d = np.tile(equirect_directions(32, 16).reshape(-1, 3), (80, 1))  # 40960 directions, 1-D
    np.testing.assert_allclose(sample_equirect(env, d), np.tile(env.reshape(-1, 3), (80, 1)), atol=1e-5)
