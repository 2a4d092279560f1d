"""Standard probe formats (ball, angular, cross, equirect), `probelit unwrap`, real chrome balls."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from probelit.apps.cli import main
from probelit.core.envmap import equirect_directions, read_env
from probelit.probe.formats import B_TO_M, convert, crop_pixels, format_directions, format_pixels, rotation_ypr

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mirrorball" / "frostkiwi"


def analytic_env(d):
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([0.5 + 0.3 * x + 0.1 * z, 0.4 + 0.25 * y + 0.2 * z * z, 0.3 + 0.2 * z + 0.1 * x * y], -1).astype(np.float32)


def test_ball_orientation():
    """Centre of the ball photo shows the camera; its top shows straight up (+Z); what the camera
    looked at (-z of the photo) is +X, the equirect's centre column."""
    d, inside = format_directions("ball", 101, 101)
    assert np.allclose(d[50, 50], B_TO_M @ [0, 0, 1]) and np.allclose(B_TO_M @ [0, 0, 1], [-1, 0, 0])
    u, v = 0.0, np.sqrt(0.5)  # normal at 45 degrees up reflects straight up
    x, y = (u + 1) * 50.5 - 0.5, (1 - v) * 50.5 - 0.5
    px = format_pixels("ball", np.array([0.0, 0.0, 1.0]), 101, 101)
    assert abs(px[0] - x) < 1e-3 and abs(px[1] - y) < 1e-3
    # Image right (+x of the photo) is -Y in M.
    assert np.allclose(B_TO_M @ [1, 0, 0], [0, -1, 0])
    assert not inside[0, 0] and inside[50, 50]


@pytest.mark.parametrize("fmt,size,fov", [("ball", 64, 360.0), ("angular", 64, 360.0), ("cross", 96, 360.0),
                                          ("equirect", 128, 360.0), ("ball", 64, 346.0), ("ball", 64, 260.0)])
def test_directions_and_pixels_are_inverse(fmt, size, fov):
    from probelit.probe.formats import format_shape

    w, h = format_shape(fmt, size)
    d, inside = format_directions(fmt, w, h, fov)
    x, y, ok = format_pixels(fmt, d[inside], w, h, fov)
    yy, xx = np.nonzero(inside)
    back = (d[inside] @ -(B_TO_M @ [0, 0, 1])) < np.cos(np.radians(5))  # away from the ball's singular rim
    sel = ok & back
    assert sel.mean() > 0.9
    assert np.abs(x[sel] - xx[sel]).max() < 0.02 and np.abs(y[sel] - yy[sel]).max() < 0.02
    assert np.allclose(np.linalg.norm(d[inside], axis=-1), 1.0, atol=1e-6)


@pytest.mark.parametrize("mid", ["ball", "angular", "cross"])
def test_round_trip_through_each_format(mid):
    env = analytic_env(equirect_directions(256, 128))
    there = convert(env, "equirect", mid, 384)
    back = convert(there, mid, "equirect", 256)
    d = equirect_directions(256, 128)
    sel = d @ -(B_TO_M @ [0, 0, 1]) < np.cos(np.radians(30)) if mid == "ball" else np.ones((128, 256), bool)
    assert np.all(np.isfinite(back))
    assert np.abs(back - env)[sel].max() < 0.03
    if mid == "ball":  # the blind spot behind the ball is filled smoothly, no invented light
        assert back.max() <= env.max() + 1e-3


def test_reflectance_is_divided_out():
    env = analytic_env(equirect_directions(128, 64))
    ball = convert(env, "equirect", "ball", 128, reflectance=[0.5, 0.6, 0.7])
    assert ball[64, 64] == pytest.approx(analytic_env(B_TO_M @ [0, 0, 1.0]) * [0.5, 0.6, 0.7], rel=0.02)
    back = convert(ball, "ball", "equirect", 128, reflectance=[0.5, 0.6, 0.7])
    seen = equirect_directions(128, 64) @ -(B_TO_M @ [0, 0, 1]) < np.cos(np.radians(30))
    assert np.abs(back - env)[seen].max() < 0.03


def test_rotation_levels_a_tilted_photo():
    """A photo taken pitched down by 20 degrees, levelled by rotation_ypr(0, 20, 0)."""
    d = equirect_directions(256, 128).astype(np.float64)
    Rt = rotation_ypr(0, 20, 0)
    tilted = analytic_env(d @ np.linalg.inv(Rt).T)  # what the tilted camera's ball shows at d
    level = convert(tilted, "equirect", "equirect", 256, rotation=Rt)
    assert np.abs(level - analytic_env(d))[5:-5].max() < 0.02


def _frostkiwi(name):
    js = (DATA / "mediaData.js")
    if not js.exists() or not (DATA / name).exists():
        pytest.skip(f"FrostKiwi mirror-ball photos not found in {DATA}")
    text = js.read_text()
    block = text[text.index(f'/media/{name}"'):]
    crop = [int(re.search(rf"{k}:\s*(\d+)", block).group(1)) for k in ("top", "bot", "left", "right")]
    fov = float(re.search(r"sphere_fov:\s*([\d.]+)", block).group(1))
    return DATA / name, crop, fov


def test_real_room_ball_unwraps_plausibly():
    path, crop, fov = _frostkiwi("room.jpg")
    img = read_env(path)
    ball = cv2.resize(crop_pixels(img, *crop), (512, 512), interpolation=cv2.INTER_AREA)
    env = convert(ball, "ball", "equirect", 512, src_fov_deg=fov, rotation=rotation_ypr(0, 24, 1))
    assert env.shape == (256, 512, 3) and np.all(np.isfinite(env))
    # The seam columns (both look along -X) agree as well as neighbouring columns do.
    seam = np.abs(env[:, 0] - env[:, -1]).mean()
    inner = np.abs(env[:, 100] - env[:, 101]).mean()
    assert seam < 2.5 * inner + 1e-3
    # The ceiling light is above the horizon, the floor (wood) below it is warmer than white.
    lum = env.mean(-1)
    assert lum[:100].max() > 0.9 and lum[:100].max() > 3 * np.median(lum[160:])
    floor = env[170:230].reshape(-1, 3).mean(0)
    assert floor[0] > floor[2] * 1.2
    # ball -> angular -> ball reproduces the photo inside the disc (rim excluded).
    ang = convert(ball, "ball", "angular", 512, src_fov_deg=fov)
    again = convert(ang, "angular", "ball", 512, dst_fov_deg=fov)
    u, v = np.meshgrid(np.linspace(-1, 1, 512), np.linspace(-1, 1, 512))
    disc = np.hypot(u, v) < 0.9
    err = np.abs(again - ball)[disc]
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.06


def test_unwrap_command(tmp_path):
    path, crop, fov = _frostkiwi("lamp.jpg")
    small = tmp_path / "lamp_small.png"
    img = cv2.imread(str(path))
    sc = 0.125
    h, w = img.shape[:2]
    cv2.imwrite(str(small), cv2.resize(img, (int(w * sc), int(h * sc)), interpolation=cv2.INTER_AREA))
    c = [int(round(v * sc)) for v in crop]
    out = tmp_path / "lamp.hdr"
    assert main(["unwrap", str(small), "-o", str(out), "--crop", *map(str, c), "--fov", str(fov), "--size", "256"]) == 0
    env = read_env(out)
    assert env.shape == (128, 256, 3) and np.all(np.isfinite(env))
    cross = tmp_path / "lamp_cross.exr"
    assert main(["unwrap", str(out), "--from", "equirect", "--to", "cross", "--size", "192", "-o", str(cross)]) == 0
    assert read_env(cross).shape == (256, 192, 3)


def test_unwrap_command_bad_input(tmp_path, capsys):
    assert main(["unwrap", str(tmp_path / "missing.jpg"), "-o", str(tmp_path / "x.hdr")]) == 2
    assert "missing.jpg" in capsys.readouterr().err
    img = tmp_path / "tiny.png"
    cv2.imwrite(str(img), np.zeros((20, 20, 3), np.uint8))
    assert main(["unwrap", str(img), "-o", str(tmp_path / "x.hdr"), "--crop", "10", "10", "0", "0"]) == 2
    assert "--crop" in capsys.readouterr().err
    assert main(["unwrap", str(img), "-o", str(tmp_path / "x.txt")]) == 2


def test_fast_ball_to_equirect_path_matches_generic_mapping():
    """The 2-D-plane path used for ball -> equirect agrees with the general format mapping."""
    from probelit.probe.formats import _ortho_ball_to_equirect_maps

    Rot = rotation_ypr(15, 24, -3)
    x, y, ok = _ortho_ball_to_equirect_maps(300, 300, 256, 128, Rot, 10.0)
    d = equirect_directions(256, 128).astype(np.float64) @ Rot.T
    gx, gy, gok = format_pixels("ball", d, 300, 300)
    back = d @ -(B_TO_M @ [0, 0, 1]) < np.cos(np.radians(10))
    assert np.array_equal(ok, back & gok)
    assert np.abs(x - gx)[ok].max() < 1e-2 and np.abs(y - gy)[ok].max() < 1e-2


def test_ball_to_equirect_fill_touches_only_the_blind_spot():
    """The fast path's remap reads 0 in the blind spot (maps outside the photo) and the fill
    replaces exactly those texels: observed texels are the plain bilinear samples, filled ones
    finite and within the range of the observed ones."""
    from probelit.probe.formats import _plan, ball_blind_deg

    ball = np.random.default_rng(3).uniform(0.2, 0.8, (128, 128, 3)).astype(np.float32)
    out = convert(ball, "ball", "equirect", 256)
    blind = ball_blind_deg(128)
    plan = _plan("ball", "equirect", 128, 128, 256, 128, 360.0, 360.0, np.eye(3).tobytes(), blind)
    assert plan.hole_is_zero and plan.hole is not None and plan.hole.any()
    raw = cv2.remap(ball, plan.map1, plan.map2, cv2.INTER_LINEAR, borderMode=plan.border)
    assert np.all(raw[plan.hole] == 0)
    ref = convert(ball, "ball", "equirect", 256, compiled=False)  # cv2.remap throughout
    assert np.array_equal(ref[~plan.hole], raw[~plan.hole])
    # The compiled remap: exact bilinear weights of the same maps (cv2's are 1/32-pixel steps).
    from probelit.probe.kernels import remap_rgb_kernel

    exact = remap_rgb_kernel(ball, *plan.blocks, np.empty((128, 256, 3), np.float32))
    assert np.all(exact[plan.hole] == 0)
    assert np.array_equal(out[~plan.hole], exact[~plan.hole])
    assert np.abs(exact - raw)[~plan.hole].max() < 0.6 / 32
    filled = out[plan.hole]
    assert np.all(np.isfinite(filled)) and filled.min() >= 0.2 - 1e-3 and filled.max() <= 0.8 + 1e-3
