"""Small statistics helpers for the per-frame probe update."""

from __future__ import annotations

import numpy as np


def median0(a: np.ndarray) -> np.ndarray:
    """np.median(a, axis=0) of a non-empty, NaN-free (N, ...) array: the same values without
    np.median's per-call overhead (tens of microseconds, on the few hundred samples used per
    frame here)."""
    s = np.sort(a, axis=0)
    m = len(s) // 2
    return s[m] if len(s) % 2 else (s[m - 1] + s[m]) * 0.5
