"""Speed and accuracy figures of the synthetic capture: ``python benchmarks/bench_synth.py``.

Speed: median wall time of one 640 x 480 frame (supersample 2) on one core, plain, with the
ball's shadow, with lens distortion. Accuracy: marker corners found in the frames against
truth.corners_px (OpenCV ArUco SUBPIX as is, and refined by edge-line fits on the decoded
frame), paper level against exposure x albedo x E / pi, share of floor irradiance from clipped
pixels in procedural rooms.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from probelit.core.color import decode_8bit  # noqa: E402
from probelit.core.types import Camera  # noqa: E402
from probelit.synth import (auto_exposure, default_camera, default_rig, lamp_share, orbit_pose,  # noqa: E402
                            procedural_room_env, random_pose, render_frame)
from probelit.synth.measure import edge_refined_corners  # noqa: E402
from probelit.synth.scene import INK_ALBEDO, SURFACE_PAPER  # noqa: E402


def _median_time(fn, repeats: int = 5) -> float:
    fn()  # warm caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    cv2.setNumThreads(1)
    cam, rig = default_camera(), default_rig()
    env = procedural_room_env()
    pose = orbit_pose(0.45, 50, -100)
    dist_cam = Camera(cam.K, np.array([-0.25, 0.08, 0.001, -0.0015, 0.0]), cam.width, cam.height)
    print("speed, 640x480, supersample 2, one core (median of 5; target well under 1 s):")
    print(f"  plain frame          {_median_time(lambda: render_frame(cam, rig, pose, env)):.3f} s")
    print(f"  with ball shadow     {_median_time(lambda: render_frame(cam, rig, pose, env, ball_shadow=True)):.3f} s")
    print(f"  distorted camera     {_median_time(lambda: render_frame(dist_cam, rig, pose, env)):.3f} s")
    print(f"  supersample 1        {_median_time(lambda: render_frame(cam, rig, pose, env, supersample=1)):.3f} s")

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    rng = np.random.default_rng(0)
    raw, refined, missed, paper_err = [], [], 0, []
    exposure = auto_exposure(env)
    for i in range(20):
        f = render_frame(cam, rig, random_pose(rng), env, exposure=exposure, seed=i)
        corners, ids, _ = det.detectMarkers(f.image_bgr)
        if ids is None or 7 not in ids.ravel():
            missed += 1
            continue
        c = corners[list(ids.ravel()).index(7)][0].astype(np.float64)
        raw.append(np.linalg.norm(c - f.truth.corners_px, axis=1))
        E = f.truth.exposure * f.truth.irradiance_floor[1] / np.pi
        gray = np.ascontiguousarray(decode_8bit(f.image_bgr)[..., 1])
        r = edge_refined_corners(gray, c, INK_ALBEDO * E, rig.paper_albedo * E)
        refined.append(np.linalg.norm(r - f.truth.corners_px, axis=1))
        paper = cv2.erode((f.truth.surface == SURFACE_PAPER).astype(np.uint8), np.ones((5, 5))).astype(bool)
        want = f.truth.exposure * rig.paper_albedo * f.truth.irradiance_floor / np.pi
        paper_err.append(np.abs(f.linear_rgb[paper].astype(np.float64) / want - 1).max())
    raw, refined = np.concatenate(raw), np.concatenate(refined)
    print("marker corners in 20 random poses (procedural room, auto exposure):")
    print(f"  found in {20 - missed}/20 frames")
    print(f"  ArUco SUBPIX on the 8-bit frame: median {np.median(raw):.3f} px, max {raw.max():.3f} px "
          "(its sRGB-edge bias)")
    print(f"  edge-line refined: median {np.median(refined):.3f} px, max {refined.max():.3f} px (target < 0.3)")
    print(f"  paper linear level vs exposure*albedo*E/pi: max relative error {max(paper_err):.2e}")
    shares = [lamp_share(procedural_room_env(256, 128, seed=s)) for s in range(10)]
    print(f"procedural rooms, seeds 0-9: clipped share of floor irradiance {min(shares):.2f}..{max(shares):.2f} "
          "(target 0.60-0.85)")


if __name__ == "__main__":
    main()
