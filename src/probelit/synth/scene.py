"""The synthetic rig on its floor, in the marker frame M (metres, CONVENTIONS.md).

Everything here is a pure function of floor-plane points (x, y) in M, vectorised over N points:

- the printed marker (black square of side ``size_m`` centred at the origin, with the bit pattern
  of ``cv2.aruco.generateImageMarker``; image top-left corner at (-s/2, +s/2, 0)),
- the white paper sheet holding the marker and the ball's footprint,
- a procedural wooden floor (planks, grain, dark gaps), deterministic from a seed.

Also the default rig and camera that ship as ``data/rig.yml`` and ``data/camera.yml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from probelit.core.color import srgb_to_linear
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, MarkerSpec, ProbeSpec, Rig

DATA_DIR = Path(__file__).resolve().parent / "data"
DEFAULT_RIG_FILE = DATA_DIR / "rig.yml"
DEFAULT_CAMERA_FILE = DATA_DIR / "camera.yml"

INK_ALBEDO = 0.03  # black laser-printer toner
A4_SIZE_M = (0.297, 0.210)  # long side, short side

# Wood tint, normalised below to Rec. 709 luminance 1 so that ``floor_albedo`` is the floor's
# mean luminance albedo.
_WOOD_TINT = np.array([1.25, 0.95, 0.70])
_WOOD_TINT = _WOOD_TINT / float(_WOOD_TINT @ np.array([0.2126, 0.7152, 0.0722]))

# Surface labels of SynthTruth.surface.
SURFACE_SKY, SURFACE_FLOOR, SURFACE_PAPER, SURFACE_INK, SURFACE_BALL = 0, 1, 2, 3, 4


def default_rig() -> Rig:
    """The CONVENTIONS example rig: ArUco DICT_4X4_50 id 7, 0.10 m; ball r = 0.025 m at
    (0, 0.11, 0.035), reflectance 0.8. Same values as ``data/rig.yml``."""
    return Rig(
        marker=MarkerSpec(family="aruco", dictionary="DICT_4X4_50", id=7, size_m=0.10),
        probe=ProbeSpec(center_m=np.array([0.0, 0.11, 0.035]), radius_m=0.025,
                        reflectance=np.full(3, 0.8)),
        paper_albedo=0.85,
        source=DEFAULT_RIG_FILE,
    )


@lru_cache(maxsize=1)
def _default_camera_640() -> Camera:
    fs = cv2.FileStorage(str(DEFAULT_CAMERA_FILE), cv2.FILE_STORAGE_READ)
    try:
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        w = int(fs.getNode("image_width").real())
        h = int(fs.getNode("image_height").real())
    finally:
        fs.release()
    return Camera(K, dist.ravel(), w, h)


def default_camera(width: int = 640, height: int = 480) -> Camera:
    """A typical webcam: about 60 degrees horizontal FOV, square pixels, principal point a few
    pixels off centre, no distortion (so ground truth is exact). ``data/camera.yml`` holds the
    640 x 480 version; other sizes are the same camera resized (``Camera.scaled_to``)."""
    if width <= 0 or height <= 0:
        raise ProbelitError(f"default_camera: image size must be positive, not {width}x{height}")
    return _default_camera_640().scaled_to(int(width), int(height))


# ----------------------------------------------------------------------------------------------
# Marker


@lru_cache(maxsize=32)
def marker_cells(dictionary: str, marker_id: int) -> np.ndarray:
    """(n, n) bool, True where the printed marker is black, including its one-cell black border.

    Row 0 is the marker image's top row (the +Y edge in M), column 0 its left column (-X).
    """
    name = str(dictionary)
    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int):
        raise ProbelitError(f"marker dictionary {name!r}: not an OpenCV predefined dictionary")
    d = cv2.aruco.getPredefinedDictionary(code)
    n_cells = d.markerSize + 2
    if not 0 <= int(marker_id) < d.bytesList.shape[0]:
        raise ProbelitError(f"marker id {marker_id}: not in {name} (0..{d.bytesList.shape[0] - 1})")
    img = cv2.aruco.generateImageMarker(d, int(marker_id), n_cells, borderBits=1)
    return img < 128


def _artoolkit_albedo_image(pattern_path, paper_albedo: float) -> np.ndarray:
    """(16, 16, 3) float32 RGB albedo of an ARToolKit template's upright rotation: its codes
    (white about 240) are sRGB-decoded and scaled so that white is the paper."""
    from probelit.tracking.artoolkit import read_pattern  # the tracker's reader of .patt files

    if pattern_path is None:
        raise ProbelitError("marker family artoolkit: the rig names no pattern file")
    bgr = read_pattern(pattern_path).rotations[0]
    lin = srgb_to_linear(np.clip(bgr[..., ::-1] / 255.0, 0, 1))
    white = float(np.percentile(lin, 95))
    return np.clip(lin / max(white, 1e-6) * paper_albedo, INK_ALBEDO, paper_albedo).astype(np.float32)


def marker_albedo(xy: np.ndarray, marker: MarkerSpec, paper_albedo: float) -> tuple[np.ndarray, np.ndarray]:
    """Albedo (N, 3) float32 and ink flag (N,) bool of the printed marker at floor points
    ``xy`` (N, 2) in M; points outside the black square get the paper.

    aruco / apriltag: the dictionary's cells (one-cell black border), exact edges.
    artoolkit: a black square whose inner half (ARToolKit's pattern ratio 0.5) shows the template
    (bilinear over its 16 x 16 samples), top row of the template towards +Y.
    """
    albedo = np.full((len(xy), 3), np.float32(paper_albedo), np.float32)
    if marker.family in ("aruco", "apriltag"):
        ink = marker_ink(xy, marker)
        albedo[ink] = np.float32(INK_ALBEDO)
        return albedo, ink
    if marker.family != "artoolkit":
        raise ProbelitError(f"marker family {marker.family!r}: synth renders aruco, apriltag and artoolkit markers")
    s = float(marker.size_m)
    img = _artoolkit_albedo_image(marker.pattern, paper_albedo)
    in_square = (np.abs(xy[:, 0]) <= s / 2) & (np.abs(xy[:, 1]) <= s / 2)
    inner = (np.abs(xy[:, 0]) < s / 4) & (np.abs(xy[:, 1]) < s / 4)
    albedo[in_square] = np.float32(INK_ALBEDO)
    idx = np.flatnonzero(inner)
    if len(idx):
        col = (xy[idx, 0] + s / 4) / (s / 2) * 16 - 0.5
        row = (s / 4 - xy[idx, 1]) / (s / 2) * 16 - 0.5
        albedo[idx] = remap_points(img, col, row, cv2.BORDER_REPLICATE)
    ink = in_square & (albedo[:, 1] < 0.5 * (INK_ALBEDO + paper_albedo))
    return albedo, ink


def marker_ink(xy: np.ndarray, marker: MarkerSpec) -> np.ndarray:
    """(N,) bool: floor points ``xy`` (N, 2) in M that fall on black ink of an ArUco/AprilTag
    marker."""
    if marker.family not in ("aruco", "apriltag"):
        raise ProbelitError(f"marker family {marker.family!r}: has no dictionary cells")
    cells = marker_cells(marker.dictionary, int(marker.id))
    n = cells.shape[0]
    s = float(marker.size_m)
    # Cell column from the left edge (-X), cell row from the top edge (+Y).
    col = np.floor((xy[:, 0] + s / 2) * (n / s)).astype(np.int64)
    row = np.floor((s / 2 - xy[:, 1]) * (n / s)).astype(np.int64)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
    ink = np.zeros(len(xy), bool)
    ink[inside] = cells[row[inside], col[inside]]
    return ink


# ----------------------------------------------------------------------------------------------
# Paper


@dataclass(frozen=True)
class Paper:
    """An axis-aligned sheet in the floor plane: centre (2,) and half sizes (2,), metres."""

    center_m: np.ndarray
    half_size_m: np.ndarray

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool for floor points ``xy`` (N, 2)."""
        cx, cy = self.center_m
        hx, hy = self.half_size_m
        return (np.abs(xy[:, 0] - cx) <= hx) & (np.abs(xy[:, 1] - cy) <= hy)


def paper_for_rig(rig: Rig, size_m: tuple[float, float] = A4_SIZE_M) -> Paper:
    """A sheet of ``size_m`` (long, short side) centred on the marker and the ball's footprint,
    its long side along the longer extent of the two."""
    s = rig.marker.size_m / 2
    c, r = rig.probe.center_m[:2], rig.probe.radius_m
    lo = np.minimum([-s, -s], c - r)
    hi = np.maximum([s, s], c + r)
    extent = hi - lo
    long_side, short_side = max(size_m), min(size_m)
    half = np.array([long_side, short_side]) / 2 if extent[0] > extent[1] else np.array([short_side, long_side]) / 2
    return Paper(center_m=(lo + hi) / 2, half_size_m=half)


# ----------------------------------------------------------------------------------------------
# Wooden floor


def as_rows(a: np.ndarray, width: int = 4096) -> np.ndarray:
    """(N, ...) -> (ceil(N / width), width, ...), zero-padded: cv2.remap maps must stay under
    32767 in each dimension, so long point lists travel as a 2-D block."""
    n = len(a)
    rows = max(1, -(-n // width))
    out = np.zeros((rows * width, *a.shape[1:]), a.dtype)
    out[:n] = a
    return out.reshape(rows, width, *a.shape[1:])


def remap_points(src: np.ndarray, x: np.ndarray, y: np.ndarray, border: int) -> np.ndarray:
    """Bilinear samples of ``src`` at N points (x (N,), y (N,) in pixels)."""
    n = len(x)
    out = cv2.remap(src, as_rows(np.asarray(x, np.float32)), as_rows(np.asarray(y, np.float32)),
                    cv2.INTER_LINEAR, borderMode=border)
    return out.reshape(-1, *src.shape[2:])[:n]


def _wrap(x: np.ndarray, period: int) -> np.ndarray:
    """x mod period for float32 arrays (np.mod is several times slower)."""
    p = np.float32(period)
    return x - np.floor(x * (1 / p)) * p


def _blur_wrap(img: np.ndarray, sigma_x: float, sigma_y: float) -> np.ndarray:
    """Gaussian blur of a tileable texture (periodic borders)."""
    py, px = int(4 * sigma_y) + 1, int(4 * sigma_x) + 1
    big = np.pad(img, ((py, py), (px, px)), mode="wrap")
    return cv2.GaussianBlur(big, (0, 0), sigmaX=sigma_x, sigmaY=sigma_y)[py:-py, px:-px]


@lru_cache(maxsize=8)
def _plank_table(seed: int) -> np.ndarray:
    """(4, 64, 64) float32 uniform [0, 1) numbers per plank (row mod 64, column mod 64): row
    stagger, shade, grain offsets along and across."""
    rng = np.random.default_rng(int(seed) + 7)
    t = rng.random((4, 64, 64), dtype=np.float32)
    t[0] = t[0, :, :1]  # the stagger depends on the row only
    return t


@lru_cache(maxsize=8)
def _grain_texture(seed: int) -> np.ndarray:
    """(64, 1024) float32 tileable zero-mean grain noise of unit std, stretched along its
    columns (the plank's length)."""
    rng = np.random.default_rng(seed)
    coarse = _blur_wrap(rng.standard_normal((64, 1024)).astype(np.float32), 24.0, 1.2)
    fine = _blur_wrap(rng.standard_normal((64, 1024)).astype(np.float32), 6.0, 0.6)
    tex = coarse / (coarse.std() + 1e-9) + 0.5 * fine / (fine.std() + 1e-9)
    return ((tex - tex.mean()) / tex.std()).astype(np.float32)


@dataclass(frozen=True)
class WoodFloor:
    """Procedural wooden planks: per-plank shade, grain and dark gaps, from ``seed``."""

    seed: int = 0
    plank_width_m: float = 0.12
    plank_length_m: float = 0.9
    gap_m: float = 0.0015
    angle_rad: float = 0.35  # plank direction, anticlockwise from +X
    plank_contrast: float = 0.12  # +- relative shade between planks
    grain_contrast: float = 0.06  # relative std of the grain
    gap_factor: float = 0.45  # albedo factor in the gaps

    @staticmethod
    def from_seed(seed: int) -> "WoodFloor":
        rng = np.random.default_rng(int(seed) + 1000)
        return WoodFloor(seed=int(seed), plank_width_m=float(rng.uniform(0.09, 0.15)),
                         plank_length_m=float(rng.uniform(0.7, 1.3)),
                         angle_rad=float(rng.uniform(0, np.pi)))

    def factor(self, xy: np.ndarray) -> np.ndarray:
        """(N,) float32 albedo factor (mean about 1) at floor points ``xy`` (N, 2)."""
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        u = (xy[:, 0] * c + xy[:, 1] * s).astype(np.float32)  # along the planks
        v = (-xy[:, 0] * s + xy[:, 1] * c).astype(np.float32)  # across
        w, length = np.float32(self.plank_width_m), np.float32(self.plank_length_m)
        table = _plank_table(self.seed).reshape(4, -1)  # per-plank random numbers (row, col mod 64)
        row = np.floor(v / w)
        r64 = (row.astype(np.int32) & 63) * 64
        uu = u + table[0][r64] * length  # staggered plank ends per row
        col = np.floor(uu / length)
        k = r64 + (col.astype(np.int32) & 63)
        plank = 1.0 + np.float32(self.plank_contrast) * (2.0 * table[1][k] - 1.0)
        # Grain: sample the stretched noise in plank-local coordinates (1 texel ~ 2 mm across,
        # ~4 mm along); each plank reads a different part of it.
        tex = _grain_texture(self.seed)
        th, tw = tex.shape
        tu = _wrap(uu * np.float32(250.0) + table[2][k] * np.float32(tw), tw)
        tv = _wrap((v - row * w) * np.float32(500.0) + table[3][k] * np.float32(th), th)
        grain = remap_points(tex, tu, tv, cv2.BORDER_WRAP)
        f = plank * (1.0 + np.float32(self.grain_contrast) * grain)
        # Gaps along both plank edges and at plank ends.
        dv = np.abs(v - (row + np.float32(0.5)) * w)
        du = np.abs(uu - (col + np.float32(0.5)) * length)
        half_gap = np.float32(self.gap_m / 2)
        gap = (dv > w / 2 - half_gap) | (du > length / 2 - half_gap)
        f[gap] = np.float32(self.gap_factor)
        return np.maximum(f, 0.05).astype(np.float32)


def floor_albedo_rgb(floor_albedo) -> np.ndarray:
    """(3,) RGB floor albedo: a scalar is the mean luminance albedo of a wood tint; an RGB
    triple is used as given."""
    a = np.asarray(floor_albedo, np.float64)
    if a.size == 1:
        return (float(a) * _WOOD_TINT).astype(np.float32)
    if a.size != 3:
        raise ProbelitError(f"floor_albedo: a scalar or an RGB triple, not shape {a.shape}")
    return a.reshape(3).astype(np.float32)
