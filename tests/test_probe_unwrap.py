"""Mirror-ball geometry: forward/inverse unwrap, the fast table path, maps, cube faces, fill."""

from __future__ import annotations

import numpy as np
import pytest

from probelit.core.envmap import equirect_directions, equirect_solid_angles
from probelit.core.types import Camera, Pose
from probelit.probe.cube import (FACE_NAMES, cube_directions, cube_solid_angles, cube_to_equirect,
                                 direction_to_cube, equirect_to_cube)
from probelit.probe.fill import fill_holes
from probelit.probe.unwrap import (BallView, direction_to_pixel, direction_to_pixel_exact, equirect_maps,
                                   max_gamma, pixel_to_direction)


def make_view(eye=(0.3, -0.35, 0.35), dist=None, radius=0.025) -> BallView:
    cam = Camera.from_fov(640, 480, 60) if dist is None else Camera(
        np.array([[520.0, 0, 330], [0, 515.0, 238], [0, 0, 1]]), np.asarray(dist), 640, 480)
    pose = Pose.look_at(eye, [0.0, 0.05, 0.03])
    return BallView(cam, pose.R, pose.to_camera([0.0, 0.11, 0.035]), radius, np.ones(3))


def random_dirs(n=4000, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("dist", [None, [0.12, -0.25, 0.001, -0.002, 0.08]])
def test_exact_inverse_is_undone_by_forward(dist):
    """direction -> ball pixel (exact) -> camera ray -> sphere -> reflection gives d back."""
    view = make_view(dist=dist)
    d = random_dirs()
    px, p, ok = direction_to_pixel_exact(view, d)
    assert ok.mean() > 0.9  # only a narrow cone behind the ball is hidden
    back, hit = pixel_to_direction(view, px[ok])
    assert hit.all()
    ang = np.degrees(np.arccos(np.clip(np.sum(back * d[ok], axis=1), -1, 1)))
    g = np.degrees(np.arccos(np.clip(d[ok] @ view.view_dir_m, -1, 1)))
    assert np.max(ang[g < 170]) < 1e-3
    # The reflection points face the camera and lie on the sphere.
    assert np.allclose(np.linalg.norm(p[ok] - view.center_c, axis=1), view.radius_m, atol=1e-9)


def test_hidden_directions_are_behind_the_ball():
    view = make_view()
    gmax = max_gamma(view.distance_ratio)
    d = random_dirs(20000, 1)
    g = np.arccos(np.clip(d @ view.view_dir_m, -1, 1))
    _, _, ok = direction_to_pixel_exact(view, d)
    # The fixed-point iteration stalls within a couple of degrees of the outline (grazing rays);
    # those directions lie deep inside the masked blind spot.
    assert ok[g < gmax - np.radians(3)].all() and not ok[g > gmax + 0.01].any()


@pytest.mark.parametrize("eye", [(0.3, -0.35, 0.35), (0.1, -0.1, 0.1), (0.5, -1.3, 0.8)])
def test_fast_table_matches_exact_solver(eye):
    view = make_view(eye)
    d = equirect_directions(128, 64).reshape(-1, 3).astype(np.float64)
    g = np.degrees(np.arccos(np.clip(d @ view.view_dir_m, -1, 1)))
    px_e, _, ok_e = direction_to_pixel_exact(view, d)
    px_f, ok_f = direction_to_pixel(view, d)
    sel = ok_e & ok_f & (g < 170)
    assert sel.sum() > 0.9 * len(d)
    assert np.max(np.hypot(*(px_e - px_f)[sel].T)) < 0.01


def test_orthographic_limit_is_the_half_vector():
    """Far away, the normal bisects d and the view direction (classic light probe)."""
    view = make_view((3.0, -3.5, 3.5))
    d = random_dirs(500, 2)
    g = np.arccos(np.clip(d @ view.view_dir_m, -1, 1))
    d = d[g < np.radians(150)]
    _, p, _ = direction_to_pixel_exact(view, d)
    n = (p - view.center_c) / view.radius_m @ view.R  # in M
    h = d + view.view_dir_m
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(n - h, axis=1)) < 0.02  # r/D ~ 0.005 -> small parallax


@pytest.mark.parametrize("eye", [(0.3, -0.35, 0.35), (0.1, -0.1, 0.1)])
def test_lowres_maps_match_exact_maps(eye):
    view = make_view(eye)
    fast = equirect_maps(view, 256, 128, max_gamma_deg=165.0)
    ref = equirect_maps(view, 256, 128, exact=True)
    g = np.degrees(np.arccos(np.clip(fast.cos_gamma, -1, 1)))
    sel = fast.valid & ref.valid & (g < 165)
    assert sel.mean() > 0.8
    err = np.hypot(fast.map_x - ref.map_x, fast.map_y - ref.map_y)
    assert err[sel].max() < 0.15 and np.median(err[sel]) < 0.03
    # Confidence: 1 at the ball's centre, falling towards the rim, 0 where not valid.
    assert np.all(fast.confidence[~fast.valid] == 0)
    c = fast.confidence
    assert c[sel & (g < 20)].min() > 0.95
    assert c[sel & (g > 150)].mean() < c[sel & (g < 60)].mean()
    assert np.abs(c - ref.confidence)[sel & (g < 120)].max() < 0.05


def test_map_coverage_counts_ball_pixels():
    """Summed frame pixels per texel over the seen sphere = the ball's area on screen."""
    view = make_view()
    maps = equirect_maps(view, 256, 128, lowres=1, exact=True)
    cov = maps.confidence * maps.density_ref * equirect_solid_angles(256, 128)
    # The density never exceeds the reference by much for this view, so the clip at 1 is mild.
    from probelit.probe.extract import sphere_outline_px

    out = sphere_outline_px(view.camera, view.center_c, view.radius_m, 720)
    x, y = out[:, 0], out[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert cov[maps.valid].sum() == pytest.approx(area, rel=0.05)


def test_cube_faces_follow_opengl_convention():
    n = 16
    d = cube_directions(n)
    assert FACE_NAMES == ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
    # OpenGL: +X face, s = t = 0 corner looks along (1, +1, +1) (sc = -z, tc = -y).
    assert np.allclose(d[0, 0, 0], np.array([1, 1, 1]) / np.sqrt(3), atol=0.1)
    # +Y face, texel (row 0, col 0): sc = +x = -1, tc = +z = -1.
    assert np.allclose(d[2, 0, 0], np.array([-1, 1, -1]) / np.sqrt(3), atol=0.1)
    # +Z face, last row: tc = -y = +1 -> y = -1.
    assert d[4, -1, n // 2, 1] < -0.5
    face, col, row = direction_to_cube(d.reshape(-1, 3), n)
    kk, rr, cc = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
    assert np.array_equal(face, kk.ravel())
    assert np.allclose(col, cc.ravel(), atol=1e-4) and np.allclose(row, rr.ravel(), atol=1e-4)
    assert cube_solid_angles(n).sum() == pytest.approx(4 * np.pi, rel=1e-5)


def test_equirect_cube_round_trip_of_smooth_map():
    d = equirect_directions(256, 128)
    env = np.stack([1 + d[..., 0], 1 + 0.5 * d[..., 1] * d[..., 2], 1.5 + d[..., 2] ** 3], -1).astype(np.float32)
    faces = equirect_to_cube(env, 64)
    dc = cube_directions(64)
    truth = np.stack([1 + dc[..., 0], 1 + 0.5 * dc[..., 1] * dc[..., 2], 1.5 + dc[..., 2] ** 3], -1)
    assert np.abs(faces - truth).max() < 0.02
    back = cube_to_equirect(faces, 256, 128)
    assert np.abs(back - env).max() < 0.03


@pytest.mark.parametrize("compiled", [True, False])
def test_fill_does_not_invent_bright_lights(compiled):
    rng = np.random.default_rng(0)
    h, w = 128, 256
    img = (0.3 + 0.05 * rng.random((h, w, 3))).astype(np.float32)
    img[60:64, 150:154] = 50.0  # a lamp right at the hole's edge
    valid = np.ones((h, w), bool)
    dirs = equirect_directions(w, h)
    centre = np.array([0.0, 0.5, 0.0]) + dirs[62, 160]
    centre /= np.linalg.norm(centre)
    valid &= dirs @ centre < np.cos(np.radians(25))  # a blind cone
    valid[:, :6] = False  # and a hole across the seam
    valid[:, -6:] = False
    out = fill_holes(img, valid, compiled=compiled)
    assert np.all(np.isfinite(out))
    assert np.array_equal(out[valid], img[valid])
    assert out[~valid].max() < 0.4  # capped at the ring, far below the lamp
    assert np.abs(out[~valid] - 0.325).max() < 0.05
    # Seam: the filled columns on both sides agree.
    assert np.abs(out[:, 0] - out[:, -1]).max() < 0.05


def test_float32_rows_solve_agrees_with_float64():
    """The maps' float32 solve gives the float64 pixels to well under the maps' own error."""
    from probelit.probe.unwrap import direction_to_pixel_rows

    view = make_view()
    d = random_dirs(20000, seed=4).T
    u64, v64, ok64 = direction_to_pixel_rows(view, d)
    u32, v32, ok32 = direction_to_pixel_rows(view, d.astype(np.float32))
    assert u32.dtype == np.float32 and u64.dtype == np.float64
    both = ok64 & ok32
    assert np.mean(ok64 != ok32) < 1e-3  # only directions on the hidden cone's edge may differ
    assert np.max(np.hypot(u32 - u64, v32 - v64)[both]) < 2e-3


def test_reference_density_is_the_jacobian_at_the_ball_centre():
    """density_ref (frame pixels per steradian where the ball faces the camera) matches a
    float64 finite difference of the exact solver."""
    view = make_view()
    maps = equirect_maps(view, 256, 128)
    v0 = view.view_dir_m
    a = np.cross(v0, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(v0, a)
    eps = 1e-4
    px, _, _ = direction_to_pixel_exact(view, np.stack([v0 + eps * a, v0 - eps * a, v0 + eps * b, v0 - eps * b]))
    du, dv = (px[0] - px[1]) / (2 * eps), (px[2] - px[3]) / (2 * eps)
    assert abs(abs(du[0] * dv[1] - du[1] * dv[0]) / maps.density_ref - 1.0) < 1e-3
