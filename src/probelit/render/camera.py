"""OpenGL matrices from OpenCV intrinsics and marker poses.

Conventions (stated once here):
- Matrices are returned in the column-vector convention (clip = P @ V @ X), as plain row-major
  NumPy arrays. GLSL wants column-major bytes, so upload them with :func:`gl_bytes`
  (``M.T`` as float32), which is what moderngl's ``Uniform.write`` expects.
- The eye frame is OpenCV's camera frame with y and z flipped (GL looks down -z, y up).
- Image rows: the render target's row 0 (GL's first row in memory, window y in [0, 1)) is the
  **top** row of the camera image, so a texture read back gives row 0 = top, exactly like a
  camera frame uploaded as-is. The projection therefore maps image v to window y = v + 0.5 (no
  flip in memory), and OpenCV pixel centres (integers) land on GL pixel centres (+0.5):
  NDC x = 2 (u + 0.5) / W - 1, NDC y = 2 (v + 0.5) / H - 1.
  Because of that y mirror, triangles that are counter-clockwise in the image are clockwise in
  NDC; the renderer does not cull back faces, and anyone who does must swap the front face.
"""

from __future__ import annotations

import numpy as np

from probelit.core.types import Camera, Pose

# OpenCV camera frame -> GL eye frame.
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def gl_projection(camera: Camera, near: float = 0.01, far: float = 20.0) -> np.ndarray:
    """(4, 4) float32 projection from the GL eye frame to clip space for ``camera``'s K.

    Exact for the principal point anywhere and for skew K[0, 1]; distortion is ignored here
    (the renderer renders undistorted and distorts the result). ``near``/``far`` in metres.
    """
    W, H = float(camera.width), float(camera.height)
    K = camera.K
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    # With x_c = x_e, y_c = -y_e, z_c = -z_e and w_clip = z_c:
    #   x_clip = (2 fx x_c + 2 s y_c + (2 cx + 1 - W) z_c) / W
    #   y_clip = (2 fy y_c + (2 cy + 1 - H) z_c) / H
    P = np.zeros((4, 4))
    P[0, 0] = 2 * fx / W
    P[0, 1] = -2 * s / W
    P[0, 2] = -(2 * cx + 1 - W) / W
    P[1, 1] = -2 * fy / H
    P[1, 2] = -(2 * cy + 1 - H) / H
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.astype(np.float32)


def gl_view(pose: Pose) -> np.ndarray:
    """(4, 4) float32 view matrix from M (metres) to the GL eye frame for ``pose``."""
    return (CV_TO_GL @ pose.matrix).astype(np.float32)


def gl_bytes(M: np.ndarray) -> bytes:
    """Column-major float32 bytes of ``M`` (row-major NumPy, column-vector convention) for a
    GLSL ``mat4``/``mat3`` uniform: ``prog['u_mvp'].write(gl_bytes(P @ V))``."""
    return np.ascontiguousarray(np.asarray(M, np.float32).T).tobytes()


def project_points_gl(camera: Camera, pose: Pose, X_m: np.ndarray) -> np.ndarray:
    """(N, 2) OpenCV pixel coordinates of points (N, 3) in M through the GL matrices
    (reference for tests: equals cv2.projectPoints without distortion)."""
    X = np.c_[np.asarray(X_m, np.float64), np.ones(len(X_m))]
    clip = (gl_projection(camera).astype(np.float64) @ gl_view(pose).astype(np.float64) @ X.T).T
    ndc = clip[:, :2] / clip[:, 3:4]
    u = (ndc[:, 0] + 1) * camera.width / 2 - 0.5
    v = (ndc[:, 1] + 1) * camera.height / 2 - 0.5
    return np.c_[u, v]
