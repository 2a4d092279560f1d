"""One-frame marker detection for any family of the rig: ArUco, AprilTag or ARToolKit."""

from __future__ import annotations

import cv2
import numpy as np

from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, MarkerSpec
from probelit.io.camera_file import camera_for_frame
from probelit.tracking.artoolkit import DEFAULT_MIN_CONFIDENCE, detect_artoolkit_marker, read_pattern
from probelit.tracking.aruco import detect_aruco_markers
from probelit.tracking.pose import MarkerDetection, estimate_pose


def to_gray(frame: np.ndarray) -> np.ndarray:
    """8-bit grey from a BGR, BGRA or grey frame."""
    frame = np.asarray(frame)
    if frame.dtype != np.uint8:
        raise ValueError(f"expected an 8-bit frame, got {frame.dtype}")
    if frame.ndim == 2:
        return frame
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY)
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


def detection_from_corners(corners_px: np.ndarray, camera: Camera, marker: MarkerSpec,
                           marker_id: int | None = None, confidence: float = 1.0) -> MarkerDetection:
    """A MarkerDetection (with both pose candidates) from corners (4, 2) px in CONVENTIONS order."""
    corners = np.asarray(corners_px, np.float64).reshape(4, 2)
    return MarkerDetection(marker_id, marker.family, corners,
                           estimate_pose(corners, camera, marker.size_m), confidence)


def find_marker_corners(frame_bgr: np.ndarray, marker: MarkerSpec, min_confidence: float = DEFAULT_MIN_CONFIDENCE,
                        ) -> tuple[np.ndarray, float, int | None] | None:
    """The rig's marker in a frame: (corners (4, 2) px in CONVENTIONS order, confidence, id), or
    None.

    ArUco/AprilTag: the marker with the rig's id (the first one found when the spec's id is
    None), confidence 1; ARToolKit: the best template match above ``min_confidence``, id None.
    """
    if marker.family in ("aruco", "apriltag"):
        if marker.dictionary is None:
            raise ProbelitError(f"rig marker: family {marker.family} needs a dictionary")
        for marker_id, corners in detect_aruco_markers(to_gray(frame_bgr), marker.dictionary, marker.family):
            if marker.id is None or marker_id == marker.id:
                return corners, 1.0, marker_id
        return None
    if marker.family == "artoolkit":
        if marker.pattern is None:
            raise ProbelitError("rig marker: family artoolkit needs a pattern file")
        frame = frame_bgr if frame_bgr.ndim == 3 and frame_bgr.shape[2] == 3 else (
            cv2.cvtColor(frame_bgr, cv2.COLOR_GRAY2BGR) if frame_bgr.ndim == 2
            else cv2.cvtColor(frame_bgr, cv2.COLOR_BGRA2BGR))
        found = detect_artoolkit_marker(frame, read_pattern(marker.pattern), min_confidence)
        return None if found is None else (found[0], found[1], marker.id)
    raise ProbelitError(f"rig marker: unknown family {marker.family!r}")


def detect_marker(frame_bgr: np.ndarray, camera: Camera, marker: MarkerSpec,
                  min_confidence: float = DEFAULT_MIN_CONFIDENCE) -> MarkerDetection | None:
    """The rig's marker and both its pose candidates in one frame, or None when not found.

    ``frame_bgr`` (H, W, 3) uint8 (grey or BGRA accepted); ``camera`` is rescaled to the frame's
    size when it was calibrated at another resolution. ``detection.pose`` is the lowest-error
    candidate; :class:`probelit.tracking.tracker.MarkerTracker` picks by continuity in video.
    """
    h, w = np.asarray(frame_bgr).shape[:2]
    cam = camera_for_frame(camera, w, h)
    found = find_marker_corners(frame_bgr, marker, min_confidence)
    if found is None:
        return None
    corners, confidence, marker_id = found
    det = detection_from_corners(corners, cam, marker, marker_id, confidence)
    return det if det.candidates else None
