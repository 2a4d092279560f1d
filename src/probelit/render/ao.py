"""Ambient occlusion baked per vertex on the GPU at load.

For ``n_directions`` directions spread evenly over the sphere, the model's depth is drawn in an
orthographic view along that direction; every vertex then tests (in a point-drawing pass,
additive blending) whether an occluder lies within ``radius_m`` towards that direction. The
floor z = 0 occludes too: a downward direction is blocked when the floor is nearer than
``radius_m`` (contact darkening), so points near the floor darken and points high above it do
not. AO = sum(cos * open) / sum(cos) over the directions on the normal's side, in [0, 1].
"""

from __future__ import annotations

import moderngl
import numpy as np

from probelit.render.camera import gl_bytes
from probelit.render.context import program
from probelit.render.self_shadow import ortho_light_matrix


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) float64 unit directions spread evenly over the sphere."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(np.maximum(0.0, 1 - z * z))
    phi = np.pi * (3 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def bake_vertex_ao(ctx: moderngl.Context, model, *, n_directions: int = 64, map_size: int = 256,
                   radius_m: float | None = None, floor: bool = True) -> list[np.ndarray]:
    """Per-vertex AO (list of (N_part,) float32 in [0, 1], one per part) for ``model`` (in M).

    ``radius_m`` defaults to 0.3 x the model's bounding-box diagonal.
    """
    positions = np.concatenate([p.positions_m for p in model.parts]).astype(np.float32)
    normals = np.concatenate([p.normals for p in model.parts]).astype(np.float32)
    lo, hi = model.bounds_m
    center, rho = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2) * 1.02 + 1e-6
    radius = 0.6 * rho if radius_m is None else float(radius_m)
    n_vert = len(positions)
    width = 1024
    height = (n_vert + width - 1) // width

    depth_prog = program(ctx, "depth.vert.glsl", "depth.frag.glsl")
    bake_prog = program(ctx, "ao_bake.vert.glsl", "ao_bake.frag.glsl")
    vbo_p = ctx.buffer(positions.tobytes())
    vbo_n = ctx.buffer(normals.tobytes())
    tri = ctx.buffer(np.concatenate([p.indices.astype(np.uint32) + off for p, off in
                                     zip(model.parts, np.cumsum([0] + [len(p.positions_m) for p in model.parts])[:-1])]).tobytes())
    depth_vao = ctx.vertex_array(depth_prog, [(vbo_p, "3f", "in_pos")], index_buffer=tri)
    bake_vao = ctx.vertex_array(bake_prog, [(vbo_p, "3f", "in_pos"), (vbo_n, "3f", "in_normal")])
    depth = ctx.depth_texture((map_size, map_size))
    depth.repeat_x = depth.repeat_y = False
    depth.compare_func = ""
    depth.filter = (moderngl.LINEAR, moderngl.LINEAR)
    depth_fbo = ctx.framebuffer(depth_attachment=depth)
    acc = ctx.texture((width, height), 4, dtype="f4")
    acc_fbo = ctx.framebuffer([acc])
    acc_fbo.clear(0.0, 0.0, 0.0, 0.0)

    bake_prog["u_depth"] = 0
    bake_prog["u_texel_m"] = 2 * rho / map_size
    bake_prog["u_radius"] = radius
    bake_prog["u_floor"] = 1.0 if floor else 0.0
    bake_prog["u_width"] = width
    bake_prog["u_target_size"] = (float(width), float(height))
    for d in fibonacci_sphere(n_directions):
        vp, rng = ortho_light_matrix(d, center, rho)
        depth_fbo.use()
        depth_fbo.clear(depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.BLEND)
        depth_prog["u_mvp"].write(gl_bytes(vp))
        depth_vao.render(moderngl.TRIANGLES)
        acc_fbo.use()
        ctx.disable(moderngl.DEPTH_TEST)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        depth.use(0)
        bake_prog["u_vp"].write(gl_bytes(vp))
        bake_prog["u_dir"] = tuple(float(x) for x in d)
        bake_prog["u_range"] = rng
        bake_vao.render(moderngl.POINTS, vertices=n_vert)
    ctx.disable(moderngl.BLEND)
    ctx.blend_func = moderngl.DEFAULT_BLENDING
    res = np.frombuffer(acc.read(), np.float32).reshape(height, width, 4)[..., :2].reshape(-1, 2)[:n_vert]
    ao = np.where(res[:, 1] > 1e-6, res[:, 0] / np.maximum(res[:, 1], 1e-6), 1.0).astype(np.float32)
    for obj in (acc_fbo, acc, depth_fbo, depth, bake_vao, depth_vao, tri, vbo_n, vbo_p, bake_prog, depth_prog):
        obj.release()
    out, k = [], 0
    for p in model.parts:
        out.append(np.clip(ao[k:k + len(p.positions_m)], 0.0, 1.0))
        k += len(p.positions_m)
    return out
