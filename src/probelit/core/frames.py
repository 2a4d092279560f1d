"""Fixed geometric conventions: marker corners in M and model up-axis into M."""

from __future__ import annotations

import numpy as np


def marker_object_points(size_m: float) -> np.ndarray:
    """(4, 3) float64 corners of the black square in M, in OpenCV's ArUco order.

    Top-left, top-right, bottom-right, bottom-left as the marker is printed:
    (-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0).
    """
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


# Y-up model coordinates (glTF, and OBJ etc. by default) enter M as (x, y, z) -> (x, -z, y).
Y_UP_TO_MARKER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def model_to_marker(up: str = "y", scale: float = 1.0, yaw_deg: float = 0.0,
                    offset_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) matrix taking model coordinates (metres) into M.

    ``up`` is the model's up axis ('y' for glTF and the default, 'z' for Z-up files). The model
    is scaled, turned ``yaw_deg`` about +Z (counter-clockwise seen from above), then moved by
    ``offset_m``.
    """
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' or 'z', not {up!r}")
    A = Y_UP_TO_MARKER if up == "y" else np.eye(3)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = Rz @ A * float(scale)
    T[:3, 3] = np.asarray(offset_m, np.float64)
    return T
