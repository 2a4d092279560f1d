"""`probelit lighting FRAME --camera CAM --rig RIG --json L.json [--env ENV.hdr] [--report R.png]`

Recover the room's lighting from one frame: find the marker and its pose, unwrap the mirror
ball, and write the lighting JSON (CONVENTIONS.md), the environment map and a report image.
With no marker in the frame the JSON is still written (marker_found false) and the command
fails with exit status 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from probelit.apps.cli import add_bracket_option
from probelit.core.color import decode_8bit
from probelit.core.errors import ProbelitError
from probelit.lighting.estimate import LIGHT_METHODS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("frame", metavar="FRAME", help="the camera frame (PNG, JPEG ...)")
    p.add_argument("--camera", required=True, metavar="CAM", help="camera file (OpenCV YAML/JSON or camera_para.dat)")
    p.add_argument("--rig", required=True, metavar="RIG", help="rig file (YAML): marker and mirror ball")
    p.add_argument("--json", metavar="L.json", default=None, help="write the lighting JSON here")
    p.add_argument("--env", metavar="ENV.hdr", default=None, help="write the unwrapped map (.hdr, .exr, .png)")
    p.add_argument("--report", metavar="R.png", default=None, help="write the lighting report image")
    p.add_argument("--lights", choices=LIGHT_METHODS, default="median_cut",
                   help="light finder: median_cut (default, up to 4 lights) or seed (brightest region)")
    add_bracket_option(p)


def merge_brackets(frames_bgr: list[np.ndarray], names: list[str]) -> np.ndarray:
    """Linear RGB (H, W, 3) in the first frame's exposure from 8-bit brackets of one view.

    The probe stage's merge (probelit.probe.hdr: exposures estimated from the frames, hat
    weights); here the frames are checked first so that an error names the file.
    """
    from probelit.probe.hdr import merge_brackets as hdr_merge

    base = frames_bgr[0]
    for f, n in zip(frames_bgr[1:], names[1:]):
        if f.shape != base.shape:
            raise ProbelitError(f"{n}: bracket of size {f.shape[1]}x{f.shape[0]}, the frame is "
                                f"{base.shape[1]}x{base.shape[0]}")
    try:
        return hdr_merge(frames_bgr)
    except ProbelitError as err:
        raise ProbelitError(f"{', '.join(names)}: {err}") from None


def run(args: argparse.Namespace) -> int:
    from probelit.io.camera_file import camera_for_frame, load_camera
    from probelit.io.frames import read_image
    from probelit.io.rig_file import load_rig
    from probelit.lighting.estimate import estimate_lighting
    from probelit.lighting.json_io import write_lighting_json
    from probelit.tracking.detect import detect_marker

    frame = read_image(args.frame)
    camera = load_camera(args.camera)
    rig = load_rig(args.rig)
    h, w = frame.shape[:2]
    camera = camera_for_frame(camera, w, h)
    det = detect_marker(frame, camera, rig.marker)
    if det is None or det.pose is None:
        if args.json:
            write_lighting_json(args.json, None, None, None, False, None)
        raise ProbelitError(f"{args.frame}: no {rig.marker.family} marker"
                            f"{'' if rig.marker.id is None else f' id {rig.marker.id}'} found")
    pose = det.pose
    if args.brackets:
        names = [args.frame, *args.brackets]
        linear = merge_brackets([frame, *[read_image(b) for b in args.brackets]], names)
    else:
        linear = decode_8bit(frame)
    try:
        lighting = estimate_lighting(linear, camera, rig, pose, method=args.lights)
    except ProbelitError as err:  # e.g. the ball is out of frame or blurred: say so in the JSON too
        if args.json:
            write_lighting_json(args.json, None, pose, None, True, None)
        raise ProbelitError(f"{args.frame}: {err}") from None
    obs = lighting.env.observation
    if args.env:
        from probelit.core.envmap import write_env

        write_env(args.env, lighting.env.equirect)
    if args.json:
        write_lighting_json(args.json, lighting, pose, obs, True, args.env)
    if args.report:
        from probelit.lighting.report import write_report

        write_report(args.report, lighting, frame_bgr=frame, observation=obs, pose=pose,
                     title=f"{Path(args.frame).name}: lighting ({args.lights})")
    parts = [f"{args.frame}: ball r = {obs.radius_px:.1f} px" if obs is not None else f"{args.frame}:"]
    for i, L in enumerate(lighting.lights):
        el = np.degrees(np.arcsin(np.clip(L.direction[2], -1, 1)))
        az = np.degrees(np.arctan2(L.direction[1], L.direction[0]))
        parts.append(f"light {i + 1} el {el:.1f} az {az:.1f} deg")
    print(", ".join(parts))
    if lighting.env is not None and lighting.env.clipped.any() and lighting.meta.get("paper_irradiance") is None:
        # the light that clipped can only come back from the paper's brightness
        print(f"{args.frame}: lamps clip in the ball, but the white paper round the marker is not usable "
              f"({lighting.meta.get('paper_samples', 0)} samples in view under the clip level): the light "
              f"they lost is not recovered; lower the exposure, or bring the paper into view")
    shift_px = float(np.hypot(*obs.offset_px)) if obs is not None and obs.offset_px is not None else 0.0
    if obs is not None and shift_px > 0.05 * obs.radius_px:
        # (the pose's own error moves it a few tenths of a pixel; the search reaches 0.3 radii)
        mm = 1e3 * shift_px * float(obs.center_c[2]) / float(camera.fx)
        print(f"{args.frame}: the ball is {shift_px:.1f} px ({mm:.1f} mm) from where the rig "
              f"file and the marker put it: check the probe centre in the rig file")
    return 0
