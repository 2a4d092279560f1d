"""`probelit live --camera-index 0 --camera CAM --rig RIG --model MODEL`: composite live from a
camera into a window (pygame). Keys: Esc/q quit, s save a still, r reset tracking, lighting and the memories.

``--source`` reads a video or folder instead of the camera and ``--max-frames`` stops after N
frames (for trying it out, and for tests with SDL_VIDEODRIVER=dummy).

``--probe-exposure F``: one frame in every ``--probe-every`` (4) is taken at 1/F of the
camera's exposure for the mirror ball, and not shown: the lamps that clip in the shown frames
get the light it measured (:mod:`probelit.apps.probe_exposure`). Needs a camera whose driver
takes OpenCV's exposure property; where none does, it says so and goes on without.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from probelit.apps.cli import add_render_options
from probelit.apps.probe_exposure import ProbeExposure
from probelit.apps.cmd_composite import add_scene_arguments, load_scene, make_pipeline
from probelit.core.errors import ProbelitError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera-index", type=int, default=0, metavar="N", help="camera to open (default 0)")
    add_scene_arguments(p)
    p.add_argument("--source", default=None, metavar="INPUT",
                   help="read a video file or folder of frames instead of the camera")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop after N frames")
    p.add_argument("--progressive-shadow", type=int, default=8, metavar="N",
                   help="rebuild the floor shadow N jittered lights per frame (default 8; 0 = at once)")
    p.add_argument("--save-dir", default=".", metavar="DIR", help="where 's' saves stills (default .)")
    p.add_argument("--probe-exposure", type=float, default=0.0, metavar="F",
                   help="take one frame in every --probe-every at 1/F of the camera's exposure, for the probe "
                        "only (not shown): the lamps that clip in the shown frames get their light from it "
                        "(e.g. 16; needs a camera that takes an exposure setting; default 0: off)")
    p.add_argument("--probe-every", type=int, default=4, metavar="N",
                   help="with --probe-exposure: one frame in N is the darker one (default 4)")
    add_render_options(p)


def _hud(pygame, font, info, fps: float) -> "pygame.Surface":
    state = "tracking" if info.found else ("held" if info.held else "marker lost")
    if info.found and not info.composited:
        state += ", no lighting yet"
    text = f"{fps:5.1f} fps  {state}"
    exposure = (info.lighting.meta.get("filter") or {}).get("exposure") if info.lighting is not None else None
    if exposure is not None and abs(exposure - 1.0) > 0.02:  # (the camera's, relative to the first frame's)
        text += f"  exposure x{exposure:.2f}"
    if info.timings_ms:
        text += "  " + " ".join(f"{k[:5]} {v:.0f}" for k, v in info.timings_ms.items())
    return font.render(text, True, (255, 255, 255), (0, 0, 0))


def run(args: argparse.Namespace) -> int:
    from probelit.io.frames import open_camera, open_frames, write_image

    if args.brackets:
        raise ProbelitError("--brackets: exposure brackets are for one frame (probelit composite), not video")
    if args.probe_exposure and (args.probe_exposure <= 1.0 or args.probe_every < 2):
        raise ProbelitError("--probe-exposure F needs F over 1 and --probe-every N at least 2")
    camera, rig, model = load_scene(args)
    if args.source is not None:
        source = open_frames(args.source, max_frames=args.max_frames)
    else:
        source = open_camera(args.camera_index, width=camera.width, height=camera.height, max_frames=args.max_frames)
    try:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
    except ImportError as err:
        raise ProbelitError("live: needs pygame (pip install pygame==2.6.1)") from err
    pygame.init()
    try:
        try:
            screen = pygame.display.set_mode((camera.width, camera.height))
        except pygame.error as err:
            raise ProbelitError(f"live: cannot open a window ({err})") from err
        pygame.display.set_caption("probelit live")
        font = pygame.font.Font(None, 20)
        print("live: preparing (the first run after an install compiles the probe's kernels: about half a minute)")
        pipe = make_pipeline(args, camera, rig, model, fps=source.fps,
                             lights_per_frame=args.progressive_shadow or None)
        probe = None
        if args.probe_exposure:
            if source.exposure is None:
                print("live: --probe-exposure needs a camera (not --source); off")
            else:
                probe = ProbeExposure(source.exposure, args.probe_exposure, args.probe_every)
                if not probe.start():
                    print(f"live: --probe-exposure off: {probe.message}")
                    probe = None
        n, t_last, fps, shown, shown_info = 0, time.perf_counter(), 0.0, None, None
        for frame in source:
            quit_now = save = False
            for ev in pygame.event.get():
                if ev.type == pygame.QUIT or (ev.type == pygame.KEYDOWN and ev.key in (pygame.K_ESCAPE, pygame.K_q)):
                    quit_now = True
                elif ev.type == pygame.KEYDOWN and ev.key == pygame.K_r:
                    pipe.tracker.reset()
                    pipe.lighting_filter.reset()
                    pipe.shadow_memory.reset()  # (the marker may be in another room now)
                    pipe.exposure_memory.reset()
                elif ev.type == pygame.KEYDOWN and ev.key == pygame.K_s:
                    save = True
            if quit_now:
                break
            darker = probe is not None and probe.frame_done(frame)
            # a darker frame is for the probe only: its lighting is taken in, the last shown
            # frame stays up
            out, info = pipe.process(frame, lighting_only=darker and shown is not None)
            if darker and shown is not None:
                out, info = shown, shown_info  # (the status line of the frame shown, too)
            if probe is not None and probe.message is not None:
                print(f"live: --probe-exposure off: {probe.message}")
                probe = None
            shown, shown_info = out, info
            now = time.perf_counter()
            rate = 1.0 / max(now - t_last, 1e-6)
            fps = rate if fps == 0.0 else 0.9 * fps + 0.1 * rate
            t_last = now
            if screen.get_size() != (out.shape[1], out.shape[0]):
                screen = pygame.display.set_mode((out.shape[1], out.shape[0]))
            # pygame surfaces are (width, height, RGB)
            surf = pygame.surfarray.make_surface(out[..., ::-1].swapaxes(0, 1))
            screen.blit(surf, (0, 0))
            screen.blit(_hud(pygame, font, info, fps), (4, 4))
            pygame.display.flip()
            if save:
                path = Path(args.save_dir) / f"probelit_live_{n:05d}.png"
                write_image(path, out)
                print(f"saved {path}")
            n += 1
        print(f"live: {n} frames" + (f", {probe.darker_frames} of them darker for the probe" if probe else ""))
    finally:
        if probe is not None:
            probe.stop()
        source.close()
        pygame.quit()
    return 0
