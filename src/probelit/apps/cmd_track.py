"""`probelit track FRAME|FOLDER|VIDEO --camera CAM --rig RIG`: print the marker's pose per frame.

One line per frame: ``index found rvec_x rvec_y rvec_z tvec_x tvec_y tvec_z reproj_err_px``
(rvec: Rodrigues vector, radians; tvec metres; X_C = R X_M + t). Frames where no pose is
reported print ``nan``.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from probelit.core.errors import ProbelitError
from probelit.io.camera_file import load_camera
from probelit.io.rig_file import load_rig
from probelit.tracking.tracker import MarkerTracker

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="an image, a folder of images (sorted by name) or a video file")
    p.add_argument("--camera", required=True, help="camera file (OpenCV YAML/JSON or camera_para.dat)")
    p.add_argument("--rig", required=True, help="rig file (YAML)")
    p.add_argument("--filter", action="store_true",
                   help="print the One-Euro-filtered pose (held for --hold frames when lost)")
    p.add_argument("--hold", type=int, default=5, help="frames to hold the last pose when lost")
    p.add_argument("--fps", type=float, default=None, help="frame rate (default: the video's, or 30)")


def frames_from(path_text: str) -> tuple[Iterator[np.ndarray], float | None]:
    """(BGR frames, frame rate or None) of an image, a folder of images or a video file."""
    path = Path(path_text)
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise ProbelitError(f"input {path}: no images in this folder")
        return (_read_image(f) for f in files), None
    if not path.is_file():
        raise ProbelitError(f"input {path}: not found")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return iter([_read_image(path)]), None
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ProbelitError(f"input {path}: cannot be opened as an image or a video")
    fps = cap.get(cv2.CAP_PROP_FPS)

    def gen():
        try:
            while True:
                ok, frame = cap.read()
                if not ok:
                    return
                yield frame
        finally:
            cap.release()

    return gen(), (fps if fps and fps > 0 else None)


def _read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ProbelitError(f"input {path}: cannot be read as an image")
    return img


def format_line(index: int, found: bool, pose, err: float) -> str:
    if pose is None:
        vals = [float("nan")] * 6
    else:
        vals = list(pose.rvec) + list(pose.t)
    return f"{index} {int(found)} " + " ".join(f"{v:.6f}" for v in vals) + f" {err:.3f}"


def run(args: argparse.Namespace) -> int:
    camera = load_camera(args.camera)
    rig = load_rig(args.rig)
    frames, fps = frames_from(args.input)
    tracker = MarkerTracker(camera, rig.marker, hold_frames=args.hold, fps=args.fps or fps or 30.0)
    print("# frame found rvec_x rvec_y rvec_z tvec_x tvec_y tvec_z reproj_err_px")
    count = 0
    for frame in frames:
        out = tracker.update(frame)
        pose = out.pose if args.filter else out.raw_pose
        print(format_line(out.frame_index, out.found, pose, out.reproj_err), flush=True)
        count += 1
    if count == 0:
        raise ProbelitError(f"input {args.input}: no frames could be read")
    return 0
