"""The GL camera matrices put the marker where cv2.projectPoints does (half-pixel and y flip)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probelit.core.frames import marker_object_points
from probelit.core.types import Camera, Pose
from probelit.lighting.types import Lighting
from probelit.render.camera import project_points_gl
from probelit.render.model import Material, MeshPart, Model

pytestmark = pytest.mark.gl

SIZE_M = 0.1


def _camera(dist=None) -> Camera:
    # Principal point well off centre, fx != fy, 640 x 480.
    K = np.array([[610.0, 0.0, 352.7], [0.0, 598.0, 211.3], [0.0, 0.0, 1.0]])
    return Camera(K, np.zeros(5) if dist is None else np.asarray(dist), 640, 480)


def _pose() -> Pose:
    return Pose.from_rvec_tvec(np.array([0.45, -0.3, 0.12]), np.array([0.013, -0.021, 0.42]))


def _marker_model() -> Model:
    """The marker's black square as two white triangles in M."""
    corners = marker_object_points(SIZE_M).astype(np.float32)
    part = MeshPart(corners, np.tile(np.float32([0, 0, 1]), (4, 1)), None,
                    np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
                    Material.metallic_roughness((1, 1, 1, 1), 0.0, 1.0))
    return Model([part])


def _white_lighting() -> Lighting:
    sh = np.zeros((9, 3), np.float32)
    sh[0] = 1.0 / 0.282095  # uniform radiance 1
    return Lighting(sh=sh, lights=[])


def _render_alpha(camera: Camera, msaa: int, aa: str = "auto") -> np.ndarray:
    from probelit.render.renderer import Renderer

    r = Renderer(camera, msaa=msaa, ao=False, shadow_size=0, aa=aa)
    r.set_model(_marker_model())
    r.set_lighting(_white_lighting())
    layer = r.render(_pose())
    alpha = layer.read()[..., 3].copy()
    r.release()
    return alpha


def _inside_convex(px: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) bool: points (N, 2) inside convex polygon (4, 2) (either winding)."""
    s = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        s.append((b[0] - a[0]) * (px[:, 1] - a[1]) - (b[1] - a[1]) * (px[:, 0] - a[0]))
    s = np.stack(s, 1)
    return np.all(s > 0, 1) | np.all(s < 0, 1)


def _edge_distance(px: np.ndarray, poly: np.ndarray) -> np.ndarray:
    d = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        ab = b - a
        t = np.clip(((px - a) @ ab) / (ab @ ab), 0, 1)
        d.append(np.linalg.norm(px - (a + t[:, None] * ab), axis=1))
    return np.min(np.stack(d, 1), 1)


def test_matrices_match_project_points():
    cam, pose = _camera(), _pose()
    X = np.random.default_rng(1).uniform(-0.1, 0.1, (50, 3))
    ref = cv2.projectPoints(X, pose.rvec, pose.t, cam.K, np.zeros(5))[0].reshape(-1, 2)
    np.testing.assert_allclose(project_points_gl(cam, pose, X), ref, atol=1e-3)


def test_rasterised_marker_matches_project_points_pixel_for_pixel():
    """msaa=1: a pixel is covered iff its centre is inside the projected square (GL rule)."""
    cam = _camera()
    poly = cv2.projectPoints(marker_object_points(SIZE_M), _pose().rvec, _pose().t, cam.K,
                             np.zeros(5))[0].reshape(4, 2)
    alpha = _render_alpha(cam, msaa=1)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    px = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)
    inside = _inside_convex(px, poly)
    covered = alpha.ravel() > 0.5
    wrong = inside != covered
    assert inside.sum() > 5000
    # Only centres within a hair of an edge may disagree (float rounding), none 0.5 px away.
    assert np.all(_edge_distance(px[wrong], poly) < 0.02), _edge_distance(px[wrong], poly).max()


def _corners_from_alpha(alpha: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(4, 2) corners of the rendered square: each edge is located to sub-pixel precision
    from the integral of coverage across it, lines are fitted and intersected."""
    h, w = alpha.shape
    lines = []
    centre = poly.mean(0)
    for i in range(4):
        a, b = poly[i], poly[(i + 1) % 4]
        t_dir = (b - a) / np.linalg.norm(b - a)
        n = np.array([-t_dir[1], t_dir[0]])
        if n @ (centre - a) < 0:
            n = -n  # inward normal
        pts = []
        for t in np.linspace(0.2, 0.8, 25):
            p0 = a + t * (b - a) - 6 * n  # 6 px outside
            s = np.arange(0.125, 12.0, 0.25)  # midpoints: the sum is the integral
            q = p0[None] + s[:, None] * n[None]
            vals = cv2.remap(alpha, q[:, 0:1].astype(np.float32), q[:, 1:2].astype(np.float32),
                             cv2.INTER_LINEAR).ravel()
            # The edge sits where the 0 -> 1 step would have to be for the same integral.
            edge_s = 12.0 - vals.sum() * 0.25
            pts.append(p0 + edge_s * n)
        pts = np.array(pts, np.float32)
        vx, vy, x0, y0 = cv2.fitLine(pts, cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        lines.append((np.array([x0, y0]), np.array([vx, vy])))
    corners = []
    for i in range(4):
        (p, d), (q, e) = lines[(i - 1) % 4], lines[i]
        st = np.linalg.solve(np.stack([d, -e], 1), q - p)
        corners.append(p + st[0] * d)
    return np.array(corners)


@pytest.mark.parametrize("aa", ["coverage", "fxaa", "msaa"])
def test_marker_corners_within_half_pixel(aa):
    """The square's corners, located from the anti-aliased coverage, vs cv2.projectPoints."""
    cam = _camera()
    pose = _pose()
    ref = cv2.projectPoints(marker_object_points(SIZE_M), pose.rvec, pose.t, cam.K, np.zeros(5))[0].reshape(4, 2)
    alpha = _render_alpha(cam, msaa=4, aa=aa)
    assert ((alpha > 0.05) & (alpha < 0.95)).sum() > 100  # edges really are anti-aliased
    found = _corners_from_alpha(alpha, ref)
    err = np.linalg.norm(found - ref, axis=1)
    assert err.max() < 0.5, err
    assert err.max() < 0.2, err  # in practice much better than the target


def test_distorted_camera_overlay_lines_up():
    """With lens distortion the layer is distorted like the frame: coverage at each pixel
    equals whether its undistorted position is inside the undistorted square."""
    dist = np.array([-0.28, 0.09, 0.001, -0.0008, 0.0])
    cam = _camera(dist)
    pose = _pose()
    alpha = _render_alpha(cam, msaa=4)
    ref = cv2.projectPoints(marker_object_points(SIZE_M), pose.rvec, pose.t, cam.K, dist)[0].reshape(4, 2)
    poly_und = cv2.projectPoints(marker_object_points(SIZE_M), pose.rvec, pose.t, cam.K, np.zeros(5))[0].reshape(4, 2)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    px = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)
    und = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, dist, P=cam.K).reshape(-1, 2)
    inside = _inside_convex(und, poly_und)
    covered = alpha.ravel() > 0.5
    wrong = inside != covered
    assert inside.sum() > 5000
    assert np.all(_edge_distance(und[wrong], poly_und) < 0.6)
    # The distorted corners (cv2.projectPoints with distortion) are covered / at the edge.
    for c in ref:
        x, y = int(round(c[0])), int(round(c[1]))
        assert 0.1 < alpha[y - 1:y + 2, x - 1:x + 2].mean() < 0.9


def test_layer_rect_read_and_depth():
    from probelit.render.renderer import Renderer

    cam, pose = _camera(), _pose()
    r = Renderer(cam, ao=False, shadow_size=0)
    r.set_model(_marker_model())
    r.set_lighting(_white_lighting())
    layer = r.render(pose)
    full = layer.read()
    part, (x0, y0) = layer.read_rect()
    x0_, y0_, x1, y1 = layer.rect
    assert (x0, y0) == (x0_, y0_)
    np.testing.assert_array_equal(part, full[y0:y1, x0:x1])
    assert full[..., 3].sum() == pytest.approx(part[..., 3].sum())  # nothing outside the rect
    depth = np.frombuffer(layer.depth.read(), np.float32).reshape(cam.height, cam.width)
    assert np.all(depth[full[..., 3] > 0.99] < 1.0) and np.all(depth[full[..., 3] == 0] == 1.0)
    # Off-screen: an empty rectangle and an empty layer.
    away = Pose(pose.R, pose.t + np.array([5.0, 0.0, 0.0]))
    layer = r.render(away)
    assert layer.rect is None and layer.read()[..., 3].max() == 0.0
    r.release()
