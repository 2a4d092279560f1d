"""Camera files: OpenCV FileStorage YAML/JSON and ARToolKit's binary ``camera_para.dat``.

The OpenCV layout (CONVENTIONS.md, "Camera file") is the one OpenCV's calibration samples write:
``camera_matrix`` (3x3), ``distortion_coefficients`` (1xN), ``image_width``, ``image_height``.

ARToolKit v1 files hold a 3x4 projection ``mat`` and a four-parameter distortion
``dist_factor = (x0, y0, f, s)`` that maps an ideal (undistorted) pixel to the observed one::

    x = s (u_ideal - x0),  y = s (v_ideal - y0)
    d = 1 - f * 1e-8 * (x^2 + y^2)
    u_obs = x0 + d x,      v_obs = y0 + d y

Its distortion centre (x0, y0) need not be the principal point and it includes a scale s, which
OpenCV's model has no direct counterpart for, so :func:`artoolkit_to_opencv` fits an OpenCV camera
(fx, fy, cx, cy, k1, k2, p1, p2) to this mapping by least squares over the whole frame and
reports the fit's worst residual (0.21 px for the classic 640x480 file).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import cv2
import numpy as np

from probelit.core.errors import ProbelitError
from probelit.core.types import Camera

ARTOOLKIT_V1_BYTES = 136  # int32 xsize, ysize; float64 mat[3][4]; float64 dist_factor[4]


def load_camera(path: str | Path) -> Camera:
    """Read a camera file: OpenCV YAML/JSON (FileStorage) or ARToolKit ``camera_para.dat``.

    Raises ProbelitError naming the file when it is missing, unreadable or lacks a field.
    """
    path = Path(path)
    if not path.is_file():
        raise ProbelitError(f"camera file {path}: not found")
    raw = path.read_bytes()
    if not _looks_textual(raw) and (path.suffix.lower() == ".dat" or len(raw) == ARTOOLKIT_V1_BYTES):
        return _load_artoolkit(path, raw)
    return _load_opencv(path, raw)


def save_camera(path: str | Path, camera: Camera) -> None:
    """Write ``camera`` as OpenCV FileStorage YAML (``.json`` suffix: FileStorage JSON)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise ProbelitError(f"camera file {path}: cannot be written")
    fs.write("image_width", int(camera.width))
    fs.write("image_height", int(camera.height))
    fs.write("camera_matrix", np.asarray(camera.K, np.float64))
    fs.write("distortion_coefficients", np.asarray(camera.dist, np.float64).reshape(1, -1))
    fs.release()


def camera_for_frame(camera: Camera, width: int, height: int) -> Camera:
    """``camera`` for frames of ``width`` x ``height`` pixels (rescaled when the size differs).

    Distortion coefficients act on normalised coordinates and so stay as they are. A change of
    aspect ratio usually means a crop, not a resize; it is accepted (scaled per axis) since the
    caller cannot tell either, but a big mismatch is most likely the wrong camera file.
    """
    return camera.scaled_to(int(width), int(height))


# ----------------------------------------------------------------------------- OpenCV format

def _looks_textual(raw: bytes) -> bool:
    head = raw[:64]
    return head.lstrip().startswith((b"%YAML", b"{", b"---")) or all(
        32 <= b < 127 or b in (9, 10, 13) for b in head)


def _load_opencv(path: Path, raw: bytes) -> Camera:
    data = _read_filestorage(path)
    if data is None:
        data = _read_plain(path, raw)
    missing = [k for k in ("camera_matrix", "distortion_coefficients", "image_width", "image_height")
               if data.get(k) is None]
    if missing:
        raise ProbelitError(f"camera file {path}: missing field {missing[0]!r}")
    try:
        K = np.asarray(data["camera_matrix"], np.float64).reshape(3, 3)
    except ValueError:
        raise ProbelitError(f"camera file {path}: camera_matrix is not 3x3") from None
    dist = np.asarray(data["distortion_coefficients"], np.float64).ravel()
    if dist.size not in (0, 4, 5, 8, 12, 14):
        raise ProbelitError(f"camera file {path}: distortion_coefficients has {dist.size} values "
                            "(OpenCV takes 4, 5, 8, 12 or 14)")
    try:
        w, h = int(data["image_width"]), int(data["image_height"])
    except (TypeError, ValueError):
        raise ProbelitError(f"camera file {path}: image_width/image_height are not integers") from None
    if w <= 0 or h <= 0:
        raise ProbelitError(f"camera file {path}: image size {w}x{h} is not positive")
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9:
        raise ProbelitError(f"camera file {path}: camera_matrix is not a valid intrinsic matrix")
    if not np.all(np.isfinite(dist)):
        raise ProbelitError(f"camera file {path}: distortion_coefficients are not finite")
    return Camera(K, dist if dist.size else np.zeros(5), w, h)


def _read_filestorage(path: Path) -> dict | None:
    """The four fields through cv2.FileStorage, or None when FileStorage cannot parse the file."""
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # FileStorage's parser rejects YAML without a %YAML header
        return None
    if not fs.isOpened():
        return None
    try:
        out = {}
        for key in ("camera_matrix", "distortion_coefficients", "image_width", "image_height"):
            node = fs.getNode(key)
            out[key] = None if node.empty() else _node_value(node)
        return out
    finally:
        fs.release()


def _node_value(node: "cv2.FileNode"):
    if node.isMap():  # an !!opencv-matrix
        return node.mat()
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt() or node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    return None


def _read_plain(path: Path, raw: bytes) -> dict:
    """Fallback for hand-written YAML/JSON (no ``%YAML:1.0`` header, plain nested lists)."""
    import yaml

    text = raw.decode("utf-8", errors="replace")
    try:
        data = json.loads(text) if text.lstrip().startswith("{") else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as err:
        raise ProbelitError(f"camera file {path}: not readable as YAML or JSON "
                            f"({str(err).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ProbelitError(f"camera file {path}: not a camera file (expected a mapping)")
    out = {}
    for key, value in data.items():
        if isinstance(value, dict) and "data" in value:  # opencv-matrix written as a mapping
            value = value["data"]
        out[key] = value
    return out


# ----------------------------------------------------------------------------- ARToolKit format

def _load_artoolkit(path: Path, raw: bytes) -> Camera:
    if len(raw) != ARTOOLKIT_V1_BYTES:
        raise ProbelitError(f"camera file {path}: {len(raw)} bytes; only ARToolKit v1 "
                            f"camera_para.dat ({ARTOOLKIT_V1_BYTES} bytes) is read")
    xsize, ysize = struct.unpack(">2i", raw[:8])
    vals = struct.unpack(">16d", raw[8:])
    mat = np.array(vals[:12]).reshape(3, 4)
    dist_factor = np.array(vals[12:16])
    if not (0 < xsize < 100000 and 0 < ysize < 100000) or not np.all(np.isfinite(vals)):
        raise ProbelitError(f"camera file {path}: not an ARToolKit camera_para.dat "
                            f"(image size {xsize}x{ysize})")
    if mat[0, 0] <= 0 or mat[1, 1] <= 0 or dist_factor[3] <= 0:
        raise ProbelitError(f"camera file {path}: ARToolKit parameters are not valid")
    return artoolkit_to_opencv(mat, dist_factor, xsize, ysize)[0]


def artoolkit_ideal_to_observed(uv_ideal: np.ndarray, dist_factor: np.ndarray) -> np.ndarray:
    """ARToolKit v1 ``arParamIdeal2Observ``: (N, 2) ideal pixels -> (N, 2) observed pixels."""
    x0, y0, f, s = (float(v) for v in dist_factor)
    x = (uv_ideal[:, 0] - x0) * s
    y = (uv_ideal[:, 1] - y0) * s
    d = 1.0 - f * 1e-8 * (x * x + y * y)
    return np.stack([x * d + x0, y * d + y0], axis=1)


def artoolkit_to_opencv(mat: np.ndarray, dist_factor: np.ndarray, width: int,
                        height: int) -> tuple[Camera, float]:
    """An OpenCV Camera that reproduces ARToolKit's projection + v1 distortion over the frame.

    ``mat`` (3, 3|4) ARToolKit projection (pixels), ``dist_factor`` (4,) = (x0, y0, f, s).
    Fits fx, fy, cx, cy (skew kept from ``mat``), k1, k2, p1, p2 on a grid of rays covering the
    frame plus a 5 % margin. Returns (camera, worst residual of the fit in pixels).
    """
    from scipy.optimize import least_squares

    mat = np.asarray(mat, np.float64)
    Ka = mat[:3, :3] / mat[2, 2]
    # Rays through a grid of ideal pixels, then where ARToolKit says they are observed.
    gu, gv = np.meshgrid(np.linspace(-0.05, 1.05, 23) * width, np.linspace(-0.05, 1.05, 17) * height)
    uv_ideal = np.stack([gu.ravel(), gv.ravel()], axis=1)
    rays = np.linalg.solve(Ka, np.vstack([uv_ideal.T, np.ones(len(uv_ideal))])).T
    xn = rays[:, :2] / rays[:, 2:3]
    uv_obs = artoolkit_ideal_to_observed(uv_ideal, dist_factor)
    skew = Ka[0, 1]

    def project(p):
        fx, fy, cx, cy, k1, k2, p1, p2 = p
        x, y = xn[:, 0], xn[:, 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([fx * xd + skew * yd + cx, fy * yd + cy], axis=1)

    x0, y0, _, s = dist_factor
    p0 = np.array([Ka[0, 0] * s, Ka[1, 1] * s, x0 + s * (Ka[0, 2] - x0), y0 + s * (Ka[1, 2] - y0),
                   0.0, 0.0, 0.0, 0.0])
    sol = least_squares(lambda p: (project(p) - uv_obs).ravel(), p0, method="lm")
    fx, fy, cx, cy, k1, k2, p1, p2 = sol.x
    K = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    cam = Camera(K, np.array([k1, k2, p1, p2, 0.0]), int(width), int(height))
    resid = np.linalg.norm(project(sol.x) - uv_obs, axis=1)
    return cam, float(resid.max())
