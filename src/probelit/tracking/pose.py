"""Marker pose from its four corners, keeping both solutions of the planar ambiguity.

A square seen nearly face-on has two poses that reproject almost equally well (the tilt can flip
sign). :func:`estimate_pose` returns both IPPE_SQUARE candidates with their reprojection errors; :func:`choose_candidate` picks one, by error alone for a single
frame, or by continuity with the previous pose when the errors are too close to tell.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from probelit.core.frames import marker_object_points
from probelit.core.types import Camera, Pose

# Two candidates whose errors are within this ratio are "ambiguous": pick by continuity instead.
DEFAULT_AMBIGUITY_RATIO = 4.0
# Errors below this (pixels) are all as good as each other (typical corner noise): the
# ratio is taken from here.
ERROR_FLOOR_PX = 0.5


@dataclass(frozen=True)
class PoseCandidate:
    """One solution of the marker's pose, and its RMS reprojection error over the 4 corners."""

    pose: Pose
    reproj_err_px: float


@dataclass
class MarkerDetection:
    """A marker found in one frame.

    ``corners_px`` (4, 2) float64 image corners in CONVENTIONS order (top-left, top-right,
    bottom-right, bottom-left of the marker as printed); ``candidates`` both pose solutions,
    lowest reprojection error first; ``confidence`` in [0, 1] (pattern correlation for ARToolKit,
    1.0 for ArUco/AprilTag whose bits decode exactly).
    """

    id: int | None
    family: str
    corners_px: np.ndarray
    candidates: list[PoseCandidate] = field(default_factory=list)
    confidence: float = 1.0

    @property
    def pose(self) -> Pose | None:
        """The lowest-error pose (single-frame choice)."""
        return self.candidates[0].pose if self.candidates else None

    @property
    def reproj_err_px(self) -> float:
        return self.candidates[0].reproj_err_px if self.candidates else float("inf")


def reprojection_error_px(pose: Pose, corners_px: np.ndarray, camera: Camera, size_m: float) -> float:
    """RMS distance, pixels, between ``corners_px`` (4, 2) and the marker corners projected."""
    proj, _ = cv2.projectPoints(marker_object_points(size_m), pose.rvec, pose.t, camera.K, camera.dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - corners_px) ** 2, axis=1))))


def _ippe_square(obj: np.ndarray, img: np.ndarray, camera: Camera, shift: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """IPPE_SQUARE solutions (rvec, tvec) with the image corners cyclically shifted by ``shift``
    (the marker frame turned by shift x 90 degrees), turned back to the marker frame."""
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, np.roll(img, -shift, axis=0), camera.K, camera.dist,
                                            flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if shift == 0:
        return [(r.reshape(3, 1).copy(), t.reshape(3, 1).copy()) for r, t in zip(rvecs[:n], tvecs[:n])]
    c, s = np.cos(np.pi / 2 * shift), np.sin(np.pi / 2 * shift)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # p_{i+shift} = Rz^T p_i
    return [(cv2.Rodrigues(cv2.Rodrigues(r)[0] @ Rz)[0].reshape(3, 1), t.reshape(3, 1).copy())
            for r, t in zip(rvecs[:n], tvecs[:n])]


def _candidates(solutions, corners: np.ndarray, camera: Camera, size_m: float) -> list[PoseCandidate]:
    """PoseCandidates of (rvec, tvec) solutions in front of the camera, lowest error first."""
    obj = marker_object_points(size_m)
    out = []
    for rvec, tvec in solutions:
        pose = Pose.from_rvec_tvec(rvec, tvec)
        if np.all(pose.to_camera(obj)[:, 2] > 0):
            out.append(PoseCandidate(pose, reprojection_error_px(pose, corners, camera, size_m)))
    out.sort(key=lambda c: c.reproj_err_px)
    return out


def estimate_pose(corners_px: np.ndarray, camera: Camera, size_m: float,
                  refine: bool = True) -> list[PoseCandidate]:
    """Both poses of a square marker of side ``size_m`` (metres) from its corners (4, 2) pixels.

    Uses cv2.solvePnPGeneric(SOLVEPNP_IPPE_SQUARE) with CONVENTIONS object points. Returns the
    candidates (usually 2) sorted by RMS reprojection error, lowest first; any behind the camera
    dropped. OpenCV's IPPE returns a wrong rotation when the true one is exactly 180 degrees
    (e.g. a synthetic camera straight above the marker's top edge); when the fit is poor it is
    also solved with the corners shifted by one (the marker frame turned 90 degrees) and the
    better pair kept. ``refine`` polishes each candidate with Levenberg-Marquardt (unless that
    merges the two, as it can near face-on): little change on clean synthetic corners, but on
    real photos it halves some reprojection errors (AprilTag series: 1.1 -> 0.6 px at 60 deg).
    """
    obj = marker_object_points(size_m)
    img = np.asarray(corners_px, np.float64).reshape(4, 1, 2)
    corners = img.reshape(4, 2)
    solutions = _ippe_square(obj, img, camera, 0)
    out = _candidates(solutions, corners, camera, size_m)
    if not out or out[0].reproj_err_px > 2.0:
        other_solutions = _ippe_square(obj, img, camera, 1)
        other = _candidates(other_solutions, corners, camera, size_m)
        if other and (not out or other[0].reproj_err_px < out[0].reproj_err_px - 1e-9):
            solutions, out = other_solutions, other
    if refine and out:
        polished = [cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, r.copy(), t.copy())
                    for r, t in solutions]
        refined = _candidates(polished, corners, camera, size_m)
        if len(refined) < 2 or rotation_angle_deg(refined[0].pose.R, refined[1].pose.R) >= 0.5:
            out = refined
    return out


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle, degrees, of the rotation taking R_a to R_b (geodesic distance on SO(3)).

    atan2 of the rotation's sine and cosine: accurate near 0 and 180 degrees alike.
    """
    D = np.asarray(R_a).T @ np.asarray(R_b)
    c = (np.trace(D) - 1.0) / 2.0
    s = 0.5 * np.linalg.norm([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]])
    return float(np.degrees(np.arctan2(s, c)))


def is_ambiguous(candidates: list[PoseCandidate], ratio: float = DEFAULT_AMBIGUITY_RATIO) -> bool:
    """True when the second candidate's error is within ``ratio`` of the best one's."""
    if len(candidates) < 2:
        return False
    best = max(candidates[0].reproj_err_px, ERROR_FLOOR_PX)
    return candidates[1].reproj_err_px <= ratio * best


def choose_candidate(candidates: list[PoseCandidate], previous: Pose | None = None,
                     ratio: float = DEFAULT_AMBIGUITY_RATIO) -> PoseCandidate:
    """The candidate to report.

    Without ``previous`` (a single frame) the lowest-error one. With ``previous`` (video), when
    the errors are ambiguous (:func:`is_ambiguous`), the one whose rotation is closest to
    ``previous``, so that the tilt does not flip from frame to frame.
    """
    if not candidates:
        raise ValueError("no pose candidates")
    if previous is None or not is_ambiguous(candidates, ratio):
        return candidates[0]
    return min(candidates[:2], key=lambda c: rotation_angle_deg(previous.R, c.pose.R))
