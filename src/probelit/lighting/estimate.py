"""The room's lighting from one frame (through the probe stage) or from a user's own map."""

from __future__ import annotations

import numpy as np

from probelit.core.color import decode_8bit
from probelit.core.envmap import resize_equirect
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, Pose, Rig
from probelit.lighting.lights import find_lights, upper_hemisphere_energy
from probelit.lighting.sh import irradiance_sh, sh_ambient_from_lights
from probelit.lighting.types import Lighting
from probelit.probe.environment import Environment

__all__ = ["lighting_from_env", "estimate_lighting", "observation_confidence", "LIGHT_METHODS"]

LIGHT_METHODS = ("median_cut", "seed")


def observation_confidence(env: Environment | None, *, pose_stable: bool = True,
                           radius_ref_px: float = 30.0, sharpness_ref: float = 0.3) -> float:
    """Confidence in [0, 1] of one frame's probe view; about 1 for a good, still view.

    The product of: the fraction of directions the ball shows (not the blind spot or gaps),
    ball size (radius_px / ``radius_ref_px``, capped at 1: a small ball sees the room
    coarsely), edge sharpness over ``sharpness_ref`` (capped at 1; motion blur lowers it), the
    visible fraction of the outline, and 0.3 when the pose is not stable (the camera moves
    fast, so the pose and the ball crop may disagree). Frames still count while moving, only
    less.
    """
    if env is None:
        return 1.0
    conf = None if env.confidence is None else np.asarray(env.confidence)
    if "seen_fraction" in env.meta:  # the probe's own count of the directions it shows
        c = float(env.meta["seen_fraction"])
    else:
        c = 1.0 if conf is None else np.count_nonzero(conf > 0) / max(conf.size, 1)  # (np.mean of a bool array is slower)
    obs = env.observation
    if obs is not None:
        c *= min(1.0, max(0.0, float(obs.radius_px / radius_ref_px)))
        c *= min(1.0, max(0.0, float(obs.sharpness) / sharpness_ref))
        c *= min(1.0, max(0.0, float(obs.visible_fraction)))
    if not pose_stable:
        c *= 0.3
    return c


def _needs_cleaning(eq: np.ndarray, compiled: bool = True) -> bool:
    """Whether the map holds NaN, inf or negative values. ``compiled``: one pass by
    :func:`probelit.lighting.kernels.finite_nonnegative` (C-contiguous maps); else a sum (NaN
    and inf show in it) and a min. (A finite sum overflowing to inf also says yes there: the
    cleaning leaves such a map as it is.)"""
    if compiled and eq.flags.c_contiguous:
        from probelit.lighting.kernels import finite_nonnegative

        return not finite_nonnegative(eq)
    return not np.isfinite(float(eq.sum())) or float(eq.min()) < 0.0


def lighting_from_env(env: np.ndarray | Environment, *, method: str = "median_cut",
                      max_lights: int = 4, pose_stable: bool = True, work_width: int | None = None,
                      **light_kw) -> Lighting:
    """Lighting (SH, main lights, ambient SH) of an equirect map (H, W, 3) or an Environment.

    ``method``: 'median_cut' (default; up to ``max_lights`` lights) or 'seed' (the original's
    brightest region, one light). ``work_width``: area-resize the map to this width (and half
    the height) for the SH and the lights, e.g. 128 for a probe map in a live loop (the probe's
    map is no sharper than that, and it halves the memory touched); default: the map as given.
    ``Lighting.env`` is always the map as given. ``light_kw`` go to the light finder.
    """
    if method not in LIGHT_METHODS:
        raise ProbelitError(f"--lights {method!r}: unknown method (use {' or '.join(LIGHT_METHODS)})")
    environment = env if isinstance(env, Environment) else None
    eq = np.asarray(environment.equirect if environment is not None else env, np.float32)
    if eq.ndim != 3 or eq.shape[2] != 3 or eq.shape[1] != 2 * eq.shape[0]:
        raise ProbelitError(f"environment map of shape {eq.shape}: expected a 2:1 RGB equirect map")
    work = None
    if (work_width and 2 * int(work_width) == eq.shape[1] and eq.shape[0] % 2 == 0 and eq.dtype == np.float32
            and eq.flags.c_contiguous):
        # Half size (a probe map in a live loop): the check and the area resize in one pass.
        from probelit.lighting.kernels import half_area_checked

        small, ok = half_area_checked(eq)
        work = small if ok else None  # (else: cleaned and resized below, as always)
    if work is None:
        # A copy is made only when the map needs cleaning.
        if _needs_cleaning(eq):
            eq = np.maximum(np.nan_to_num(eq, nan=0.0, posinf=0.0, neginf=0.0), 0.0)
        work = eq
        if work_width and work_width < eq.shape[1]:
            work = resize_equirect(eq, int(work_width), int(work_width) // 2)
    sh = irradiance_sh(work)
    if method == "median_cut":
        lights = find_lights(work, "median_cut", max_lights=max_lights, **light_kw)
    else:
        lights = find_lights(work, "seed", **light_kw)
    meta = {"method": method, "upper_energy": upper_hemisphere_energy(work)}
    if environment is not None:
        meta.update({k: v for k, v in environment.meta.items() if k != "cube_faces"})
    return Lighting(sh=sh, lights=lights, sh_ambient=sh_ambient_from_lights(sh, lights),
                    env=environment if environment is not None else Environment(
                        eq, np.ones(eq.shape[:2], np.float32), np.zeros(eq.shape[:2], bool)),
                    confidence=observation_confidence(environment, pose_stable=pose_stable),
                    meta=meta)


def _frame_linear(frame: np.ndarray) -> np.ndarray:
    """BGR uint8 (decoded with sRGB) or linear RGB float (H, W, 3) to linear RGB float32."""
    a = np.asarray(frame)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ProbelitError(f"frame of shape {a.shape}: expected an (H, W, 3) image")
    if a.dtype == np.uint8:
        return decode_8bit(a)
    return np.asarray(a, np.float32)


def estimate_lighting(frame_bgr_or_linear: np.ndarray, camera: Camera, rig: Rig, pose: Pose, *,
                      method: str = "median_cut", max_lights: int = 4, width: int = 256,
                      height: int = 128, cube_size: int = 64, recover_clipped: bool = True,
                      pose_stable: bool = True, work_width: int | None = 128, shadow_memory=None,
                      compressed: bool | None = None, clip_level: float | None = None,
                      exposure_memory=None, exposure: float | None = None, **light_kw) -> Lighting:
    """The lighting at the marker from one frame with a known pose.

    ``frame_bgr_or_linear``: a BGR uint8 frame (sRGB-decoded) or linear RGB float32 (H, W, 3).
    The probe stage unwraps the mirror ball (``width`` x ``height`` map, ``cube_size`` faces);
    raises the probe's ProbeRejected (a ProbelitError) when the ball cannot be used. SH and
    lights are computed at ``work_width`` (see :func:`lighting_from_env`). ``shadow_memory``: a
    :class:`probelit.probe.shadow_memory.ShadowMemory` kept across the frames of one video:
    a lamp's share of the floor's light measured from its shadow on one frame is used on the
    frames where that shadow hides behind the ball's image. ``compressed``: whether the frame
    went through a codec (see :func:`probelit.probe.capture.saturation_level`; None: decided
    from the frame). ``clip_level``: the sensor's clip level in linear camera units (None:
    found from the frame, see :func:`probelit.probe.capture.saturation_level`). ``exposure_memory``:
    a :class:`probelit.probe.exposure_memory.ExposureMemory` kept across the frames of one video:
    lamps that clip here take the radiance a darker frame measured (``exposure``: this frame's
    exposure relative to the memory's reference, where known; None: measured).
    """
    from probelit.probe.capture import capture_environment

    env = capture_environment(_frame_linear(frame_bgr_or_linear), camera, rig, pose, width=width,
                              height=height, cube_size=cube_size, recover_clipped=recover_clipped,
                              shadow_memory=shadow_memory, compressed=compressed, clip_level=clip_level,
                              exposure_memory=exposure_memory, exposure=exposure)
    return lighting_from_env(env, method=method, max_lights=max_lights, pose_stable=pose_stable,
                             work_width=work_width, **light_kw)
