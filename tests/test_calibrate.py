"""Camera calibration: ChArUco photos against OpenCV's published result, a synthetic chessboard
with known intrinsics, board specs, and the `probelit calibrate` command."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import shared_path
from probelit.apps.cli import main
from probelit.core.errors import ProbelitError
from probelit.core.types import Pose
from probelit.io.camera_file import load_camera
from probelit.tracking.calibration import BoardSpec, calibrate, calibrate_camera, parse_board

CHARUCO = "charuco:5x7:0.04:0.02:DICT_6X6_250"  # aruco_calibration.markdown: -w=5 -h=7 -sl=0.04 -ml=0.02 -d=10


def _charuco_images():
    folder = shared_path("markers", "aruco_opencv", "tutorials", "aruco_calibration", "images")
    return [folder / f"img_{i:02d}.jpg" for i in range(4)]


def test_charuco_photos_agree_with_opencv_result():
    ref = load_camera(shared_path("markers", "aruco_opencv", "samples", "tutorial_camera_charuco.yml"))
    result = calibrate(_charuco_images(), CHARUCO)
    cam = result.camera
    assert len(result.used) == 4 and min(result.corners_per_view) >= 20
    assert abs(cam.fx / ref.fx - 1) < 0.02 and abs(cam.fy / ref.fy - 1) < 0.02
    assert abs(cam.cx - ref.cx) < 5 and abs(cam.cy - ref.cy) < 5
    assert result.rms_px < 0.3
    camera, rms = calibrate_camera(_charuco_images(), parse_board(CHARUCO))
    assert rms == pytest.approx(result.rms_px) and camera.fx == pytest.approx(cam.fx)


def _chessboard_view(K, pose: Pose, cols=9, rows=7, square_px=40, size=(640, 480)):
    """A chessboard of cols x rows squares (square 1 unit = 0.03 m) rendered through K at pose."""
    board = np.full(((rows + 2) * square_px, (cols + 2) * square_px), 255, np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                board[(r + 1) * square_px:(r + 2) * square_px, (c + 1) * square_px:(c + 2) * square_px] = 0
    # Board pixel (u, v) -> board plane point; the first inner corner at the origin.
    s = 0.03 / square_px
    A = np.array([[s, 0, -(2 * square_px - 0.5) * s], [0, s, -(2 * square_px - 0.5) * s], [0, 0, 1]])
    H = K @ np.column_stack([pose.R[:, 0], pose.R[:, 1], pose.t]) @ A
    return cv2.GaussianBlur(cv2.warpPerspective(board, H / H[2, 2], size, flags=cv2.INTER_AREA,
                                                borderValue=255), (0, 0), 0.6)


def test_synthetic_chessboard_recovers_intrinsics():
    K = np.array([[520.0, 0.0, 322.0], [0.0, 518.0, 236.0], [0.0, 0.0, 1.0]])
    centre = np.array([0.105, 0.075, 0.0])  # middle of the 8 x 6 inner corners
    eyes = [[0.1, -0.2, -0.45], [-0.15, 0.1, -0.45], [0.2, 0.15, -0.4], [0.0, 0.25, -0.42],
            [-0.2, -0.15, -0.4], [0.05, 0.0, -0.5]]
    views = []
    for eye in eyes:
        pose = Pose.look_at(centre + np.array(eye), centre, up_m=(0.0, -1.0, 0.0))
        views.append(_chessboard_view(K, pose))
    cam, rms = calibrate_camera(views, BoardSpec("chessboard", 8, 6, 0.03), flags=cv2.CALIB_FIX_K3)
    assert rms < 0.3
    assert abs(cam.fx / 520 - 1) < 0.01 and abs(cam.fy / 518 - 1) < 0.01
    assert abs(cam.cx - 322) < 3 and abs(cam.cy - 236) < 3
    assert np.all(np.abs(cam.dist[:4]) < 0.05)


@pytest.mark.parametrize("text", ["chessboard:9x6", "chessboard:9by6:0.02", "chessboard:1x6:0.02",
                                  "charuco:5x7:0.04:0.05:DICT_6X6_250", "charuco:5x7:0.04:0.02:DICT_NOPE",
                                  "charuco:5x7:0.04:0.02", "charuco:5x7:0.04:0.02:DICT_6X6_250:old",
                                  "circles:4x11:0.02"])
def test_bad_board_specs(text):
    with pytest.raises(ProbelitError):
        parse_board(text)


def test_board_spec_parsing():
    b = parse_board("charuco:5x7:0.04:0.02:DICT_6X6_250:legacy")
    assert (b.kind, b.cols, b.rows, b.square_m, b.marker_m, b.dictionary, b.legacy) == (
        "charuco", 5, 7, 0.04, 0.02, "DICT_6X6_250", True)
    assert parse_board("chessboard:9x6:0.025") == BoardSpec("chessboard", 9, 6, 0.025)


def test_too_few_views(tmp_path):
    blank = np.full((480, 640), 200, np.uint8)
    with pytest.raises(ProbelitError, match="found in 0 of 3"):
        calibrate_camera([blank] * 3, "chessboard:9x6:0.025")


def test_cli_calibrate(tmp_path, capsys):
    out = tmp_path / "cam.yml"
    rc = main(["calibrate", *map(str, _charuco_images()), "--board", CHARUCO, "-o", str(out)])
    assert rc == 0
    cam = load_camera(out)
    assert (cam.width, cam.height) == (640, 480) and 440 < cam.fx < 475
    assert "RMS reprojection error" in capsys.readouterr().out
    assert main(["calibrate", str(tmp_path / "none.jpg"), "--board", CHARUCO, "-o", str(out)]) == 2
    assert main(["calibrate", *map(str, _charuco_images()), "--board", "charuco:5x7", "-o", str(out)]) == 2
