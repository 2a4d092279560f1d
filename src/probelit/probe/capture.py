"""The per-frame probe update: frame + pose -> environment in M (called by the lighting stage)."""

from __future__ import annotations

import time
from functools import lru_cache

import cv2
import numpy as np

from probelit.core.envmap import equirect_directions
from probelit.core.types import Camera, Pose, Rig
from probelit.probe.cube import equirect_to_cube
from probelit.probe.environment import Environment, ProbeObservation
from probelit.probe.extract import locate_probe
from probelit.probe.fill import fill_holes
from probelit.probe.paper import ball_shadow_share, paper_irradiance, recover_clipped_energy
from probelit.probe.unwrap import BallView, equirect_maps, max_gamma, rim_gamma


def blind_spot_deg(view: BallView, radius_px: float, *, blind_deg: float = 10.0, rim_px: float = 1.5,
                   height: int = 128, lowres: int = 4) -> float:
    """Half-angle (degrees) of the masked cone around the direction away from the camera: at
    least ``blind_deg``; wider where the ball shows directions within ``rim_px`` pixels of its
    outline (too compressed, mixed with the background), and clear of the directions the ball
    cannot show at all by two map-grid steps."""
    grid = 2.0 * lowres * 180.0 / height
    hidden = 180.0 - np.degrees(max_gamma(view.distance_ratio)) + grid
    rim = 180.0 - np.degrees(rim_gamma(view, radius_px, rim_px))
    return float(max(blind_deg, hidden, rim))


def sample_frame(frame: np.ndarray, map_xy: np.ndarray) -> np.ndarray:
    """cv2.remap (bilinear) of the frame (H, W, 3) at a map (h, w, 2) of pixel (x, y);
    texels at (-1, -1) (invalid) read 0."""
    if frame.dtype != np.float32:
        frame = frame.astype(np.float32)
    return cv2.remap(frame, map_xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def clipped_texels(frame: np.ndarray, map_xy: np.ndarray, outline_px: np.ndarray, clip_level: float) -> np.ndarray:
    """(h, w, 3) bool: per channel, texels whose bilinear footprint touches a clipped frame pixel
    (a lamp a pixel or two wide on the ball still marks its texels, though its interpolated
    value is below the clip level). Works on the ball's bounding box of the frame."""
    H, W = frame.shape[:2]
    x0 = max(int(np.floor(outline_px[:, 0].min())) - 2, 0)
    y0 = max(int(np.floor(outline_px[:, 1].min())) - 2, 0)
    x1 = min(int(np.ceil(outline_px[:, 0].max())) + 3, W)
    y1 = min(int(np.ceil(outline_px[:, 1].max())) + 3, H)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((*map_xy.shape[:2], 3), bool)
    # 255 where clipped: the uint8 bilinear result is non-zero for any footprint weight > 0.2%.
    # Written into a zero frame-sized buffer (kept between calls) so the maps apply unchanged.
    buf = _zero_frame(H, W)
    buf[y0:y1, x0:x1] = (frame[y0:y1, x0:x1] >= clip_level).view(np.uint8) * np.uint8(255)
    try:
        return cv2.remap(buf, map_xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT) > 0
    finally:
        buf[y0:y1, x0:x1] = 0


@lru_cache(maxsize=2)
def _zero_frame(h: int, w: int) -> np.ndarray:
    return np.zeros((h, w, 3), np.uint8)


class _MapCache:
    """The last frame's maps, reused while the ball has not moved by more than ``tol_px`` in the
    image nor turned by more than ``tol_rad`` (a camera on a tripod, a paused video)."""

    def __init__(self) -> None:
        self.key = None
        self.view: BallView | None = None
        self.maps = None

    def get(self, key, view: BallView, tol_px: float = 0.01, tol_rad: float = 1e-4):
        if self.key != key or self.view is None:
            return None
        c0, c1 = self.view.center_c, view.center_c
        shift_px = float(np.linalg.norm(c1 - c0)) * view.camera.fx / max(float(c1[2]), 1e-9)
        turn = float(np.linalg.norm(view.R - self.view.R))
        return self.maps if shift_px < tol_px and turn < tol_rad else None

    def put(self, key, view: BallView, maps) -> None:
        self.key, self.view, self.maps = key, view, maps


_MAP_CACHE = _MapCache()


class _Stages:
    """Records CPU seconds between calls into a dict (no-op without one)."""

    def __init__(self, out: dict | None):
        self.out = out
        self.t = time.thread_time() if out is not None else 0.0

    def __call__(self, name: str) -> None:
        if self.out is not None:
            t = time.thread_time()
            self.out[name] = self.out.get(name, 0.0) + t - self.t
            self.t = t


@lru_cache(maxsize=4)
def _low_dirs(width: int, height: int, k: int) -> np.ndarray:
    return equirect_directions(width // k, height // k)


def light_directions(clipped: np.ndarray, max_lights: int = 8, lowres: int = 4) -> np.ndarray:
    """(<= max_lights, 3) mean directions (M) of the largest clipped regions above the horizon
    of an equirect mask (H, W), found on a grid ``lowres`` times coarser."""
    h, w = clipped.shape
    k = lowres if (h % lowres == 0 and w % lowres == 0) else 1
    low = cv2.resize(np.ascontiguousarray(clipped).view(np.uint8), (w // k, h // k), interpolation=cv2.INTER_AREA) > 0
    dirs = _low_dirs(w, h, k)
    low &= dirs[..., 2] > 0
    if not low.any():
        return np.zeros((0, 3))
    n, lab = cv2.connectedComponents(low.view(np.uint8), connectivity=8)
    flat = lab.ravel()
    area = np.bincount(flat, minlength=n)[1:]
    sums = np.stack([np.bincount(flat, weights=dirs[..., i].ravel(), minlength=n)[1:] for i in range(3)], -1)
    sums = sums[np.argsort(-area)[:max_lights]]
    return sums / np.maximum(np.linalg.norm(sums, axis=1, keepdims=True), 1e-12)


def capture_environment(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose, *,
                        width: int = 256, height: int = 128, cube_size: int = 64,
                        recover_clipped: bool = True, clip_level: float = 0.999,
                        refine: bool = True, blind_deg: float = 10.0, camera_deg: float = 8.0,
                        rim_px: float = 1.5, lowres: int = 4, observation: ProbeObservation | None = None,
                        paper_ring: tuple[float, float] = (0.08, 0.30), reuse_maps: bool = True,
                        timings: dict | None = None, **locate_kwargs) -> Environment:
    """The environment around the ball in one frame.

    ``frame_linear_rgb`` (H, W, 3) float32 linear camera units (core.color.decode_8bit or the
    HDR merge), seen by ``camera`` at marker ``pose``. Returns an :class:`Environment`:
    ``equirect`` (height, width, 3) radiance in M divided by the ball's reflectance, holes
    (blind spot behind the ball, the camera's own reflection, off-frame) filled;
    ``confidence`` (height, width) in [0, 1] (frame pixels per steradian relative to the ball's
    best-seen point; 0 where filled); ``clipped`` (height, width) bool; ``observation``;
    ``meta``: "cube_faces" (6, n, n, 3) (order and orientation in :mod:`probelit.probe.cube`),
    "view_dir_m" (3,) from the ball towards the camera, "blind_spot_deg", "camera_mask_deg",
    "density_px_per_sr" (frame pixels per steradian where the confidence is 1),
    "energy_scale" (3,) factor applied to the clipped texels above the horizon,
    "paper_irradiance" (3,) or None, "predicted_irradiance" (3,) or None (+Z irradiance of the
    map before recovery), "paper_samples".

    Raises :class:`~probelit.probe.extract.ProbeRejected` when the ball is not usable
    (``locate_kwargs`` go to :func:`~probelit.probe.extract.locate_probe`). ``paper_ring``: the
    paper is sampled from ``inner`` to ``outer`` marker sizes beyond the black square's edge
    (keep it on the white paper). ``reuse_maps``: keep the previous call's maps while the ball
    stays put (within 0.01 px and 1e-4 rad; they would not change). A ``timings`` dict receives
    the CPU seconds of each stage.
    """
    clock = _Stages(timings)
    obs = observation or locate_probe(frame_linear_rgb, camera, rig, pose, refine=refine, **locate_kwargs)
    clock("extract")
    view = BallView.from_pose(camera, rig, pose, center_c=obs.center_c)
    blind = blind_spot_deg(view, obs.radius_px, blind_deg=blind_deg, rim_px=rim_px, height=height, lowres=lowres)
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.width, camera.height, width, height, lowres,
           round(blind, 6), float(camera_deg), float(rig.probe.radius_m))
    maps = _MAP_CACHE.get(key, view) if reuse_maps else None
    if maps is None:
        maps = equirect_maps(view, width, height, lowres, max_gamma_deg=180.0 - blind, min_gamma_deg=camera_deg)
        if reuse_maps:
            _MAP_CACHE.put(key, view, maps)
    seen = maps.valid  # shown by the ball, in the frame, outside the blind spot and the camera's reflection
    clock("maps")
    sample = sample_frame(frame_linear_rgb, maps.map_xy)
    clipped_rgb = clipped_texels(frame_linear_rgb, maps.map_xy, obs.outline_px, clip_level)
    clipped = cv2.inRange(clipped_rgb.view(np.uint8), (0, 0, 0), (0, 0, 0)) == 0  # any channel
    radiance = cv2.transform(sample, np.diag(1.0 / view.reflectance).astype(np.float32))
    clock("remap")
    env = fill_holes(radiance, seen, lowres=lowres, invalid_is_zero=True)
    clock("fill")
    meta: dict = {"view_dir_m": view.view_dir_m, "blind_spot_deg": blind, "camera_mask_deg": camera_deg,
                  "density_px_per_sr": maps.density_ref, "energy_scale": np.ones(3), "paper_irradiance": None,
                  "predicted_irradiance": None, "paper_samples": 0}
    if recover_clipped:
        lights = light_directions(clipped, lowres=lowres)
        E_obs, n_used = paper_irradiance(frame_linear_rgb, camera, rig, pose, ball_center_px=obs.center_px,
                                         ball_radius_px=obs.radius_px, light_dirs_m=lights, clip_level=clip_level,
                                         inner=paper_ring[0], outer=paper_ring[1])
        meta["paper_samples"] = n_used
        if E_obs is not None:
            open_L = E_obs * float(rig.paper_albedo) / np.pi  # the unshadowed paper's radiance

            def shadow_share(d_m):  # the light's share of the floor's irradiance, from the ball's shadow
                return ball_shadow_share(frame_linear_rgb, camera, rig, pose, d_m, open_L,
                                         ball_center_px=obs.center_px, ball_radius_px=obs.radius_px)

            env, scale, E_pred = recover_clipped_energy(env, clipped_rgb, E_obs, clipped_any=clipped,
                                                        shadow_share=shadow_share)
            meta.update(energy_scale=scale, paper_irradiance=E_obs, predicted_irradiance=E_pred)
    clock("recover")
    meta["cube_faces"] = equirect_to_cube(env, cube_size)
    confidence = maps.confidence.copy()  # the maps may be reused by the next frame
    clock("cube")
    return Environment(equirect=env, confidence=confidence, clipped=clipped, observation=obs, meta=meta)
