"""Marker tracking through video: continuity between pose candidates, hold-on-loss, filtering."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from probelit.core.types import Camera, MarkerSpec, Pose
from probelit.tracking.artoolkit import DEFAULT_MIN_CONFIDENCE
from probelit.tracking.detect import detect_marker, detection_from_corners
from probelit.tracking.filter import PoseFilter, PoseFilterParams
from probelit.tracking.pose import DEFAULT_AMBIGUITY_RATIO, MarkerDetection, PoseCandidate, choose_candidate


@dataclass
class TrackedPose:
    """What the tracker says about one frame.

    ``pose``: filtered pose, the held pose while lost for up to ``hold_frames`` frames, then None
    (reported missing). ``raw_pose``: this frame's chosen candidate, unfiltered (None if not
    found). ``found``: marker seen in this frame. ``held``: ``pose`` is the last pose held while
    lost. ``stable``: the camera is still (filtered speeds below thresholds for a while).
    ``reproj_err``: RMS reprojection error of ``raw_pose``, pixels. ``candidates``: both pose
    solutions, lowest error first. ``corners_px`` (4, 2) or None.
    """

    frame_index: int
    pose: Pose | None
    raw_pose: Pose | None
    found: bool
    held: bool = False
    stable: bool = False
    reproj_err: float = float("nan")
    corners_px: np.ndarray | None = None
    candidates: list[PoseCandidate] = field(default_factory=list)
    confidence: float = 0.0


class MarkerTracker:
    """Track the rig's marker in a video.

    ``update(frame_bgr)`` detects the marker, picks the pose candidate continuous with the
    previous (filtered) pose when the two candidates' errors are within ``ambiguity_ratio``
    (else the lowest-error one), filters it
    (One Euro, :class:`~probelit.tracking.filter.PoseFilter`) and, when the marker is lost, holds
    the last pose for ``hold_frames`` frames before reporting it missing. Frame times default to
    frame index / ``fps``; pass ``timestamp_s`` for variable-rate input. With
    ``filter_enabled=False`` ``pose`` is the raw chosen pose (the filter still runs for
    continuity and the ``stable`` signal).
    """

    def __init__(self, camera: Camera, marker_spec: MarkerSpec, hold_frames: int = 5, fps: float = 30.0,
                 filter_params: PoseFilterParams | None = None, filter_enabled: bool = True,
                 ambiguity_ratio: float = DEFAULT_AMBIGUITY_RATIO,
                 min_confidence: float = DEFAULT_MIN_CONFIDENCE):
        self.camera = camera
        self.marker_spec = marker_spec
        self.hold_frames = int(hold_frames)
        self.filter_enabled = bool(filter_enabled)
        self.ambiguity_ratio = float(ambiguity_ratio)
        self.min_confidence = float(min_confidence)
        self.filter = PoseFilter(fps, filter_params)
        self.reset()

    def reset(self) -> None:
        self.filter.reset()
        self._frame = 0
        self._lost = 0
        self._last_raw: Pose | None = None
        self._last_pose: Pose | None = None

    def update(self, frame_bgr: np.ndarray, timestamp_s: float | None = None) -> TrackedPose:
        """Track one frame (H, W, 3) uint8 BGR."""
        det = detect_marker(frame_bgr, self.camera, self.marker_spec, self.min_confidence)
        return self.update_detection(det, timestamp_s)

    def update_corners(self, corners_px: np.ndarray | None, timestamp_s: float | None = None) -> TrackedPose:
        """Track from corners (4, 2) px already found (CONVENTIONS order), or None for lost."""
        det = None
        if corners_px is not None:
            det = detection_from_corners(corners_px, self.camera, self.marker_spec, self.marker_spec.id)
            det = det if det.candidates else None
        return self.update_detection(det, timestamp_s)

    def update_detection(self, det: MarkerDetection | None, timestamp_s: float | None = None) -> TrackedPose:
        """Track from this frame's detection (None when the marker was not found)."""
        index = self._frame
        self._frame += 1
        t = timestamp_s if timestamp_s is not None else index / self.filter.fps
        if det is None or not det.candidates:
            self._lost += 1
            if self._last_pose is not None and self._lost <= self.hold_frames:
                return TrackedPose(index, self._last_pose, None, False, held=True)
            # Missing: forget the past so the next sighting starts afresh (no stale filtering).
            self.filter.reset()
            self._last_raw = self._last_pose = None
            return TrackedPose(index, None, None, False)
        self._lost = 0
        # Continuity reference: the filtered pose (less noisy than the last raw choice, so a
        # noisy frame is less likely to drag the choice onto the other branch).
        reference = self.filter.pose if self.filter.pose is not None else self._last_raw
        chosen = choose_candidate(det.candidates, reference, self.ambiguity_ratio)
        self._last_raw = chosen.pose
        filtered = self.filter.update(chosen.pose, t)
        stable = self.filter.stable
        pose = filtered if self.filter_enabled else chosen.pose
        self._last_pose = pose
        return TrackedPose(index, pose, chosen.pose, True, held=False, stable=stable,
                           reproj_err=chosen.reproj_err_px, corners_px=det.corners_px,
                           candidates=list(det.candidates), confidence=det.confidence)
