"""`probelit demo`: the whole pipeline on a capture that probelit makes itself; needs no input.

It ray-casts a short synthetic video of the rig (marker on paper, mirror ball) in a room made
here (:mod:`probelit.synth`), then runs the spine on it frame by frame -- tracking, lighting from
the ball, rendering, floor shadow, compositing -- in both shading modes, and writes:

- ``input.mp4`` and ``composite_pbr.mp4`` / ``composite_seed.mp4``: the capture and the result;
- ``still_pbr.png`` / ``still_seed.png`` and ``side_by_side_pbr.png`` / ``side_by_side_seed.png``
  (input | composite) of the middle frame;
- ``lighting_report.png``, ``lighting.json`` and ``environment.hdr`` for that frame;
- ``camera.yml``, ``rig.yml`` and ``model.glb`` so that ``probelit run`` can replay it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from probelit.core.errors import ProbelitError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--frames", type=int, default=36, help="length of the synthetic video")
    p.add_argument("--env", default=None, help="equirect .hdr/.exr to light the room with "
                   "(default: a room made here)")
    p.add_argument("--model", default=None, help="model file (default: a ceramic column with a gold ball)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)


def demo_model():
    """The default object: a white ceramic column (4.4 cm wide, 6 cm tall) with a gold ball on it.

    Two materials, so both diffuse IBL and glossy reflections show; the ball self-shadows the
    column, and the whole (11 cm tall) casts a floor shadow that reaches past the marker's black
    square onto the white paper, where it can be seen. Returns (Model in M, trimesh in M).
    """
    import trimesh

    from probelit.render.model import Material, Model

    column = trimesh.creation.cylinder(radius=0.022, height=0.06, sections=64)
    column.apply_translation((0.0, 0.0, 0.03))
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.024)
    ball.apply_translation((0.0, 0.0, 0.06 + 0.024))
    ceramic = Material.metallic_roughness((0.80, 0.78, 0.74), metallic=0.0, roughness=0.45, name="ceramic")
    gold = Material.metallic_roughness((1.0, 0.77, 0.34), metallic=1.0, roughness=0.22, name="gold")
    return Model([Model.from_trimesh(column, ceramic).parts[0], Model.from_trimesh(ball, gold).parts[0]]), \
        trimesh.util.concatenate([column, ball])


def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    out = img.copy()
    cv2.rectangle(out, (0, 0), (12 + 11 * len(text), 28), (20, 20, 20), -1)
    cv2.putText(out, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (240, 240, 240), 1, cv2.LINE_AA)
    return out


def _rotation_error_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def run(args: argparse.Namespace) -> int:
    from probelit import synth
    from probelit.apps.pipeline import ARPipeline
    from probelit.core.envmap import read_env, write_env
    from probelit.core.sh import sh_irradiance
    from probelit.io.camera_file import save_camera
    from probelit.io.frames import write_image
    from probelit.io.rig_file import save_rig
    from probelit.io.video import VideoWriter
    from probelit.lighting.json_io import write_lighting_json
    from probelit.lighting.report import write_report
    from probelit.lighting.sh import irradiance_sh
    from probelit.render.model import load_model

    if args.frames < 1:
        raise ProbelitError(f"--frames {args.frames}: need at least one frame")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    camera = synth.default_camera(args.width, args.height)
    rig = synth.default_rig()
    env = read_env(args.env) if args.env else synth.procedural_room_env()
    save_camera(out / "camera.yml", camera)
    save_rig(out / "rig.yml", rig)
    if args.model:
        model = load_model(args.model)
    else:
        model, mesh = demo_model()
        mesh.apply_transform(np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]]))
        mesh.export(out / "model.glb")  # stored +Y up, as glTF wants; it enters M as +Z up

    print(f"probelit demo: ray-casting {args.frames} frames of the rig at {args.width}x{args.height} ...",
          flush=True)
    frames = list(synth.orbit_sequence(args.frames, env, camera=camera, rig=rig, noise_std=0.004, ball_shadow=True,
                                       blur_px=0.4))
    with VideoWriter(out / "input.mp4", fps=30) as vw:
        for f in frames:
            vw.write(f.image_bgr)
    mid = len(frames) // 2

    summary = {}
    for shading in ("pbr", "seed"):
        pipe = ARPipeline(camera, rig, model, shading=shading)
        times, relit, rot_err, trans_err = [], [], [], []
        mid_out = mid_info = None
        with VideoWriter(out / f"composite_{shading}.mp4", fps=30) as vw:
            for i, f in enumerate(frames):
                t0 = time.perf_counter()
                composite, info = pipe.process(f.image_bgr, timestamp_s=i / 30.0)
                times.append(time.perf_counter() - t0)
                relit.append(info.shadow_rebuilt or info.renderer_relit)
                vw.write(composite)
                if info.pose is not None:
                    rot_err.append(_rotation_error_deg(info.pose.R, f.truth.pose.R))
                    trans_err.append(1e3 * float(np.linalg.norm(info.pose.t - f.truth.pose.t)))
                if i == mid:
                    mid_out, mid_info = composite, info
        pipe.release()
        if mid_info is None or not mid_info.composited:
            raise ProbelitError(f"demo: the {shading} pipeline did not composite the middle frame "
                                f"({mid_info.lighting_error if mid_info else 'no frame'})")
        write_image(out / f"still_{shading}.png", mid_out)
        side = np.hstack([_label(frames[mid].image_bgr, "input"), _label(mid_out, f"composite ({shading})")])
        write_image(out / f"side_by_side_{shading}.png", side)
        t_frames = np.array(times[1:] or times)
        r_frames = np.array(relit[1:] or relit, bool)
        summary[shading] = ((t_frames, r_frames), mid_info, rot_err, trans_err)

    # lighting of the middle frame: report, JSON, environment map; compared with the truth
    _, info, rot_err, trans_err = summary["pbr"]
    lighting = info.lighting
    truth = frames[mid].truth
    write_report(out / "lighting_report.png", lighting, frame_bgr=frames[mid].image_bgr, pose=info.pose,
                 title="probelit demo: lighting recovered from the mirror ball (middle frame)")
    env_path = out / "environment.hdr"
    write_env(env_path, lighting.env.equirect)
    obs = lighting.env.observation
    write_lighting_json(out / "lighting.json", lighting, info.pose, obs, True, env_path.name)
    up = np.array([0.0, 0.0, 1.0])
    e_est = sh_irradiance(lighting.sh, up)
    e_true = sh_irradiance(irradiance_sh(truth.env * truth.exposure), up)

    print(f"\nwrote to {out.resolve()}:")
    for name in ("input.mp4", "composite_pbr.mp4", "composite_seed.mp4", "still_pbr.png", "still_seed.png",
                 "side_by_side_pbr.png", "side_by_side_seed.png", "lighting_report.png", "lighting.json",
                 "environment.hdr", "camera.yml", "rig.yml", "model.glb"):
        if (out / name).exists():
            print(f"  {out / name}")
    print("\nfigures:")
    print(f"  pose error vs truth: rotation median {np.median(rot_err):.2f} deg, "
          f"translation median {np.median(trans_err):.1f} mm over {len(rot_err)} frames")
    print(f"  floor irradiance (+Z) recovered / true: {float(e_est.mean() / e_true.mean()):.3f} "
          f"(clipped energy recovered: x{np.mean(lighting.env.meta.get('energy_scale', 1.0)):.2f})")
    for shading, ((t, r), *_rest) in summary.items():
        steady = f"{1e3 * np.median(t[~r]):.0f} ms" if (~r).any() else "-"
        again = f"{1e3 * np.median(t[r]):.0f} ms" if r.any() else "-"
        print(f"  {shading}: whole spine per frame (tracking, lighting, render, shadow, composite), median: "
              f"{steady} when the lighting holds, {again} on the {int(r.sum())} of {len(r)} frames that "
              f"re-light and recast the floor shadow")
    print(f"  total {time.perf_counter() - t_start:.0f} s")
    return 0
