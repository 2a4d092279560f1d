"""Render-stage speed: ``.venv/bin/python benchmarks/bench_render.py [--frames N]``.

A ~20k-triangle model (Keenan Crane's spot subdivided once, or an icosphere when the shared
data is absent) with everything on: pbr (or seed) shading, the prefiltered environment
rebuilt every frame (set_lighting), soft self-shadows from two lights (PCSS for the strongest,
PCF for the second), msaa=4 (on llvmpipe the 4x-multisampled silhouette with one-sample
shading, ``aa='coverage'``, see Renderer's ``aa``; ``--aa msaa`` forces hardware MSAA of the
shaded pass, ``--aa fxaa`` the post-process), per-vertex AO (baked at load), and read-back of the object's rectangle and of the whole layer. The shadow maps are
cached while the lights stay put (their redraw time is printed separately). Prints the
median frame time / FPS over N frames (default 200) at 640x480 and 1280x720, and the median
time of each part, so it is clear where the time goes. Targets (2-core machine, llvmpipe):
>= 30 FPS at 640x480, >= 20 FPS at 1280x720 for the render stage (pbr, rectangle read-back).
Also prints the complete per-frame path as the issue defines it (``--stage full``): the render
stage (set_lighting + render) plus the cached floor shadow (FloorShadowCaster) and the
composite with the read-back of the BGR frame (Compositor.composite), chained as in
probelit.apps.pipeline; the >= 30 / >= 20 FPS targets apply to this line. ``--png DIR`` writes
its last composite for a look.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", str(os.cpu_count() or 2))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from probelit.core.envmap import equirect_directions, equirect_solid_angles, read_env  # noqa: E402
from probelit.core.sh import project_sh  # noqa: E402
from probelit.core.types import Camera, Pose  # noqa: E402
from probelit.lighting.types import Light, Lighting  # noqa: E402
from probelit.probe.environment import Environment  # noqa: E402
from probelit.render.model import Material, Model  # noqa: E402
from probelit.render.renderer import Renderer  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def bench_model() -> Model:
    spot = DATA / "models" / "spot.obj"
    if spot.is_file():
        m = trimesh.load(str(spot), force="mesh")
        m = m.subdivide()
        m.apply_transform(np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]]))  # y-up -> M
        m.apply_scale(0.1)
        m.apply_translation((0, 0, -m.bounds[0, 2]))  # stand on the floor
        return Model.from_trimesh(m, Material.metallic_roughness((0.8, 0.6, 0.5, 1), 0.0, 0.4))
    m = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    m.apply_translation((0, 0, 0.05))
    return Model.from_trimesh(m, Material.metallic_roughness((0.8, 0.6, 0.5, 1), 0.0, 0.4))


def bench_lighting() -> Lighting:
    hdr = DATA / "hdri" / "polyhaven_1k" / "lebombo_1k.hdr"
    if hdr.is_file():
        env = read_env(hdr)
    else:
        d = equirect_directions(1024, 512)
        env = (0.3 + 0.7 * np.clip(d[..., 2:3], 0, 1) * np.ones(3)).astype(np.float32)
    env = cv2.resize(env, (512, 256), interpolation=cv2.INTER_AREA)
    h, w = env.shape[:2]
    sh = project_sh(env, equirect_directions(w, h), equirect_solid_angles(w, h))
    lights = [Light(np.array([0.5, 0.3, 0.81]) / np.linalg.norm([0.5, 0.3, 0.81]), np.array([1.0, 0.95, 0.9]), 0.01),
              Light(np.array([-0.6, 0.2, 0.77]) / np.linalg.norm([-0.6, 0.2, 0.77]), np.array([0.3, 0.3, 0.35]), 0.05)]
    e = Environment(env, np.ones((h, w), np.float32), np.zeros((h, w), bool))
    return Lighting(sh=sh, lights=lights, env=e)


def orbit_pose(model: Model, i: int) -> Pose:
    """Frame i of the benchmark's camera orbit: round the model once in 120 frames, at 1.6 x
    its diagonal and 0.9 x above its centre."""
    lo, hi = model.bounds_m
    c = (lo + hi) / 2
    size = float(np.linalg.norm(hi - lo))
    a = 2 * np.pi * i / 120
    return Pose.look_at(c + size * np.array([1.6 * np.cos(a), 1.6 * np.sin(a), 0.9]), c)


def run(width: int, height: int, shading: str, frames: int, model: Model, lighting: Lighting, aa: str = "auto") -> dict:
    cam = Camera.from_fov(width, height, 60.0)
    r = Renderer(cam, shading=shading, msaa=4, aa=aa)
    t0 = time.perf_counter()
    r.set_model(model)  # uploads and bakes the per-vertex AO
    r.ctx.finish()
    t_model = time.perf_counter() - t0
    r.set_lighting(lighting)
    redraw = []
    for _ in range(5):  # shadow maps are redrawn only when a light moves; what that costs
        t0 = time.perf_counter()
        r._update_shadows(force=True)
        r.ctx.finish()
        redraw.append(time.perf_counter() - t0)
    parts = {k: [] for k in ("lighting (env+prefilter+shadow maps)", "render+resolve", "read rect", "read full", "frame",
                             "frame cpu")}
    ctx = r.ctx
    for i in range(frames + 5):
        pose = orbit_pose(model, i)
        c0 = time.process_time()
        t0 = time.perf_counter()
        r.set_lighting(lighting)
        ctx.finish()
        t1 = time.perf_counter()
        layer = r.render(pose)
        ctx.finish()
        t2 = time.perf_counter()
        layer.read_rect()
        t3 = time.perf_counter()
        c3 = time.process_time()
        layer.read()
        t4 = time.perf_counter()
        if i >= 5:  # warm-up
            parts["lighting (env+prefilter+shadow maps)"].append(t1 - t0)
            parts["render+resolve"].append(t2 - t1)
            parts["read rect"].append(t3 - t2)
            parts["read full"].append(t4 - t3)
            parts["frame"].append(t3 - t0)
            parts["frame cpu"].append(c3 - c0)
    rect = layer.rect
    r.release()
    out = {k: 1000 * float(np.median(v)) for k, v in parts.items()}
    out["frame+full read"] = out["frame"] + out["read full"]
    out["rect"] = rect
    out["aa"] = r.aa
    out["set_model"] = 1000 * t_model
    out["shadow redraw"] = 1000 * float(np.median(redraw))
    return out


def run_full(width: int, height: int, shading: str, frames: int, model: Model, lighting: Lighting,
             aa: str = "auto", png: str | None = None) -> dict:
    """The complete per-frame render path as the issue defines it (see apps/pipeline.py):
    Renderer.set_lighting + render, the cached floor shadow (FloorShadowCaster.update) and
    Compositor.composite including the read-back of the BGR frame. Medians over ``frames``."""
    from probelit.composite.differential import Compositor
    from probelit.render.floor_shadow import FloorShadowCaster

    cam = Camera.from_fov(width, height, 60.0)
    r = Renderer(cam, shading=shading, msaa=4, aa=aa)
    ctx = r.ctx
    r.set_model(model)
    caster = FloorShadowCaster(ctx)
    caster.set_model(model)
    caster.update(lighting)  # built once; cached while the lighting stays put
    comp = Compositor(cam, ctx)
    rng = np.random.default_rng(0)
    x, y = np.meshgrid(np.linspace(0, 1, width), np.linspace(0, 1, height))
    base = (120 + 60 * np.sin(40 * x) * np.sin(30 * y))[..., None] * np.array([0.8, 1.0, 1.1])
    frame = np.clip(base + rng.normal(0, 4, (height, width, 3)), 0, 255).astype(np.uint8)
    parts = {k: [] for k in ("render", "shadow+composite", "frame", "frame cpu")}
    out = None
    for i in range(frames + 5):
        pose = orbit_pose(model, i)
        c0 = time.process_time()
        t0 = time.perf_counter()
        r.set_lighting(lighting)
        layer = r.render(pose)
        t1 = time.perf_counter()
        shadow = caster.update(lighting)
        out = comp.composite(frame, pose, layer, shadow)  # reads the frame back: implies a sync
        t2 = time.perf_counter()
        c2 = time.process_time()
        if i >= 5:
            parts["render"].append(t1 - t0)
            parts["shadow+composite"].append(t2 - t1)
            parts["frame"].append(t2 - t0)
            parts["frame cpu"].append(c2 - c0)
    if png:
        cv2.imwrite(png, out)
    comp.release()
    caster.release()
    r.release()
    return {**{k: 1000 * float(np.median(v)) for k, v in parts.items()}, "aa": r.aa}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--aa", default="auto", choices=["auto", "msaa", "coverage", "fxaa"],
                    help="edge anti-aliasing for msaa=4 (auto: coverage on llvmpipe, msaa on a GPU)")
    ap.add_argument("--shading", nargs="+", default=["pbr", "seed"], choices=["pbr", "seed"])
    ap.add_argument("--stage", nargs="+", default=["render", "full"], choices=["render", "full"],
                    help="render: the render stage alone; full: the complete per-frame path "
                         "(render + cached floor shadow + composite + BGR read-back)")
    ap.add_argument("--png", default="", help="folder to write the last complete-path composite to")
    args = ap.parse_args()
    model, lighting = bench_model(), bench_lighting()
    print(f"model: {model.n_triangles} triangles; LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS')}; "
          f"{args.frames} frames, medians")
    for shading in args.shading:
        for w, h, target in ((640, 480, 30), (1280, 720, 20)):
            if "full" in args.stage:
                png = os.path.join(args.png, f"full_{shading}_{w}x{h}.png") if args.png else None
                if png:
                    os.makedirs(args.png, exist_ok=True)
                f = run_full(w, h, shading, args.frames, model, lighting, args.aa, png)
                fps = 1000 / f["frame"]
                print(f"{shading:4s} {w}x{h} (aa {f['aa']}): {fps:6.1f} FPS complete path (target {target}: "
                      f"{'met' if fps >= target else 'MISSED'}): render {f['render']:.2f} ms, cached floor "
                      f"shadow + composite + read-back {f['shadow+composite']:.2f} ms, CPU {f['frame cpu']:.2f} ms")
            if "render" not in args.stage:
                continue
            res = run(w, h, shading, args.frames, model, lighting, args.aa)
            fps = 1000 / res["frame"]
            print(f"{shading:4s} {w}x{h} (aa {res['aa']}): {fps:6.1f} FPS render stage (target {target}: "
                  f"{'met' if fps >= target else 'MISSED'}), {1000 / res['frame+full read']:6.1f} FPS with full read-back")
            for k in ("lighting (env+prefilter+shadow maps)", "render+resolve", "read rect", "read full"):
                print(f"      {k:38s} {res[k]:7.2f} ms")
            print(f"      {'CPU time of the frame (all threads)':38s} {res['frame cpu']:7.2f} ms  "
                  f"(/ {os.cpu_count()} cores = {res['frame cpu'] / (os.cpu_count() or 1):.2f} ms: the wall time an idle machine would need at best)")
            print(f"      object rectangle {res['rect']}; set_model (upload + AO bake) {res['set_model']:.0f} ms; "
                  f"shadow-map redraw when a light moves {res['shadow redraw']:.1f} ms (not per frame)")


if __name__ == "__main__":
    main()
