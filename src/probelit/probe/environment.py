"""What the probe stage hands to the lighting stage."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ProbeObservation:
    """Where the mirror ball is in one frame, and how well it is seen."""

    center_px: np.ndarray  # (2,) projected sphere centre (x, y), pixels (not the outline centre)
    radius_px: float  # radius of the circle of equal area to the projected outline, pixels
    visible_fraction: float  # fraction of the outline inside the frame, 0..1
    sharpness: float  # edge-sharpness measure in [0, 1]; low = blurred
    outline_px: np.ndarray | None = None  # (N, 2) points of the true perspective outline (an ellipse)
    center_c: np.ndarray | None = None  # (3,) ball centre in the camera frame C, metres, after refinement
    offset_px: np.ndarray | None = None  # (2,) image shift found by the edge refinement, pixels


@dataclass
class Environment:
    """Radiance around the probe, in M, linear camera units, divided by the ball's reflectance."""

    equirect: np.ndarray  # (H, W, 3) float32, CONVENTIONS equirectangular layout
    confidence: np.ndarray  # (H, W) float32 in [0, 1]; 0 where nothing was observed (filled)
    clipped: np.ndarray  # (H, W) bool: observed at or above the sensor's clip level
    observation: ProbeObservation | None = None
    meta: dict = field(default_factory=dict)  # e.g. {"recovered_energy_scale": 3.1}
