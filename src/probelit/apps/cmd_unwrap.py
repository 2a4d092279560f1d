"""`probelit unwrap`: convert a mirror-ball photo (or another probe format) to an environment map.

    probelit unwrap BALL.jpg -o ENV.hdr [--from ball|angular|cross|equirect]
        [--to equirect|angular|cross|ball] [--size W] [--crop TOP BOT LEFT RIGHT]
        [--reflectance R [G B]] [--fov DEG] [--rotate YAW PITCH ROLL]

Formats and their orientation: :mod:`probelit.probe.formats`. Default: a ball photo cropped to
the ball, out to an equirect 2:1 in M (image up = +Z, the photo's view direction = +X).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from probelit.core.envmap import read_env, write_env
from probelit.core.errors import ProbelitError
from probelit.probe.formats import FORMATS, convert, crop_pixels, rotation_ypr, square_ball


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="probe image (.jpg/.png 8-bit sRGB, .hdr/.exr linear)")
    p.add_argument("-o", "--output", required=True, help="output map (.hdr, .exr, .png, .jpg)")
    p.add_argument("--from", dest="src", choices=FORMATS, default="ball", help="input format (default ball)")
    p.add_argument("--to", dest="dst", choices=FORMATS, default="equirect", help="output format (default equirect)")
    p.add_argument("--size", type=int, default=None, metavar="W",
                   help="output width in pixels (default: twice a ball or angular input's width for an equirect, else 1024; at most 2048)")
    p.add_argument("--crop", nargs=4, type=int, default=None, metavar=("TOP", "BOT", "LEFT", "RIGHT"),
                   help="pixels to cut off each edge of the input first (FrostKiwi mediaData.js 'crop')")
    p.add_argument("--reflectance", nargs="+", type=float, default=[1.0], metavar="R",
                   help="the ball's reflectance, one value or R G B (default 1)")
    p.add_argument("--fov", type=float, default=360.0, metavar="DEG",
                   help="angle of view covered by the ball's outline (FrostKiwi 'sphere_fov'); 360 = orthographic")
    p.add_argument("--rotate", nargs=3, type=float, default=None, metavar=("YAW", "PITCH", "ROLL"),
                   help="level the photo: camera yaw, downward pitch and roll in degrees (FrostKiwi 'world_rotation')")


def run(args: argparse.Namespace) -> int:
    img = read_env(args.input)
    if args.crop is not None:
        img = crop_pixels(img, *args.crop)
    if args.src in ("ball", "angular"):
        img = square_ball(img)
    refl = args.reflectance
    if len(refl) not in (1, 3) or not all(r > 0 for r in refl):
        raise ProbelitError(f"--reflectance {' '.join(map(str, refl))}: one or three positive values")
    if not 180.0 < args.fov <= 360.0:
        raise ProbelitError(f"--fov {args.fov:g}: must be above 180 and at most 360 degrees")
    size = args.size
    if size is None:
        size = 1024 if args.src not in ("ball", "angular") or args.dst != "equirect" else min(2048, 2 * img.shape[1])
        size = min(size, 2048)
    if size < 8:
        raise ProbelitError(f"--size {size}: too small")
    out = convert(img, args.src, args.dst, size, src_fov_deg=args.fov if args.src == "ball" else 360.0,
                  dst_fov_deg=args.fov if args.dst == "ball" else 360.0, reflectance=np.asarray(refl),
                  rotation=None if args.rotate is None else rotation_ypr(*args.rotate))
    if not np.all(np.isfinite(out)):
        raise ProbelitError(f"{args.input}: the conversion produced non-finite values")
    write_env(args.output, out)
    print(f"{os.path.basename(args.input)} ({args.src}) -> {args.output} ({args.dst}, {out.shape[1]}x{out.shape[0]})")
    return 0
