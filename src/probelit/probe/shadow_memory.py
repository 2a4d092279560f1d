"""What the ball's shadow said on earlier frames of a video, for the frames where it cannot.

A clipped light's share of the floor's irradiance is measured from the ball's shadow on the
paper (:func:`probelit.probe.paper.ball_shadow_shares`) only where that shadow lies on the
paper in view. When the camera stands between a lamp and the ball, the lamp's shadow hides
behind the ball's image and its share is left to priors: on a 12-view orbit of one benchmark
room, the one view with the lamp behind the camera had an SH error of 18 % where the other
views had 1-3 %. The room's lights stay put in the marker frame M while the camera moves, so
a share measured from another view still holds: :class:`ShadowMemory` keeps each measured
light by direction in M, and :func:`~probelit.probe.paper.recover_clipped_energy` gives a
clipped region it could not measure the shares remembered inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probelit.core.envmap import direction_to_equirect_px

__all__ = ["ShadowMemory"]


@dataclass
class _Entry:
    direction: np.ndarray  # (3,) unit, in M: a texel inside the measured region
    share: np.ndarray  # (3,) the region's share of the paper's irradiance, per channel
    omega_sr: float  # the region's solid angle when measured
    ratio: float  # the paper's irradiance over the clipped map's (luminance) when measured
    frame: int  # the frame it was last measured on
    count: int = 1  # measurements averaged in


class ShadowMemory:
    """Shares of the floor's light measured from the ball's shadow, kept by direction in M
    across the frames of one video (one memory per video; the marker stays put in the room).

    An entry is recalled for a clipped region of a later frame when its direction falls on the
    region's texels (or their 8 neighbours: outlines move by a texel between views), it is at
    most ``max_age_frames`` old, the region's solid angle is within ``omega_factor`` of the
    measured one, and the paper's irradiance over the clipped map's (the light the clipping
    hides, which exposure alone does not change) is within ``ratio_tolerance`` of its value
    then: a lamp switched on or off, or the marker moved to another room, changes it, and the
    entries are not used. A region measured again replaces the entries inside it.
    """

    def __init__(self, *, max_age_frames: int = 300, omega_factor: float = 2.0,
                 ratio_tolerance: float = 0.2, average_over: int = 8) -> None:
        self.max_age_frames = int(max_age_frames)
        self.average_over = int(average_over)
        self.omega_factor = float(omega_factor)
        self.ratio_tolerance = float(ratio_tolerance)
        self.reset()

    def reset(self) -> None:
        """Forget every entry."""
        self._entries: list[_Entry] = []
        self.frame = 0
        self._ratio = 1.0
        self.last_recalled = 0  # regions of the latest frame that took remembered shares

    def __len__(self) -> int:
        return len(self._entries)

    def begin_frame(self, ratio: float) -> None:
        """Start a frame whose paper irradiance over the clipped map's is ``ratio`` (luminance):
        drops the entries too old to keep."""
        self.frame += 1
        self._ratio = float(ratio)
        self._entries = [e for e in self._entries if self.frame - e.frame <= self.max_age_frames]

    def _usable(self, e: _Entry) -> bool:
        """Whether the paper's light over the clipped map's is still within ``ratio_tolerance``
        of its value when ``e`` was measured."""
        return abs(self._ratio / max(e.ratio, 1e-12) - 1.0) <= self.ratio_tolerance

    def _regions_of(self, entries: list[_Entry], idx: np.ndarray, lab: np.ndarray, width: int,
                    height: int) -> np.ndarray:
        """(E,) the region (0..n-1) each entry's direction falls on, -1 for none: its texel of
        the (height, width) equirect, else a clipped 8-neighbour (``idx`` (N,) ascending flat
        indices of the clipped texels, ``lab`` (N,) their regions)."""
        out = np.full(len(entries), -1, np.int64)
        if not entries or len(idx) == 0:
            return out
        col, row = direction_to_equirect_px(np.array([e.direction for e in entries]), width, height)
        c0 = np.floor(col + 0.5).astype(np.int64) % width
        r0 = np.clip(np.floor(row + 0.5).astype(np.int64), 0, height - 1)
        # the texel itself first, then its neighbours
        for dr, dc in [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]:
            rr, cc = r0 + dr, (c0 + dc) % width
            t = np.where((rr >= 0) & (rr < height), rr * width + cc, -1)
            k = np.clip(np.searchsorted(idx, t), 0, len(idx) - 1)
            hit = (out < 0) & (t >= 0) & (idx[k] == t)
            out[hit] = lab[k[hit]]
        return out

    def recall(self, idx: np.ndarray, lab: np.ndarray, omega_sr: np.ndarray, width: int,
               height: int) -> np.ndarray:
        """(n, 3) the remembered shares of each of this frame's n clipped regions (summed over
        the entries inside it; NaN where none). ``idx`` (N,) ascending flat indices of the
        clipped texels of a (height, width) equirect in M, ``lab`` (N,) their regions,
        ``omega_sr`` (n,) the regions' solid angles."""
        n = len(omega_sr)
        out = np.full((n, 3), np.nan)
        usable = [e for e in self._entries if self._usable(e)]
        regions = self._regions_of(usable, idx, lab, width, height)
        for e, c in zip(usable, regions.tolist()):
            if c < 0 or not (e.omega_sr / self.omega_factor <= omega_sr[c] <= e.omega_sr * self.omega_factor):
                continue
            out[c] = np.where(np.isnan(out[c]), 0.0, out[c]) + e.share
        return out

    def remember(self, directions: np.ndarray, shares: np.ndarray, regions: np.ndarray, idx: np.ndarray,
                 lab: np.ndarray, omega_sr: np.ndarray, width: int, height: int) -> None:
        """Keep this frame's measured lights: ``directions`` (m, 3) unit in M (a texel inside
        each), ``shares`` (m, 3) of the paper's irradiance, ``regions`` (m,) their regions
        among this frame's (``idx``, ``lab``, ``omega_sr`` as :meth:`recall`). The entries
        that fall inside these regions are replaced."""
        regions = np.asarray(regions, np.int64)
        measured = set(regions.tolist())
        old = self._regions_of(self._entries, idx, lab, width, height)
        keep = []
        before: dict[int, tuple[np.ndarray, int]] = {}  # region: (the old shares inside it, summed; their count)
        for e, c in zip(self._entries, old.tolist()):
            if c not in measured:
                keep.append(e)
            elif self._usable(e):
                s, k = before.get(c, (np.zeros(3), 0))
                before[c] = (s + e.share, max(k, e.count))
        self._entries = keep
        for d, s, c in zip(np.asarray(directions, np.float64), np.asarray(shares, np.float64), regions.tolist()):
            k = 0
            if c in before:  # a running mean over the last few measurements: one view's shadow is noisy
                s_old, k = before[c]
                a = 1.0 / (min(k, self.average_over - 1) + 1)
                s = (1.0 - a) * s_old + a * s
            self._entries.append(_Entry(d.copy(), s.copy(), float(omega_sr[c]), self._ratio, self.frame, k + 1))
