"""`probelit track`: one line per frame for an image, a folder of images and a video."""

from __future__ import annotations

import cv2
import numpy as np
import yaml

from conftest import shared_path
from probelit.apps.cli import main
from probelit.io.camera_file import save_camera
from probelit.core.types import Camera


def _apriltag_setup(tmp_path):
    info_path = shared_path("markers", "apriltag_pose", "test_info.yaml")
    info = yaml.safe_load(info_path.read_text())["rotation_test"]
    cam = tmp_path / "cam.yml"
    save_camera(cam, Camera(np.array(info["K"]).reshape(3, 3), np.zeros(5), info["width"], info["height"]))
    rig = tmp_path / "rig.yml"
    rig.write_text(yaml.safe_dump({
        "marker": {"family": "apriltag", "dictionary": "DICT_APRILTAG_36h11", "id": 76, "size": 0.065},
        "probe": {"center": [0.0, 0.06, 0.03], "radius": 0.02}}))
    return info_path.parent, cam, rig


def _lines(out: str) -> list[list[str]]:
    return [line.split() for line in out.splitlines() if line and not line.startswith("#")]


def test_track_folder_and_single_image(tmp_path, capsys):
    src, cam, rig = _apriltag_setup(tmp_path)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, yaw in enumerate((-20, -10, 0)):
        (frames / f"f{i:02d}.png").symlink_to(src / f"test_image_rotation_{yaw}.png")
    (frames / "notes.txt").write_text("not an image")
    assert main(["track", str(frames), "--camera", str(cam), "--rig", str(rig)]) == 0
    rows = _lines(capsys.readouterr().out)
    assert [r[0] for r in rows] == ["0", "1", "2"] and all(r[1] == "1" for r in rows)
    rvecs = [np.array(r[2:5], float) for r in rows]
    tvecs = [np.array(r[5:8], float) for r in rows]
    assert all(0.15 < t[2] < 0.3 for t in tvecs)
    # Neighbouring images are ~10 degrees apart.
    steps = [np.degrees(np.linalg.norm(cv2.Rodrigues(cv2.Rodrigues(a)[0].T @ cv2.Rodrigues(b)[0])[0]))
             for a, b in zip(rvecs[:-1], rvecs[1:])]
    assert all(3 < s < 16 for s in steps)
    assert main(["track", str(frames / "f00.png"), "--camera", str(cam), "--rig", str(rig)]) == 0
    single = _lines(capsys.readouterr().out)
    assert len(single) == 1 and single[0][:5] == rows[0][:5]


def test_track_video_with_lost_frames(tmp_path, capsys):
    """A video whose middle frames are blank: found, then held (filtered output), then missing."""
    src, cam, rig = _apriltag_setup(tmp_path)
    frame = cv2.imread(str(src / "test_image_rotation_30.png"))
    blank = np.full_like(frame, 128)
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, frame.shape[1::-1])
    assert writer.isOpened()
    for f in [frame] * 3 + [blank] * 4 + [frame]:
        writer.write(f)
    writer.release()
    assert main(["track", str(video), "--camera", str(cam), "--rig", str(rig), "--filter", "--hold", "2"]) == 0
    rows = _lines(capsys.readouterr().out)
    assert len(rows) == 8
    assert [r[1] for r in rows] == ["1", "1", "1", "0", "0", "0", "0", "1"]
    assert rows[3][2] != "nan" and rows[4][2] != "nan"  # held for 2 frames
    assert rows[5][2] == "nan" and rows[6][2] == "nan"  # then reported missing


def test_track_errors(tmp_path, capsys):
    src, cam, rig = _apriltag_setup(tmp_path)
    assert main(["track", str(tmp_path / "nope.mp4"), "--camera", str(cam), "--rig", str(rig)]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["track", str(tmp_path / "empty"), "--camera", str(cam), "--rig", str(rig)]) == 2
    assert main(["track", str(src / "test_image_rotation_0.png"), "--camera", str(tmp_path / "x.yml"),
                 "--rig", str(rig)]) == 2
    err = capsys.readouterr().err
    assert "nope.mp4" in err and "no images" in err and "x.yml" in err
