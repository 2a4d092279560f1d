"""One PNG a person reads at a glance: what the probe saw and what lighting came out of it.

Panels, left to right: the ball crop with its fitted outline; the unwrapped map (tone-mapped)
with the blind spot hatched, clipped pixels in red and the found lights circled and numbered;
a diffuse and a chrome sphere rendered under the recovered lighting (analytic per-pixel
shading in NumPy); below, the numbers (lights as elevation/azimuth, colour and share of the
irradiance on the floor, SH irradiance at +Z, energy recovered from clipping, ball radius).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

import cv2

from probelit.core.color import encode_8bit, luminance
from probelit.core.envmap import direction_to_equirect_px, equirect_solid_angles, sample_equirect
from probelit.core.errors import ProbelitError
from probelit.core.sh import sh_irradiance
from probelit.core.types import Pose
from probelit.lighting.types import Lighting
from probelit.probe.environment import ProbeObservation

__all__ = ["render_report", "write_report", "preview_spheres", "tone_map", "light_share"]

PANEL = 256
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def tone_map(rgb: np.ndarray, key: float) -> np.ndarray:
    """Reinhard on luminance after scaling by ``key``; linear RGB (..., 3) to display-linear [0, 1]."""
    x = np.asarray(rgb, np.float32) * key
    lum = luminance(x)[..., None]
    return np.clip(x / (1.0 + lum), 0.0, 1.0)


def _key_for(env: np.ndarray) -> float:
    """Exposure that puts the map's mean (solid-angle weighted) luminance at 0.5."""
    h, w = env.shape[:2]
    mean = float(np.sum(luminance(env) * equirect_solid_angles(w, h)) / (4 * np.pi))
    return 0.5 / max(mean, 1e-12)


def _view_basis(view_dir_m: np.ndarray) -> np.ndarray:
    """(3, 3) rows: screen right, screen up, towards the viewer; in M, for a view direction."""
    v = np.asarray(view_dir_m, np.float64)
    v = v / np.linalg.norm(v)  # from the sphere towards the viewer
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(up, v)
    if np.linalg.norm(right) < 1e-6:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(v, right), v])


def preview_spheres(lighting: Lighting, size: int = PANEL, view_dir_m=(0.0, -1.0, 0.5),
                    albedo: float = 0.8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A diffuse and a chrome sphere under ``lighting``, seen orthographically along ``view_dir_m``.

    ``view_dir_m``: direction from the sphere towards the viewer, in M. Returns (diffuse, chrome,
    mask): linear RGB (size, size, 3) and the sphere's (size, size) bool mask. Diffuse radiance
    is albedo / pi x (ambient SH irradiance + the lights' direct light max(n.l, 0) x colour);
    chrome samples the environment map along the reflected view ray (the SH when there is no map).
    """
    B = _view_basis(np.asarray(view_dir_m))
    c = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid(c, -c)
    r2 = x * x + y * y
    mask = r2 < 1.0
    z = np.sqrt(np.clip(1 - r2, 0, 1))
    n = (np.stack([x, y, z], -1) @ B).astype(np.float32)  # normals in M
    amb = lighting.sh if lighting.sh_ambient is None else lighting.sh_ambient
    E = sh_irradiance(amb, n)
    for L in lighting.lights:
        E = E + np.maximum(n @ L.direction.astype(np.float32), 0.0)[..., None] * L.color.astype(np.float32)
    diffuse = np.maximum(E, 0.0) * (albedo / np.pi)
    v = B[2].astype(np.float32)
    refl = 2 * (n @ v)[..., None] * n - v
    if lighting.env is not None:
        chrome = sample_equirect(lighting.env.equirect, refl)
    else:
        from probelit.core.sh import sh_radiance

        chrome = np.maximum(sh_radiance(lighting.sh, refl), 0.0)
    diffuse[~mask] = 0
    chrome[~mask] = 0
    return diffuse.astype(np.float32), chrome.astype(np.float32), mask


def light_share(lighting: Lighting) -> list[float]:
    """Each light's share of the irradiance on the floor (normal +Z), from the full SH."""
    e_up = float(luminance(sh_irradiance(lighting.sh, np.array([0, 0, 1], np.float32))))
    return [float(luminance(L.color.astype(np.float32))) * max(float(L.direction[2]), 0.0)
            / max(e_up, 1e-12) for L in lighting.lights]


def _text(img, s, org, scale=0.45, color=(235, 235, 235)):
    cv2.putText(img, s, org, _FONT, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, s, org, _FONT, scale, color, 1, cv2.LINE_AA)


def _light_colors_bgr():
    return [(0, 255, 255), (255, 200, 0), (0, 165, 255), (255, 0, 255)]


def _ball_panel(frame_bgr, observation: ProbeObservation | None) -> np.ndarray:
    panel = np.full((PANEL, PANEL, 3), 40, np.uint8)
    if frame_bgr is None or observation is None:
        _text(panel, "no ball view", (70, PANEL // 2))
        return panel
    cx, cy = map(float, observation.center_px)
    half = max(8.0, 1.4 * float(observation.radius_px))
    s = PANEL / (2 * half)
    # Affine crop so that the outline can be drawn in the same coordinates.
    A = np.array([[s, 0, PANEL / 2 - s * cx], [0, s, PANEL / 2 - s * cy]], np.float64)
    panel = cv2.warpAffine(frame_bgr, A, (PANEL, PANEL), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=(40, 40, 40))
    if observation.outline_px is not None and len(observation.outline_px) > 2:
        pts = np.asarray(observation.outline_px, np.float64) @ A[:, :2].T + A[:, 2]
        cv2.polylines(panel, [np.round(pts * 16).astype(np.int32)], True, (0, 255, 0), 1,
                      cv2.LINE_AA, shift=4)
    else:
        cv2.circle(panel, (PANEL // 2, PANEL // 2), int(round(s * observation.radius_px)),
                   (0, 255, 0), 1, cv2.LINE_AA)
    cv2.drawMarker(panel, (PANEL // 2, PANEL // 2), (0, 255, 0), cv2.MARKER_CROSS, 10, 1)
    _text(panel, f"ball r = {observation.radius_px:.1f} px", (6, 18))
    if observation.offset_px is not None:
        # where the edge search found the ball, against where the pose and rig put it: a
        # large, steady shift is the rig file's ball centre (or the camera file) being off
        dx, dy = map(float, observation.offset_px)
        _text(panel, f"edge found {np.hypot(dx, dy):.1f} px off", (6, 36))
    return panel


def _map_panel(lighting: Lighting, key: float) -> np.ndarray:
    env = lighting.env
    eq = env.equirect
    h, w = 2 * PANEL // 2, 2 * PANEL  # 256 x 512
    img = encode_8bit(cv2.resize(tone_map(eq, key), (w, h), interpolation=cv2.INTER_AREA))
    conf = cv2.resize(env.confidence.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
    blind = conf < 0.05
    if blind.any():
        yy, xx = np.mgrid[:h, :w]
        hatch = blind & (((xx + yy) // 4) % 2 == 0)
        img[hatch] = (img[hatch] * 0.4 + np.array([160, 60, 160]) * 0.6).astype(np.uint8)
        cnts, _ = cv2.findContours(blind.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, cnts, -1, (200, 80, 200), 1)
    if env.clipped is not None and env.clipped.any():
        clip = cv2.resize(env.clipped.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        cnts, _ = cv2.findContours(clip, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, cnts, -1, (0, 0, 255), 1)
    cv2.line(img, (0, h // 2), (w, h // 2), (120, 120, 120), 1)  # horizon
    for i, L in enumerate(lighting.lights):
        col, row = direction_to_equirect_px(L.direction, w, h)
        rad = max(6, int(round(L.extent_rad / np.pi * h)))
        color = _light_colors_bgr()[i % 4]
        p = (int(round(float(col))), int(round(float(row))))
        cv2.circle(img, p, rad, color, 2, cv2.LINE_AA)
        _text(img, str(i + 1), (p[0] + rad + 2, p[1] - rad), 0.5, color)
    # Label at the bottom: lights are all in the upper half.
    _text(img, "unwrapped map (zenith at top, azimuth -180..180)", (6, h - 8))
    return img


def _sphere_panels(lighting: Lighting, key: float, pose: Pose | None) -> list[np.ndarray]:
    # Without a camera, look from the side of the strongest light so its terminator shows.
    view = (0.0, -1.0, 0.5)
    if lighting.lights:
        d = lighting.lights[0].direction
        az = np.arctan2(d[1], d[0]) + np.pi / 2
        view = (np.cos(az), np.sin(az), 0.35)
    if pose is not None:
        cam = pose.camera_center_m - np.asarray([0.0, 0.0, 0.0])
        if np.linalg.norm(cam) > 1e-6:
            view = cam
    diffuse, chrome, mask = preview_spheres(lighting, PANEL, view)
    out = []
    for img, name in ((diffuse, "diffuse (SH + lights)"), (chrome, "chrome (map)")):
        p = encode_8bit(tone_map(img, key))
        p[~mask] = 40
        _text(p, name, (6, 18))
        out.append(p)
    return out


def _numbers(lighting: Lighting, observation: ProbeObservation | None, width: int) -> np.ndarray:
    lines = []
    shares = light_share(lighting)
    for i, (L, sh) in enumerate(zip(lighting.lights, shares)):
        el = np.degrees(np.arcsin(np.clip(L.direction[2], -1, 1)))
        az = np.degrees(np.arctan2(L.direction[1], L.direction[0]))
        lines.append((f"light {i + 1}: elevation {el:5.1f} deg  azimuth {az:6.1f} deg  colour "
                      f"({L.color[0]:.3g}, {L.color[1]:.3g}, {L.color[2]:.3g})  radius "
                      f"{np.degrees(L.extent_rad):.1f} deg  share of floor irradiance {100 * sh:.0f} %",
                      _light_colors_bgr()[i % 4]))
    if not lighting.lights:
        lines.append(("no light found", (200, 200, 200)))
    e_up = sh_irradiance(lighting.sh, np.array([0, 0, 1], np.float32))
    lines.append((f"SH irradiance at +Z: ({e_up[0]:.3g}, {e_up[1]:.3g}, {e_up[2]:.3g})   "
                  f"method: {lighting.meta.get('method', '?')}   confidence {lighting.confidence:.2f}",
                  (235, 235, 235)))
    rec = None
    for k in ("energy_scale", "recovered_energy_scale", "recovered_energy"):
        if k in lighting.meta:
            rec = lighting.meta[k]
            break
    clipped = 0.0 if lighting.env is None else float(np.mean(lighting.env.clipped)) * 100
    if rec is None:
        rec_s = "n/a"
    else:
        r = np.atleast_1d(np.asarray(rec, np.float64))
        rec_s = "x " + ", ".join(f"{v:.3g}" for v in r)
    radius = "n/a" if observation is None else f"{observation.radius_px:.1f} px"
    vis = "" if observation is None else (f"   visible {100 * observation.visible_fraction:.0f} %"
                                          f"   sharpness {observation.sharpness:.2f}")
    lines.append((f"clipped {clipped:.1f} % of map   energy recovered from clipping: {rec_s}   "
                  f"ball radius {radius}{vis}", (235, 235, 235)))
    if lighting.meta.get("compressed"):
        lines.append(("compressed frame (JPEG, video): channels near the clip level in a clipped pixel "
                      "read as clipped", (235, 235, 235)))
    img = np.full((22 * len(lines) + 14, width, 3), 24, np.uint8)
    for i, (s, color) in enumerate(lines):
        _text(img, s, (8, 24 + 22 * i), 0.5, color)
    return img


def render_report(lighting: Lighting, *, frame_bgr: np.ndarray | None = None,
                  observation: ProbeObservation | None = None, pose: Pose | None = None,
                  title: str = "") -> np.ndarray:
    """The report image, BGR uint8 (about 1280 x 400)."""
    if lighting.env is None:
        raise ProbelitError("lighting report: the lighting carries no environment map")
    obs = observation if observation is not None else lighting.env.observation
    key = _key_for(lighting.env.equirect)
    top = np.hstack([_ball_panel(frame_bgr, obs), _map_panel(lighting, key),
                     *_sphere_panels(lighting, key, pose)])
    img = np.vstack([top, _numbers(lighting, obs, top.shape[1])])
    if title:
        bar = np.full((26, img.shape[1], 3), 24, np.uint8)
        _text(bar, title, (8, 18), 0.55)
        img = np.vstack([bar, img])
    return img


def write_report(path: str | os.PathLike, lighting: Lighting, **kw) -> None:
    """Write :func:`render_report` as a PNG; ProbelitError when it cannot be written."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(os.fspath(p), render_report(lighting, **kw)):
        raise ProbelitError(f"{p}: could not write the report image")
