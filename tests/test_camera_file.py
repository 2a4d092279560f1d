"""Camera files: OpenCV YAML/JSON round trips, ARToolKit camera_para.dat, errors."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from conftest import shared_path
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera
from probelit.io.camera_file import (artoolkit_ideal_to_observed, artoolkit_to_opencv, camera_for_frame,
                                     load_camera, save_camera)


def _camera() -> Camera:
    K = np.array([[612.5, 0.0, 318.2], [0.0, 611.0, 241.7], [0.0, 0.0, 1.0]])
    return Camera(K, np.array([0.11, -0.25, 0.001, -0.002, 0.07]), 640, 480)


@pytest.mark.parametrize("suffix", [".yml", ".yaml", ".json"])
def test_round_trip(tmp_path, suffix):
    cam = _camera()
    path = tmp_path / f"cam{suffix}"
    save_camera(path, cam)
    back = load_camera(path)
    np.testing.assert_allclose(back.K, cam.K, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.dist, cam.dist, rtol=0, atol=1e-12)
    assert (back.width, back.height) == (640, 480)


def test_reads_opencv_sample():
    cam = load_camera(shared_path("markers", "aruco_opencv", "samples", "tutorial_camera_charuco.yml"))
    assert (cam.width, cam.height) == (640, 480)
    assert cam.fx == pytest.approx(452.51072219637672)
    assert cam.cy == pytest.approx(277.75155919135995)
    assert cam.dist.shape == (5,) and cam.dist[4] == pytest.approx(2.9542589406810080)


def test_plain_yaml_and_json_lists(tmp_path):
    (tmp_path / "a.yml").write_text(
        "camera_matrix: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n"
        "distortion_coefficients: [0.1, 0.0, 0.0, 0.0]\nimage_width: 640\nimage_height: 480\n")
    (tmp_path / "b.json").write_text(
        '{"camera_matrix": [500, 0, 320, 0, 500, 240, 0, 0, 1], "distortion_coefficients": [[0.1, 0, 0, 0, 0]],'
        ' "image_width": 640, "image_height": 480}')
    for name in ("a.yml", "b.json"):
        cam = load_camera(tmp_path / name)
        assert cam.fx == 500 and cam.cx == 320 and cam.dist[0] == pytest.approx(0.1)


@pytest.mark.parametrize("text, needle", [
    ("%YAML:1.0\nimage_width: 640\nimage_height: 480\n", "camera_matrix"),
    ("camera_matrix: [[1, 0, 0], [0, 1, 0]]\ndistortion_coefficients: [0, 0, 0, 0]\n"
     "image_width: 640\nimage_height: 480\n", "3x3"),
    ("camera_matrix: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\ndistortion_coefficients: [0, 0, 0]\n"
     "image_width: 640\nimage_height: 480\n", "distortion_coefficients"),
    ("camera_matrix: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\ndistortion_coefficients: [0, 0, 0, 0]\n"
     "image_width: -640\nimage_height: 480\n", "image size"),
    ("camera_matrix: [[-500, 0, 320], [0, 500, 240], [0, 0, 1]]\ndistortion_coefficients: [0, 0, 0, 0]\n"
     "image_width: 640\nimage_height: 480\n", "intrinsic"),
    ("just: [unbalanced\n", "not readable"),
    ("- a list\n- not a mapping\n", "mapping"),
])
def test_bad_files_name_the_file_and_field(tmp_path, text, needle):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(ProbelitError) as err:
        load_camera(path)
    msg = str(err.value)
    assert str(path) in msg and needle in msg and "\n" not in msg


def test_missing_file(tmp_path):
    with pytest.raises(ProbelitError, match="not found"):
        load_camera(tmp_path / "nope.yml")


def test_wrong_size_dat(tmp_path):
    path = tmp_path / "camera_para.dat"
    path.write_bytes(b"\x00" * 100)
    with pytest.raises(ProbelitError, match="136 bytes"):
        load_camera(path)


def test_artoolkit_file_matches_artoolkit_projection():
    """The fitted OpenCV camera reproduces ARToolKit's ideal->observed mapping over the frame."""
    path = shared_path("markers", "artoolkit", "camera_para.dat")
    raw = path.read_bytes()
    xsize, ysize = struct.unpack(">2i", raw[:8])
    vals = np.array(struct.unpack(">16d", raw[8:]))
    mat, dist_factor = vals[:12].reshape(3, 4), vals[12:]
    cam = load_camera(path)
    assert (cam.width, cam.height) == (xsize, ysize) == (640, 480)
    _, worst = artoolkit_to_opencv(mat, dist_factor, xsize, ysize)
    assert worst < 0.5
    # Random rays inside the frame: ARToolKit's observed pixel vs OpenCV's projection.
    rng = np.random.default_rng(3)
    uv_ideal = rng.uniform([0, 0], [xsize, ysize], (200, 2))
    rays = np.linalg.solve(mat[:, :3], np.vstack([uv_ideal.T, np.ones(200)])).T
    proj, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist)
    observed = artoolkit_ideal_to_observed(uv_ideal, dist_factor)
    assert np.max(np.linalg.norm(proj.reshape(-1, 2) - observed, axis=1)) < 0.5
    # Barrel distortion (ARToolKit f > 0) comes out as a negative k1.
    assert cam.dist[0] < 0


def test_artoolkit_ideal_to_observed_formula():
    uv = np.array([[318.5, 263.5], [418.5, 263.5]])
    out = artoolkit_ideal_to_observed(uv, np.array([318.5, 263.5, 26.2, 1.0]))
    np.testing.assert_allclose(out[0], [318.5, 263.5])
    np.testing.assert_allclose(out[1], [318.5 + 100 * (1 - 26.2e-8 * 1e4), 263.5])


def test_camera_for_frame_rescales():
    cam = _camera()
    half = camera_for_frame(cam, 320, 240)
    assert half.fx == pytest.approx(cam.fx / 2) and half.cx == pytest.approx((cam.cx + 0.5) / 2 - 0.5)
    np.testing.assert_array_equal(half.dist, cam.dist)
    assert camera_for_frame(cam, 640, 480) is cam
