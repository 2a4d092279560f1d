"""ArUco and AprilTag detection and pose on real photos (../shared/data/markers)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from conftest import shared_path
from probelit.core.types import Camera, MarkerSpec
from probelit.tracking.aruco import detect_aruco_markers
from probelit.tracking.detect import detect_marker
from probelit.tracking.pose import choose_candidate, is_ambiguous, rotation_angle_deg

YAWS = list(range(-70, 71, 10))


def test_all_six_markers_found_with_ids():
    path = shared_path("markers", "aruco_opencv", "tutorials", "aruco_detection", "images",
                       "singlemarkersoriginal.jpg")
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    found = detect_aruco_markers(gray, "DICT_6X6_250")
    assert sorted(i for i, _ in found) == [23, 40, 62, 98, 124, 203]
    for _, corners in found:
        assert corners.shape == (4, 2)
        x, y = corners[:, 0], corners[:, 1]
        assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0  # TL, TR, BR, BL: clockwise


def test_detect_marker_picks_the_rig_id():
    path = shared_path("markers", "aruco_opencv", "tutorials", "aruco_detection", "images",
                       "singlemarkersoriginal.jpg")
    frame = cv2.imread(str(path))
    cam = Camera.from_fov(640, 480, 60)
    det = detect_marker(frame, cam, MarkerSpec("aruco", "DICT_6X6_250", 62, 0.05))
    assert det is not None and det.id == 62 and len(det.candidates) == 2
    assert det.pose.t[2] > 0 and det.reproj_err_px < 1.0
    assert detect_marker(frame, cam, MarkerSpec("aruco", "DICT_6X6_250", 61, 0.05)) is None


@pytest.fixture(scope="module")
def rotation_series():
    """{yaw_deg: MarkerDetection} for the AprilTag rotation series, and its camera."""
    info_path = shared_path("markers", "apriltag_pose", "test_info.yaml")
    info = yaml.safe_load(info_path.read_text())["rotation_test"]
    cam = Camera(np.array(info["K"], np.float64).reshape(3, 3), np.zeros(5), info["width"], info["height"])
    spec = MarkerSpec("apriltag", "DICT_APRILTAG_36h11", None, float(info["tag_size"]))
    dets = {}
    for yaw in YAWS:
        frame = cv2.imread(str(info_path.parent / f"test_image_rotation_{yaw}.png"))
        dets[yaw] = detect_marker(frame, cam, spec)
    return dets


def test_rotation_series_steps(rotation_series):
    dets = rotation_series
    assert all(d is not None for d in dets.values())
    assert {d.id for d in dets.values()} == {76}
    for a, b in zip(YAWS[:-1], YAWS[1:]):
        if abs(a) >= 20 and abs(b) >= 20:
            step = rotation_angle_deg(dets[a].pose.R, dets[b].pose.R)
            assert abs(step - 10.0) <= 2.5, (a, b, step)
    total = rotation_angle_deg(dets[-60].pose.R, dets[60].pose.R)
    assert abs(total - 120.0) <= 3.0, total
    for d in dets.values():
        assert 0.15 < d.pose.t[2] < 0.3  # the tag is ~0.2 m in front of the camera
        assert d.reproj_err_px < 2.5


def test_rotation_series_continuity_near_frontal(rotation_series):
    """Through the near-frontal images (-30..30) the video-style choice stays on one branch: every
    step is a plausible 10 degree step, never a jump onto the mirrored solution (> 20 degrees)."""
    dets = rotation_series
    prev = None
    chosen = {}
    for yaw in range(-30, 31, 10):
        chosen[yaw] = choose_candidate(dets[yaw].candidates, prev).pose
        prev = chosen[yaw]
    for a in range(-30, 30, 10):
        step = rotation_angle_deg(chosen[a].R, chosen[a + 10].R)
        assert 3.0 <= step <= 16.0, (a, step)
    for yaw in (-10, 0, 10):
        # These images really are ambiguous (errors within the ratio), and the candidate not
        # chosen would have been a jump of more than 20 degrees from the previous image.
        cands = dets[yaw].candidates
        assert len(cands) == 2 and is_ambiguous(cands)
        other = next(c.pose for c in cands if c.pose is not chosen[yaw])
        assert rotation_angle_deg(chosen[yaw - 10].R, other.R) > 20.0
