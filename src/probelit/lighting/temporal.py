"""Lighting over time: a confidence-weighted filter in the lighting domain, with change detection.

Every frame updates the estimate (not only still ones). The filter keeps an exponentially
weighted mean of the SH coefficients, the ambient SH and the main lights (colour, direction,
size), each frame weighted by its confidence (ball size, sharpness, visible fraction, pose
stability), so a still scene does not flicker. A real change (a lamp switched on) shows as a
large, consistent change of irradiance, beyond the noise the filter has seen, on
``change_frames`` consecutive frames; the filter then snaps to the new lighting.

The lighting is in linear camera units, so a camera whose exposure changes (a webcam's auto
exposure, or darker frames taken for the probe) changes it as much as a light would. Where the
caller knows each frame's exposure step (the probe's exposure memory measures it from the
paper, checked against the map), the filter works in the units of its first frame's exposure:
each frame is divided by its exposure before it is folded in, and the output is the filtered
lighting times the frame's exposure.
An exposure change then neither reads as a change of the room's light (held back a frame,
then snapped to) nor lags behind as the blend catches up, and a darker frame adds what it
measured like any other. (Weighting darker frames down, for their noisier dim light, was
tried: the mean SH error within 0.15 points either way where every fourth frame is 16 x
darker, 0.3-0.6 points worse after the exposure halves, where the darker frames clip less
and are the better ones.)
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from probelit.core.color import LUMA_709_F64 as _LUM, luminance
from probelit.core.sh import SH_BAND_FACTORS, sh_basis
from probelit.lighting.types import Light, Lighting

__all__ = ["LightingFilter", "irradiance_change"]


def _probe_normals() -> np.ndarray:
    """(14, 3) unit normals: the 6 axes and 8 cube diagonals, where irradiance is compared."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    diag /= np.sqrt(3.0)
    return np.vstack([axes, diag]).astype(np.float32)


_NORMALS = _probe_normals()
# Luminance irradiance at the 14 normals is one (14, 9) @ (9, 3) @ (3,) product: precomputed.
_IRR = (sh_basis(_NORMALS) * SH_BAND_FACTORS[None, :]).astype(np.float64)


def _irradiance_lum(sh: np.ndarray) -> np.ndarray:
    return _IRR @ np.asarray(sh, np.float64) @ _LUM


def irradiance_change(sh_new: np.ndarray, sh_ref: np.ndarray) -> float:
    """Relative change of SH irradiance: RMS over 14 normals of luminance differences / RMS of ref."""
    return _relative_change(_irradiance_lum(sh_new), _irradiance_lum(sh_ref))


def _relative_change(a: np.ndarray, b: np.ndarray) -> float:
    """:func:`irradiance_change` of the luminance irradiances (14,) ``a`` (new) and ``b`` (ref)."""
    n = a.size  # (the means as sum / n: np.mean's own arithmetic, without its per-call cost)
    return float(math.sqrt(float(((a - b) ** 2).sum()) / n) / max(math.sqrt(float((b ** 2).sum()) / n), 1e-12))


def _blend_light(s: Light, r: Light, a: float) -> Light:
    d = (1 - a) * s.direction + a * r.direction
    d /= max(np.linalg.norm(d), 1e-12)
    return Light(d, (1 - a) * s.color + a * r.color, (1 - a) * s.solid_angle + a * r.solid_angle,
                 (1 - a) * s.extent_rad + a * r.extent_rad)


def _lum(L: Light) -> float:
    return float(luminance(L.color.astype(np.float32)))


class LightingFilter:
    """Confidence-weighted temporal filter of Lighting, with snap on real changes.

    Parameters
    ----------
    forget : float
        Weight kept from the past each frame (0..1). The steady-state blend of a frame of
        confidence 1 is 1 - forget (0.1 at the default).
    change_threshold : float
        Relative irradiance change (see :func:`irradiance_change`) counted as real; the filter
        raises it to 4 x the change noise it has seen on still frames.
    change_frames : int
        Consecutive frames of consistent large change before snapping (1 or 2).
    match_deg : float
        Lights of successive frames within this angle are the same light.
    min_confidence : float
        Frames below it do not update the estimate and do not count towards a change.
    exposure_deadband : float
        The exposure the filter divides out follows the measured one only once the two differ
        by more than this (relative, as a log).
    """

    def __init__(self, *, forget: float = 0.9, change_threshold: float = 0.12, change_frames: int = 2,
                 match_deg: float = 15.0, min_confidence: float = 0.02, max_lights: int = 4,
                 exposure_deadband: float = 0.02) -> None:
        self.exposure_deadband = float(exposure_deadband)
        self.forget = float(forget)
        self.change_threshold = float(change_threshold)
        self.change_frames = int(change_frames)
        self.cos_match = float(np.cos(np.radians(match_deg)))
        self.min_confidence = float(min_confidence)
        self.max_lights = int(max_lights)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next frame is taken as it is."""
        self.state: Lighting | None = None
        self.weight = 0.0
        self.noise_rms = 0.0
        self._pending: list[np.ndarray] = []  # SH of the frames that differ from the state
        self.frames = 0
        self.exposure = 1.0  # the last frame's exposure, in the units of the first frame's
        self._measured_exposure = 1.0  # the product of the measured steps (exposure follows it outside the dead band)

    def update(self, lighting: Lighting, confidence: float | None = None, *,
               pose_stable: bool = True, exposure_step: float | None = None) -> Lighting:
        """Fold one frame's raw ``lighting`` in and return the filtered Lighting.

        ``confidence`` defaults to ``lighting.confidence``; it is cut to 0.3 x when
        ``pose_stable`` is False (fast camera motion). The returned Lighting carries the raw
        frame's env and ``meta['filter']`` = {'blend', 'change', 'snapped', 'confidence',
        'exposure'}.

        ``exposure_step``: the frame's exposure over the previous frame's, where known (e.g.
        the probe's ``meta['exposure_memory']['exposure_step']``; None: unchanged). The filter
        keeps its :attr:`state` in the units of its first frame's exposure, :attr:`exposure`
        the present frame's in those units (the product of the steps, 'exposure' in the meta);
        the returned Lighting is in the frame's units (the state times it).
        """
        c = float(lighting.confidence if confidence is None else confidence)
        c = min(1.0, max(0.0, c)) * (1.0 if pose_stable else 0.3)
        self.frames += 1
        if exposure_step is not None and math.isfinite(exposure_step) and exposure_step > 0:
            self._measured_exposure *= float(exposure_step)
            # (a measured step carries the paper's noise, a few tenths of a per cent: at a fixed
            # exposure it would pass into the output unfiltered; what stays within the dead band
            # is the filter's to smooth, like any change of the lighting)
            if abs(math.log(self._measured_exposure / self.exposure)) > self.exposure_deadband:
                self.exposure = self._measured_exposure
        k = self.exposure
        if k != 1.0:  # (the env passes through as it is: the output carries the raw frame's)
            lighting = lighting.scaled(1.0 / k, env=False)
        if self.state is None:
            if c < self.min_confidence:
                return self._out(lighting, lighting, 0.0, 0.0, False, c)
            return self._snap(lighting, c, 0.0)
        if c < self.min_confidence:
            return self._out(self.state, lighting, 0.0, 0.0, False, c)

        lum_new = _irradiance_lum(lighting.sh)  # (once: compared with the state and the pending frame)
        change = _relative_change(lum_new, _irradiance_lum(self.state.sh))
        threshold = max(self.change_threshold, 4.0 * self.noise_rms)
        if change > threshold:
            consistent = (not self._pending
                          or _relative_change(lum_new, _irradiance_lum(self._pending[-1])) < threshold)
            self._pending = (self._pending if consistent else []) + [np.asarray(lighting.sh)]
            if len(self._pending) >= self.change_frames:
                return self._snap(lighting, c, change)
            # Hold on to the old state until the change is confirmed.
            return self._out(self.state, lighting, 0.0, change, False, c)
        self._pending = []
        # Running RMS of the change seen on frames that are not changes: the noise level.
        self.noise_rms = float(np.sqrt(0.9 * self.noise_rms ** 2 + 0.1 * change ** 2))

        self.weight = self.forget * self.weight + c
        a = c / self.weight
        s = self.state
        sh = (1 - a) * np.asarray(s.sh, np.float64) + a * np.asarray(lighting.sh, np.float64)
        amb_s = s.sh if s.sh_ambient is None else s.sh_ambient
        amb_r = lighting.sh if lighting.sh_ambient is None else lighting.sh_ambient
        amb = (1 - a) * np.asarray(amb_s, np.float64) + a * np.asarray(amb_r, np.float64)
        lights = self._blend_lights(s.lights, lighting.lights, a)
        self.state = Lighting(sh.astype(np.float32), lights, amb.astype(np.float32), lighting.env,
                              c, dict(lighting.meta))
        return self._out(self.state, lighting, a, change, False, c)

    def _blend_lights(self, state: list[Light], raw: list[Light], a: float) -> list[Light]:
        """Match raw lights to the state's by direction; blend matched, fade the others in/out."""
        used = set()
        out = []
        for r in raw:
            best, best_cos = None, self.cos_match
            for i, s in enumerate(state):
                cs = float(s.direction @ r.direction)
                if i not in used and cs >= best_cos:
                    best, best_cos = i, cs
            if best is None:
                out.append(r.scaled(a))
            else:
                used.add(best)
                out.append(_blend_light(state[best], r, a))
        out += [s.scaled(1 - a) for i, s in enumerate(state) if i not in used]
        out.sort(key=lambda L: -_lum(L))
        if out:
            floor = 0.02 * _lum(out[0])
            out = [L for L in out if _lum(L) > floor]
        return out[: self.max_lights + 2]

    def _snap(self, lighting: Lighting, c: float, change: float) -> Lighting:
        self.state = replace(lighting, sh=np.asarray(lighting.sh, np.float32),
                             lights=[L.scaled(1.0) for L in lighting.lights],
                             meta=dict(lighting.meta))
        self.weight = c
        self._pending = []
        return self._out(self.state, lighting, 1.0, change, True, c)

    def _out(self, state: Lighting, raw: Lighting, blend: float, change: float, snapped: bool,
             c: float) -> Lighting:
        meta = dict(state.meta)
        k = self.exposure
        meta["filter"] = {"blend": float(blend), "change": float(change), "snapped": bool(snapped),
                          "confidence": float(c), "exposure": float(k)}
        out = Lighting(state.sh, list(state.lights), state.sh_ambient, raw.env, c, meta)
        return out.scaled(k, env=False)
