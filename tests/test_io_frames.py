"""Frame and video I/O: images, folders, videos, cameras, and the errors users cause."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probelit.core.errors import ProbelitError
from probelit.io.frames import list_frames, open_frames, read_image, write_image
from probelit.io.video import VideoWriter, available_encoder, read_video, video_info


def gradient(w=64, h=48, shift=0) -> np.ndarray:
    x, y = np.meshgrid(np.arange(w), np.arange(h))
    return np.stack([(x * 4 + shift) % 256, (y * 5) % 256, ((x + y) * 2 + shift) % 256], -1).astype(np.uint8)


def test_read_write_image_round_trip_and_formats(tmp_path):
    img = gradient()
    write_image(tmp_path / "a.png", img)
    assert np.array_equal(read_image(tmp_path / "a.png"), img)
    grey = img[..., 0]
    cv2.imwrite(str(tmp_path / "g.png"), grey)
    assert np.array_equal(read_image(tmp_path / "g.png"), np.repeat(grey[..., None], 3, 2))
    cv2.imwrite(str(tmp_path / "w.png"), img.astype(np.uint16) * 257)
    assert np.array_equal(read_image(tmp_path / "w.png"), img)
    cv2.imwrite(str(tmp_path / "rgba.png"), np.dstack([img, np.full(img.shape[:2], 128, np.uint8)]))
    assert np.array_equal(read_image(tmp_path / "rgba.png"), img)


def test_image_errors_name_the_file(tmp_path):
    with pytest.raises(ProbelitError, match="no such image"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(ProbelitError, match="junk.png: not a readable image"):
        read_image(tmp_path / "junk.png")
    with pytest.raises(ProbelitError, match="does not exist"):
        write_image(tmp_path / "nope" / "a.png", gradient())


def test_folder_is_read_in_natural_order(tmp_path):
    for i in (10, 2, 1):
        write_image(tmp_path / f"frame_{i}.png", gradient(shift=i))
    (tmp_path / "notes.txt").write_text("ignored")
    assert [p.name for p in list_frames(tmp_path)] == ["frame_1.png", "frame_2.png", "frame_10.png"]
    src = open_frames(str(tmp_path), fps=12)
    assert len(src) == 3 and src.fps == 12
    frames = list(src)
    assert [int(f[0, 0, 0]) for f in frames] == [1, 2, 10]
    assert len(list(open_frames(tmp_path, max_frames=2))) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ProbelitError, match="holds no images"):
        open_frames(empty)


def test_video_round_trip_h264(tmp_path):
    assert available_encoder() in ("libx264", "libopenh264")  # the PyPI wheel has H.264
    path = tmp_path / "v.mp4"
    frames = [gradient(96, 64, shift=8 * i) for i in range(7)]
    with VideoWriter(path, fps=15) as w:
        for f in frames:
            w.write(f)
    info = video_info(path)
    assert (info["width"], info["height"]) == (96, 64) and info["fps"] == pytest.approx(15)
    back = list(read_video(path))
    assert len(back) == 7
    for a, b in zip(frames, back):
        assert b.shape == a.shape
        assert np.mean(np.abs(a.astype(int) - b.astype(int))) < 6  # lossy, but the same pictures
    src = open_frames(path)
    assert len(src) == 7 and len(list(src)) == 7


def test_odd_sized_frames_and_mpeg4(tmp_path):
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, fps=10, codec="mpeg4") as w:
        for i in range(3):
            w.write(gradient(33, 21, shift=i))
    info = video_info(path)
    assert (info["width"], info["height"]) == (34, 22)
    assert len(list(read_video(path))) == 3


def test_bad_inputs(tmp_path):
    with pytest.raises(ProbelitError, match="no such file, folder or camera index"):
        open_frames(tmp_path / "nothing.mp4")
    (tmp_path / "bad.mp4").write_bytes(b"\x00" * 100)
    with pytest.raises(ProbelitError, match="bad.mp4: not a readable video"):
        open_frames(tmp_path / "bad.mp4")
    with pytest.raises(ProbelitError, match="camera 97: cannot be opened"):
        open_frames("97")
    with pytest.raises(ProbelitError, match="does not exist"):
        VideoWriter(tmp_path / "no" / "x.mp4")


def test_single_image_source(tmp_path):
    write_image(tmp_path / "one.jpg", gradient())
    src = open_frames(tmp_path / "one.jpg")
    assert len(src) == 1
    (f,) = list(src)
    assert f.shape == (48, 64, 3)
