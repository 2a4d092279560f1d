"""High dynamic range from exposure brackets of the same view.

Each 8-bit frame is linearised (sRGB decoding by default, or a camera response recovered by
Debevec & Malik's method), divided by its exposure relative to the first frame, and the frames
are averaged with a hat weight that is zero at codes 0 and 255 (clipped or black codes carry no
information). The result is linear RGB float32 in the camera units of the first (reference)
exposure: where the reference is not clipped, it agrees with core.color.decode_8bit of it.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from probelit.core.color import srgb_to_linear
from probelit.core.errors import ProbelitError

_SRGB_LUT = srgb_to_linear(np.arange(256, dtype=np.float32) / 255.0)  # as core.color.decode_8bit

# Hat weight on 8-bit codes: 0 at 0 and 255, 1 in the middle.
HAT = (1.0 - np.abs(np.arange(256, dtype=np.float32) - 127.5) / 127.5).astype(np.float32)
HAT[0] = HAT[255] = 0.0


def _check(frames_bgr: Sequence[np.ndarray]) -> list[np.ndarray]:
    frames = [np.asarray(f) for f in frames_bgr]
    if not frames:
        raise ProbelitError("brackets: no frames given")
    for i, f in enumerate(frames):
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            raise ProbelitError(f"bracket {i}: expected an 8-bit BGR image, got {f.dtype} {f.shape}")
        if f.shape != frames[0].shape:
            raise ProbelitError(f"bracket {i}: size {f.shape[1]}x{f.shape[0]} differs from the first frame's "
                                f"{frames[0].shape[1]}x{frames[0].shape[0]}")
    return frames


def calibrate_response(frames_bgr: Sequence[np.ndarray], exposure_times: Sequence[float], *,
                       samples: int = 70, smoothness: float = 10.0) -> np.ndarray:
    """(256, 3) RGB inverse camera response (linear value at each code) by Debevec & Malik
    (cv2.createCalibrateDebevec), scaled so that code 255 maps to 1.0 (the clip level) in
    every channel, for core.color.decode_8bit(response=...)."""
    frames = _check(frames_bgr)
    if len(frames) < 2:
        raise ProbelitError("brackets: a camera response needs at least two exposures")
    times = np.asarray(exposure_times, np.float32)
    cal = cv2.createCalibrateDebevec(samples=samples, lambda_=smoothness)
    resp = cal.process(frames, times).reshape(256, 3)[:, ::-1].astype(np.float64)  # BGR -> RGB
    resp = np.maximum.accumulate(np.maximum(resp, 1e-9), axis=0)  # a response never decreases
    return (resp / resp[255]).astype(np.float32)


def estimate_exposure_ratios(frames_bgr: Sequence[np.ndarray], response: np.ndarray | None = None) -> np.ndarray:
    """(N,) exposures relative to the first frame, estimated from the frames: sorted by
    brightness, each is compared with the placed frame sharing the most pixels well exposed in
    both (codes 20..235): the median ratio of linear values, chained."""
    frames = _check(frames_bgr)
    lut = _lut(response)
    order = np.argsort([float(np.mean(f)) for f in frames])
    ok = [(f[..., ::-1] > 20) & (f[..., ::-1] < 235) for f in frames]  # RGB, as _linear
    rel = np.ones(len(frames))
    for i, b in enumerate(order[1:], 1):
        # Pair with the already-placed frame that shares the most well-exposed pixels.
        counts = [np.count_nonzero(ok[a] & ok[b]) for a in order[:i]]
        a = order[int(np.argmax(counts))]
        good = ok[a] & ok[b]
        if np.count_nonzero(good) < 50:
            raise ProbelitError("brackets: too few well-exposed pixels shared by the exposures to "
                                "estimate their ratios; give the exposure times")
        rel[b] = rel[a] * float(np.median(_linear(frames[b], lut)[good] / _linear(frames[a], lut)[good]))
    return rel / rel[0]


def _lut(response: np.ndarray | None) -> np.ndarray:
    if response is None:
        return np.repeat(_SRGB_LUT[:, None], 3, axis=1)
    lut = np.asarray(response, np.float32)
    return np.repeat(lut[:, None], 3, axis=1) if lut.ndim == 1 else lut.reshape(256, 3)


def _linear(frame_bgr: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear RGB of a BGR 8-bit frame through a (256, 3) RGB table (per channel)."""
    rgb = frame_bgr[..., ::-1]
    return np.stack([lut[rgb[..., c], c] for c in range(3)], -1)


def merge_brackets(frames_bgr: Sequence[np.ndarray], exposures: Sequence[float] | None = None, *,
                   response: str | np.ndarray = "srgb") -> np.ndarray:
    """Merge exposure brackets (N frames (H, W, 3) uint8 BGR of the same view) into linear RGB
    float32 (H, W, 3) in the camera units of the first frame.

    ``exposures``: exposure times (seconds) or factors; only their ratios to the first matter;
    None estimates them from the frames. ``response``: "srgb" (default), "debevec" (recovered
    from the brackets, needs exposures) or a (256, 3)/(256,) inverse response table.
    Where every frame is clipped, the shortest exposure's (clipped) value is kept; where every
    frame is black, the longest exposure's.
    """
    frames = _check(frames_bgr)
    if isinstance(response, str):
        if response == "srgb":
            lut = _lut(None)
        elif response == "debevec":
            if exposures is None:
                raise ProbelitError("brackets: the Debevec response needs the exposure times")
            lut = calibrate_response(frames, exposures)
        else:
            raise ProbelitError(f"response {response!r}: use 'srgb', 'debevec' or a table")
    else:
        lut = _lut(response)
    if exposures is None:
        rel = estimate_exposure_ratios(frames, lut)
    else:
        ex = np.asarray(exposures, np.float64).ravel()
        if len(ex) != len(frames) or not np.all(ex > 0):
            raise ProbelitError(f"brackets: need {len(frames)} positive exposures, got {list(ex)}")
        rel = ex / ex[0]
    num = np.zeros(frames[0].shape, np.float32)
    den = np.zeros(frames[0].shape, np.float32)
    for f, k in zip(frames, rel):
        w = HAT[f[..., ::-1]]
        num += w * (_linear(f, lut) / np.float32(k))
        den += w
    out = num / np.maximum(den, 1e-12)
    none = den <= 0
    if none.any():
        short, long_ = int(np.argmin(rel)), int(np.argmax(rel))
        fs = frames[short][..., ::-1]
        fallback = np.where(fs >= 128, _linear(frames[short], lut) / np.float32(rel[short]),
                            _linear(frames[long_], lut) / np.float32(rel[long_]))
        out = np.where(none, fallback, out)
    return out.astype(np.float32)
