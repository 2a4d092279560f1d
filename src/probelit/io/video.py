"""Video files with PyAV: decode to BGR uint8 frames, encode mp4.

The encoder is the first of H.264 (libx264, libopenh264) and MPEG-4 part 2 that the installed
PyAV wheel has (PyPI's av 15 has libx264 and libopenh264).
"""

from __future__ import annotations

import os
from fractions import Fraction
from typing import Iterator

import numpy as np

from probelit.core.errors import ProbelitError

ENCODERS = ("libx264", "libopenh264", "mpeg4")


def available_encoder(preferred: tuple[str, ...] = ENCODERS) -> str:
    """The first encoder in ``preferred`` that this PyAV build can write with."""
    import av

    for name in preferred:
        try:
            av.codec.Codec(name, "w")
            return name
        except Exception:  # not built into this wheel
            continue
    raise ProbelitError(f"video: none of the encoders {', '.join(preferred)} is available in PyAV")


def video_info(path: str | os.PathLike) -> dict:
    """{'width', 'height', 'fps', 'frames'} of a video file ('frames' may be 0 when unknown)."""
    import av

    p = os.fspath(path)
    try:
        with av.open(p) as c:
            if not c.streams.video:
                raise ProbelitError(f"{p}: holds no video stream")
            s = c.streams.video[0]
            fps = float(s.average_rate or s.guessed_rate or 30)
            return {"width": s.codec_context.width, "height": s.codec_context.height,
                    "fps": fps, "frames": int(s.frames or 0)}
    except ProbelitError:
        raise
    except Exception as err:  # av.error.* for missing / malformed files
        raise ProbelitError(f"{p}: not a readable video ({err})") from err


def read_video(path: str | os.PathLike) -> Iterator[np.ndarray]:
    """BGR uint8 frames (H, W, 3) of a video file, in order."""
    import av

    p = os.fspath(path)
    if not os.path.isfile(p):
        raise ProbelitError(f"{p}: no such video file")
    try:
        container = av.open(p)
    except Exception as err:
        raise ProbelitError(f"{p}: not a readable video ({err})") from err
    with container:
        if not container.streams.video:
            raise ProbelitError(f"{p}: holds no video stream")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        try:
            for frame in container.decode(stream):
                yield frame.to_ndarray(format="bgr24")
        except ProbelitError:
            raise
        except Exception as err:  # corrupt data mid-stream
            raise ProbelitError(f"{p}: video decoding failed ({err})") from err


class VideoWriter:
    """Writes BGR uint8 frames to an mp4 (or any container PyAV knows by extension).

    ``fps`` frames per second; ``crf`` quality for libx264 (lower is better); the frame size is
    taken from the first frame (even sizes are needed by yuv420p: odd ones are padded by one
    pixel, copied from the edge). Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path: str | os.PathLike, fps: float = 30.0, *, codec: str | None = None, crf: int = 18) -> None:
        self.path = os.fspath(path)
        self.fps = fps
        self.codec = codec or available_encoder()
        self.crf = crf
        self._container = None
        self._stream = None
        self.frames = 0
        d = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(d):
            raise ProbelitError(f"{self.path}: the folder {d} does not exist")

    def _open(self, w: int, h: int) -> None:
        import av

        try:
            self._container = av.open(self.path, mode="w")
        except Exception as err:
            raise ProbelitError(f"{self.path}: cannot write a video here ({err})") from err
        rate = Fraction(self.fps).limit_denominator(1001)
        s = self._container.add_stream(self.codec, rate=rate)
        s.width, s.height = w + (w % 2), h + (h % 2)
        s.pix_fmt = "yuv420p"
        if self.codec == "libx264":
            s.options = {"crf": str(self.crf), "preset": "veryfast"}
        elif self.codec == "mpeg4":
            s.bit_rate = 8_000_000
        else:
            s.bit_rate = 6_000_000
        self._stream = s

    def write(self, frame_bgr: np.ndarray) -> None:
        import av

        f = np.ascontiguousarray(frame_bgr, np.uint8)
        if self._stream is None:
            self._open(f.shape[1], f.shape[0])
        if f.shape[1] % 2 or f.shape[0] % 2:
            f = np.pad(f, ((0, f.shape[0] % 2), (0, f.shape[1] % 2), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(f, format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._container is None:
            return
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
