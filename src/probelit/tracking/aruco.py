"""ArUco and AprilTag square markers through cv2.aruco.ArucoDetector."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from probelit.core.errors import ProbelitError
from probelit.tracking.corners import refine_quad_corners


def dictionary_by_name(name: str) -> "cv2.aruco.Dictionary":
    """The cv2.aruco predefined dictionary called ``name`` (e.g. 'DICT_4X4_50')."""
    code = getattr(cv2.aruco, str(name), None) if str(name).startswith("DICT_") else None
    if not isinstance(code, int):
        raise ProbelitError(f"dictionary {name!r}: not a cv2.aruco predefined dictionary")
    return cv2.aruco.getPredefinedDictionary(code)


@lru_cache(maxsize=16)
def aruco_detector(dictionary: str, family: str = "aruco") -> "cv2.aruco.ArucoDetector":
    """A detector for ``dictionary`` with sub-pixel corners.

    AprilTag dictionaries use OpenCV's AprilTag corner refinement (edge fits on the quad, the
    method the AprilTag library uses); ArUco ones CORNER_REFINE_SUBPIX.
    """
    params = cv2.aruco.DetectorParameters()
    if family == "apriltag" or dictionary.upper().startswith("DICT_APRILTAG"):
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    else:
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = 5
        params.cornerRefinementMinAccuracy = 0.01
        params.cornerRefinementMaxIterations = 50
    return cv2.aruco.ArucoDetector(dictionary_by_name(dictionary), params)


def detect_aruco_markers(gray: np.ndarray, dictionary: str, family: str = "aruco",
                         refine_edges: bool = True) -> list[tuple[int, np.ndarray]]:
    """All markers of ``dictionary`` in an 8-bit grey frame: [(id, corners (4, 2) px)].

    Corners are in OpenCV's order (top-left, top-right, bottom-right, bottom-left as printed),
    which is the CONVENTIONS order. With ``refine_edges`` OpenCV's corners are refined further
    by line fits to the black border's edges in linear light
    (:func:`probelit.tracking.corners.refine_quad_corners`); on the synthetic captures this
    brings corner errors from 0.3-0.8 px down to about 0.1-0.2 px.
    """
    corners, ids, _ = aruco_detector(dictionary, family).detectMarkers(gray)
    if ids is None:
        return []
    out = []
    for c, i in zip(corners, ids.ravel()):
        c = np.asarray(c, np.float64).reshape(4, 2)
        out.append((int(i), refine_quad_corners(gray, c) if refine_edges else c))
    return out
