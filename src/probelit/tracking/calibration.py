"""Camera intrinsics from photos of a chessboard or a ChArUco board (OpenCV's calibrateCamera).

Board specs as the command line takes them::

    chessboard:COLSxROWS:SQUARE_M                 inner corners (OpenCV's patternSize), metres
    charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT      squares, metres, cv2.aruco dictionary name

ChArUco boards printed by OpenCV < 4.6 with an even number of rows use the old ("legacy")
layout; :func:`calibrate_camera` tries both layouts and keeps the one that finds more corners.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from probelit.core.errors import ProbelitError
from probelit.core.types import Camera
from probelit.tracking.aruco import dictionary_by_name

MIN_VIEWS = 3
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class BoardSpec:
    """A calibration target. ``cols`` x ``rows``: inner corners (chessboard) or squares (ChArUco)."""

    kind: str  # chessboard | charuco
    cols: int
    rows: int
    square_m: float
    marker_m: float | None = None  # ChArUco marker side
    dictionary: str | None = None  # ChArUco dictionary name
    legacy: bool | None = None  # ChArUco layout: None = try both


def parse_board(text: str) -> BoardSpec:
    """Parse ``chessboard:9x6:0.025`` or ``charuco:5x7:0.04:0.02:DICT_6X6_250`` (see module doc)."""
    parts = str(text).split(":")
    kind = parts[0].lower()
    usage = ("expected chessboard:COLSxROWS:SQUARE_M or "
             "charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT[:legacy]")
    if kind not in ("chessboard", "charuco") or len(parts) < 3:
        raise ProbelitError(f"board {text!r}: {usage}")
    try:
        cols, rows = (int(v) for v in parts[1].lower().split("x"))
        square = float(parts[2])
    except ValueError:
        raise ProbelitError(f"board {text!r}: {usage}") from None
    if cols < 2 or rows < 2 or square <= 0:
        raise ProbelitError(f"board {text!r}: needs at least 2x2 and a positive square size")
    if kind == "chessboard":
        if len(parts) != 3:
            raise ProbelitError(f"board {text!r}: {usage}")
        return BoardSpec("chessboard", cols, rows, square)
    if len(parts) not in (5, 6):
        raise ProbelitError(f"board {text!r}: {usage}")
    try:
        marker = float(parts[3])
    except ValueError:
        raise ProbelitError(f"board {text!r}: marker size {parts[3]!r} is not a number") from None
    if not 0 < marker < square:
        raise ProbelitError(f"board {text!r}: marker size must be positive and below the square size")
    dictionary_by_name(parts[4])  # raises for an unknown name
    legacy = None
    if len(parts) == 6:
        if parts[5].lower() not in ("legacy", "new"):
            raise ProbelitError(f"board {text!r}: last field must be 'legacy' or 'new'")
        legacy = parts[5].lower() == "legacy"
    return BoardSpec("charuco", cols, rows, square, marker, parts[4], legacy)


def _read_gray(image, index: int) -> tuple[np.ndarray, str]:
    if isinstance(image, (str, Path)):
        gray = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise ProbelitError(f"image {image}: cannot be read")
        return gray, str(image)
    arr = np.asarray(image)
    if arr.ndim == 3:
        arr = cv2.cvtColor(arr, cv2.COLOR_BGR2GRAY)
    return arr.astype(np.uint8), f"image #{index}"


def chessboard_points(gray: np.ndarray, board: BoardSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """(object points (N, 3) metres, image points (N, 2) px) of a chessboard, or None."""
    size = (board.cols, board.rows)
    found, corners = cv2.findChessboardCorners(
        gray, size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
    gx, gy = np.meshgrid(np.arange(board.cols), np.arange(board.rows))
    obj = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1) * board.square_m
    return obj.astype(np.float32), corners.reshape(-1, 2).astype(np.float32)


def charuco_board(board: BoardSpec, legacy: bool) -> "cv2.aruco.CharucoBoard":
    b = cv2.aruco.CharucoBoard((board.cols, board.rows), board.square_m, board.marker_m,
                               dictionary_by_name(board.dictionary))
    b.setLegacyPattern(bool(legacy))
    return b


def charuco_points(gray: np.ndarray, cboard: "cv2.aruco.CharucoBoard") -> tuple[np.ndarray, np.ndarray] | None:
    """(object points (N, 3), image points (N, 2)) of the ChArUco corners found, or None."""
    params = cv2.aruco.CharucoParameters()
    dparams = cv2.aruco.DetectorParameters()
    # Marker corners only seed the ChArUco corners, which get their own cornerSubPix; refining
    # them as well (SUBPIX) pulls the seeds off the chessboard corners on blurred photos. This is
    # also what OpenCV's ChArUco calibration tutorial uses (samples/detector_params.yml).
    dparams.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    detector = cv2.aruco.CharucoDetector(cboard, params, dparams)
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        return None
    obj, img = cboard.matchImagePoints(corners, ids)
    if obj is None or len(obj) < MIN_CHARUCO_CORNERS:
        return None
    return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


def board_views(images, board: BoardSpec) -> tuple[list, list, list[str], tuple[int, int]]:
    """Detect the board in each image: (object point sets, image point sets, names used, (w, h))."""
    grays = [_read_gray(im, i) for i, im in enumerate(images)]
    if not grays:
        raise ProbelitError("calibrate: no images given")
    sizes = [g.shape[::-1] for g, _ in grays]
    size = max(set(sizes), key=sizes.count)
    odd = [name for (g, name), s in zip(grays, sizes) if s != size]
    if odd:
        raise ProbelitError(f"calibrate: {', '.join(odd[:3])}{' ...' if len(odd) > 3 else ''}: "
                            f"not {size[0]}x{size[1]} like the others (one camera mode only)")
    if board.kind == "chessboard":
        found = [(chessboard_points(g, board), name) for g, name in grays]
    else:
        layouts = [board.legacy] if board.legacy is not None else [False, True]
        best = None
        for legacy in layouts:
            cb = charuco_board(board, legacy)
            f = [(charuco_points(g, cb), name) for g, name in grays]
            count = sum(len(v[0]) for v, _ in f if v is not None)
            if best is None or count > best[0]:
                best = (count, f)
        found = best[1]
    obj = [v[0] for v, _ in found if v is not None]
    img = [v[1] for v, _ in found if v is not None]
    names = [n for v, n in found if v is not None]
    return obj, img, names, size


@dataclass
class Calibration:
    """A calibration's result: the camera, its RMS reprojection error (px), the images where the
    board was found, the corners used per image, and the standard deviations of
    (fx, fy, cx, cy, k1, k2, p1, p2, k3) that OpenCV estimates (how well the views pin them)."""

    camera: Camera
    rms_px: float
    used: list[str]
    corners_per_view: list[int]
    std: np.ndarray


def calibrate(images, board: BoardSpec | str, flags: int = 0) -> Calibration:
    """:func:`calibrate_camera` with the details (see :class:`Calibration`)."""
    if isinstance(board, str):
        board = parse_board(board)
    images = list(images)
    obj, img, names, (w, h) = board_views(images, board)
    if len(obj) < MIN_VIEWS:
        raise ProbelitError(f"calibrate: the board was found in {len(obj)} of {len(images)} "
                            f"images; need at least {MIN_VIEWS}")
    rms, K, dist, _, _, std, _, _ = cv2.calibrateCameraExtended(obj, img, (w, h), None, None, flags=flags)
    return Calibration(Camera(K, dist.ravel(), w, h), float(rms), names, [len(o) for o in obj],
                       std.ravel()[:9].copy())


def calibrate_camera(images, board: BoardSpec | str, flags: int = 0) -> tuple[Camera, float]:
    """Intrinsics from photos of ``board``: (Camera, RMS reprojection error in pixels).

    ``images``: paths or BGR/grey arrays, all of one size, at least 3 showing the board from
    different viewpoints; ``board`` a BoardSpec or its text (:func:`parse_board`). Chessboard:
    findChessboardCorners + cornerSubPix; ChArUco: CharucoDetector + matchImagePoints; then
    cv2.calibrateCamera (k1 k2 p1 p2 k3; ``flags`` as OpenCV's, e.g. CALIB_FIX_K3).
    """
    result = calibrate(images, board, flags)
    return result.camera, result.rms_px
