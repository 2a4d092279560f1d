"""The per-frame probe update: frame + pose -> environment in M (called by the lighting stage)."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from functools import cached_property, lru_cache

import cv2
import numpy as np

from probelit.core.envmap import equirect_directions
from probelit.core.types import Camera, Pose, Rig
from probelit.probe.cube import equirect_to_cube
from probelit.probe.environment import Environment, ProbeObservation
from probelit.probe.extract import locate_probe
from probelit.probe.fill import fill_holes
from probelit.probe.paper import ball_shadow_shares, paper_irradiance, recover_clipped_energy
from probelit.probe.unwrap import BallView, EquirectMaps, equirect_maps, max_gamma, rim_gamma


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


@dataclass(frozen=True)
class BallSampler:
    """What :func:`sample_ball` needs of a map, built once per map by :meth:`from_maps` (and
    reused with it while the ball stays put).

    ``map1`` (h, w, 2) int16, ``map2`` (h, w) uint16: cv2.remap's own fixed-point form of the
    float map (integer pixel of the footprint's top-left, and the 1/32-pixel fraction index);
    a remap converts float maps to it on every call anyway, so this gives the same samples for
    less work. ``taps`` (h, w, 3) uint8, worked out from ``map2`` on first use (only the NumPy
    path reads it; the compiled one reads the same bits from the fraction index): per texel,
    bits 1, 2, 4, 8 set for the footprint's top-left, top-right, bottom-left and bottom-right
    pixel where its bilinear weight is not 0 (the same in the three channels).
    """

    maps: EquirectMaps
    map1: np.ndarray
    map2: np.ndarray
    camera_cone: np.ndarray | None = None  # (K,) flat indices of the texels within the camera mask's angle

    @cached_property
    def taps(self) -> np.ndarray:
        taps = _taps_of_fraction_index().take(self.map2)
        return cv2.merge([taps, taps, taps])

    @staticmethod
    def from_maps(maps: EquirectMaps, camera_deg: float = 0.0) -> "BallSampler":
        """``camera_deg``: the valid texels within this angle of the direction to the camera
        are listed in ``camera_cone`` (None where there are none)."""
        cone = None
        if camera_deg > 0:
            c_min = np.float32(np.cos(np.radians(camera_deg)))
            r0, r1 = _cone_rows(maps, camera_deg)
            w = maps.cos_gamma.shape[1]
            cone = np.flatnonzero((maps.cos_gamma[r0:r1] >= c_min) & maps.valid[r0:r1]) + r0 * w
            cone = cone if len(cone) else None
        if maps.fixed_point is not None:  # the compiled maps come with it
            return BallSampler(maps, *maps.fixed_point, camera_cone=cone)
        m1, m2 = cv2.convertMaps(maps.float_map, None, cv2.CV_16SC2)
        return BallSampler(maps, m1, m2, camera_cone=cone)


def clipped_depth_px(frame: np.ndarray, sampler: BallSampler, clipped: np.ndarray, clip_level: float,
                     rows: int, compiled: bool = True) -> np.ndarray:
    """How deep inside the frame's clipped blob each clipped texel of the first ``rows`` rows
    lies, in frame pixels: (rows, w) float32, 0 at texels not clipped.

    ``frame`` (H, W, 3) linear, ``clipped`` (h, w) bool (the texels :func:`sample_ball`
    marked). A pixel is clipped where a channel reaches ``clip_level``; its depth is the
    distance to the nearest pixel that is not (OpenCV's 3 x 3 chamfer, 0.955 px a step, so a
    pixel on the blob's edge reads 0.955; bilinear at the texel's frame position). One frame
    pixel spans many texels away from the ball's middle, so a lamp's blob of a few pixels
    covers a wide patch of the map whose centroid is not the lamp's: the depth says where in
    the patch the frame saw the blob's centre. ``compiled``: one kernel
    (:func:`probelit.probe.recovery_kernels.clipped_depth_px`, the same to rounding) instead of
    NumPy and OpenCV."""
    out = np.zeros((rows, clipped.shape[1]), np.float32)
    idx = np.flatnonzero(clipped[:rows])
    if len(idx) == 0:
        return out
    x0, y0, x1, y1 = sampler.maps.box_px
    if compiled:
        from probelit.probe.recovery_kernels import clipped_depth_px as kernel

        kernel(frame, x0, y0, x1, y1, float(clip_level), sampler.map1.reshape(-1, 2), sampler.map2.reshape(-1), idx,
               out.reshape(-1))
        return out
    box = frame[y0:y1, x0:x1]
    # (the channels' maximum as two np.maximum: .max(axis=2) on the strided box is 20 x slower)
    blob = np.maximum(np.maximum(box[..., 0], box[..., 1]), box[..., 2]) >= np.float32(clip_level)
    # a zero border: a blob running off the box ends there, not beyond
    blob = cv2.copyMakeBorder(blob.view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(blob, cv2.DIST_L2, 3)  # (the 3 x 3 chamfer: within 3 % of exact, 5 x faster)
    # the clipped texels' own fixed-point map entries, moved to the bordered box's origin
    m1 = (sampler.map1.reshape(-1, 2).take(idx, axis=0) - np.array([x0 - 1, y0 - 1])).astype(np.int16)
    m2 = sampler.map2.reshape(-1).take(idx)
    out.reshape(-1)[idx] = cv2.remap(dist, m1.reshape(1, -1, 2), m2.reshape(1, -1), cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)[0]
    return out


def _cone_rows(maps: EquirectMaps, cone_deg: float) -> tuple[int, int]:
    """Rows [r0, r1) of the maps' equirect that hold every texel within ``cone_deg`` of the
    direction ``cos_gamma`` is measured from (all rows where it is not known): a texel's angle
    to it is at least the difference of their polar angles; a degree more for the float32
    cosines."""
    h = maps.cos_gamma.shape[0]
    v = maps.view_dir_m
    if v is None:
        return 0, h
    theta = math.acos(min(max(float(v[2]), -1.0), 1.0))
    reach = math.radians(cone_deg + 1.0)
    r0 = max(math.floor((theta - reach) * h / math.pi - 0.5), 0)
    r1 = min(math.ceil((theta + reach) * h / math.pi - 0.5) + 1, h)
    return r0, max(r1, r0)


@lru_cache(maxsize=1)
def _taps_of_fraction_index() -> np.ndarray:
    """(1024,) uint8: the :class:`BallSampler` ``taps`` bits of each cv2.remap fraction index
    (y fraction * 32 + x fraction, in 1/32 pixel: cv2.INTER_TAB_SIZE)."""
    i = np.arange(32 * 32)
    fx, fy = (i % 32) > 0, (i // 32) > 0
    return (1 + 2 * fx + 4 * fy + 8 * (fx & fy)).astype(np.uint8)


# A compressed frame (JPEG, a video codec, a webcam's YUV stream: chroma at half resolution)
# does not leave a clipped lamp at the clip level in every channel: the lamp's pixels read,
# say, (255, 247, 238), so with the clip level alone it looks clipped in red only, a tinted
# patch barely over the clip, and the light the paper says is missing has nowhere to go (on the
# 40 benchmark frames rendered through JPEG at quality 70-90: both targets on 0-2 of 40 8-bit
# frames). In such a frame, a pixel with a channel at the clip level has its channels at or
# over NEAR_CLIP clipped too. The frame is taken as compressed where at least
# COMPRESSED_FRACTION of the ball's saturated pixels have a channel in [NEAR_CLIP, clip): on
# 480 frames rendered without compression that fraction is at most 0.55 (the rim of a white
# lamp's blob, a warm sky clipped in red), through JPEG at quality 70-90 at least 0.63 (120
# frames; median 0.94).
NEAR_CLIP = 0.8  # linear camera units: sRGB code 231
COMPRESSED_FRACTION = 0.6


def saturation_counts(frame: np.ndarray, box: tuple, clip_level: float, near_level: float = NEAR_CLIP,
                      compiled: bool = True) -> tuple[int, int, float]:
    """In the frame (H, W, 3) region ``box`` (x0, y0, x1, y1), end exclusive: the saturated
    pixels (a channel at or above ``clip_level``), how many of them have another channel in
    [``near_level``, ``clip_level``), and the largest value. ``compiled``:
    :func:`probelit.probe.kernels.saturation_counts`."""
    if compiled and frame.dtype == np.float32 and frame.ndim == 3 and frame.flags.c_contiguous:
        from probelit.probe.kernels import saturation_counts as counts

        n_sat, n_near, top = counts(frame, np.asarray(box, np.int64), float(clip_level), float(near_level))
        return int(n_sat), int(n_near), float(top)
    x0, y0, x1, y1 = (int(v) for v in box)
    px = np.asarray(frame[max(y0, 0):y1, max(x0, 0):x1], np.float32).reshape(-1, 3)
    if len(px) == 0:
        return 0, 0, -np.inf
    mx = px.max(axis=1)
    sat = mx >= np.float32(clip_level)
    near = sat & ((px >= np.float32(near_level)) & (px < np.float32(clip_level))).any(axis=1)
    return int(np.count_nonzero(sat)), int(np.count_nonzero(near)), float(mx.max())


# Not every camera clips at code 255: a tone curve's knee or a video's range can leave a lamp
# at, say, 250 (a clip level of 0.956). Then nothing reached 0.999, the lamps were not clipped
# at all to the probe and no light was recovered (the benchmark's 8-bit frames cut at code 250
# or 240: both targets on 0 of 20). Where nothing in the ball's region reaches 0.999, but at
# least SENSOR_CLIP_PIXELS of its pixels share the largest value exactly (a plateau: light
# beyond the sensor's range), that value is the clip level.
SENSOR_CLIP_PIXELS = 8
SENSOR_CLIP_MIN = 0.5  # (a "clip level" under half the range is a dark frame's brightest patch)
SENSOR_CLIP_BAND = 0.973  # the band under the top: about 3 sRGB codes near code 250


def _clip_value(threshold: float) -> float:
    """The value a clipped pixel reads at a clip threshold: 1 for code 255's (0.999 and up),
    else the threshold itself (a sensor clipping under code 255)."""
    return 1.0 if threshold >= 0.999 else float(threshold)


def saturation_level(frame: np.ndarray, box: tuple, clip_level: float = 0.999, *, find_level: bool = True,
                     compiled: bool = True) -> tuple[float, bool, float | None]:
    """How the 8-bit frame (H, W, 3) clips in the ball's region ``box``, and whether it went
    through a codec: (clip threshold, compressed, near-clip fraction).

    The clip threshold is ``clip_level`` unless (``find_level``) the region's largest value is
    under it and at least SENSOR_CLIP_PIXELS pixels reach it exactly (see there). Compressed:
    at least COMPRESSED_FRACTION of the saturated pixels have another channel in [NEAR_CLIP x
    the clip value (:func:`_clip_value`), the threshold) (see NEAR_CLIP); the fraction is None
    where no pixel saturated. A frame with values over 1 (an HDR merge) is not clipped at 1: not compressed."""
    threshold = float(clip_level)
    n_sat, n_near, top = saturation_counts(frame, box, threshold, NEAR_CLIP * _clip_value(threshold), compiled)
    if find_level and n_sat == 0 and SENSOR_CLIP_MIN <= top < threshold:
        t = float(np.float32(top))
        n2, near2, _ = saturation_counts(frame, box, t, NEAR_CLIP * t, compiled)
        # a plateau, not the top of a smooth patch (whose pixels thin out towards its largest
        # value): more pixels at the top than in the band of about 3 codes under it, halved
        n_band = saturation_counts(frame, box, SENSOR_CLIP_BAND * t, NEAR_CLIP * t, compiled)[0] - n2
        if n2 >= SENSOR_CLIP_PIXELS and 2 * n2 >= n_band:
            threshold, n_sat, n_near = t, n2, near2
    if n_sat == 0:
        return threshold, False, None
    frac = n_near / n_sat
    return threshold, bool(top <= 1.0 and frac >= COMPRESSED_FRACTION), frac


class CompressionVote:
    """Whether a video's frames are compressed, decided once by a majority of its first
    ``frames`` frames that have saturated pixels to tell by (meta "near_clip_fraction" of
    :func:`capture_environment`): a video's codec does not change, and deciding frame by frame
    near the threshold would switch how its clipped lamps are read, and the lighting with it.
    ``decision``: None until then (each frame decides for itself)."""

    def __init__(self, frames: int = 5) -> None:
        self.frames = int(frames)
        self.votes: list[bool] = []
        self.decision: bool | None = None

    def add(self, meta: dict) -> None:
        """Count a frame's vote from its environment's (or lighting's) meta."""
        if self.decision is not None or meta.get("near_clip_fraction") is None:
            return
        self.votes.append(bool(meta.get("compressed")))
        if len(self.votes) >= self.frames:
            self.decision = 2 * sum(self.votes) > len(self.votes)


class ClipLevelMemory:
    """A video's sensor clip level under code 255 (meta "clip_level" of
    :func:`capture_environment`), kept once ``frames`` frames found the same one: a frame
    whose lamps leave too few pixels on the plateau to tell (a small lamp on a small ball)
    would otherwise read as not clipped at all, and the object's light drop for that frame.
    ``level``: None until then (each frame finds its own). Only the last ``window`` levels
    found are kept (a long live session whose frames never agree would otherwise keep every
    frame's, and count through them all on each)."""

    def __init__(self, frames: int = 2, tol: float = 1e-4, window: int = 300) -> None:
        self.frames, self.tol, self.window = int(frames), float(tol), max(int(window), 1)
        self.seen: list[float] = []
        self.level: float | None = None

    def add(self, meta: dict) -> None:
        """Count a frame's clip level from its environment's (or lighting's) meta."""
        lv = meta.get("clip_level")
        if self.level is not None or lv is None or lv >= 0.999:
            return
        self.seen.append(float(lv))
        del self.seen[:-self.window]
        if sum(abs(v - lv) <= self.tol for v in self.seen) >= self.frames:
            self.level = float(lv)


def sample_ball(frame: np.ndarray, sampler: BallSampler, scale: np.ndarray,
                clip_level: float, compiled: bool = True,
                near_level: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the frame (H, W, 3) float32 at the sampler's equirect maps, on the ball only.

    Returns ``radiance`` (h, w, 3) float32: the bilinear samples times ``scale`` (3,) (1 /
    reflectance), 0 where invalid (maps at (-1, -1)); ``clipped_rgb`` (h, w, 3) bool: per
    channel, texels whose bilinear footprint gives weight to a frame pixel at or above
    ``clip_level`` (a lamp a pixel or two wide on the ball still marks its texels, though its
    interpolated value is below the clip level); and ``clipped`` (h, w) bool, any channel.

    Both remaps read zero frame-sized buffers (kept between calls) into which only the ball's
    region ``maps.box_px`` is written, then zeroed again: the scaled frame, and per pixel the
    clipped flags of its 2 x 2 block to the lower right packed in 4 bits, which a nearest
    look-up at each footprint's top-left pixel reads and the texel's ``taps`` select.
    ``compiled``: instead, one kernel (:func:`probelit.probe.kernels.sample_and_clip_flags`)
    that samples the frame itself as cv2.remap does (to the bit), scales the samples and reads
    the footprints' pixels for the flags (the same result; the tests compare the two).
    ``near_level`` (a compressed frame, see NEAR_CLIP): in a pixel with a channel at or above the
    clip level, the channels at or above it count as clipped too and read as its largest channel.
    """
    maps = sampler.maps
    H, W = frame.shape[:2]
    h, w = maps.valid.shape
    x0, y0, x1, y1 = maps.box_px
    if compiled:
        from probelit.probe.kernels import NO_NEAR_LEVEL, remap_weights, sample_and_clip_flags

        if x1 <= x0 or y1 <= y0:
            x0, y0, x1, y1 = 0, 0, W, H
        s = np.empty(3)
        s[...] = scale  # (3,) or a scalar (np.broadcast_to costs more)
        box = np.array([x0, y0, x1, y1], np.int64)
        return sample_and_clip_flags(np.ascontiguousarray(frame), box, np.ascontiguousarray(sampler.map1),
                                     np.ascontiguousarray(sampler.map2), remap_weights(),
                                     float(clip_level), s, NO_NEAR_LEVEL if near_level is None else float(near_level))
    if x1 <= x0 or y1 <= y0:
        if not maps.valid.any():
            z = np.zeros((h, w, 3), bool)
            return np.zeros((h, w, 3), np.float32), z, np.zeros((h, w), bool)
        x0, y0, x1, y1 = 0, 0, W, H  # maps built without a box: the whole frame
    buf_f, buf_u8 = _zero_frames(H, W)
    src = frame[y0:y1, x0:x1]
    if near_level is not None and near_level < clip_level:
        src = src.copy()
        mx = src.max(axis=2, keepdims=True)
        src = np.where((mx >= np.float32(clip_level)) & (src >= np.float32(near_level)), mx, src)
    box_f, box_u8 = buf_f[y0:y1, x0:x1], buf_u8[y0:y1, x0:x1]
    try:
        s = np.broadcast_to(np.asarray(scale, np.float64), (3,))
        cv2.multiply(src, (float(s[0]), float(s[1]), float(s[2]), 0.0), dst=box_f)
        radiance = cv2.remap(buf_f, sampler.map1, sampler.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        clip = (src >= clip_level).view(np.uint8)  # (bh, bw, 3) 0/1
        box_u8[...] = clip  # bit 1: the pixel itself (top-left of the block)
        box_u8[:, :-1] |= clip[:, 1:] << 1  # bit 2: right
        box_u8[:-1] |= clip[1:] << 2  # bit 4: below
        box_u8[:-1, :-1] |= clip[1:, 1:] << 3  # bit 8: below right
        packed = cv2.remap(buf_u8, sampler.map1, None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    finally:
        box_f[...] = 0.0
        box_u8[...] = 0
    hits = cv2.bitwise_and(packed, sampler.taps)
    clipped = cv2.inRange(hits, (0, 0, 0), (0, 0, 0)) == 0  # any channel
    return radiance, hits != 0, clipped


@lru_cache(maxsize=2)
def _zero_frames(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero (h, w, 3) float32 and uint8 buffers, kept between calls (see :func:`sample_ball`)."""
    return np.zeros((h, w, 3), np.float32), np.zeros((h, w, 3), np.uint8)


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
        # (np.linalg.norm's values, sqrt(x . x) of the flattened difference, for less)
        d, dR = c1 - c0, (view.R - self.view.R).ravel()
        shift_px = math.sqrt(d.dot(d)) * view.camera.fx / max(float(c1[2]), 1e-9)
        turn = math.sqrt(dR.dot(dR))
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


def light_directions(clipped: np.ndarray, max_lights: int = 8, lowres: int = 4, compiled: bool = True) -> np.ndarray:
    """(<= max_lights, 3) mean directions (M) of the largest clipped regions above the horizon
    of an equirect mask (H, W), found on a grid ``lowres`` times coarser (largest first, ties in
    raster order). ``compiled``: :func:`probelit.probe.recovery_kernels.clipped_blob_directions`."""
    h, w = clipped.shape
    k = lowres if (h % lowres == 0 and w % lowres == 0) else 1
    if compiled:
        from probelit.probe.recovery_kernels import clipped_blob_directions

        return clipped_blob_directions(np.ascontiguousarray(clipped, bool), k, _low_dirs(w, h, k), max_lights)
    low = cv2.resize(np.ascontiguousarray(clipped).view(np.uint8), (w // k, h // k), interpolation=cv2.INTER_AREA) > 0
    dirs = _low_dirs(w, h, k)
    low &= dirs[..., 2] > 0
    if not low.any():
        return np.zeros((0, 3))
    n, lab = cv2.connectedComponents(low.view(np.uint8), connectivity=8)
    cells = np.flatnonzero(lab)  # the labelled cells only: few, so the bincounts below are cheap
    flat = lab.ravel()[cells] - 1  # (M,) region 0..n-2
    d = dirs.reshape(-1, 3)[cells]  # (M, 3)
    area = np.bincount(flat, minlength=n - 1)
    sums = np.stack([np.bincount(flat, weights=d[:, i], minlength=n - 1) for i in range(3)], -1)
    sums = sums[np.argsort(-area, kind="stable")[:max_lights]]
    return sums / np.maximum(np.linalg.norm(sums, axis=1, keepdims=True), 1e-12)


def capture_environment(frame_linear_rgb: np.ndarray, camera: Camera, rig: Rig, pose: Pose, *,
                        width: int = 256, height: int = 128, cube_size: int = 64,
                        recover_clipped: bool = True, clip_level: float | None = None,
                        refine: bool = True, blind_deg: float = 10.0, camera_deg: float = 8.0,
                        rim_px: float = 1.5, lowres: int = 4, observation: ProbeObservation | None = None,
                        paper_ring: tuple[float, float] = (0.08, 0.30), reuse_maps: bool = True,
                        timings: dict | None = None, compiled: bool = True, shadow_memory=None,
                        compressed: bool | None = None, exposure_memory=None, exposure: float | None = None,
                        **locate_kwargs) -> Environment:
    """The environment around the ball in one frame.

    ``frame_linear_rgb`` (H, W, 3) float32 linear camera units (core.color.decode_8bit or the
    HDR merge), seen by ``camera`` at marker ``pose``. Returns an :class:`Environment`:
    ``equirect`` (height, width, 3) radiance in M divided by the ball's reflectance, holes
    (blind spot behind the ball, the camera's own reflection within ``camera_deg`` of the
    direction to the camera except where it clips, off-frame) filled;
    ``confidence`` (height, width) in [0, 1] (frame pixels per steradian relative to the ball's
    best-seen point; 0 where filled); ``clipped`` (height, width) bool; ``observation``;
    ``meta``: "cube_faces" (6, n, n, 3) (order and orientation in :mod:`probelit.probe.cube`),
    "view_dir_m" (3,) from the ball towards the camera, "blind_spot_deg", "camera_mask_deg",
    "density_px_per_sr" (frame pixels per steradian where the confidence is 1),
    "energy_scale" (3,) factor applied to the clipped texels above the horizon,
    "paper_irradiance" (3,) or None, "predicted_irradiance" (3,) or None (+Z irradiance of the
    map before recovery), "paper_samples", "compressed" (whether the frame was read as
    compressed), "near_clip_fraction" (None where it was given, or no pixel saturated) and
    "clip_level" (the clip threshold used).

    Raises :class:`~probelit.probe.extract.ProbeRejected` when the ball is not usable
    (``locate_kwargs`` go to :func:`~probelit.probe.extract.locate_probe`). ``paper_ring``: the
    paper is sampled from ``inner`` to ``outer`` marker sizes beyond the black square's edge
    (keep it on the white paper). ``reuse_maps``: keep the previous call's maps while the ball
    stays put (within 0.01 px and 1e-4 rad; they would not change). A ``timings`` dict receives
    the CPU seconds of each stage. ``shadow_memory``: a
    :class:`~probelit.probe.shadow_memory.ShadowMemory` kept across a video's frames (see
    :func:`~probelit.probe.paper.recover_clipped_energy`; meta "shadow_recalled": how many
    clipped regions took shares measured on earlier frames). ``compressed``: whether the frame's
    clipped lamps carry a compression's chroma errors (see NEAR_CLIP); None: decided from the
    ball's saturated pixels (:func:`saturation_level`). ``clip_level``: where the sensor
    clips, in linear camera units; None: 0.999 (code 255), or lower where the ball's region
    shows a plateau under it (:func:`saturation_level`; meta "clip_level"). ``exposure_memory``: an
    :class:`~probelit.probe.exposure_memory.ExposureMemory` kept across a video's frames: texels
    clipped here take the radiance a darker frame measured there unclipped, before the paper's
    recovery places what is still missing (meta "exposure_memory": its
    :class:`~probelit.probe.exposure_memory.MemoryFill` as a dict; ``clipped`` then marks the texels left
    clipped). ``exposure``: this frame's exposure relative to the memory's reference, where the
    caller knows it (None: measured from the paper, checked against the map). ``compiled``: the fused kernels of
    :mod:`probelit.probe.kernels` and :mod:`probelit.probe.recovery_kernels` where they apply
    (False: the NumPy reference throughout).
    """
    clock = _Stages(timings)
    obs = observation or locate_probe(frame_linear_rgb, camera, rig, pose, refine=refine, compiled=compiled,
                                      **locate_kwargs)
    clock("extract")
    view = BallView.from_pose(camera, rig, pose, center_c=obs.center_c)
    blind = blind_spot_deg(view, obs.radius_px, blind_deg=blind_deg, rim_px=rim_px, height=height, lowres=lowres)
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.width, camera.height, width, height, lowres,
           round(blind, 6), float(camera_deg), float(rig.probe.radius_m), bool(compiled))
    cached = _MAP_CACHE.get(key, view) if reuse_maps else None
    if cached is None:
        # the camera's reflection is sampled too, and masked below where it shows no light
        maps = equirect_maps(view, width, height, lowres, max_gamma_deg=180.0 - blind, compiled=compiled,
                             float_map=False)
        cached = BallSampler.from_maps(maps, camera_deg)
        if reuse_maps:
            _MAP_CACHE.put(key, view, cached)
    sampler = cached
    maps = sampler.maps
    seen = maps.valid  # shown by the ball, in the frame, outside the blind spot
    clock("maps")
    frame = np.asarray(frame_linear_rgb, np.float32)
    near_frac = None
    if clip_level is None or compressed is None:
        level, seen_compressed, near_frac = saturation_level(
            frame, maps.box_px, 0.999 if clip_level is None else clip_level, find_level=clip_level is None,
            compiled=compiled)
        clip_level = level
        compressed = seen_compressed if compressed is None else compressed
    clip_value = _clip_value(clip_level)
    radiance, clipped_rgb, clipped = sample_ball(frame, sampler, 1.0 / view.reflectance, clip_level, compiled,
                                                 NEAR_CLIP * clip_value if compressed else None)
    camera_hides = confidence = None
    if sampler.camera_cone is not None:
        # Round the direction to the camera the ball shows the camera itself, not the room:
        # masked and filled, except where it is at the clip level. The camera is not that
        # bright; a light seen past it is (a lamp just behind the camera would otherwise be
        # lost: its shadow falls behind the ball's image, so the paper's surplus went to the
        # map's other lights).
        if compiled:  # (the steps below and the confidence's copy and mask, in one call)
            from probelit.probe.kernels import mask_camera

            camera_hides, seen, confidence = mask_camera(sampler.camera_cone, clipped, seen, radiance,
                                                         maps.confidence)
        else:
            camera_hides = sampler.camera_cone[~clipped.reshape(-1)[sampler.camera_cone]]
            seen = seen.copy()
            seen.reshape(-1)[camera_hides] = False
            radiance.reshape(-1, 3)[camera_hides] = 0.0
    clock("remap")
    rig_found, E_obs, n_used = rig, None, 0
    if recover_clipped or exposure_memory is not None:
        # The paper, with the lamps as the frame shows them (their shadows are kept off it),
        # so before the memory's merge clears the flags of the lamps it fills.
        if obs.offset_px is not None and float(np.hypot(*obs.offset_px)) > 1.0:
            # the paper and the ball's shadow on it, with the ball where the edge search found
            # it (the rig file's centre, moved parallel to the image plane; its depth stays the
            # rig file's), once that is well beyond the search's own scatter (a few tenths of a
            # pixel): with the ball 1-2 mm off per axis, 10 more of 400 8-bit frames meet both
            # targets, though single frames can go either way
            found_m = pose.R.T @ (np.asarray(obs.center_c, np.float64) - pose.t)
            rig_found = replace(rig, probe=replace(rig.probe, center_m=found_m))
        lights = light_directions(clipped, lowres=lowres, compiled=compiled)
        E_obs, n_used = paper_irradiance(frame_linear_rgb, camera, rig_found, pose, ball_center_px=obs.center_px,
                                         ball_radius_px=obs.radius_px, light_dirs_m=lights, clip_level=clip_level,
                                         inner=paper_ring[0], outer=paper_ring[1], compiled=compiled)
        clock("recover")  # (the stage it belongs to; the dict sums a stage's parts)
    memory_fill = None
    if exposure_memory is not None:
        clip_radiance = np.float32(clip_value) / np.asarray(view.reflectance, np.float32)
        memory_fill = exposure_memory.merge(radiance, clipped_rgb, clipped, seen, clip_radiance, exposure=exposure,
                                            paper_E=E_obs, view_dir=view.view_dir_m,
                                            confidence=maps.confidence if confidence is None else confidence)
        clock("exposure_memory")
    env = fill_holes(radiance, seen, lowres=lowres, invalid_is_zero=True, compiled=compiled, in_place=True)
    clock("fill")
    meta: dict = {"view_dir_m": view.view_dir_m, "blind_spot_deg": blind, "camera_mask_deg": camera_deg,
                  "density_px_per_sr": maps.density_ref, "energy_scale": np.ones(3), "paper_irradiance": None,
                  "predicted_irradiance": None, "paper_samples": 0,
                  "seen_fraction": np.count_nonzero(seen) / max(seen.size, 1), "compressed": bool(compressed),
                  "near_clip_fraction": near_frac, "clip_level": float(clip_level)}
    if memory_fill is not None:
        meta["exposure_memory"] = asdict(memory_fill)
    if recover_clipped:
        rig = rig_found
        meta["paper_samples"] = n_used
        if E_obs is not None:
            open_L = E_obs * float(rig.paper_albedo) / np.pi  # the unshadowed paper's radiance
            # the upper hemisphere's light outside the clipped regions, coarse (64 x 32 map):
            # the ball hides some of it from its shadows as well
            if compiled and width % 64 == 0 and (height // 2) % 16 == 0 and width // 64 == (height // 2) // 16:
                from probelit.probe.recovery_kernels import unclipped_block_means

                known = unclipped_block_means(env, clipped, height // 2, width // 64)
            else:
                known = env[: height // 2].copy()
                known[clipped[: height // 2]] = 0.0
                known = cv2.resize(known, (64, 16), interpolation=cv2.INTER_AREA)

            def shadow_shares(d_m, sources=None, point_search=None):  # the lights' shares of the floor's light,
                return ball_shadow_shares(frame_linear_rgb, camera, rig, pose, d_m, open_L,  # from the ball's shadow
                                          ball_center_px=obs.center_px, ball_radius_px=obs.radius_px,
                                          known_upper=known, sources=sources, point_search=point_search,
                                          compiled=compiled)

            env, scale, E_pred = recover_clipped_energy(env, clipped_rgb, E_obs, clipped_any=clipped,
                                                        shadow_shares=shadow_shares, locate_in_regions=True,
                                                        pixel_density=maps.confidence * maps.density_ref,
                                                        clip_depth_px=clipped_depth_px(frame, sampler, clipped,
                                                                                       clip_level, height // 2,
                                                                                       compiled),
                                                        compiled=compiled, in_place=True,
                                                        shadow_memory=shadow_memory)
            meta.update(energy_scale=scale, paper_irradiance=E_obs, predicted_irradiance=E_pred)
            if shadow_memory is not None:
                meta["shadow_recalled"] = shadow_memory.last_recalled
    clock("recover")
    meta["cube_faces"] = equirect_to_cube(env, cube_size, compiled=compiled)
    if confidence is None:
        confidence = maps.confidence.copy()  # the maps may be reused by the next frame
        if camera_hides is not None:
            confidence.reshape(-1)[camera_hides] = 0.0
    clock("cube")
    return Environment(equirect=env, confidence=confidence, clipped=clipped, observation=obs, meta=meta)
