"""One Euro pose filter and tracker behaviour on synthetic corner tracks (known poses)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probelit.core.frames import marker_object_points
from probelit.core.types import Camera, MarkerSpec, Pose
from probelit.tracking.filter import OneEuroFilter, PoseFilter, rotation_exp
from probelit.tracking.pose import rotation_angle_deg
from probelit.tracking.tracker import MarkerTracker

CAM = Camera.from_fov(640, 480, 60)
SPEC = MarkerSpec("aruco", "DICT_4X4_50", 0, 0.10)
BASE = Pose.look_at([0.0, -0.35, 0.38], [0.0, 0.0, 0.0])  # ~0.5 m away, 47 degrees above the floor
FPS = 30.0


def _corners(pose: Pose) -> np.ndarray:
    p, _ = cv2.projectPoints(marker_object_points(SPEC.size_m), pose.rvec, pose.t, CAM.K, CAM.dist)
    return p.reshape(4, 2)


def _mean_rotation(Rs) -> np.ndarray:
    U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def _jitter_deg(poses) -> float:
    """RMS rotation angle of each pose relative to the mean rotation, degrees."""
    Rs = [p.R for p in poses]
    Rm = _mean_rotation(Rs)
    return float(np.sqrt(np.mean([rotation_angle_deg(Rm, R) ** 2 for R in Rs])))


def test_one_euro_scalar_behaviour():
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.0)
    assert f(np.array([1.0]), 0.0)[0] == 1.0  # first sample passes through
    # A plain low-pass when beta = 0: alpha = r / (r + 1), r = 2 pi fc dt.
    r = 2 * np.pi / FPS
    assert f(np.array([2.0]), 1 / FPS)[0] == pytest.approx(1.0 + r / (r + 1))
    # With beta > 0 a fast step is followed more closely than with beta = 0.
    slow, fast = OneEuroFilter(1.0, 0.0), OneEuroFilter(1.0, 1.0)
    for g in (slow, fast):
        g(np.zeros(1), 0.0)
    assert fast(np.array([10.0]), 1 / FPS)[0] > slow(np.array([10.0]), 1 / FPS)[0]


def test_static_jitter_drops_3x_and_camera_is_still():
    rng = np.random.default_rng(1)
    tracker = MarkerTracker(CAM, SPEC)
    raw, filt, stable = [], [], []
    for _ in range(200):
        out = tracker.update_corners(_corners(BASE) + rng.normal(0, 0.3, (4, 2)))
        raw.append(out.raw_pose)
        filt.append(out.pose)
        stable.append(out.stable)
    raw, filt = raw[30:], filt[30:]  # after the filter settles
    ratio = _jitter_deg(raw) / _jitter_deg(filt)
    assert ratio >= 3.0, ratio
    t_raw = np.std([p.t for p in raw], axis=0).sum()
    t_filt = np.std([p.t for p in filt], axis=0).sum()
    assert t_raw / t_filt >= 2.5
    # The filtered pose stays centred on the truth.
    assert rotation_angle_deg(_mean_rotation([p.R for p in filt]), BASE.R) < 0.2
    assert all(stable[30:])


@pytest.mark.parametrize("noise_px", [0.0, 0.3])
def test_moving_lag_under_one_frame(noise_px):
    """Constant angular (30 deg/s) and linear (0.15 m/s) velocity: after the filter settles, the
    filtered pose trails the true one by less than one frame's motion."""
    rng = np.random.default_rng(2)
    omega_dps, speed_mps = 30.0, 0.15
    axis = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    vel = np.array([0.6, 0.3, 0.2]) / np.linalg.norm([0.6, 0.3, 0.2]) * speed_mps
    tracker = MarkerTracker(CAM, SPEC, fps=FPS)
    rot_err, trans_err, stable = [], [], []
    for k in range(90):
        tt = k / FPS
        truth = Pose(rotation_exp(axis * np.radians(omega_dps) * tt) @ BASE.R, BASE.t + vel * tt)
        out = tracker.update_corners(_corners(truth) + rng.normal(0, noise_px, (4, 2)))
        stable.append(out.stable)
        if k >= 30:
            rot_err.append(rotation_angle_deg(out.pose.R, truth.R))
            trans_err.append(np.linalg.norm(out.pose.t - truth.t))
    one_frame_deg, one_frame_m = omega_dps / FPS, speed_mps / FPS
    if noise_px == 0:
        assert max(rot_err) < one_frame_deg and max(trans_err) < one_frame_m
    else:
        assert np.mean(rot_err) < one_frame_deg and np.mean(trans_err) < one_frame_m
    assert not any(stable)  # a moving camera is never "still"


def test_hold_then_missing_then_fresh_start():
    tracker = MarkerTracker(CAM, SPEC, hold_frames=3)
    for _ in range(10):
        seen = tracker.update_corners(_corners(BASE))
    assert seen.found and not seen.held and seen.pose is not None
    held = [tracker.update_corners(None) for _ in range(3)]
    for out in held:
        assert not out.found and out.held and out.raw_pose is None
        assert rotation_angle_deg(out.pose.R, seen.pose.R) == 0 and np.array_equal(out.pose.t, seen.pose.t)
    missing = tracker.update_corners(None)
    assert not missing.found and not missing.held and missing.pose is None
    # Seen again somewhere else: starts afresh there (no pull from the old pose).
    moved = Pose(BASE.R, BASE.t + np.array([0.05, 0.0, 0.0]))
    again = tracker.update_corners(_corners(moved))
    assert again.found and np.allclose(again.pose.t, moved.t, atol=1e-6)
    assert [o.frame_index for o in held] == [10, 11, 12] and again.frame_index == 14


def test_timestamps_drive_the_filter():
    """A frame that comes twice as late is followed further (the filter uses real time)."""
    a, b = PoseFilter(), PoseFilter()
    step = Pose(BASE.R, BASE.t + np.array([0.01, 0.0, 0.0]))
    for f in (a, b):
        f.update(BASE, 0.0)
    pa = a.update(step, 1 / 30)
    pb = b.update(step, 2 / 30)
    assert pb.t[0] - BASE.t[0] > pa.t[0] - BASE.t[0] > 0
