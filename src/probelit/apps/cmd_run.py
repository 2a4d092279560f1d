"""`probelit run INPUT --camera CAM --rig RIG --model MODEL -o OUT.mp4`: composite a model into
a video file, a folder of frames or a live camera (INPUT an index), with a progress bar."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from probelit.apps.cli import add_render_options
from probelit.apps.cmd_composite import add_scene_arguments, load_scene, make_pipeline, marker_name
from probelit.core.errors import ProbelitError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", metavar="INPUT", help="a video file, a folder of frames or a camera index")
    add_scene_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT.mp4", help="the composited video")
    p.add_argument("--fps", type=float, default=None, help="frame rate of a folder of frames (default 30)")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop after N frames")
    p.add_argument("--progressive-shadow", type=int, default=None, metavar="N",
                   help="rebuild the floor shadow N jittered lights per frame (default: at once)")
    p.add_argument("--crf", type=int, default=18, metavar="Q",
                   help="H.264 quality, 0 (lossless) to 51 (default 18)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_render_options(p)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from probelit.io.frames import VIDEO_EXTENSIONS, open_frames
    from probelit.io.video import VideoWriter

    out_path = Path(args.output)
    if out_path.suffix.lower() not in VIDEO_EXTENSIONS:
        raise ProbelitError(f"{out_path}: the output must be a video file ({', '.join(VIDEO_EXTENSIONS[:4])}, ...)")
    if args.max_frames is not None and args.max_frames < 1:
        raise ProbelitError(f"--max-frames {args.max_frames}: must be at least 1")
    if args.brackets:
        raise ProbelitError("--brackets: exposure brackets are for one frame (probelit composite), not video")
    camera, rig, model = load_scene(args)
    source = open_frames(args.input, fps=args.fps or 30.0, max_frames=args.max_frames)
    pipe = make_pipeline(args, camera, rig, model, fps=source.fps, lights_per_frame=args.progressive_shadow)
    found = composited = 0
    if not 0 <= args.crf <= 51:
        raise ProbelitError(f"--crf {args.crf}: must be between 0 and 51")
    with VideoWriter(out_path, fps=source.fps, crf=args.crf) as writer:
        bar = tqdm(source, total=len(source) or None, unit="frame", disable=args.no_progress,
                   desc=Path(str(source.name)).name or str(source.name), file=sys.stderr)
        for frame in bar:
            out, info = pipe.process(frame)
            writer.write(out)
            found += info.found
            composited += info.composited
        n = writer.frames
    if n == 0:
        raise ProbelitError(f"{args.input}: no frames to read")
    print(f"wrote {out_path}: {n} frames, marker ({marker_name(rig)}) found in {found}, "
          f"object composited in {composited}")
    return 0
