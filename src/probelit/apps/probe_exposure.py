"""Darker frames for the probe in a live stream (`probelit live --probe-exposure F`).

In an 8-bit frame the room's lamps clip on the mirror ball and carry most of its light; the
paper round the marker says how much is missing, not where. A frame at a shorter exposure sees
the lamps unclipped, and the probe's exposure memory
(:class:`probelit.probe.exposure_memory.ExposureMemory`, kept by the video pipeline) gives the
later, brighter frames' clipped texels the radiance it measured (on the benchmark's orbits with
every 4th view at 1/16: both lighting targets on 126 -> 156 of 180 views). A webcam's own auto
exposure seldom makes such frames; :class:`ProbeExposure` asks the camera for them, one frame
in every ``every``, and keeps them off the screen.

What a camera does with the request is its driver's (see
:class:`probelit.io.frames.CameraExposure`): the darker frame may come a frame or two late, or
never. So each frame is measured, not assumed: a frame whose mean brightness is under
1 / sqrt(``factor``) of the brightest of the last few is a darker one (a 16 x step is far
beyond what a frame's content changes between two frames); the pipeline itself measures its
exact exposure from the paper and divides it out of the lighting. Where no darker frame came
within ``give_up`` frames of the first request, the camera did not take the setting, and the
probe exposure stops, saying so.
"""

from __future__ import annotations

import numpy as np

from probelit.core.color import decode_8bit, luminance

__all__ = ["ProbeExposure"]


def frame_brightness(frame_bgr: np.ndarray, step: int = 8) -> float:
    """Mean linear luminance of every ``step``-th pixel of a BGR uint8 frame."""
    return float(luminance(decode_8bit(np.ascontiguousarray(frame_bgr[::step, ::step]))).mean())


class ProbeExposure:
    """Ask ``control`` (a :class:`probelit.io.frames.CameraExposure`) for 1/``factor`` of the
    exposure on one frame in every ``every``, and tell which frames came darker.

    Call :meth:`start` once, :meth:`frame_done` on each frame as it is read (it says whether
    that frame came darker, for the probe only: its lighting is taken in, nothing drawn, see
    ``ARPipeline.process(lighting_only=)``; and it sets the exposure for the next), :meth:`stop`
    at the end. ``message``: why the probe exposure stopped on its own (None while it runs)."""

    def __init__(self, control, factor: float = 16.0, every: int = 4, *, give_up: int = 30,
                 window: int = 8) -> None:
        if factor <= 1.0:
            raise ValueError("ProbeExposure: factor must be over 1")
        self.control, self.factor, self.every = control, float(factor), max(int(every), 2)
        self.give_up, self.window = int(give_up), int(window)
        self.frames = 0
        self.darker_frames = 0  # frames that came darker
        self.running = False
        self.message: str | None = None
        self._recent: list[float] = []  # the shown frames' brightness

    def start(self) -> bool:
        """Take the camera's exposure in hand; False (and ``message``) where it cannot be."""
        if self.control is None or not self.control.start():
            self.message = "the camera gives no control of its exposure"
            return False
        self.running = True
        return True

    def frame_done(self, frame_bgr: np.ndarray) -> bool:
        """Whether the frame just read came darker (keep it off the screen); then ask for the
        next frame's exposure."""
        b = frame_brightness(frame_bgr)
        darker = bool(self._recent) and b < max(self._recent) / np.sqrt(self.factor)
        if darker:
            self.darker_frames += 1
        else:
            self._recent = (self._recent + [b])[-self.window:]
        self.frames += 1
        if self.running:
            if self.darker_frames == 0 and self.frames >= self.give_up:
                self.stop()
                self.message = (f"no frame came darker in {self.frames} frames: the camera does not take "
                                f"the exposure setting")
            elif self.frames % self.every == 0:
                self.control.set_darker(self.factor)
            else:
                self.control.set_normal()
        return darker

    def stop(self) -> None:
        if self.running:
            self.control.stop()
            self.running = False
