"""What a video's darker frames saw of the lamps that clip in its brighter ones.

A lamp that clips in an 8-bit frame has lost its radiance there; the paper around the marker
says how much light went missing (:func:`probelit.probe.paper.recover_clipped_energy`), but not
where among the clipped texels it sits, and nothing says it for light near the horizon. A frame
taken at a shorter exposure (a webcam's auto exposure turning down as the view swings towards
a window, or darker frames the user puts into the stream) sees the same lamps unclipped, or
clipped over a smaller core. The ball's unwrap puts every frame's view into the marker frame
M, which stays put in the room while the camera moves, so that a texel's radiance measured in
one frame holds in the next: :class:`ExposureMemory` keeps, per texel of the environment map,
the radiance last measured there unclipped, in the units of a reference exposure, and gives a
later, brighter frame's clipped texels the remembered radiance where it agrees with what the
frame shows (where it is well under the frame's own sample, the light got brighter since, and
the memory there is dropped); texels clipped in every exposure are raised to the darker
frame's sample, a lower bound. The paper's recovery then only has to place what is still
missing. (Measured on the benchmark's orbits: ``benchmarks/bench_lighting.py --orbits
--short-every 4``, docs/lighting.md.)

Each frame's exposure relative to the reference is the ratio of the paper's brightness in it
to the paper's in the reference frame (thousands of pixels of a diffuse reflector: precise at
1:64, and the same from every view), checked against the median ratio of the map's texels that
both measured well (which a lamp switched on hardly moves, while the paper's changes: where
the two disagree, the room's light changed and the memory starts again); or given by the caller.
On the benchmark's rooms the map's ratio alone at 1:16 was up to 25 % off (few texels are well
exposed in both, and the views blur them differently).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from probelit.core.color import LUMA_709 as _LUMA, LUMA_709_F64 as _LUMA64

_KERNEL3 = np.ones((3, 3), np.uint8)

__all__ = ["ExposureMemory", "MemoryFill"]


def _dilate_wrapped(mask: np.ndarray, texels: int) -> np.ndarray:
    """``mask`` (h, w) uint8 grown by ``texels`` texels, across the equirect map's seam at
    azimuth +-180 deg too (its left and right columns are neighbours)."""
    padded = cv2.copyMakeBorder(mask, 0, 0, texels, texels, cv2.BORDER_WRAP)
    return cv2.dilate(padded, _KERNEL3, iterations=texels)[:, texels:-texels]


def _upper_rows(h: int) -> int:
    """The map's rows that the exposure ratios use: above 5 deg under the horizon. (Below it
    the ball shows the floor round the rig, near enough that each view sees it differently
    (its own shadow, parallax); on one benchmark room the whole map's median ratio of two views
    at one exposure was 0.957, the upper's 1.001.)"""
    return int(h * 85 / 180)


@dataclass(frozen=True)
class MemoryFill:
    """What :meth:`ExposureMemory.merge` did to one frame."""

    exposure: float | None  # the frame's exposure relative to the memory's reference (None: unknown)
    exposure_from: str  # "reference" (the first frame), "paper", "map", "given" or "none"
    filled: int  # clipped texels given the remembered radiance
    dropped: int  # remembered texels found stale (clipped now, and under the frame's sample in memory)
    raised: int  # texels left clipped, raised to what a darker frame said of them (a lower bound)
    ratio_texels: int  # texels the map's exposure ratio was measured on
    exposure_map: float | None = None  # the map's own ratio (see ExposureMemory.exposure_of), None: too few texels
    # this frame's exposure over the last one's that had a step (None: unknown, measured by the
    # map alone, or the first frame); where the memory started again, the two maps' ratio
    # (see ExposureMemory.step_of)
    exposure_step: float | None = None


class ExposureMemory:
    """Unclipped radiance per texel of one video's environment maps, kept in M.

    Only a frame at least ``shorter`` times darker than the present one fills or raises its
    clipped texels (at one exposure, a texel that clips now was never measured over the clip
    level; the views differ in blur and resolution at a lamp's edge, and those are left to the
    paper's recovery as in a frame alone: a video at a fixed exposure gets what it got without
    the memory). ``max_age_frames``: a texel's memory is used for at most this many frames after
    it was measured (a lamp dimmed while it stays clipped is not seen to change).
    ``min_texels``: the map's exposure ratio needs at least this many texels above the horizon
    that both measured between ``low`` and ``high`` of the clip level (with 8-bit frames, up to
    about 1:32); it checks the paper's ratio to within a factor 1 + ``agree`` (on studio's
    orbit the map's ratio was 25 % low, and a tighter check started the memory again there for
    nothing). ``resolution``: a
    texel is filled only from a view that saw it at least this fraction as sharply as the
    present one (the ball's rim smears a lamp over tens of degrees). ``store_low``:
    texels under this fraction of the clip level are not remembered (noise). ``change``: a new
    measurement this far (relative) from the remembered one replaces it (a light switched), if
    it is at least ``change_signal`` of the clip level (over the noise); otherwise the two are
    averaged, weighted by their signal. ``tolerance``: a remembered radiance under the frame's
    own sample of a clipped texel by more than this (relative) is stale (the light got
    brighter) and dropped; within it, the views' blur at the lamp's edge. ``ring``: filled
    texels within this many texels of one still clipped keep their flags (see :meth:`merge`).
    ``step_agree``: from one frame to the next, the paper's ratio and the ratio of the two
    maps (:meth:`step_of`) agree to within a factor 1 + ``step_agree`` where only the
    exposure changed; beyond it the room's light changed and the memory starts again (a
    lamp switched on that adds 30 % to the paper's light is within the reference check's
    factor 1.5, and would otherwise read as a 1.3 x longer exposure). On 22 videos of 32
    frames moving 4 deg a frame (every 4th frame 16 x darker, the exposure halving, ramping
    down to a quarter and back, or fixed) the two differed by 0.1-3.5 % (medians), 18 % at
    most (kiara at a 16 x step, studio in the ramp): hence 0.25. Only between views at
    most ``step_deg`` apart (a video's successive frames): between views further apart the
    ball shows each texel at another resolution, and on the benchmark's orbits (views 30 deg
    apart, every fourth 16 x darker) the maps' ratio was off by more than that. Nor where the
    ratios of the texels spread wide: their quartiles more than ``step_spread`` of the median
    apart (see :meth:`step_of`).
    """

    def __init__(self, *, shorter: float = 1.5, max_age_frames: int = 150, min_texels: int = 200,
                 low: float = 0.02, high: float = 0.8, store_low: float = 0.002, change: float = 0.3,
                 change_signal: float = 0.05, tolerance: float = 0.6, agree: float = 0.5,
                 resolution: float = 0.5, ring: int = 1, step_agree: float = 0.25, step_deg: float = 10.0,
                 step_spread: float = 0.2) -> None:
        self.shorter = float(shorter)
        self.max_age_frames = int(max_age_frames)
        self.min_texels = int(min_texels)
        self.low, self.high, self.store_low = float(low), float(high), float(store_low)
        self.change, self.change_signal = float(change), float(change_signal)
        self.tolerance = float(tolerance)
        self.agree, self.resolution, self.ring = float(agree), float(resolution), int(ring)
        self.step_agree, self.step_spread = float(step_agree), float(step_spread)
        self._cos_step = float(np.cos(np.radians(step_deg)))
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new room, another map size)."""
        self._shape: tuple[int, int] | None = None
        self.frame = 0
        self._forget_last()

    def _forget_last(self) -> None:
        # the previous frame, for the frame-to-frame step: its luminance (frame units) and
        # where it measured it, its paper's luminance and its exposure (reference units)
        self._last_lum: np.ndarray | None = None
        self._last_valid: np.ndarray | None = None
        self._last_paper: float | None = None
        self._last_exposure: float | None = None
        self._last_view: np.ndarray | None = None

    def _allocate(self, h: int, w: int) -> None:
        self._shape = (h, w)
        self._radiance = np.zeros((h, w, 3), np.float32)  # measured, reference units
        self._weight = np.zeros((h, w), np.float32)  # its signal weight; 0: none
        self._frame_of = np.zeros((h, w), np.int64)  # frame last measured
        self._exposure = np.zeros((h, w), np.float32)  # shortest exposure averaged in
        self._floor = np.zeros((h, w, 3), np.float32)  # a clipped texel's lower bound, reference units
        self._floor_lum = np.zeros((h, w), np.float32)  # its luminance; 0: none
        self._floor_frame = np.zeros((h, w), np.int64)
        self._floor_exposure = np.zeros((h, w), np.float32)
        self._conf = np.zeros((h, w), np.float32)  # the measuring views' resolution (confidence)
        self._paper: np.ndarray | None = None  # (3,) the paper's irradiance, reference units

    def _recent(self, frame_of: np.ndarray) -> np.ndarray:
        """Where a texel's entry, last written on ``frame_of``, is young enough to use."""
        return self.frame - frame_of <= self.max_age_frames

    @property
    def empty(self) -> bool:
        return self._shape is None or not bool((self._weight > 0).any())

    def exposure_of(self, lum: np.ndarray, clipped: np.ndarray, seen: np.ndarray,
                    clip_lum: float) -> tuple[float | None, int]:
        """The frame's exposure relative to the memory's reference, from the texels both
        measured well: (median luminance ratio, texel count), (None, count) when too few.
        ``lum`` (h, w): the frame's luminance.
        (Chosen on the memory's values predicted at the paper's exposure, as :meth:`step_of`
        chooses on the brighter frame's, the texels took in the sun's glow that darker views
        from elsewhere had remembered: 0.0096 for 0.062 on lebombo at 1:16.)"""
        if self.empty:
            return None, 0
        mem = self._radiance @ _LUMA
        # (well measured in memory too: its weight is the signal of the frames that measured it,
        # relative to their clip level; a darker frame's dim texels carry its noise)
        live = (self._weight >= self.low) & self._recent(self._frame_of)
        good = self._well_exposed(lum, clipped, seen, clip_lum) & live & (mem > 0)
        n = int(np.count_nonzero(good))
        if n < self.min_texels:
            return None, n
        k = float(np.median(lum[good] / mem[good]))
        # The band again on both sides (chosen on the frame's values alone, it selects on that
        # frame's noise and blur).
        pred = mem * np.float32(k)
        both = good & (pred >= self.low * clip_lum) & (pred <= self.high * clip_lum)
        if np.count_nonzero(both) >= self.min_texels:
            k = float(np.median(lum[both] / mem[both]))
            n = int(np.count_nonzero(both))
        return k, n

    def _well_exposed(self, lum: np.ndarray, clipped: np.ndarray, seen: np.ndarray, clip_lum: float) -> np.ndarray:
        """The texels of the upper rows (:func:`_upper_rows`) measured between ``low`` and
        ``high`` of the clip level."""
        good = seen & ~clipped & (lum >= self.low * clip_lum) & (lum <= self.high * clip_lum)
        good[_upper_rows(good.shape[0]):] = False
        return good

    def step_of(self, lum: np.ndarray, valid: np.ndarray, clip_lum: float, view_dir: np.ndarray | None = None,
                guess: float | None = None) -> float | None:
        """The ratio of this frame's map to the previous frame's, from the texels above the
        horizon that both measured between ``low`` and ``high`` of the clip level (median; None
        when under ``min_texels``): the exposure step. The two views are a frame apart, nearly
        the same, so this holds to a few per cent, where the ratio to the memory, of views
        from all round, scatters by 10-15 %; and a lamp switched on moves it little, while the
        paper's ratio takes the lamp's light in full. ``lum`` (h, w) the frame's luminance,
        ``valid`` where it is measured (seen, not clipped, above the horizon). ``guess``: the
        step expected (the paper's): the texels are then chosen on the brighter frame's values
        alone (both predicted in the band), not on the darker frame's, whose noise at a
        fiftieth of the clip level would choose its own upward errors (at 1:16 in one room:
        0.086 for 0.0625). None also where ``view_dir`` and the last frame's are over
        ``step_deg`` apart (None: the same view)."""
        if self._last_lum is None or self._last_lum.shape != lum.shape:
            return None
        if view_dir is not None and self._last_view is not None and float(
                np.dot(view_dir, self._last_view)) < self._cos_step:
            return None
        lo, hi = np.float32(self.low * clip_lum), np.float32(self.high * clip_lum)
        last = self._last_lum
        if guess is None or guess <= 0:
            brighter, k = None, 1.0
        elif guess <= 1.0:
            brighter, k = last, np.float32(guess)
        else:
            brighter, k = lum, np.float32(1.0 / guess)
        if brighter is None:
            both = valid & self._last_valid & (lum >= lo) & (lum <= hi) & (last >= lo) & (last <= hi)
        else:
            darker = brighter * k
            both = valid & self._last_valid & (brighter <= hi) & (darker >= lo) & (last > 0)
        if np.count_nonzero(both) < self.min_texels:
            return None
        q = lum[both] / last[both]
        p25, p50, p75 = np.percentile(q, [25, 50, 75])
        # Two near views at one exposure step give nearly one ratio everywhere; where the
        # ratios spread wide the views differ (a texel seen at another resolution, the sun's
        # glow) and the median says little (lebombo at a 16 x step: 30.9, its quartiles 25 and
        # 37.5; where right, the spread is under 0.16 at such steps).
        if p75 - p25 > self.step_spread * p50:
            return None
        return float(p50)

    def _steps_differ(self, step_paper: float | None, step_map: float | None) -> bool | None:
        """Whether the paper's and the maps' steps from the last frame differ by more than a
        factor 1 + ``step_agree`` (the light changed); None where either is unknown."""
        if step_paper is None or step_map is None or step_paper <= 0 or step_map <= 0:
            return None
        return bool(abs(np.log(step_paper / step_map)) > np.log1p(self.step_agree))

    def _exposure_now(self, lum, clipped, seen, clip_lum, paper_lum, step_map, step_paper,
                      ) -> tuple[float | None, str, int, float | None]:
        """(exposure, where from, texels of the map's ratio, the map's ratio); resets the memory
        where the paper and the map disagree, against the reference or from the last frame
        (the room's light changed: this frame is the new reference). ``paper_lum``: the
        paper's luminance irradiance (None: not measured)."""
        if self.empty and self._paper is None:
            return 1.0, "reference", 0, None
        k_paper = None
        if paper_lum is not None and self._paper is not None:
            ref = float(self._paper @ _LUMA64)
            if ref > 0:
                k_paper = paper_lum / ref
        k_map, n = self.exposure_of(lum, clipped, seen, clip_lum)
        if k_paper is not None and k_paper > 0:
            steps_agree = not self._steps_differ(step_paper, step_map)
            if steps_agree and (k_map is None or abs(np.log(k_map / k_paper)) <= np.log1p(self.agree)):
                return k_paper, "paper", n, k_map
            self._allocate(*self._shape)
            return 1.0, "reference", n, k_map
        return (k_map, "map", n, k_map) if k_map is not None else (None, "none", n, None)

    def merge(self, radiance: np.ndarray, clipped_rgb: np.ndarray, clipped: np.ndarray, seen: np.ndarray,
              clip_radiance: np.ndarray, *, exposure: float | None = None, paper_E: np.ndarray | None = None,
              confidence: np.ndarray | None = None, view_dir: np.ndarray | None = None) -> MemoryFill:
        """Fill the frame's clipped texels from memory and remember its unclipped ones, in place.

        ``radiance`` (h, w, 3) float32 in the frame's units (divided by the ball's reflectance;
        0 where not seen), ``clipped_rgb`` (h, w, 3) and ``clipped`` (h, w) bool (the per-channel
        and any-channel clip flags of :func:`probelit.probe.capture.sample_ball`), ``seen``
        (h, w) bool the texels the ball shows; ``clip_radiance`` (3,) the radiance at the clip
        level per channel. A filled texel's clipped channels take the remembered radiance (its
        other channels keep the frame's) and its flags are cleared; a texel left clipped is
        raised to what a darker frame's sample there said, where that is more (it is a lower
        bound: that frame clipped too), and stays flagged. ``exposure``: the frame's exposure
        relative to the memory's reference, where the caller knows it (None: measured, see the
        module's text; the first frame is the reference). ``paper_E`` (3,): the paper's
        irradiance in this frame (:func:`probelit.probe.paper.paper_irradiance`), or None.
        ``confidence`` (h, w): the map's resolution (as ``Environment.confidence``), or None.
        ``view_dir`` (3,): the unit direction from the ball to the camera in M (None: taken as
        the last frame's), for the frame-to-frame check (:meth:`step_of`).
        """
        h, w = clipped.shape
        clip3 = np.broadcast_to(np.asarray(clip_radiance, np.float32), (3,))
        clip_lum = float(clip3 @ _LUMA)
        if self._shape != (h, w):
            self._allocate(h, w)
            self._forget_last()
        lum_now = radiance @ _LUMA
        valid_now = seen & ~clipped
        valid_now[_upper_rows(h):] = False
        view = None if view_dir is None else np.asarray(view_dir, np.float64).reshape(3)
        paper_lum = None if paper_E is None else float(np.asarray(paper_E, np.float64) @ _LUMA64)
        step_paper = paper_lum / self._last_paper if paper_lum and self._last_paper else None
        step_map = self.step_of(lum_now, valid_now, clip_lum, view, guess=step_paper)
        n_ratio, source, k_map = 0, "given", None
        if exposure is None:
            exposure, source, n_ratio, k_map = self._exposure_now(lum_now, clipped, seen, clip_lum, paper_lum,
                                                                  step_map, step_paper)
        if exposure is not None and paper_E is not None and self._paper is None:
            self._paper = np.asarray(paper_E, np.float64) / float(exposure)
        # The step, for a caller that follows the exposure from frame to frame (the temporal
        # filter): from the paper's exposures (or the caller's), which are all against one
        # reference, so that the steps multiply up to the present one's without drift; the
        # map's ratio to the memory scatters by 10-15 % from view to view: a frame measured by
        # it alone gives no step, and the next step is from the last frame that had one.
        if source == "reference":
            # The memory started again: where the two frames' maps agree with the paper's step
            # (it was the reference check that failed), that is the step; where they do not,
            # the light changed between the frames, and the maps' ratio is the step.
            step = step_paper if self._steps_differ(step_paper, step_map) is False else step_map
        elif source in ("paper", "given") and exposure is not None and self._last_exposure:
            step = float(exposure) / self._last_exposure
        else:
            step = None
        self._last_lum, self._last_valid, self._last_paper = lum_now, valid_now, paper_lum
        if source in ("paper", "given", "reference") and exposure is not None:
            self._last_exposure = float(exposure)
        self._last_view = view if view is not None else self._last_view
        conf = np.ones((h, w), np.float32) if confidence is None else np.asarray(confidence, np.float32)
        filled = dropped = raised = 0
        if exposure is not None and exposure > 0:
            k = np.float32(exposure)
            darker = k / np.float32(self.shorter)  # a frame at most this exposure was darker
            measured = seen & ~clipped  # (before the fill: a filled texel is not measured again)
            cand = (clipped & seen & (self._weight > 0) & (self._exposure <= darker)
                    & self._recent(self._frame_of)
                    & (self._conf >= np.float32(self.resolution) * conf))
            if cand.any():
                ys, xs = np.nonzero(cand)
                mem = self._radiance[ys, xs] * k  # (m, 3) in the frame's units
                crgb = clipped_rgb[ys, xs]
                r = radiance[ys, xs]
                # Clipping only lowers a sample: the memory agrees with the frame where it is
                # about the sample or more in every clipped channel.
                ok = np.all(~crgb | (mem >= r * np.float32(1.0 - self.tolerance)), axis=1)
                if ok.any():
                    fy, fx = ys[ok], xs[ok]
                    radiance[fy, fx] = np.where(crgb[ok], np.maximum(mem[ok], r[ok]), r[ok])
                    was_rgb = clipped_rgb[fy, fx].copy()
                    clipped_rgb[fy, fx] = False
                    clipped[fy, fx] = False
                    filled = int(np.count_nonzero(ok))
                    if self.ring > 0:
                        # Next to what still clips (a source clipped in every exposure) a filled
                        # texel is mostly the darker view's blur of that source: it keeps the
                        # remembered radiance but stays clipped, so that the paper's missing
                        # light is shared over the source and its blur.
                        near = _dilate_wrapped((clipped & seen).view(np.uint8), self.ring)
                        back = near[fy, fx] > 0
                        clipped_rgb[fy[back], fx[back]] = was_rgb[back]
                        clipped[fy[back], fx[back]] = True
                        filled -= int(np.count_nonzero(back))
                        raised = int(np.count_nonzero(back))
                if not ok.all():
                    self._weight[ys[~ok], xs[~ok]] = 0.0
                    dropped = int(np.count_nonzero(~ok))
            still = clipped & seen
            if still.any():
                ys, xs = np.nonzero(still)
                crgb = clipped_rgb[ys, xs]
                fl_live = (self._floor_lum[ys, xs] > 0) & self._recent(self._floor_frame[ys, xs])
                r = radiance[ys, xs]
                up = crgb & (fl_live & (self._floor_exposure[ys, xs] <= darker))[:, None] & (self._floor[ys, xs] * k > r)
                if up.any():
                    radiance[ys, xs] = np.where(up, self._floor[ys, xs] * k, r)
                    raised += int(np.count_nonzero(up.any(axis=1)))
                # This frame's bound: its sample itself (a texel flagged for its footprint's
                # clipped pixel reads under the clip level, and its light may be under it too).
                bound = radiance[ys, xs] / k  # (m, 3) reference units
                bl = bound @ _LUMA
                renew = ~fl_live | (bl > self._floor_lum[ys, xs])
                ry, rx = ys[renew], xs[renew]
                self._floor[ry, rx] = bound[renew]
                self._floor_lum[ry, rx] = bl[renew]
                self._floor_frame[ry, rx] = self.frame
                self._floor_exposure[ry, rx] = k
            self._remember(radiance, measured, k, clip_lum, conf)
        self.frame += 1
        return MemoryFill(None if exposure is None else float(exposure), source, filled, dropped, raised, n_ratio, k_map,
                          step)

    def _remember(self, radiance, measured, k, clip_lum, conf) -> None:
        """Average the frame's unclipped texels (``radiance`` / ``k``) into memory (whole-map
        arithmetic, written where measured: cheaper than gathering the texels)."""
        lum = radiance @ _LUMA
        new = measured & (lum >= np.float32(self.store_low * clip_lum))
        if not new.any():
            return
        k = np.float32(k)
        wn = np.where(new, lum / np.float32(clip_lum), np.float32(0.0))  # signal, relative to the clip level
        wo = self._weight
        lo, lv = self._radiance @ _LUMA, lum / k
        # a change is only seen by a measurement well over the noise; a noisy one is averaged in
        changed = (wo <= 0) | ((np.abs(lv - lo) > np.float32(self.change) * np.maximum(lo, np.float32(1e-12)))
                               & (wn >= np.float32(self.change_signal)))
        wo = np.where(changed, np.float32(0.0), wo)
        wt = np.where(new, wo + wn, np.float32(1.0))
        avg = (self._radiance * wo[..., None] + radiance * (wn / k)[..., None]) / wt[..., None]
        np.copyto(self._radiance, avg, where=new[..., None])
        np.copyto(self._conf, (self._conf * wo + conf * wn) / wt, where=new)
        np.copyto(self._weight, np.minimum(wt, np.float32(50.0)), where=new)  # (so that a later exposure still weighs in)
        np.copyto(self._exposure, np.where(changed, k, np.minimum(self._exposure, k)), where=new)
        self._frame_of[new] = self.frame
        self._floor_lum[new] = 0.0  # measured: no longer only a lower bound
