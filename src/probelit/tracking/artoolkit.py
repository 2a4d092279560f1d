"""ARToolKit template markers (``patt.hiro`` style): a black square with a picture inside.

Detection follows ARToolKit (Kato & Billinghurst 1999): threshold, find dark convex quads,
unwarp the square's interior to 16x16 and correlate it with the template's four rotations
(ARToolKit's ``arGetCode``), then order the corners so that the template's top-left comes first.
Corners are refined to sub-pixel by fitting lines to grey-level edge points on each side.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from probelit.core.errors import ProbelitError
from probelit.tracking.corners import refine_quad_corners

PATTERN_SIZE = 16  # ARToolKit's AR_PATT_SIZE_X/Y
# The template covers the inner 50 % of the black square (ARToolKit's default pattern ratio).
PATTERN_RATIO = 0.5
DEFAULT_MIN_CONFIDENCE = 0.6


@dataclass(frozen=True)
class Pattern:
    """An ARToolKit template: ``rotations`` (4, 16, 16, 3) float32 BGR, rotation h being the
    template as printed turned h x 90 degrees counter-clockwise (as ARToolKit stores them)."""

    rotations: np.ndarray
    source: Path | None = None


@lru_cache(maxsize=8)
def read_pattern(path: str | Path) -> Pattern:
    """Read an ARToolKit ``.patt`` file: 4 orientations x 3 colour planes (B, G, R) x 16 x 16
    integers 0..255, whitespace separated. Raises ProbelitError naming the file if malformed."""
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except (OSError, UnicodeDecodeError) as err:
        raise ProbelitError(f"pattern file {path}: cannot be read ({err.__class__.__name__})") from None
    try:
        values = np.array(text.split(), dtype=np.float64)
    except ValueError:
        raise ProbelitError(f"pattern file {path}: not an ARToolKit pattern (non-numeric values)") from None
    n = 4 * 3 * PATTERN_SIZE * PATTERN_SIZE
    if values.size != n or values.min() < 0 or values.max() > 255:
        raise ProbelitError(f"pattern file {path}: expected {n} values in 0..255, found {values.size}")
    planes = values.reshape(4, 3, PATTERN_SIZE, PATTERN_SIZE)
    return Pattern(np.ascontiguousarray(planes.transpose(0, 2, 3, 1)).astype(np.float32), path)


def pattern_correlation(sample: np.ndarray, pattern: Pattern) -> np.ndarray:
    """Normalised cross-correlation (4,) of a 16x16x3 ``sample`` with the 4 template rotations,
    as ARToolKit's ``arGetCode`` (colour template mode): zero-mean, unit-norm dot product."""
    s = sample.astype(np.float64).ravel()
    s = s - s.mean()
    p = pattern.rotations.reshape(4, -1).astype(np.float64)
    p = p - p.mean(axis=1, keepdims=True)
    denom = np.linalg.norm(p, axis=1) * max(np.linalg.norm(s), 1e-9)
    return (p @ s) / np.maximum(denom, 1e-9)


def sample_interior(frame_bgr: np.ndarray, quad_px: np.ndarray, ratio: float = PATTERN_RATIO,
                    size: int = PATTERN_SIZE, oversample: int = 4) -> np.ndarray:
    """(size, size, 3) float32: the central ``ratio`` of the square with corners ``quad_px``
    (4, 2) (corner 0 -> top-left of the sample, going clockwise), area-averaged."""
    n = size * oversample
    full = n / ratio  # side of the whole square in the oversampled canonical frame
    a = (1.0 - ratio) / 2.0 * full  # where the inner region starts
    src = np.array([[0, 0], [full, 0], [full, full], [0, full]], np.float32) - 0.5
    H = cv2.getPerspectiveTransform(quad_px.astype(np.float32), src)
    T = np.array([[1, 0, -a], [0, 1, -a], [0, 0, 1]], np.float64)  # crop to the inner region
    patch = cv2.warpPerspective(frame_bgr, T @ H, (n, n), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
    return cv2.resize(patch, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)


def find_dark_quads(gray: np.ndarray, min_side_px: float = 12.0) -> list[np.ndarray]:
    """Convex dark quadrilaterals (outer outlines of dark regions) in an 8-bit grey frame.

    Thresholds with Otsu and with an adaptive mean (for uneven light), keeps the outer contours
    that approxPolyDP reduces to 4 convex vertices. Each quad is (4, 2) float64, clockwise on
    screen. Near-duplicates from the two thresholds are merged.
    """
    h, w = gray.shape
    binaries = [cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)[1]]
    block = int(max(15, (min(h, w) // 8) | 1))
    binaries.append(cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                          cv2.THRESH_BINARY_INV, block, 7))
    quads: list[np.ndarray] = []
    for binary in binaries:
        contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hierarchy is None:
            continue
        for contour, hier in zip(contours, hierarchy[0]):
            if hier[3] != -1 or len(contour) < 4 * min_side_px:
                continue  # a hole, or too small
            peri = cv2.arcLength(contour, True)
            approx = cv2.approxPolyDP(contour, 0.03 * peri, True)
            if len(approx) != 4 or not cv2.isContourConvex(approx):
                continue
            q = approx.reshape(4, 2).astype(np.float64)
            sides = np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)
            if sides.min() < min_side_px or cv2.contourArea(approx.astype(np.float32)) < min_side_px ** 2:
                continue
            if np.any(q <= 1) or np.any(q[:, 0] >= w - 2) or np.any(q[:, 1] >= h - 2):
                continue  # touches the frame edge: cut off
            q = _clockwise(q)
            if not any(np.max(np.linalg.norm(_align(q, p) - p, axis=1)) < 0.1 * sides.min() for p in quads):
                quads.append(q)
    return quads


def _clockwise(q: np.ndarray) -> np.ndarray:
    """Order (4, 2) vertices clockwise on screen (image y down: positive shoelace area)."""
    x, y = q[:, 0], q[:, 1]
    area = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return q if area > 0 else q[::-1].copy()


def _align(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``q`` cyclically shifted to best match ``ref`` vertex by vertex."""
    shifts = [np.roll(q, k, axis=0) for k in range(4)]
    return min(shifts, key=lambda s: np.sum((s - ref) ** 2))


def detect_artoolkit_marker(frame_bgr: np.ndarray, pattern: Pattern,
                            min_confidence: float = DEFAULT_MIN_CONFIDENCE,
                            ratio: float = PATTERN_RATIO) -> tuple[np.ndarray, float] | None:
    """The best match of ``pattern`` in a BGR frame: (corners (4, 2) px in CONVENTIONS order,
    i.e. the template's top-left first, clockwise; confidence = correlation in [-1, 1]), or None
    when no quad correlates above ``min_confidence``."""
    bgr = frame_bgr if frame_bgr.ndim == 3 else cv2.cvtColor(frame_bgr, cv2.COLOR_GRAY2BGR)
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    best: tuple[np.ndarray, float] | None = None
    for quad in find_dark_quads(gray):
        corr = pattern_correlation(sample_interior(bgr, quad, ratio), pattern)
        h = int(np.argmax(corr))
        conf = float(corr[h])
        if conf < min_confidence or (best is not None and conf <= best[1]):
            continue
        # Sample row/col 0 lies at quad[0]; if it matches rotation h (the template turned h x 90
        # degrees counter-clockwise) the template's top-left is at quad[(4 - h) % 4] (arGetCode's
        # "dir"), and the rest follow clockwise.
        order = [(4 - h + k) % 4 for k in range(4)]
        best = (quad[order], conf)
    if best is None:
        return None
    corners = refine_quad_corners(gray, best[0])
    return corners, best[1]
