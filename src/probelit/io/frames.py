"""Frames in and out: one image, a folder of frames, a video file, a camera index.

Frames are BGR uint8 (H, W, 3) as OpenCV reads them. :func:`open_frames` turns a command-line
INPUT into a :class:`FrameSource` (an iterator of frames with ``fps`` and, when known, ``len``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from probelit.core.errors import ProbelitError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """One image as BGR uint8 (H, W, 3); grey images are repeated to 3 channels, 16-bit ones
    are scaled to 8 bits, alpha is dropped."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise ProbelitError(f"{p}: no such image file")
    img = cv2.imread(p, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ProbelitError(f"{p}: not a readable image")
    if img.dtype == np.uint16:
        img = (img.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ProbelitError(f"{p}: an 8- or 16-bit image is needed, not {img.dtype}")
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(img)


def write_image(path: str | os.PathLike, frame_bgr: np.ndarray) -> None:
    """Write a BGR uint8 frame (PNG lossless; any extension OpenCV writes)."""
    p = os.fspath(path)
    d = os.path.dirname(os.path.abspath(p))
    if not os.path.isdir(d):
        raise ProbelitError(f"{p}: the folder {d} does not exist")
    try:
        ok = cv2.imwrite(p, np.ascontiguousarray(frame_bgr))
    except cv2.error as err:
        raise ProbelitError(f"{p}: cannot write an image with this extension ({err.msg.strip()})") from err
    if not ok:
        raise ProbelitError(f"{p}: could not write the image")


def _natural_key(name: str) -> list:
    # frame_2 before frame_10
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def list_frames(folder: str | os.PathLike) -> list[Path]:
    """Image files in ``folder``, in natural order (frame_2 before frame_10)."""
    d = Path(os.fspath(folder))
    if not d.is_dir():
        raise ProbelitError(f"{d}: no such folder")
    files = [f for f in d.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS]
    if not files:
        raise ProbelitError(f"{d}: the folder holds no images ({', '.join(IMAGE_EXTENSIONS[:4])}, ...)")
    return sorted(files, key=lambda f: _natural_key(f.name))


class CameraExposure:
    """A live camera's exposure setting, through ``cv2.VideoCapture`` properties.

    What the properties mean is the capture backend's and the driver's: V4L2 (Linux) takes
    CAP_PROP_AUTO_EXPOSURE 1 for manual and 3 for auto (older OpenCV builds 0.25 and 0.75) and
    CAP_PROP_EXPOSURE as a time in 100 us units; DirectShow and Media Foundation (Windows) take
    CAP_PROP_EXPOSURE as log2 of seconds (-1 .. -13); many cameras ignore one or the other.
    So nothing here is trusted: a caller measures what exposure each frame came at (the
    probe's exposure memory does, from the paper) and gives up where it never changes.
    ``cap``: anything with VideoCapture's ``get`` and ``set``."""

    def __init__(self, cap) -> None:
        self.cap = cap
        self.base: float | None = None  # the exposure found when manual control was taken
        self._auto: float | None = None  # CAP_PROP_AUTO_EXPOSURE as it was, to give back

    @property
    def active(self) -> bool:
        return self.base is not None

    def start(self) -> bool:
        """Take manual control at the present exposure; False where the camera gives none."""
        self._auto = float(self.cap.get(cv2.CAP_PROP_AUTO_EXPOSURE))
        for manual in (1.0, 0.25):  # (V4L2's manual, then the older OpenCV builds' value)
            if self.cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, manual):
                break
        value = float(self.cap.get(cv2.CAP_PROP_EXPOSURE))
        if value == 0.0 or not np.isfinite(value):  # (what a backend without the control reads)
            return False
        self.base = value
        return True

    def value_for(self, factor: float) -> float:
        """The property's value for 1 / ``factor`` of the base exposure (a log2 scale where the
        backend reads negative values)."""
        if self.base is None:
            raise ValueError("CameraExposure: start() first")
        return self.base - float(np.log2(factor)) if self.base < 0 else self.base / float(factor)

    def set_darker(self, factor: float) -> None:
        self.cap.set(cv2.CAP_PROP_EXPOSURE, self.value_for(factor))

    def set_normal(self) -> None:
        if self.base is not None:
            self.cap.set(cv2.CAP_PROP_EXPOSURE, self.base)

    def stop(self) -> None:
        """Back to the base exposure and the camera's own exposure mode."""
        self.set_normal()
        if self._auto is not None:
            self.cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, self._auto)
        self.base = None


class FrameSource:
    """An iterator of BGR uint8 frames with ``fps``, ``name`` and ``len()`` (0 when unknown,
    e.g. a live camera). ``max_frames`` stops after that many. ``exposure``: a live camera's
    :class:`CameraExposure` (None for files and folders)."""

    def __init__(self, frames: Iterator[np.ndarray], *, name: str, fps: float = 30.0, length: int = 0,
                 max_frames: int | None = None, closer=None, exposure: CameraExposure | None = None) -> None:
        self.exposure = exposure
        self._frames, self.name, self.fps = frames, name, float(fps)
        self._length = length if max_frames is None else (min(length, max_frames) if length else max_frames)
        self._max = max_frames
        self._closer = closer

    def __len__(self) -> int:
        return self._length

    def __iter__(self) -> Iterator[np.ndarray]:
        n = 0
        try:
            for f in self._frames:
                if self._max is not None and n >= self._max:
                    break
                n += 1
                yield f
        finally:
            self.close()

    def close(self) -> None:
        if self._closer is not None:
            self._closer()
            self._closer = None


def open_image(path: str | os.PathLike) -> FrameSource:
    return FrameSource(iter([read_image(path)]), name=os.fspath(path), length=1)


def open_folder(folder: str | os.PathLike, fps: float = 30.0, max_frames: int | None = None) -> FrameSource:
    files = list_frames(folder)
    return FrameSource((read_image(f) for f in files), name=os.fspath(folder), fps=fps, length=len(files),
                       max_frames=max_frames)


def open_video(path: str | os.PathLike, max_frames: int | None = None) -> FrameSource:
    from probelit.io.video import read_video, video_info

    info = video_info(path)
    return FrameSource(read_video(path), name=os.fspath(path), fps=info["fps"], length=info["frames"],
                       max_frames=max_frames)


def open_camera(index: int, *, width: int | None = None, height: int | None = None,
                max_frames: int | None = None) -> FrameSource:
    """Frames from camera ``index`` (cv2.VideoCapture) until it stops or ``max_frames``."""
    cap = cv2.VideoCapture(int(index))
    if not cap.isOpened():
        cap.release()
        raise ProbelitError(f"camera {index}: cannot be opened")
    if width:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
    if height:
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0

    def frames() -> Iterator[np.ndarray]:
        while True:
            ok, f = cap.read()
            if not ok:
                return
            yield f

    exposure = CameraExposure(cap)

    def close() -> None:
        if exposure.active:
            exposure.stop()
        cap.release()

    return FrameSource(frames(), name=f"camera {index}", fps=fps if fps > 0 else 30.0, max_frames=max_frames,
                       closer=close, exposure=exposure)


def open_frames(source: str | os.PathLike | int, *, fps: float = 30.0, max_frames: int | None = None) -> FrameSource:
    """A FrameSource for a command-line INPUT: a camera index (an integer, or a string of
    digits that is not an existing path), a folder of frames, an image or a video file."""
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit() and not os.path.exists(source)):
        return open_camera(int(source), max_frames=max_frames)
    p = Path(os.fspath(source))
    if p.is_dir():
        return open_folder(p, fps=fps, max_frames=max_frames)
    if not p.exists():
        raise ProbelitError(f"{p}: no such file, folder or camera index")
    if p.suffix.lower() in IMAGE_EXTENSIONS:
        src = open_image(p)
        return src
    return open_video(p, max_frames=max_frames)
