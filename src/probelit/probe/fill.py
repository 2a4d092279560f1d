"""Fill the directions a mirror ball does not show (blind spot, camera reflection, off-frame).

Push-pull (a masked image pyramid): every hole texel gets a smooth weighted average of the
observed texels around it, wrapping across the equirect's seam. A filled value is capped at a
high quantile of the observed ring around the hole, so a lamp next to the hole is not smeared
into it: filling never invents a bright light.
"""

from __future__ import annotations

import cv2
import numpy as np


def push_pull_fill(img: np.ndarray, valid: np.ndarray, wrap: bool = True) -> np.ndarray:
    """(H, W, C) float32 copy of ``img`` with texels where ``valid`` (H, W) is False replaced by
    a smooth extension of the valid ones; with ``wrap`` the columns are periodic (equirect)."""
    img = np.asarray(img, np.float32)
    h, w = valid.shape
    pad = w // 4 if wrap else 0
    wgt = valid.astype(np.float32)
    col = img * wgt[..., None]
    if pad:
        col = np.concatenate([col[:, -pad:], col, col[:, :pad]], axis=1)
        wgt = np.concatenate([wgt[:, -pad:], wgt, wgt[:, :pad]], axis=1)
    levels = [(col, wgt)]
    while min(levels[-1][1].shape) > 2:
        c, m = levels[-1]
        levels.append((cv2.pyrDown(c), cv2.pyrDown(m)))
    # Pull: from the coarsest level up, keep each level's own average where it has support.
    c, m = levels[-1]
    filled = c / np.maximum(m, 1e-12)[..., None]
    for c, m in reversed(levels[:-1]):
        up = cv2.resize(filled, (m.shape[1], m.shape[0]), interpolation=cv2.INTER_LINEAR)
        own = c / np.maximum(m, 1e-12)[..., None]
        a = np.clip(m * 4.0, 0.0, 1.0)[..., None]  # full trust once a quarter of the support is data
        filled = a * own + (1.0 - a) * up
    if pad:
        filled = filled[:, pad:pad + w]
    return np.where(valid[..., None], img, filled).astype(np.float32)


def fill_holes(img: np.ndarray, valid: np.ndarray, *, lowres: int = 4, cap_quantile: float = 0.9,
               wrap: bool = True) -> np.ndarray:
    """Fill the holes (``valid`` False) of an equirect (H, W, C) float32 by push-pull.

    The fill is computed on a grid ``lowres`` times coarser (holes are filled smoothly anyway)
    and each channel is capped at the ``cap_quantile`` of the observed texels bordering the
    holes; observed texels are returned unchanged. All-invalid gives zeros.
    """
    img = np.asarray(img, np.float32)
    if valid.all():
        return img.copy()
    if not valid.any():
        return np.zeros_like(img)
    h, w = valid.shape
    k = lowres if (lowres > 1 and h % lowres == 0 and w % lowres == 0 and h // lowres >= 4) else 1
    m = valid.astype(np.float32)
    if k > 1:
        cw = cv2.resize(img * m[..., None], (w // k, h // k), interpolation=cv2.INTER_AREA)
        mw = cv2.resize(m, (w // k, h // k), interpolation=cv2.INTER_AREA)
    else:
        cw, mw = img * m[..., None], m
    own = cw / np.maximum(mw, 1e-12)[..., None]
    seen = mw > 0.5
    low = push_pull_fill(own, seen, wrap)
    # Cap at the ring of observed texels around the holes: no lamp gets smeared into a hole.
    hole = ~seen
    ring = cv2.dilate(hole.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & seen
    if wrap:
        ring[:, 0] |= seen[:, 0] & hole[:, -1]
        ring[:, -1] |= seen[:, -1] & hole[:, 0]
    src = own[ring] if ring.any() else own[seen]
    if len(src):
        low = np.minimum(low, np.quantile(src, cap_quantile, axis=0).astype(np.float32))
    if k > 1:
        wl = w // k
        padded = np.concatenate([low[:, -1:], low, low[:, :1]], axis=1) if wrap else \
            np.concatenate([low[:, :1], low, low[:, -1:]], axis=1)
        up = cv2.resize(padded, ((wl + 2) * k, h), interpolation=cv2.INTER_LINEAR)[:, k:k + w]
    else:
        up = low
    return np.where(valid[..., None], img, up)
