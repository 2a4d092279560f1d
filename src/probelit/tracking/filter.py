"""One Euro filtering of marker poses (Casiez, Roussel & Vogel, CHI 2012), and a stillness signal.

The One Euro filter is a first-order low-pass whose cutoff rises with the (low-passed) speed:
``cutoff = min_cutoff + beta * |speed|``. Slow motion is smoothed hard (no jitter), fast motion
lightly (little lag). Translation is filtered per component; rotation on the manifold: the raw
rotation is expressed relative to the previous filtered one as a rotation vector ``delta``, and
the filtered rotation steps a fraction alpha along it (a slerp with the adaptive alpha).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from probelit.core.types import Pose
from probelit.tracking.pose import rotation_angle_deg


def smoothing_factor(dt_s: float, cutoff_hz: np.ndarray | float) -> np.ndarray | float:
    """Exponential-smoothing alpha of a first-order low-pass with ``cutoff_hz`` sampled every ``dt_s``."""
    r = 2.0 * math.pi * np.asarray(cutoff_hz, np.float64) * dt_s
    return r / (r + 1.0)


class OneEuroFilter:
    """One Euro filter of a vector signal, per component (Casiez et al. 2012).

    ``min_cutoff_hz`` sets the smoothing at rest, ``beta`` (per unit of the signal's speed) how
    fast the cutoff rises with speed, ``d_cutoff_hz`` the low-pass on the speed estimate.
    """

    def __init__(self, min_cutoff_hz: float = 1.0, beta: float = 0.0, d_cutoff_hz: float = 1.0):
        self.min_cutoff_hz = float(min_cutoff_hz)
        self.beta = float(beta)
        self.d_cutoff_hz = float(d_cutoff_hz)
        self.reset()

    def reset(self) -> None:
        self.value: np.ndarray | None = None
        self.speed = None  # low-passed derivative, units of the signal per second

    def __call__(self, x: np.ndarray, dt_s: float) -> np.ndarray:
        x = np.asarray(x, np.float64)
        if self.value is None:
            self.value, self.speed = x.copy(), np.zeros_like(x)
            return self.value.copy()
        if dt_s <= 0:  # no time has passed (a repeated timestamp): nothing to update
            return self.value.copy()
        dx = (x - self.value) / dt_s
        self.speed = self.speed + smoothing_factor(dt_s, self.d_cutoff_hz) * (dx - self.speed)
        a = smoothing_factor(dt_s, self.min_cutoff_hz + self.beta * np.abs(self.speed))
        self.value = self.value + a * (x - self.value)
        return self.value.copy()


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) radians of a rotation matrix (3, 3)."""
    return cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (3,) radians."""
    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


@dataclass
class PoseFilterParams:
    """Tuning of :class:`PoseFilter`. Speeds: rad/s and m/s; cutoffs Hz.

    Defaults suit a hand-held or tripod camera at 30 fps with a 10 cm marker at ~0.5 m: at rest
    the rotation jitter drops ~4x, while at 30 deg/s and 0.15 m/s it lags under one frame
    (benchmarks/bench_tracking.py and tests/test_tracking_filter.py measure both).
    """

    min_cutoff_rot_hz: float = 0.2
    beta_rot: float = 12.0  # Hz per rad/s
    min_cutoff_trans_hz: float = 0.2
    beta_trans: float = 50.0  # Hz per m/s
    d_cutoff_hz: float = 0.7
    still_angular_dps: float = 2.0  # "camera still": the filtered pose turned slower than this...
    still_linear_mps: float = 0.01  # ...and moved slower than this...
    still_frames: int = 10  # ...on average over the last this many frames


class PoseFilter:
    """One Euro filter on a marker pose (see module doc) with a camera-still signal.

    Call :meth:`update` once per frame with the raw pose and the frame's time (seconds; default
    frame index / ``fps``). ``stable`` is True when, over the last ``still_frames`` frames, the
    filtered pose turned and moved slower on average than the thresholds (an average over a
    window, so that the residual jitter at rest does not flicker the signal).
    """

    def __init__(self, fps: float = 30.0, params: PoseFilterParams | None = None):
        self.fps = float(fps)
        self.params = params or PoseFilterParams()
        self.reset()

    def reset(self) -> None:
        p = self.params
        self._trans = OneEuroFilter(p.min_cutoff_trans_hz, p.beta_trans, p.d_cutoff_hz)
        self._R: np.ndarray | None = None
        self._omega = np.zeros(3)  # low-passed angular velocity, rad/s (in the filtered frame)
        self._t_last: float | None = None
        self._frames = 0
        self._history: deque[tuple[float, Pose]] = deque(maxlen=max(2, self.params.still_frames + 1))
        self.pose: Pose | None = None

    @property
    def angular_speed_dps(self) -> float:
        """Filtered angular speed, degrees per second."""
        return float(np.degrees(np.linalg.norm(self._omega)))

    @property
    def linear_speed_mps(self) -> float:
        """Filtered linear speed of the marker origin in C, metres per second."""
        s = self._trans.speed
        return 0.0 if s is None else float(np.linalg.norm(s))

    @property
    def stable(self) -> bool:
        """True when the filtered pose has been still over the last ``still_frames`` frames."""
        h = self._history
        if len(h) < h.maxlen:
            return False
        (t0, p0), (t1, p1) = h[0], h[-1]
        dt = t1 - t0
        if dt <= 0:
            return False
        turn = rotation_angle_deg(p0.R, p1.R) / dt
        move = float(np.linalg.norm(p1.t - p0.t)) / dt
        return turn < self.params.still_angular_dps and move < self.params.still_linear_mps

    def update(self, pose: Pose, timestamp_s: float | None = None) -> Pose:
        """Filter ``pose`` (the raw pose of this frame) and return the filtered pose."""
        t = self._frames / self.fps if timestamp_s is None else float(timestamp_s)
        dt = 0.0 if self._t_last is None else t - self._t_last
        self._t_last, self._frames = t, self._frames + 1
        trans = self._trans(pose.t, dt)
        if self._R is None:
            self._R, self._omega = pose.R.copy(), np.zeros(3)
        elif dt > 0:
            p = self.params
            delta = rotation_log(self._R.T @ pose.R)  # raw relative to the filtered, body frame
            self._omega += smoothing_factor(dt, p.d_cutoff_hz) * (delta / dt - self._omega)
            a = smoothing_factor(dt, p.min_cutoff_rot_hz + p.beta_rot * np.linalg.norm(self._omega))
            self._R = self._R @ rotation_exp(a * delta)
        self.pose = Pose(self._R, trans)
        if dt > 0 or not self._history:
            self._history.append((t, self.pose))
        return self.pose
