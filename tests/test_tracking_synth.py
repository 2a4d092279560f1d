"""Pose accuracy on synthetic captures of the rig (probelit.synth: exact ground truth).

8 random poses, 640x480, 10 cm marker at 0.35-0.6 m, camera 30-70 degrees above the floor,
sensor noise, blur and JPEG on. benchmarks/bench_tracking.py runs the same with 50 poses.
"""

from __future__ import annotations

import numpy as np
import pytest

synth = pytest.importorskip("probelit.synth")

from probelit.tracking.detect import detect_marker  # noqa: E402
from probelit.tracking.pose import rotation_angle_deg  # noqa: E402

NOISE_STD, BLUR_PX, JPEG_QUALITY = 0.01, 0.8, 90


def pose_errors(n_poses: int, seed: int = 0):
    """(rotation errors deg, translation errors m, reprojection errors px, misses) over n poses."""
    camera, rig = synth.default_camera(640, 480), synth.default_rig()
    env = synth.procedural_room_env()
    exposure = synth.auto_exposure(env, rig.paper_albedo)
    rng = np.random.default_rng(seed)
    rot, trans, reproj, misses = [], [], [], 0
    for k in range(n_poses):
        pose = synth.random_pose(rng, distance_range=(0.35, 0.6), elevation_deg_range=(30, 70),
                                 camera=camera, rig=rig)
        frame = synth.render_frame(camera, rig, pose, env, exposure=exposure, noise_std=NOISE_STD,
                                   blur_px=BLUR_PX, jpeg_quality=JPEG_QUALITY, seed=seed * 1000 + k)
        det = detect_marker(frame.image_bgr, camera, rig.marker)
        if det is None:
            misses += 1
            rot.append(np.inf)
            trans.append(np.inf)
            continue
        rot.append(rotation_angle_deg(det.pose.R, frame.truth.pose.R))
        trans.append(float(np.linalg.norm(det.pose.t - frame.truth.pose.t)))
        reproj.append(det.reproj_err_px)
    return np.array(rot), np.array(trans), np.array(reproj), misses


def test_synthetic_pose_accuracy():
    rot, trans, reproj, misses = pose_errors(8, seed=1)
    assert misses == 0
    good = (rot < 1.0) & (trans < 0.005)
    assert good.mean() >= 0.95, (rot, trans)
    assert np.median(rot) < 0.3 and np.median(trans) < 0.002
    assert np.median(reproj) < 0.3
