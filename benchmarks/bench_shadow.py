"""Floor-shadow and compositing cost, and the shadow's geometric accuracy.

    .venv/bin/python benchmarks/bench_shadow.py [--repeats 7] [--out /tmp/bench_shadow]

Prints: the cost of one full floor-shadow rebuild with 25 and 64 jittered lights per main light
(a 20k-triangle model, two main lights + 64 ambient directions, 384^2 and 512^2 floor textures,
decimated to 4000 triangles or not; median of ``--repeats``), the per-frame cost of a progressive rebuild step, the per-frame cost of the
cached shadow + composite + read-back at 640x480 and 1280x720, and accuracy figures against
geometry (shadow extent of a cube under a point light, offset under a 35-degree light,
umbra darkness), and the whole pipeline's cost per stage on a synthetic capture. Writes the
composite PNGs for a look to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "src"))

import trimesh  # noqa: E402

from probelit.composite import Compositor  # noqa: E402
from probelit.core.types import Camera, Pose  # noqa: E402
from probelit.lighting.types import Light, Lighting  # noqa: E402
from probelit.render.context import gl_context  # noqa: E402
from probelit.render.floor_shadow import FloorShadowCaster  # noqa: E402


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def room_lighting() -> Lighting:
    sh = np.zeros((9, 3))
    sh[0] = np.array([0.25, 0.27, 0.3]) / np.pi / 0.282095
    sh[2] = 0.3 * sh[0]  # brighter from above
    return Lighting(sh=sh, sh_ambient=sh, lights=[
        Light(unit([0.5, 0.3, 1.0]), [1.2, 1.1, 0.9], 0.02, 0.08),
        Light(unit([-0.6, 0.4, 0.7]), [0.5, 0.5, 0.6], 0.05, 0.15),
    ])


def timed(fn, repeats: int, ctx) -> float:
    """Median wall time of ``fn`` in ms, the GL queue drained each time."""
    fn()
    ctx.finish()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ctx.finish()
        ts.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(ts)


def bench_rebuild(ctx, tris, repeats: int) -> None:
    L = room_lighting()
    print(f"full floor-shadow rebuild, {len(tris)}-triangle model, 2 main lights + 64 ambient directions:")
    for res, max_tris in ((384, 4000), (384, None), (512, None)):
        cast = f"decimated to {max_tris}" if max_tris else "all triangles"
        for grid in (5, 8):
            c = FloorShadowCaster(ctx, light_grid=grid, ambient_grid=8, resolution=res, max_triangles=max_tris)
            c.set_model(tris)
            s = c.build(L)
            ms = timed(lambda: c.build(L), repeats, ctx)
            line = (f"  {res}^2 texels, {cast:>16}, {grid * grid:2d} jittered lights per light "
                    f"({s.n_samples:3d} samples): {ms:7.1f} ms")
            if max_tris:
                c2 = FloorShadowCaster(ctx, light_grid=grid, ambient_grid=8, resolution=res,
                                       max_triangles=max_tris, lights_per_frame=8)
                c2.set_model(tris)
                c2.update(L)
                L2 = room_lighting()
                L2.lights[0] = Light(unit([-0.2, 0.6, 1.0]), [1.2, 1.1, 0.9], 0.02, 0.08)
                steps, frames = [], 0
                for k in range(2):  # two rebuilds, to L2 and back to L
                    target, before = (L2, L)[k % 2], c2.rebuilds
                    while c2.rebuilds == before:
                        t0 = time.perf_counter()
                        c2.update(target)
                        ctx.finish()
                        steps.append(1e3 * (time.perf_counter() - t0))
                        frames += 1
                line += (f"; progressive, 8 samples a frame: median {statistics.median(steps):5.1f} ms, "
                         f"max {max(steps):5.1f} ms a frame, {frames // 2} frames a rebuild")
                c2.release()
            print(line)
            c.release()


def bench_composite(ctx, model_tris, repeats: int, out_dir: str | None) -> None:
    from probelit.render.model import Model
    from probelit.render.renderer import Renderer

    L = room_lighting()
    mesh = trimesh.Trimesh(model_tris.reshape(-1, 3), np.arange(len(model_tris) * 3).reshape(-1, 3), process=True)
    model = Model.from_trimesh(mesh)
    caster = FloorShadowCaster(ctx)
    caster.set_model(model)
    caster.update(L)
    print("per frame, cached shadow + composite (upload, shade, read-back) with a rendered object layer:")
    for w, h in ((640, 480), (1280, 720)):
        cam = Camera.from_fov(w, h, 60)
        pose = Pose.look_at([0.3, -0.35, 0.3], [0, 0, 0.03])
        r = Renderer(cam, msaa=4, shadow_size=512)
        r.set_model(model)
        r.set_lighting(L)
        layer = r.render(pose)
        comp = Compositor(cam, ctx)
        rng = np.random.default_rng(0)
        x, y = np.meshgrid(np.linspace(0, 1, w), np.linspace(0, 1, h))
        base = (120 + 60 * np.sin(40 * x) * np.sin(30 * y))[..., None] * np.array([0.8, 1.0, 1.1])
        frame = np.clip(base + rng.normal(0, 4, (h, w, 3)), 0, 255).astype(np.uint8)

        def step():
            s = caster.update(L)
            comp.composite(frame, pose, layer, s)

        ms = timed(step, repeats * 2, ctx)
        print(f"  {w}x{h}: {ms:6.1f} ms  ({1e3 / ms:5.1f} frames/s for this stage)")
        if out_dir:
            import cv2

            os.makedirs(out_dir, exist_ok=True)
            out = comp.composite(frame, pose, layer, caster.update(L))
            cv2.imwrite(os.path.join(out_dir, f"composite_{w}x{h}.png"), out)
        comp.release()
        r.release()
    caster.release()


def accuracy(ctx) -> None:
    side, lift = 0.08, 0.004
    box = trimesh.creation.box((side, side, side))
    box.apply_translation((0, 0, side / 2 + lift))
    c = FloorShadowCaster(ctx, ambient_grid=0)
    c.set_model(box.triangles)
    zero = np.zeros((9, 3))
    s = c.build(Lighting(sh=zero, sh_ambient=zero, lights=[Light([0, 0, 1], [1, 1, 1], 0.0, 0.0)]))
    xs, ys = s.texel_centers_m()
    r = s.read()[..., 0]
    row = r[int(np.argmin(np.abs(ys)))]
    dark = xs[row < 0.5]
    width = dark.max() - dark.min() + s.texel_m
    print("accuracy against geometry (cube side 80 mm):")
    print(f"  point light overhead: shadow width {1e3 * width:.2f} mm vs 80.00 mm "
          f"({abs(width - side) / s.texel_m:.2f} texels off, texel {1e3 * s.texel_m:.3f} mm); "
          f"umbra ratio {r[r < 0.5].max():.4f} (truth 0)")
    el = np.radians(35.0)
    lift = 0.06
    box = trimesh.creation.box((side, side, side))
    box.apply_translation((0, 0, side / 2 + lift))
    c.set_model(box.triangles)
    e1, e2 = 0.7, 0.9 * np.sin(el)
    s = c.build(Lighting(sh=zero, sh_ambient=zero, lights=[Light([0, 0, 1], [0.7] * 3, 0.0, 0.0),
                                                          Light([0, np.cos(el), np.sin(el)], [0.9] * 3, 0.0, 0.0)]))
    r = s.read()[..., 0]
    xs, ys = s.texel_centers_m()
    X, Y = np.meshgrid(xs, ys)
    m = np.abs(r - e1 / (e1 + e2)) < 1e-3
    truth = -(lift + side / 2) / np.tan(el)
    print(f"  35-degree light: shadow centre y {1e3 * Y[m].mean():.2f} mm vs h/tan(el) {1e3 * truth:.2f} mm; "
          f"its darkness {r[m].mean():.4f} vs E1/(E1+E2) {e1 / (e1 + e2):.4f}")
    c.release()


def bench_pipeline(n: int) -> None:
    """ARPipeline.process per stage on a synthetic 640x480 capture (static camera, so the
    cached shadow and renderer lighting are reused after the first frame)."""
    from probelit.apps.pipeline import ARPipeline
    from probelit.render.model import Model
    from probelit.synth import default_camera, default_rig, orbit_pose, static_sequence

    cam, rig = default_camera(), default_rig()
    frames = [f.image_bgr for f in static_sequence(n, orbit_pose(0.45, 50, -110), supersample=1)]
    sphere = trimesh.creation.icosphere(5, 0.03)
    sphere.apply_translation((0, 0, 0.03))
    pipe = ARPipeline(cam, rig, Model.from_trimesh(sphere))
    rows = []
    for f in frames:
        t0 = time.perf_counter()
        _, info = pipe.process(f)
        rows.append(dict(info.timings_ms, total=1e3 * (time.perf_counter() - t0)))
    later = rows[1:] or rows
    keys = list(rows[0])
    print(f"whole pipeline per frame, 640x480 synthetic capture, 20k-triangle sphere ({n} frames):")
    print("  first frame: " + ", ".join(f"{k} {rows[0][k]:.0f}" for k in keys) + " ms")
    print("  later (median): " + ", ".join(f"{k} {statistics.median(r[k] for r in later):.0f}" for k in keys)
          + " ms")
    pipe.release()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", default="/tmp/bench_shadow", help="folder for the composite PNGs ('' for none)")
    ap.add_argument("--pipeline-frames", type=int, default=6, help="frames for the whole-pipeline timing (0: skip)")
    args = ap.parse_args()
    ctx = gl_context()
    print(f"GL: {ctx.info['GL_RENDERER']}")
    sphere = trimesh.creation.icosphere(5, 0.05)  # 20480 triangles
    sphere.apply_translation((0, 0, 0.05))
    tris = np.asarray(sphere.triangles, np.float32)
    bench_rebuild(ctx, tris, args.repeats)
    bench_composite(ctx, tris, args.repeats, args.out or None)
    accuracy(ctx)
    if args.pipeline_frames > 0:
        bench_pipeline(args.pipeline_frames)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
