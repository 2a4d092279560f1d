"""Small typed dataclasses that pass between stages.

Frames (CONVENTIONS.md):
- Marker frame M, metres: origin at the centre of the marker's black square, +X along the
  printed top edge (left to right), +Y from bottom edge to top edge, +Z out of the printed face
  towards the camera. The floor is z = 0.
- Camera frame C: OpenCV's (x right, y down, z forward).
- A pose (R, t) maps marker to camera: X_C = R @ X_M + t.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics with OpenCV distortion, for frames of ``width`` x ``height`` pixels."""

    K: np.ndarray  # (3, 3) float64, pixels
    dist: np.ndarray  # (N,) float64 OpenCV distortion coefficients (k1 k2 p1 p2 [k3 ...])
    width: int
    height: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, np.float64).reshape(3, 3))
        object.__setattr__(self, "dist", np.asarray(self.dist, np.float64).ravel())

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        # Asked several times per frame: worked out once (the arrays are not changed in place).
        known = self.__dict__.get("_has_distortion")
        if known is None:
            known = bool(np.any(np.abs(self.dist) > 0))
            object.__setattr__(self, "_has_distortion", known)
        return known

    def scaled_to(self, width: int, height: int) -> "Camera":
        """The same camera for frames resized to ``width`` x ``height`` (pixel-centre exact).

        Pixel centres sit at integer coordinates (OpenCV), so a scale s maps c to
        s * (c + 0.5) - 0.5.
        """
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return Camera(K, self.dist.copy(), int(width), int(height))

    @staticmethod
    def from_fov(width: int, height: int, hfov_deg: float = 60.0) -> "Camera":
        """A distortion-free camera with the given horizontal field of view, centred."""
        f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
        return Camera(K, np.zeros(5), width, height)


@dataclass(frozen=True)
class Pose:
    """Rigid transform from the marker frame M to the camera frame C: X_C = R X_M + t (metres)."""

    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,) metres

    def __post_init__(self) -> None:
        object.__setattr__(self, "R", np.asarray(self.R, np.float64).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, np.float64).reshape(3))

    @property
    def rvec(self) -> np.ndarray:
        import cv2

        return cv2.Rodrigues(self.R)[0].ravel()

    @staticmethod
    def from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> "Pose":
        import cv2

        R = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))[0]
        return Pose(R, np.asarray(tvec, np.float64).ravel())

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous marker-to-camera matrix."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    def inverse_matrix(self) -> np.ndarray:
        """(4, 4) camera-to-marker matrix."""
        T = np.eye(4)
        T[:3, :3] = self.R.T
        T[:3, 3] = -self.R.T @ self.t
        return T

    @property
    def camera_center_m(self) -> np.ndarray:
        """The camera's optical centre in M, metres."""
        return -self.R.T @ self.t

    def to_camera(self, X_m: np.ndarray) -> np.ndarray:
        """Points (..., 3) in M to C."""
        return np.asarray(X_m) @ self.R.T + self.t

    @staticmethod
    def look_at(eye_m: np.ndarray, target_m: np.ndarray, up_m=(0.0, 0.0, 1.0)) -> "Pose":
        """The pose of a camera at ``eye_m`` looking at ``target_m`` (both in M) with image-up
        roughly along ``up_m``."""
        eye = np.asarray(eye_m, np.float64)
        z = np.asarray(target_m, np.float64) - eye
        z /= np.linalg.norm(z)
        up = np.asarray(up_m, np.float64)
        x = np.cross(z, up)  # camera x (right) = forward x up, since camera y points down
        if np.linalg.norm(x) < 1e-9:
            x = np.cross(z, [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])  # rows: camera axes expressed in M
        return Pose(R, -R @ eye)


@dataclass(frozen=True)
class MarkerSpec:
    family: str  # aruco | apriltag | artoolkit
    dictionary: str | None  # OpenCV predefined dictionary name for aruco/apriltag
    id: int | None
    size_m: float  # side of the black square
    pattern: Path | None = None  # artoolkit template file (absolute once loaded)


@dataclass(frozen=True)
class ProbeSpec:
    center_m: np.ndarray  # (3,) centre of the mirror ball in M
    radius_m: float
    reflectance: np.ndarray = field(default_factory=lambda: np.ones(3))  # (3,) RGB

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", np.asarray(self.center_m, np.float64).reshape(3))
        refl = np.broadcast_to(np.asarray(self.reflectance, np.float64), (3,)).copy()
        object.__setattr__(self, "reflectance", refl)


@dataclass(frozen=True)
class Rig:
    """The physical set-up: one marker, one mirror ball at a known offset, white paper."""

    marker: MarkerSpec
    probe: ProbeSpec
    paper_albedo: float = 0.85  # diffuse albedo of the paper the marker is printed on
    source: Path | None = None  # the rig file it came from, for messages
