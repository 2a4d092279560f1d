"""`probelit calibrate IMAGES... --board SPEC -o CAM.yml`: camera intrinsics from board photos."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from probelit.core.errors import ProbelitError
from probelit.io.camera_file import save_camera
from probelit.tracking.calibration import calibrate, parse_board

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = (
        "board specs:\n"
        "  chessboard:COLSxROWS:SQUARE_M            COLSxROWS = inner corners (OpenCV patternSize),\n"
        "                                           e.g. chessboard:9x6:0.025\n"
        "  charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT[:legacy|:new]\n"
        "                                           COLSxROWS = squares; DICT a cv2.aruco name,\n"
        "                                           e.g. charuco:5x7:0.04:0.02:DICT_6X6_250\n"
        "  ChArUco boards from OpenCV < 4.6 with an even number of rows use the legacy layout;\n"
        "  without :legacy/:new both are tried and the one finding more corners is kept.")
    p.add_argument("images", nargs="+", help="photos of the board (files or folders of images)")
    p.add_argument("--board", required=True, help="the board, see below")
    p.add_argument("-o", "--output", required=True, help="camera file to write (OpenCV YAML)")
    p.add_argument("--fix-k3", action="store_true", help="estimate k1 k2 p1 p2 only (few views)")


def _expand(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for name in paths:
        path = Path(name)
        if path.is_dir():
            out += sorted(f for f in path.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        elif path.is_file():
            out.append(path)
        else:
            raise ProbelitError(f"image {path}: not found")
    if not out:
        raise ProbelitError("calibrate: no images found in " + ", ".join(paths))
    return out


def run(args: argparse.Namespace) -> int:
    board = parse_board(args.board)
    images = _expand(args.images)
    result = calibrate(images, board, cv2.CALIB_FIX_K3 if args.fix_k3 else 0)
    cam = result.camera
    save_camera(args.output, cam)
    std = result.std
    print(f"board found in {len(result.used)} of {len(images)} images "
          f"({sum(result.corners_per_view)} corners); RMS reprojection error {result.rms_px:.3f} px")
    print(f"fx {cam.fx:.2f} +- {std[0]:.2f}  fy {cam.fy:.2f} +- {std[1]:.2f}  "
          f"cx {cam.cx:.2f} +- {std[2]:.2f}  cy {cam.cy:.2f} +- {std[3]:.2f}  ({cam.width}x{cam.height})")
    print("distortion " + " ".join(f"{v:.5f}" for v in cam.dist))
    print(f"wrote {args.output}")
    return 0
