"""Pose from four corners: exact recovery, both candidates, continuity through the ambiguity."""

from __future__ import annotations

import cv2
import numpy as np

from probelit.core.frames import marker_object_points
from probelit.core.types import Camera, MarkerSpec, Pose
from probelit.tracking.filter import rotation_exp
from probelit.tracking.pose import (PoseCandidate, choose_candidate, estimate_pose, is_ambiguous,
                                    rotation_angle_deg)
from probelit.tracking.tracker import MarkerTracker

CAM = Camera.from_fov(640, 480, 60)
SPEC = MarkerSpec("aruco", "DICT_4X4_50", 0, 0.10)


def _project(pose: Pose, size=0.10, camera=CAM) -> np.ndarray:
    p, _ = cv2.projectPoints(marker_object_points(size), pose.rvec, pose.t, camera.K, camera.dist)
    return p.reshape(4, 2)


def _facing(yaw_deg: float, distance_m: float) -> Pose:
    """The marker facing the camera (its +Z towards it), turned ``yaw_deg`` about its Y axis."""
    R = rotation_exp([0.0, np.radians(yaw_deg), 0.0]) @ np.diag([1.0, -1.0, -1.0])
    return Pose(R, [0.0, 0.0, distance_m])


def test_exact_corners_give_exact_pose():
    cam = Camera(np.array([[600.0, 0, 330], [0, 605, 236], [0, 0, 1]]), np.array([0.05, -0.1, 0, 0, 0]), 640, 480)
    truth = Pose.look_at([0.1, -0.3, 0.4], [0, 0, 0])
    cands = estimate_pose(_project(truth, camera=cam), cam, 0.10)
    assert len(cands) == 2
    assert cands[0].reproj_err_px < 1e-6 and cands[1].reproj_err_px > 1.0
    assert rotation_angle_deg(cands[0].pose.R, truth.R) < 1e-5
    np.testing.assert_allclose(cands[0].pose.t, truth.t, atol=1e-9)


def test_corner_order_defines_the_marker_frame():
    """Corner 0 is the printed top-left (-s/2, +s/2): a pose looking from +Y (above the top
    edge) puts the top edge nearer the camera and lower in the image."""
    truth = Pose.look_at([0.0, 0.4, 0.3], [0, 0, 0])
    c = _project(truth)
    top, bottom = np.linalg.norm(c[0] - c[1]), np.linalg.norm(c[3] - c[2])
    assert top > bottom and c[0, 1] > c[3, 1]
    assert rotation_angle_deg(estimate_pose(c, CAM, 0.1)[0].pose.R, truth.R) < 1e-5


def test_choose_candidate_by_error_and_by_continuity():
    a = PoseCandidate(_facing(10, 0.5), 0.50)
    b = PoseCandidate(_facing(-10, 0.5), 0.55)
    c = PoseCandidate(_facing(-10, 0.5), 5.0)
    assert choose_candidate([a, b]) is a  # a single frame: lowest error
    assert choose_candidate([a, b], previous=_facing(-12, 0.5)) is b  # ambiguous: continuity
    assert is_ambiguous([a, b]) and not is_ambiguous([a, c])
    assert choose_candidate([a, c], previous=_facing(-12, 0.5)) is a  # clear-cut: error wins


def test_video_continuity_avoids_flips():
    """A 10 cm marker 1 m away turning slowly near face-on (12 degrees), 0.3 px corner noise:
    picking by error alone jumps to the mirrored solution now and then; the tracker, which
    entered from an unambiguous view, does not."""
    flips_by_error = flips_tracked = 0
    for seed in range(4):
        rng = np.random.default_rng(seed)
        tracker = MarkerTracker(CAM, SPEC, filter_enabled=False)
        yaws = np.concatenate([np.linspace(35, 12, 25), 12 + 0.05 * np.arange(80)])
        for k, yaw in enumerate(yaws):
            truth = _facing(yaw, 1.0)
            corners = _project(truth) + rng.normal(0, 0.3, (4, 2))
            out = tracker.update_corners(corners)
            if k < 25:
                continue
            flipped = 2 * 12 * 0.6  # the mirrored solution is ~2 x the tilt away
            flips_by_error += rotation_angle_deg(out.candidates[0].pose.R, truth.R) > flipped
            flips_tracked += rotation_angle_deg(out.raw_pose.R, truth.R) > flipped
    assert flips_by_error >= 3
    assert flips_tracked == 0
