"""Synthetic camera frames of the rig, ray-cast in NumPy, with exact ground truth.

Scene (marker frame M, metres): the floor z = 0 (procedural wood, Lambertian), a sheet of paper
holding the marker and the ball's footprint, the marker printed on it, and the mirror ball
floating at ``rig.probe.center_m`` (no stand, no post). Every Lambertian surface is lit by the
environment's exact irradiance E on the +Z normal, summed over the map's pixels and solid
angles; radiance = albedo E / pi. By default nothing casts a shadow; ``ball_shadow=True`` adds
the ball's (synth.shadow, truth.shade). The ball is an exact mirror of
``rig.probe.reflectance`` that sees the map (distant environment), not the synthetic floor.
Rays that miss everything see the map.

Ground-truth note: OpenCV's ArUco corners found on ``image_bgr`` sit about 0.2-0.8 px off
``truth.corners_px``, mostly towards the marker's inside: the sRGB encoding makes an
anti-aliased edge look shifted towards its dark side. Edge fits on the decoded (linear) frame
agree with the truth to about 0.1 px (see tests/test_synth.py, benchmarks/bench_synth.py).

Camera model: pixel centres at integer coordinates (OpenCV); each pixel averages ``supersample**2``
stratified, jittered rays (in linear radiance, before clipping, as a sensor integrates). With
distortion, rays come from the exact undistortion (cv2.undistortPointsIter) of every integer
pixel position, interpolated bilinearly to the sub-pixel positions (error far below 0.001 px).

Exposure pipeline: linear radiance x ``exposure`` -> Gaussian blur (``blur_px`` sigma, optics)
= ``linear_rgb`` -> + Gaussian noise (``noise_std`` in linear camera units, sensor) -> clip to
[0, 1] -> sRGB 8-bit (core.color.encode_8bit) -> optional JPEG round trip.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from probelit.core.color import encode_8bit
from probelit.core.envmap import sample_equirect
from probelit.core.errors import ProbelitError
from probelit.core.frames import marker_object_points
from probelit.core.types import Camera, Pose, Rig
from probelit.synth.envs import _check_env
from probelit.synth.shadow import ball_shadow_irradiance, no_shadow
from probelit.synth.scene import (A4_SIZE_M, SURFACE_BALL, SURFACE_FLOOR, SURFACE_INK, SURFACE_PAPER,
                                  SURFACE_SKY, WoodFloor, as_rows, default_camera, default_rig, floor_albedo_rgb,
                                  marker_albedo, paper_for_rig)


@dataclass
class SynthTruth:
    """Exact ground truth of one synthetic frame."""

    pose: Pose  # marker -> camera
    camera: Camera
    corners_px: np.ndarray  # (4, 2) projected marker corners, OpenCV ArUco order, pixels
    probe_center_px: np.ndarray  # (2,) projected sphere centre (not the outline's centre)
    ball_mask: np.ndarray  # (H, W) bool: the pixel centre's ray hits the ball
    env: np.ndarray  # (h, w, 3) the environment as given (radiance, unclipped)
    exposure: float
    irradiance_floor: np.ndarray  # (3,) E on the +Z normal, radiance units (before exposure)
    paper_albedo: float
    floor_albedo: object  # as given: the floor's mean luminance albedo, or an RGB triple
    # Extras beyond the shared contract:
    rig: Rig | None = None
    floor_albedo_rgb: np.ndarray | None = None  # (3,) mean RGB albedo of the wood
    probe_radius_px: float = 0.0  # radius of the circle of equal area to the projected outline
    probe_outline_px: np.ndarray | None = None  # (N, 2) exact perspective outline of the ball
    surface: np.ndarray | None = None  # (H, W) uint8 labels at pixel centres (scene.SURFACE_*)
    albedo: np.ndarray | None = None  # (H, W, 3) float32 pixel-mean albedo of Lambertian rays (0 elsewhere)
    shade: np.ndarray | None = None  # (H, W) float32 pixel-mean received / unshadowed irradiance (luminance); 1 = lit
    noise_std: float = 0.0
    blur_px: float = 0.0
    jpeg_quality: int | None = None


@dataclass
class SynthFrame:
    image_bgr: np.ndarray  # (H, W, 3) uint8, what a camera delivers
    linear_rgb: np.ndarray  # (H, W, 3) float32, exposure x radiance (blurred), before noise and clipping
    truth: SynthTruth


_LUMA32 = np.array([0.2126, 0.7152, 0.0722], np.float32)

# ----------------------------------------------------------------------------------------------
# Rays


def _subpixel_offsets(height: int, width: int, supersample: int,
                      rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """(S, H, W) float32 x and y sub-pixel positions, S = supersample**2, pixel centres at
    integers. Stratified: one sample per cell of an s x s grid, jittered within it unless
    ``rng`` is None. Sample-major so that averaging a pixel's samples adds whole images."""
    s = int(supersample)
    cell = (np.arange(s, dtype=np.float32) + 0.5) / s - 0.5
    ox, oy = np.meshgrid(cell, cell)
    xs = ox.reshape(-1, 1, 1) + np.arange(width, dtype=np.float32)[None, None, :]
    ys = oy.reshape(-1, 1, 1) + np.arange(height, dtype=np.float32)[None, :, None]
    xs, ys = np.broadcast_to(xs, (s * s, height, width)), np.broadcast_to(ys, (s * s, height, width))
    if rng is not None and s > 1:
        jit = rng.random((2, s * s, height, width), dtype=np.float32) - 0.5
        return xs + jit[0] / s, ys + jit[1] / s
    return np.ascontiguousarray(xs), np.ascontiguousarray(ys)


def _pixel_mean(samples: np.ndarray, S: int, H: int, W: int) -> np.ndarray:
    """(H, W, ...) mean of sample-major values (S * H * W, ...)."""
    v = samples.reshape(S, H, W, *samples.shape[1:])
    out = v[0].copy()
    for k in range(1, S):
        out += v[k]
    return out / np.float32(S)


@lru_cache(maxsize=4)
def _undistort_grid(K_bytes: bytes, dist_bytes: bytes, width: int, height: int) -> np.ndarray:
    """(H + 2, W + 2, 2) float32 normalised undistorted coordinates of the integer pixel
    positions -1..W, -1..H of a distorted camera (cv2.undistortPointsIter to 1e-12)."""
    K = np.frombuffer(K_bytes, np.float64).reshape(3, 3)
    dist = np.frombuffer(dist_bytes, np.float64)
    gy, gx = np.mgrid[-1:height + 1, -1:width + 1].astype(np.float64)
    pts = np.stack([gx.ravel(), gy.ravel()], -1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
    und = cv2.undistortPointsIter(pts, K, dist, None, None, crit)
    return und.reshape(height + 2, width + 2, 2).astype(np.float32)


def _bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of a 2-channel ``grid`` (h, w, 2) at float positions x, y (N,), in full
    float precision (cv2.remap rounds positions to 1/32 pixel), clamped to the grid."""
    h, w = grid.shape[:2]
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    i = y0.astype(np.int64) * w + x0.astype(np.int64)
    g = grid.reshape(-1, 2)
    top = g[i] * (1 - fx) + g[i + 1] * fx
    bottom = g[i + w] * (1 - fx) + g[i + w + 1] * fx
    out = top * (1 - fy) + bottom * fy
    return out[:, 0], out[:, 1]


def pixel_rays(camera: Camera, pose: Pose, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Unit ray directions (..., 3) float32 in M through image positions ``xs``, ``ys`` (...,)
    (pixels, distorted image coordinates when the camera has distortion).

    With distortion, the exact undistortion of every integer pixel position is interpolated
    bilinearly (the map is smooth: the error is far below 0.001 px).
    """
    shape = xs.shape
    if camera.has_distortion:
        grid = _undistort_grid(camera.K.tobytes(), camera.dist.tobytes(), camera.width, camera.height)
        xn, yn = _bilinear(grid, xs.ravel() + 1.0, ys.ravel() + 1.0)
    else:
        K = camera.K
        yn = (ys.ravel() - np.float32(K[1, 2])) / np.float32(K[1, 1])
        xn = (xs.ravel() - np.float32(K[0, 2]) - np.float32(K[0, 1]) * yn) / np.float32(K[0, 0])
    d_c = np.stack([xn, yn, np.ones_like(xn)], -1)
    d_m = d_c @ pose.R.astype(np.float32)  # R^T d_c, row vectors
    d_m /= np.linalg.norm(d_m, axis=-1, keepdims=True)
    return d_m.reshape(*shape, 3)


def _trace(eye: np.ndarray, d: np.ndarray, rig: Rig):
    """Nearest hits of rays from ``eye`` (3,) along ``d`` (N, 3).

    Returns (on_ball (N,) bool, t_ball (N,), on_floor (N,) bool, t_floor (N,)); ``on_floor`` is
    False where the ball is nearer.
    """
    c = rig.probe.center_m.astype(np.float32)
    r = np.float32(rig.probe.radius_m)
    oc = (eye - c).astype(np.float32)
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    hit = disc > 0
    t_ball = np.full(len(d), np.inf, np.float32)
    t_ball[hit] = -b[hit] - np.sqrt(disc[hit])
    on_ball = hit & (t_ball > 0)
    dz = d[:, 2]
    down = dz < 0
    t_floor = np.full(len(d), np.inf, np.float32)
    t_floor[down] = -np.float32(eye[2]) / dz[down]
    on_ball &= t_ball < t_floor
    on_floor = down & ~on_ball
    return on_ball, t_ball, on_floor, t_floor


def _sample_env(env: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N, 3) bilinear radiance of ``env`` along directions ``d`` (N, 3) (core sample_equirect,
    fed as a 2-D block: its 1-D path hits cv2.remap's 32767 limit)."""
    return sample_equirect(env, as_rows(d)).reshape(-1, 3)[: len(d)]


def _floor_albedo_at(xy: np.ndarray, rig: Rig, paper, wood: WoodFloor | None,
                     floor_rgb: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Albedo (N, 3) float32 (None when ``wood`` is None: labels only) and surface labels (N,)
    uint8 (floor, paper, ink) at floor points ``xy`` (N, 2)."""
    label = np.full(len(xy), SURFACE_FLOOR, np.uint8)
    idx = np.flatnonzero(paper.contains(xy))
    label[idx] = SURFACE_PAPER
    marker_alb, ink = marker_albedo(xy[idx], rig.marker, rig.paper_albedo)
    label[idx[ink]] = SURFACE_INK
    if wood is None:
        return None, label
    albedo = np.empty((len(xy), 3), np.float32)
    albedo[idx] = marker_alb
    wi = np.flatnonzero(label == SURFACE_FLOOR)
    albedo[wi] = wood.factor(xy[wi])[:, None] * floor_rgb[None, :]
    return albedo, label


# ----------------------------------------------------------------------------------------------
# Ground-truth geometry


def project_points(camera: Camera, pose: Pose, X_m: np.ndarray) -> np.ndarray:
    """(N, 2) float64 pixels of points (N, 3) in M, with the camera's distortion."""
    px, _ = cv2.projectPoints(np.asarray(X_m, np.float64).reshape(-1, 1, 3), pose.rvec, pose.t, camera.K, camera.dist)
    return px.reshape(-1, 2)


def probe_outline(camera: Camera, pose: Pose, rig: Rig, n_points: int = 720) -> tuple[np.ndarray, float]:
    """The ball's exact perspective outline (n_points, 2) in pixels and the radius (pixels) of
    the circle of equal area.

    The outline is the image of the circle where rays from the camera graze the sphere: centre
    P + (r^2 / D^2)(C - P), radius r sqrt(1 - r^2 / D^2), D = |C - P|.
    """
    P = rig.probe.center_m
    r = rig.probe.radius_m
    eye = pose.camera_center_m
    v = eye - P
    D = float(np.linalg.norm(v))
    if D <= r:
        raise ProbelitError("pose: the camera is inside the mirror ball")
    axis = v / D
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    a = np.linspace(0, 2 * np.pi, n_points, endpoint=False)
    q = P + (r * r / D**2) * v
    rho = r * np.sqrt(1 - r * r / D**2)
    circle = q + rho * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    px = project_points(camera, pose, circle)
    x, y = px[:, 0], px[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    return px, float(np.sqrt(area / np.pi))


# ----------------------------------------------------------------------------------------------
# Render


def render_frame(camera: Camera, rig: Rig, pose: Pose, env: np.ndarray, *, exposure: float = 1.0,
                 floor_albedo=0.35, noise_std: float = 0.0, blur_px: float = 0.0,
                 jpeg_quality: int | None = None, supersample: int = 2, seed: int = 0,
                 jitter: bool = True, floor_seed: int | None = None, ball_shadow: bool = False,
                 paper_size_m: tuple[float, float] = A4_SIZE_M) -> SynthFrame:
    """Ray-cast one camera frame of ``rig`` seen from ``pose`` under ``env``.

    camera: intrinsics and frame size; rig: marker, ball, paper albedo; pose: marker -> camera;
    env: (h, 2h, 3) equirectangular radiance in M (CONVENTIONS), linear camera units.
    exposure: multiplies radiance; floor_albedo: mean luminance albedo of the wood (or RGB);
    noise_std: std of additive Gaussian sensor noise in linear camera units (before clipping);
    blur_px: Gaussian blur sigma in pixels; jpeg_quality: JPEG round trip at this quality;
    supersample: s for s x s rays per pixel; seed: jitter and noise; jitter: False puts the
    sub-pixel rays on a regular grid; floor_seed: the wood pattern's seed (default ``seed``);
    ball_shadow: the ball shadows the floor and paper (synth.shadow); off by default, so that
    every Lambertian pixel is exactly albedo x E / pi (truth.shade says where it is not);
    paper_size_m: the sheet's (long, short) sides, metres (default A4), centred on the marker
    and the ball's footprint.
    """
    env = _check_env(env)
    if not isinstance(supersample, (int, np.integer)) or supersample < 1:
        raise ProbelitError(f"supersample: a positive integer, not {supersample!r}")
    if not exposure > 0:
        raise ProbelitError(f"exposure: must be positive, not {exposure}")
    if noise_std < 0 or blur_px < 0:
        raise ProbelitError("noise_std and blur_px must not be negative")
    if jpeg_quality is not None and not 1 <= int(jpeg_quality) <= 100:
        raise ProbelitError(f"jpeg_quality: 1..100, not {jpeg_quality}")
    eye = pose.camera_center_m
    if not eye[2] > 0:
        raise ProbelitError(f"pose: the camera is at z = {eye[2]:.3f} m, not above the floor")

    rng = np.random.default_rng(seed)
    H, W = camera.height, camera.width
    S = int(supersample) ** 2
    env32 = np.ascontiguousarray(env, np.float32)
    floor_light = ball_shadow_irradiance(env32, rig) if ball_shadow else no_shadow(env32)
    E = floor_light.E
    floor_rgb = floor_albedo_rgb(floor_albedo)
    wood = WoodFloor.from_seed(seed if floor_seed is None else floor_seed)
    paper = paper_for_rig(rig, paper_size_m)
    refl = rig.probe.reflectance.astype(np.float32)

    xs, ys = _subpixel_offsets(H, W, supersample, rng if jitter else None)
    d = pixel_rays(camera, pose, xs, ys).reshape(-1, 3)
    eye32 = eye.astype(np.float32)
    on_ball, t_ball, on_floor, t_floor = _trace(eye32, d, rig)

    radiance = np.empty((len(d), 3), np.float32)
    albedo = np.zeros((len(d), 3), np.float32)
    # Floor, paper, ink: Lambertian under the +Z irradiance.
    fi = np.flatnonzero(on_floor)
    xy = eye32[:2] + t_floor[fi, None] * d[fi, :2]
    alb, _ = _floor_albedo_at(xy, rig, paper, wood, floor_rgb)
    albedo[fi] = alb
    irr = floor_light.at(xy)
    radiance[fi] = alb * (irr / np.float32(np.pi))
    shade = np.ones(len(d), np.float32)
    shade[fi] = (irr @ _LUMA32) / np.float32(E @ _LUMA32)
    # Mirror ball: reflect about the normal, look up the map.
    bi = np.flatnonzero(on_ball)
    if len(bi):
        db = d[bi]
        n = (eye32 + t_ball[bi, None] * db - rig.probe.center_m.astype(np.float32)) / np.float32(rig.probe.radius_m)
        r_dir = db - 2.0 * np.sum(db * n, axis=1, keepdims=True) * n
        radiance[bi] = refl * _sample_env(env32, r_dir)
    # Everything else sees the room.
    si = np.flatnonzero(~on_floor & ~on_ball)
    if len(si):
        radiance[si] = _sample_env(env32, d[si])

    img = _pixel_mean(radiance, S, H, W)
    albedo_px = _pixel_mean(albedo, S, H, W)
    shade_px = _pixel_mean(shade, S, H, W)

    # Pixel-centre labels (exact geometry, no jitter).
    yc, xc = np.mgrid[0:H, 0:W].astype(np.float32)
    dc = pixel_rays(camera, pose, xc, yc).reshape(-1, 3)
    c_ball, _, c_floor, c_tf = _trace(eye32, dc, rig)
    surface = np.full(H * W, SURFACE_SKY, np.uint8)
    surface[c_ball] = SURFACE_BALL
    ci = np.flatnonzero(c_floor)
    _, surface[ci] = _floor_albedo_at(eye32[:2] + c_tf[ci, None] * dc[ci, :2], rig, paper, None, floor_rgb)
    surface = surface.reshape(H, W)

    linear = img * np.float32(exposure)
    if blur_px > 0:
        linear = cv2.GaussianBlur(linear, (0, 0), float(blur_px), borderType=cv2.BORDER_REFLECT)
    sensor = linear
    if noise_std > 0:
        sensor = linear + rng.normal(0.0, noise_std, linear.shape).astype(np.float32)
    bgr = encode_8bit(np.clip(sensor, 0.0, 1.0))
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)

    outline, radius_px = probe_outline(camera, pose, rig)
    truth = SynthTruth(
        pose=pose, camera=camera,
        corners_px=project_points(camera, pose, marker_object_points(rig.marker.size_m)),
        probe_center_px=project_points(camera, pose, rig.probe.center_m[None])[0],
        ball_mask=surface == SURFACE_BALL, env=env, exposure=float(exposure),
        irradiance_floor=E, paper_albedo=float(rig.paper_albedo), floor_albedo=floor_albedo,
        rig=rig, floor_albedo_rgb=floor_rgb, probe_radius_px=radius_px, probe_outline_px=outline,
        surface=surface, albedo=albedo_px.astype(np.float32), shade=shade_px.astype(np.float32),
        noise_std=float(noise_std),
        blur_px=float(blur_px), jpeg_quality=jpeg_quality,
    )
    return SynthFrame(image_bgr=bgr, linear_rgb=linear.astype(np.float32), truth=truth)


# ----------------------------------------------------------------------------------------------
# Poses


def orbit_pose(distance_m: float, elevation_deg: float, azimuth_deg: float, target_m=(0.0, 0.03, 0.0),
               roll_deg: float = 0.0) -> Pose:
    """A camera ``distance_m`` from ``target_m`` (M), ``elevation_deg`` above the floor, at
    azimuth ``azimuth_deg`` (from +X towards +Y), looking at the target, image-up towards +Z,
    turned ``roll_deg`` about its optical axis."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    target = np.asarray(target_m, np.float64)
    eye = target + distance_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    pose = Pose.look_at(eye, target, up_m=(0.0, 0.0, 1.0))
    if roll_deg:
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pose = Pose(Rz @ pose.R, Rz @ pose.t)
    return pose


def rig_in_view(camera: Camera, rig: Rig, pose: Pose, margin_px: float = 10.0) -> bool:
    """True when the marker's corners and the ball's whole outline lie inside the frame with
    ``margin_px`` to spare, both are in front of the camera, and the ball (grown by
    ``margin_px``) hides no part of the marker."""
    pts = np.vstack([marker_object_points(rig.marker.size_m), rig.probe.center_m[None]])
    if np.any(pose.to_camera(pts)[:, 2] <= 0.05):
        return False
    outline, _ = probe_outline(camera, pose, rig, n_points=64)
    corners = project_points(camera, pose, marker_object_points(rig.marker.size_m))
    px = np.vstack([corners, outline])
    inside = bool(np.all(px[:, 0] >= margin_px) and np.all(px[:, 0] <= camera.width - 1 - margin_px)
                  and np.all(px[:, 1] >= margin_px) and np.all(px[:, 1] <= camera.height - 1 - margin_px))
    if not inside:
        return False
    centre = outline.mean(axis=0)
    rad = np.linalg.norm(outline - centre, axis=1, keepdims=True)
    grown = centre + (outline - centre) * (rad + margin_px) / rad
    area, _ = cv2.intersectConvexConvex(corners.astype(np.float32), grown.astype(np.float32))
    return bool(area <= 0)


def random_pose(rng: np.random.Generator, distance_range=(0.35, 0.6), elevation_deg_range=(30, 70),
                target_jitter_m: float = 0.02, *, roll_deg_max: float = 8.0, camera: Camera | None = None,
                rig: Rig | None = None, max_tries: int = 200) -> Pose:
    """A random camera looking at a point between the marker's centre and the ball (plus up to
    ``target_jitter_m`` of jitter), from a distance and elevation (above the floor) drawn
    uniformly in the ranges, any azimuth, a small roll; redrawn until the marker and the whole
    ball are in view of ``camera`` (default_camera())."""
    camera = camera or default_camera()
    rig = rig or default_rig()
    ball_xy = rig.probe.center_m[:2]
    for _ in range(max_tries):
        target = np.zeros(3)
        target[:2] = rng.uniform(0.2, 0.5) * ball_xy + rng.uniform(-target_jitter_m, target_jitter_m, 2)
        pose = orbit_pose(float(rng.uniform(*distance_range)), float(rng.uniform(*elevation_deg_range)),
                          float(rng.uniform(0, 360)), target, float(rng.uniform(-roll_deg_max, roll_deg_max)))
        if rig_in_view(camera, rig, pose):
            return pose
    raise ProbelitError(f"random_pose: no pose in {max_tries} tries keeps the rig in view of a "
                        f"{camera.width}x{camera.height} camera at {distance_range} m")
