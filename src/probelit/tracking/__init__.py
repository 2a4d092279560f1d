"""Marker tracking: detection (ArUco, AprilTag, ARToolKit templates), pose with both planar
candidates, continuity in video, One Euro filtering, and camera calibration.

    from probelit.tracking import detect_marker, MarkerTracker
    det = detect_marker(frame_bgr, camera, rig.marker)        # one frame: det.pose, det.candidates
    tracker = MarkerTracker(camera, rig.marker, hold_frames=5)
    for frame in video:
        tp = tracker.update(frame)                            # tp.pose (filtered) or None, tp.stable
"""

from probelit.tracking.calibration import BoardSpec, Calibration, calibrate, calibrate_camera, parse_board
from probelit.tracking.detect import detect_marker, detection_from_corners, find_marker_corners
from probelit.tracking.filter import OneEuroFilter, PoseFilter, PoseFilterParams
from probelit.tracking.pose import (MarkerDetection, PoseCandidate, choose_candidate, estimate_pose,
                                    is_ambiguous, reprojection_error_px, rotation_angle_deg)
from probelit.tracking.tracker import MarkerTracker, TrackedPose

__all__ = [
    "BoardSpec", "Calibration", "MarkerDetection", "MarkerTracker", "OneEuroFilter", "PoseCandidate",
    "PoseFilter", "PoseFilterParams", "TrackedPose", "calibrate", "calibrate_camera", "choose_candidate",
    "detect_marker", "detection_from_corners", "estimate_pose", "find_marker_corners", "is_ambiguous",
    "parse_board", "reprojection_error_px", "rotation_angle_deg",
]
