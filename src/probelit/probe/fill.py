"""Fill the directions a mirror ball does not show (blind spot, camera reflection, off-frame).

Push-pull (a masked image pyramid): every hole texel gets a smooth weighted average of the
observed texels around it, wrapping across the equirect's seam. A filled value is capped at a
high quantile of the observed ring around the hole, so a lamp next to the hole is not smeared
into it: filling never invents a bright light.

(Arrays here avoid NumPy broadcasts of (H, W, 1) against (H, W, 3): they are slow; OpenCV's
masked copies do the same work in a fraction of the time.)
"""

from __future__ import annotations

import cv2
import numpy as np


def push_pull_fill(img: np.ndarray, valid: np.ndarray, wrap: bool = True, max_levels: int = 6,
                   invalid_is_zero: bool = False) -> np.ndarray:
    """(H, W, C) float32: ``img`` where ``valid`` (H, W) is True, elsewhere a smooth extension
    of the valid texels (up to ``max_levels`` pyramid levels); with ``wrap`` the columns are
    periodic (equirect). ``invalid_is_zero``: ``img`` is already 0 where not valid."""
    img = np.asarray(img, np.float32)
    h, w = valid.shape
    m = valid.astype(np.float32)
    # premultiplied (weights 0/1)
    col = img if invalid_is_zero else cv2.copyTo(img, valid.view(np.uint8), np.zeros_like(img))
    pad = w // 4 if wrap else 0
    if pad:
        col = np.concatenate([col[:, -pad:], col, col[:, :pad]], axis=1)
        m = np.concatenate([m[:, -pad:], m, m[:, :pad]], axis=1)
    levels = [(col, m)]
    while min(levels[-1][1].shape) > 2 and len(levels) < max_levels:
        c, mm = levels[-1]
        levels.append((cv2.pyrDown(c), cv2.pyrDown(mm)))
    c, mm = levels[-1]
    filled = c / np.maximum(mm, 1e-12)[..., None]
    for c, mm in reversed(levels[:-1]):
        up = cv2.pyrUp(filled, dstsize=(mm.shape[1], mm.shape[0]))  # cheap on tiny levels
        if up.ndim == 2:
            up = up[..., None]
        own = c / np.maximum(mm, 1e-12)[..., None]
        a = np.minimum(mm * 4.0, 1.0)[..., None]  # full trust once a quarter of the support is data
        filled = up + a * (own - up)
    if pad:
        filled = filled[:, pad:pad + w]
    out = np.ascontiguousarray(filled, np.float32)
    cv2.copyTo(img, valid.view(np.uint8), out)
    return out


def dilate3(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: ``mask`` (H, W) bool dilated by a 3 x 3 square (nothing beyond the edges);
    separable, in place on two copies (cheaper than cv2.dilate's set-up on small masks)."""
    d = mask.copy()
    d[1:] |= mask[:-1]
    d[:-1] |= mask[1:]
    e = d.copy()
    e[:, 1:] |= d[:, :-1]
    e[:, :-1] |= d[:, 1:]
    return e


def fill_holes(img: np.ndarray, valid: np.ndarray, *, lowres: int = 4, cap_quantile: float = 0.9,
               wrap: bool = True, invalid_is_zero: bool = False, compiled: bool = True,
               in_place: bool = False) -> np.ndarray:
    """Fill the holes (``valid`` False) of an equirect (H, W, C) float32 by push-pull.

    The fill is computed on a grid ``lowres`` times coarser (holes are filled smoothly anyway)
    and each channel is capped at the ``cap_quantile`` of the observed texels bordering the
    holes; observed texels are returned unchanged. ``invalid_is_zero`` says the hole texels of
    ``img`` are already 0 (saves a copy). All-invalid gives zeros.

    ``compiled``: one fused kernel (:func:`probelit.probe.kernels.fill_holes_kernel`: a 2 x 2
    box push-pull and bilinear up-sampling) for (H, W, 3) images; False: this module's OpenCV
    pyramid (Gaussian pyrDown/pyrUp), the reference the tests compare it with. ``in_place``:
    the compiled fill writes the holes into ``img`` itself (a contiguous float32 map the caller
    owns) and returns it.
    """
    img = np.asarray(img, np.float32)
    valid = np.ascontiguousarray(valid, bool)
    if valid.all():
        return img.copy()
    if not valid.any():
        return np.zeros_like(img)
    h, w = valid.shape
    vu8 = valid.view(np.uint8)
    k = lowres if (lowres > 1 and h % lowres == 0 and w % lowres == 0 and h // lowres >= 4) else 1
    if compiled and img.ndim == 3 and img.shape[2] == 3:
        from probelit.probe.kernels import fill_holes_kernel

        src = np.ascontiguousarray(img)
        return fill_holes_kernel(src, valid, k, bool(wrap), float(cap_quantile), 6, bool(in_place and src is img))
    if k > 1:
        zeroed = img if invalid_is_zero else cv2.copyTo(img, vu8, np.zeros_like(img))
        cw = cv2.resize(zeroed, (w // k, h // k), interpolation=cv2.INTER_AREA)
        mw = cv2.resize(valid.astype(np.float32), (w // k, h // k), interpolation=cv2.INTER_AREA)
        own = cw / np.maximum(mw, 1e-12)[..., None]
        seen = mw > 0.5
    else:
        own, seen = img, valid
    low = push_pull_fill(own, seen, wrap, invalid_is_zero=invalid_is_zero and k == 1)
    # Cap at the ring of observed texels around the holes: no lamp gets smeared into a hole.
    hole = ~seen
    ring = dilate3(hole) & seen
    if wrap:
        ring[:, 0] |= seen[:, 0] & hole[:, -1]
        ring[:, -1] |= seen[:, -1] & hole[:, 0]
    src = own[ring] if ring.any() else own[seen]
    if len(src):
        srt = np.sort(src, axis=0)
        cap = srt[int(round(cap_quantile * (len(srt) - 1)))]
        low = np.minimum(low, cap.astype(np.float32))
    if k > 1:
        padded = np.concatenate([low[:, -1:], low, low[:, :1]], axis=1) if wrap else \
            np.concatenate([low[:, :1], low, low[:, -1:]], axis=1)
        if k in (2, 4, 8):  # pyrUp steps (Gaussian, smooth; a fraction of a texel off-centre: fine for a fill)
            up = padded
            for _ in range(int(np.log2(k))):
                up = cv2.pyrUp(up)
        else:
            up = cv2.resize(padded, ((w // k + 2) * k, h), interpolation=cv2.INTER_LINEAR)
        out = np.ascontiguousarray(up[:, k:k + w])
    else:
        out = np.ascontiguousarray(low)
    cv2.copyTo(img, vu8, out)
    return out
