"""`probelit composite FRAME --camera CAM --rig RIG --model MODEL -o OUT.png [--json L.json]`:
the model with its floor shadow in one frame, lit by the probe seen in that frame."""

from __future__ import annotations

import argparse
from pathlib import Path

from probelit.apps.cli import add_render_options
from probelit.core.errors import ProbelitError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("frame", metavar="FRAME", help="the photo (any image OpenCV reads)")
    add_scene_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT.png", help="the composited frame")
    p.add_argument("--json", default=None, metavar="L.json", help="also write the frame's lighting JSON")
    add_render_options(p)


def add_scene_arguments(p: argparse.ArgumentParser) -> None:
    """--camera, --rig, --model and the floor-shadow quality options (composite, run, live)."""
    p.add_argument("--camera", required=True, metavar="CAM", help="camera file (OpenCV YAML/JSON or camera_para.dat)")
    p.add_argument("--rig", required=True, metavar="RIG", help="rig file (YAML: marker and mirror ball)")
    p.add_argument("--model", required=True, metavar="MODEL", help="model file (OBJ, glTF/GLB, PLY, STL)")
    p.add_argument("--shadow-lights", type=int, choices=[1, 2, 3, 4, 5, 6, 7, 8], default=5, metavar="K",
                   help="K x K jittered point lights per main light for the floor shadow (default 5)")


def load_scene(args: argparse.Namespace):
    """(camera, rig, model) from the command line's files and placement options."""
    from probelit.io.camera_file import load_camera
    from probelit.io.rig_file import load_rig
    from probelit.render.model import load_model

    camera = load_camera(args.camera)
    rig = load_rig(args.rig)
    model = load_model(args.model, up=args.up, scale=args.scale, yaw_deg=args.yaw, offset_m=args.offset)
    return camera, rig, model


def make_pipeline(args: argparse.Namespace, camera, rig, model, **kw):
    from probelit.apps.pipeline import ARPipeline

    return ARPipeline(camera, rig, model, shading=args.shading, light_grid=args.shadow_lights, **kw)


def marker_name(rig) -> str:
    m = rig.marker
    return f"{m.family} {m.dictionary or ''} id {m.id}".replace("  ", " ").strip()


def run(args: argparse.Namespace) -> int:
    from probelit.io.frames import read_image, write_image

    out_dir = Path(args.output).resolve().parent
    if not out_dir.is_dir():
        raise ProbelitError(f"{args.output}: the folder {out_dir} does not exist")
    frame = read_image(args.frame)
    camera, rig, model = load_scene(args)
    probe_linear = None
    if args.brackets:  # the probe read from the HDR merge; the picture is FRAME's
        from probelit.apps.cmd_lighting import merge_brackets

        names = [args.frame, *args.brackets]
        probe_linear = merge_brackets([frame, *[read_image(b) for b in args.brackets]], names)
    pipe = make_pipeline(args, camera, rig, model, hold_frames=0)
    out, info = pipe.process(frame, probe_linear=probe_linear)
    if args.json:  # written in every case, as `probelit lighting` does
        from probelit.lighting.json_io import write_lighting_json

        env = pipe.lighting.env if pipe.lighting is not None else None
        write_lighting_json(args.json, pipe.lighting, info.pose, getattr(env, "observation", None), info.found, None)
    if not info.found:
        raise ProbelitError(f"{args.frame}: no marker ({marker_name(rig)}) found")
    if not info.composited:
        raise ProbelitError(f"{args.frame}: the mirror ball gives no lighting ({info.lighting_error})")
    write_image(args.output, out)
    print(f"wrote {Path(args.output)}")
    return 0
