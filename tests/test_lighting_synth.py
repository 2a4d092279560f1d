"""The lighting stage end to end on synthetic captures with exact ground truth (probelit.synth).

- accuracy: strongest light direction and SH irradiance on 640 x 480 frames of real HDRIs with a
  lamp added (ball radius about 30 px), from the frame's linear radiance with sensor noise (as a
  bracket merge gives it), and on an 8-bit frame of the procedural room;
- over time: pose noise typical of tracking (0.3 deg, 1 mm) on a still scene does not make the
  filtered irradiance flicker; a lamp switched on shows within 3 frames.
The benchmark (benchmarks/bench_lighting.py) runs the same measures on more scenes.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import shared_path
from probelit.core.color import encode_8bit, luminance
from probelit.core.envmap import equirect_directions, equirect_solid_angles, read_env, resize_equirect
from probelit.core.sh import sh_irradiance
from probelit.core.types import Pose
from probelit.lighting.estimate import estimate_lighting, lighting_from_env
from probelit.lighting.sh import irradiance_sh
from probelit.lighting.temporal import LightingFilter, irradiance_change
from probelit.synth import (Lamp, add_lamps, auto_exposure, default_camera, default_rig, floor_irradiance,
                            orbit_pose, procedural_room_env, render_frame)

CAM = default_camera(640, 480)
RIG = default_rig()
UP = np.array([0.0, 0.0, 1.0], np.float32)
UP_N = equirect_directions(64, 32)[:16]  # upward normals (n_z > 0)
UP_W = equirect_solid_angles(64, 32)[:16]


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(_unit(a), _unit(b)), -1, 1))))


def sh_irradiance_rmse(est_map: np.ndarray, true_map: np.ndarray) -> float:
    """Relative RMSE of SH9 irradiance over upward normals, solid-angle weighted."""
    Ee = sh_irradiance(irradiance_sh(est_map), UP_N)
    Et = sh_irradiance(irradiance_sh(true_map), UP_N)
    w = UP_W[..., None]
    return float(np.sqrt(np.sum(w * (Ee - Et) ** 2) / np.sum(w * Et ** 2)))


def _e_up(lighting) -> float:
    return float(luminance(sh_irradiance(lighting.sh, UP)))


@pytest.mark.parametrize("hdri,lamp_dir,view", [
    ("blender_world/sunset.exr", (0.5, -0.4, 0.77), (0.45, 45.0, -70.0)),
    ("polyhaven_1k/empty_warehouse_01_1k.hdr", (-0.3, 0.6, 0.74), (0.45, 40.0, 150.0)),
])
def test_accuracy_on_hdr_frames_of_real_maps(hdri, lamp_dir, view):
    env0 = resize_equirect(read_env(shared_path("hdri", *hdri.split("/"))), 512, 256)
    lamp = _unit(lamp_dir)
    env = add_lamps(env0, [Lamp(lamp, 3.0 * floor_irradiance(env0), np.radians(3.0))])
    pose = orbit_pose(*view)
    exposure = auto_exposure(env, RIG.paper_albedo)
    fr = render_frame(CAM, RIG, pose, env, exposure=exposure, supersample=2, seed=3)
    rng = np.random.default_rng(0)
    linear = fr.linear_rgb + rng.normal(0, 0.002, fr.linear_rgb.shape).astype(np.float32)
    lighting = estimate_lighting(linear, CAM, RIG, pose)
    err = _angle_deg(lighting.lights[0].direction, lamp)
    true_map = resize_equirect(env, 256, 128) * np.float32(exposure)
    blind = lighting.env.confidence <= 0
    rmse = sh_irradiance_rmse(np.where(blind[..., None], true_map, lighting.env.equirect), true_map)
    print(f"\n{hdri}: ball r {lighting.env.observation.radius_px:.1f} px, light error {err:.2f} deg, "
          f"SH irradiance RMSE (blind spot from truth) {100 * rmse:.1f} %")
    assert 25 < lighting.env.observation.radius_px < 40
    assert err < 3.0
    assert rmse < 0.05
    # The lamp's colour is its integrated radiance x exposure, within 15 %.
    np.testing.assert_allclose(lighting.lights[0].color, 3.0 * floor_irradiance(env0) * exposure, rtol=0.15)


@pytest.fixture(scope="module")
def room():
    """The procedural room, one view, exposure locked; and the same with a lamp switched on."""
    env = procedural_room_env(256, 128)
    pose = orbit_pose(0.45, 50.0, -100.0)
    exposure = auto_exposure(env, RIG.paper_albedo)
    off = render_frame(CAM, RIG, pose, env, exposure=exposure, supersample=1, seed=1)
    # Small enough that the white paper does not clip at the locked exposure.
    lamp = Lamp(_unit([0.5, -0.6, 0.62]), 0.45 * floor_irradiance(env), 0.04)
    env_on = add_lamps(env, [lamp])
    on = render_frame(CAM, RIG, pose, env_on, exposure=exposure, supersample=1, seed=1)
    return dict(env=env, env_on=env_on, pose=pose, exposure=exposure, off=off, on=on)


def _camera_frame(linear: np.ndarray, rng) -> np.ndarray:
    """A fresh 8-bit camera frame of the same radiance: new sensor noise, clipped, sRGB."""
    return encode_8bit(np.clip(linear + rng.normal(0, 0.003, linear.shape).astype(np.float32), 0, 1))


def _jitter(pose: Pose, rng, rot_deg: float = 0.3, t_m: float = 0.001) -> Pose:
    """The pose as a tracker reports it: rotated by rot_deg about a random axis, moved t_m."""
    axis = _unit(rng.normal(size=3))
    R = cv2.Rodrigues(axis * np.radians(rot_deg))[0]
    return Pose(R @ pose.R, pose.t + t_m * _unit(rng.normal(size=3)))


def test_8bit_room_frame(room):
    lighting = estimate_lighting(room["off"].image_bgr, CAM, RIG, room["pose"])
    true_map = resize_equirect(room["env"], 256, 128) * np.float32(room["exposure"])
    truth = lighting_from_env(true_map)
    e_true = float(luminance(floor_irradiance(true_map).astype(np.float32)))
    err = min(_angle_deg(lighting.lights[0].direction, L.direction) for L in truth.lights[:2])
    print(f"\n8-bit room: E(+Z) {_e_up(lighting):.3f} vs true {e_true:.3f}; strongest light "
          f"{err:.2f} deg from the nearer of the two ceiling lamps")
    assert len(truth.lights) >= 2  # the room's two ceiling lamps
    assert abs(_e_up(lighting) / e_true - 1) < 0.03
    # From one 8-bit frame the lamps clip; the probe spreads the missing energy uniformly over
    # every clipped texel (the lamp's glow on the ceiling too), which pulls the light off the
    # lamp by about 5 degrees here (0.8 degrees from the linear frame). Brackets fix it.
    assert err < 8.0


def test_pose_noise_on_a_still_scene_does_not_flicker(room):
    rng = np.random.default_rng(5)
    filt = LightingFilter()
    raw, out = [], []
    for _ in range(12):
        L = estimate_lighting(_camera_frame(room["off"].linear_rgb, rng), CAM, RIG, _jitter(room["pose"], rng))
        raw.append(L)
        out.append(filt.update(L))
    e = np.array([_e_up(o) for o in out])
    settled = slice(4, None)
    ftf = np.abs(np.diff(e) / e[:-1])[settled]
    ftf_sh = [irradiance_change(a.sh, b.sh) for a, b in zip(out[5:], out[4:-1])]
    raw_sh = [irradiance_change(a.sh, b.sh) for a, b in zip(raw[5:], raw[4:-1])]
    print(f"\npose noise, still scene: filtered frame-to-frame change of E(+Z) max {100 * ftf.max():.3f} %, "
          f"of SH irradiance (14 normals) max {100 * max(ftf_sh):.3f} % (raw max {100 * max(raw_sh):.3f} %)")
    assert ftf.max() < 0.01
    assert max(ftf_sh) < 0.01
    assert not any(o.meta["filter"]["snapped"] for o in out[1:])


def test_lamp_switched_on_shows_within_three_frames(room):
    rng = np.random.default_rng(6)
    filt = LightingFilter()
    for _ in range(6):
        out = filt.update(estimate_lighting(_camera_frame(room["off"].linear_rgb, rng), CAM, RIG,
                                            _jitter(room["pose"], rng)))
    e_old = _e_up(out)
    e_new = _e_up(estimate_lighting(room["on"].image_bgr, CAM, RIG, room["pose"]))
    e_true = float(luminance(floor_irradiance(room["env_on"]).astype(np.float32))) * room["exposure"]
    reached = []
    for _ in range(3):
        out = filt.update(estimate_lighting(_camera_frame(room["on"].linear_rgb, rng), CAM, RIG,
                                            _jitter(room["pose"], rng)))
        reached.append((_e_up(out) - e_old) / (e_new - e_old))
    print(f"\nlamp on: E(+Z) {e_old:.3f} -> {e_new:.3f} (true {e_true:.3f}); share of the change "
          f"shown after 1, 2, 3 frames: {np.round(reached, 3)}")
    assert abs(e_new / e_true - 1) < 0.03
    assert e_new > 1.2 * e_old
    assert reached[2] >= 0.9
