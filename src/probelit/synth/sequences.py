"""Lazy sequences of synthetic frames for video tests (generators of SynthFrame)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from probelit.core.types import Camera, Pose, Rig
from probelit.synth.capture import SynthFrame, orbit_pose, render_frame
from probelit.synth.envs import Lamp, add_lamps, auto_exposure, floor_irradiance, procedural_room_env
from probelit.synth.scene import default_camera, default_rig


def _setup(camera, rig, env, exposure):
    camera = camera or default_camera()
    rig = rig or default_rig()
    env = procedural_room_env() if env is None else env
    exposure = auto_exposure(env, rig.paper_albedo) if exposure is None else float(exposure)
    return camera, rig, env, exposure


def static_sequence(n: int, pose: Pose, env: np.ndarray | None = None, *, camera: Camera | None = None,
                    rig: Rig | None = None, exposure: float | None = None, seed: int = 0,
                    **render_kwargs) -> Iterator[SynthFrame]:
    """``n`` frames from a fixed ``pose``; only the sensor noise and jitter change (seed + i).

    env defaults to procedural_room_env(), exposure to auto_exposure(env); ``render_kwargs`` go
    to render_frame (noise_std, blur_px, jpeg_quality, supersample, floor_albedo ...).
    """
    camera, rig, env, exposure = _setup(camera, rig, env, exposure)
    for i in range(int(n)):
        yield render_frame(camera, rig, pose, env, exposure=exposure, seed=seed + i, floor_seed=seed,
                           **render_kwargs)


def orbit_poses(n: int, distance_m: float = 0.45, elevation_deg: float = 50.0, azimuth_start_deg: float = -120.0,
                azimuth_span_deg: float = 60.0, elevation_swing_deg: float = 8.0,
                target_m=(0.0, 0.03, 0.0)) -> list[Pose]:
    """``n`` poses of a camera moving smoothly round the rig: azimuth sweeps ``azimuth_span_deg``
    from ``azimuth_start_deg`` with an ease-in/ease-out, elevation swings by +- ``elevation_swing_deg``."""
    poses = []
    for i in range(int(n)):
        u = i / max(n - 1, 1)
        ease = 0.5 - 0.5 * np.cos(np.pi * u)
        poses.append(orbit_pose(distance_m, elevation_deg + elevation_swing_deg * np.sin(2 * np.pi * u),
                                azimuth_start_deg + azimuth_span_deg * ease, target_m))
    return poses


def orbit_sequence(n: int, env: np.ndarray | None = None, *, camera: Camera | None = None, rig: Rig | None = None,
                   exposure: float | None = None, seed: int = 0, distance_m: float = 0.45,
                   elevation_deg: float = 50.0, azimuth_start_deg: float = -120.0, azimuth_span_deg: float = 60.0,
                   elevation_swing_deg: float = 8.0, **render_kwargs) -> Iterator[SynthFrame]:
    """``n`` frames from a camera moving smoothly round the rig (see orbit_poses); truth.pose of
    each frame gives its exact pose."""
    camera, rig, env, exposure = _setup(camera, rig, env, exposure)
    poses = orbit_poses(n, distance_m, elevation_deg, azimuth_start_deg, azimuth_span_deg, elevation_swing_deg)
    for i, pose in enumerate(poses):
        yield render_frame(camera, rig, pose, env, exposure=exposure, seed=seed + i, floor_seed=seed,
                           **render_kwargs)


def clipped_lamp_views(n: int = 3, *, camera: Camera | None = None, rig: Rig | None = None,
                       **render_kwargs) -> Iterator[SynthFrame]:
    """``n`` frames of a room (procedural_room_env seed 3) with a lamp that clips at the
    paper's auto exposure, from views 5 degrees apart in elevation and 40 in azimuth round the
    rig (frame i with seed i): the probe's per-frame update on 8-bit frames, in tests and
    benchmarks alike. ``render_kwargs`` go to render_frame (default supersample 1)."""
    camera, rig = camera or default_camera(), rig or default_rig()
    env = add_lamps(procedural_room_env(256, 128, seed=3), [Lamp([0.3, 0.2, 0.93], [3.0, 2.8, 2.5], 0.05)])
    exposure = auto_exposure(env)
    render_kwargs.setdefault("supersample", 1)
    for i in range(int(n)):
        pose = orbit_pose(0.45, 45 + 5 * i, -60 + 40 * i, (0, 0.05, 0))
        yield render_frame(camera, rig, pose, env, exposure=exposure, seed=i, **render_kwargs)


def light_switch_sequence(n: int, switch_frame: int, pose: Pose | None = None, env: np.ndarray | None = None,
                          lamp: Lamp | None = None, *, camera: Camera | None = None, rig: Rig | None = None,
                          exposure: float | None = None, seed: int = 0, **render_kwargs) -> Iterator[SynthFrame]:
    """``n`` frames from a fixed pose; from frame ``switch_frame`` on, ``lamp`` is switched on
    (added to ``env`` with add_lamps), and truth.env is the map with it.

    The default lamp stands to the side at 45 degrees elevation and gives the floor as much
    light again as the room. Exposure stays fixed, as with a camera whose exposure is locked;
    by default it is auto_exposure of the lit room, so the paper does not clip after the switch
    (before it, the frame is about half as bright).
    """
    camera = camera or default_camera()
    rig = rig or default_rig()
    env = procedural_room_env() if env is None else env
    if pose is None:
        pose = orbit_pose(0.45, 50.0, -100.0)
    if lamp is None:
        direction = np.array([np.cos(np.radians(30)), np.sin(np.radians(30)), 1.0])
        direction /= np.linalg.norm(direction)
        irr = floor_irradiance(env) / direction[2] * np.array([1.0, 0.95, 0.85])
        lamp = Lamp(direction=direction, irradiance=irr, angular_radius_rad=0.04)
    env_on = add_lamps(env, [lamp])
    exposure = auto_exposure(env_on, rig.paper_albedo) if exposure is None else float(exposure)
    for i in range(int(n)):
        yield render_frame(camera, rig, pose, env_on if i >= switch_frame else env, exposure=exposure,
                           seed=seed + i, floor_seed=seed, **render_kwargs)
