"""Tracking accuracy: ``.venv/bin/python benchmarks/bench_tracking.py [--poses N]``.

1. Synthetic pose accuracy (probelit.synth ray-caster, exact ground truth): N random poses
   (default 50), 640x480, the default rig's 10 cm ArUco marker at 0.35-0.6 m, camera 30-70
   degrees above the floor, sensor noise, blur and JPEG on. Prints the fraction of poses with
   rotation error < 1 deg and translation error < 5 mm (target >= 95 %) and the median errors.
2. One Euro filter on synthetic corner tracks (0.3 px noise): rotation jitter at rest, raw vs
   filtered (target: >= 3x lower), and lag while moving at 30 deg/s and 0.15 m/s (target: under
   one frame's motion).
3. Real photos (../shared/data/markers when present): the AprilTag rotation series' 10 degree
   steps and its -60 -> 60 relative rotation (target 120 +- 3), the Hiro frame, and ChArUco
   calibration against OpenCV's published result (fx, fy within 2 %, cx, cy within 5 px).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
DATA = REPO.parent / "shared" / "data"

from probelit.core.types import Camera, MarkerSpec  # noqa: E402
from probelit.io.camera_file import load_camera  # noqa: E402
from probelit.tracking.calibration import calibrate  # noqa: E402
from probelit.tracking.detect import detect_marker  # noqa: E402
from probelit.tracking.pose import rotation_angle_deg  # noqa: E402


def bench_synthetic(n_poses: int) -> None:
    from test_tracking_synth import BLUR_PX, JPEG_QUALITY, NOISE_STD, pose_errors

    t0 = time.perf_counter()
    rot, trans, reproj, misses = pose_errors(n_poses, seed=0)
    good = (rot < 1.0) & (trans < 0.005)
    print(f"synthetic poses: {n_poses} (noise_std {NOISE_STD}, blur {BLUR_PX} px, JPEG q{JPEG_QUALITY}), "
          f"{misses} missed, {time.perf_counter() - t0:.0f} s with rendering")
    print(f"  rot < 1 deg and trans < 5 mm: {100 * good.mean():.1f} %   (target >= 95 %)")
    found = np.isfinite(rot)
    print(f"  rotation error    median {np.median(rot[found]):.3f} deg   p95 {np.percentile(rot[found], 95):.3f}"
          f"   max {rot[found].max():.3f}")
    print(f"  translation error median {1000 * np.median(trans[found]):.2f} mm   "
          f"p95 {1000 * np.percentile(trans[found], 95):.2f}   max {1000 * trans[found].max():.2f}")
    print(f"  reprojection error median {np.median(reproj):.3f} px")


def bench_filter() -> None:
    from test_tracking_filter import BASE, CAM, FPS, SPEC, _corners, _jitter_deg

    from probelit.core.types import Pose
    from probelit.tracking.filter import rotation_exp
    from probelit.tracking.tracker import MarkerTracker

    rng = np.random.default_rng(1)
    tracker = MarkerTracker(CAM, SPEC)
    outs = [tracker.update_corners(_corners(BASE) + rng.normal(0, 0.3, (4, 2))) for _ in range(300)][30:]
    jr, jf = _jitter_deg([o.raw_pose for o in outs]), _jitter_deg([o.pose for o in outs])
    tr = np.std([o.raw_pose.t for o in outs], axis=0)
    tf = np.std([o.pose.t for o in outs], axis=0)
    print("One Euro filter, static camera, 0.3 px corner noise, 10 cm marker at 0.5 m:")
    print(f"  rotation jitter raw {jr:.3f} deg -> filtered {jf:.3f} deg: {jr / jf:.1f}x lower (target >= 3x)")
    print(f"  translation std raw {1000 * np.linalg.norm(tr):.2f} mm -> filtered {1000 * np.linalg.norm(tf):.2f} mm")
    print(f"  'stable' reported in {100 * np.mean([o.stable for o in outs]):.0f} % of the frames")
    for omega, speed in ((30.0, 0.15), (60.0, 0.3)):
        for noise in (0.0, 0.3):
            axis = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
            vel = np.array([0.6, 0.3, 0.2]) / np.linalg.norm([0.6, 0.3, 0.2]) * speed
            tracker = MarkerTracker(CAM, SPEC, fps=FPS)
            er, et, st = [], [], []
            for k in range(90):
                truth = Pose(rotation_exp(axis * np.radians(omega) * k / FPS) @ BASE.R, BASE.t + vel * k / FPS)
                o = tracker.update_corners(_corners(truth) + rng.normal(0, noise, (4, 2)))
                st.append(o.stable)
                if k >= 30:
                    er.append(rotation_angle_deg(o.pose.R, truth.R))
                    et.append(np.linalg.norm(o.pose.t - truth.t))
            print(f"  moving {omega:.0f} deg/s, {speed} m/s, noise {noise} px: lag rotation mean {np.mean(er):.2f}"
                  f" (one frame {omega / FPS:.2f}) deg, translation mean {1000 * np.mean(et):.2f} "
                  f"(one frame {1000 * speed / FPS:.2f}) mm; stable in {100 * np.mean(st):.0f} % of frames")


def bench_real() -> None:
    markers = DATA / "markers"
    if not markers.is_dir():
        print(f"real photos: {markers} not found, skipped")
        return
    info = yaml.safe_load((markers / "apriltag_pose" / "test_info.yaml").read_text())["rotation_test"]
    cam = Camera(np.array(info["K"]).reshape(3, 3), np.zeros(5), info["width"], info["height"])
    spec = MarkerSpec("apriltag", "DICT_APRILTAG_36h11", 76, 0.065)
    dets = {a: detect_marker(cv2.imread(str(markers / "apriltag_pose" / f"test_image_rotation_{a}.png")), cam, spec)
            for a in range(-70, 71, 10)}
    steps = {f"{a}..{a + 10}": rotation_angle_deg(dets[a].pose.R, dets[a + 10].pose.R) for a in range(-70, 70, 10)}
    far = [v for k, v in steps.items() if all(abs(int(x)) >= 20 for x in k.split(".."))]
    print("AprilTag rotation series (10 degree steps):")
    print("  steps " + ", ".join(f"{k}: {v:.1f}" for k, v in steps.items()))
    print(f"  worst step error where |yaw| >= 20: {max(abs(v - 10) for v in far):.2f} deg (target <= 2.5)")
    print(f"  -60 -> 60: {rotation_angle_deg(dets[-60].pose.R, dets[60].pose.R):.2f} deg (target 120 +- 3)")
    frame = cv2.imread(str(markers / "artoolkit" / "320x240ABGR.png"))
    hiro = MarkerSpec("artoolkit", None, None, 0.08, markers / "artoolkit" / "patt.hiro")
    det = detect_marker(frame, load_camera(markers / "artoolkit" / "camera_para.dat"), hiro)
    print(f"Hiro frame: confidence {det.confidence:.3f}, distance {np.linalg.norm(det.pose.t):.3f} m, "
          f"reprojection error {det.reproj_err_px:.2f} px (folded paper)")
    ref = load_camera(markers / "aruco_opencv" / "samples" / "tutorial_camera_charuco.yml")
    images = [markers / "aruco_opencv" / "tutorials" / "aruco_calibration" / "images" / f"img_{i:02d}.jpg"
              for i in range(4)]
    res = calibrate(images, "charuco:5x7:0.04:0.02:DICT_6X6_250")
    c = res.camera
    print(f"ChArUco calibration (4 photos): fx {c.fx:.1f} ({100 * (c.fx / ref.fx - 1):+.1f} %, +- {res.std[0]:.1f}), "
          f"fy {c.fy:.1f} ({100 * (c.fy / ref.fy - 1):+.1f} %), cx {c.cx - ref.cx:+.1f} px, "
          f"cy {c.cy - ref.cy:+.1f} px vs OpenCV's result; RMS {res.rms_px:.3f} px")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=50)
    args = parser.parse_args()
    bench_synthetic(args.poses)
    bench_filter()
    bench_real()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
