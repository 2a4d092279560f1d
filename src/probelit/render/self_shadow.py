"""Soft self-shadows: one orthographic shadow map per main light, in a 2 x 2 depth atlas.

Each map's orthographic projection is fitted to the model's bounding sphere along the light
direction (depth range 2 rho). The fragment shader (shading_common.glsl, ``shadow_factor``)
does PCSS for the strongest light: a blocker search on the raw depth, then hardware-compared
PCF over a disc whose radius is the penumbra of a light of the light's angular radius; a
weaker shadowed light gets the PCF alone, with the penumbra of an occluder at half the search
distance (``shadow_factor_pcf``; Renderer's ``pcss_lights``). Bias: slope-scaled polygon
offset when drawing, plus a normal offset of 1.5 texels at look-up.

A wide light's map is coarser (:func:`shadow_map_level`): its penumbrae span many texels,
and the few PCF taps, each a bilinear look-up, then cover the disc instead of showing as noise.
"""

from __future__ import annotations

import moderngl
import numpy as np

from probelit.render.camera import gl_bytes

MAX_LIGHTS = 4


def ortho_light_matrix(direction_m: np.ndarray, center_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, float]:
    """(4, 4) float64 M -> clip of an orthographic view looking along -direction (from the
    light) at a sphere (centre, radius in metres), and the depth range in metres."""
    d = np.asarray(direction_m, np.float64)
    z = d / np.linalg.norm(d)  # GL eye looks down -z, so +z points back at the light
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rho = max(float(radius_m), 1e-6)
    eye = np.asarray(center_m, np.float64) + z * 2.0 * rho
    V = np.eye(4)
    V[:3, :3] = np.stack([x, y, z])
    V[:3, 3] = -V[:3, :3] @ eye
    near, far = rho * 0.999, 3.0 * rho * 1.001
    P = np.diag([1.0 / rho, 1.0 / rho, -2.0 / (far - near), 1.0])
    P[2, 3] = -(far + near) / (far - near)
    return P @ V, far - near


PCF_FINE_TEXELS = 6.0  # typical penumbra radius (texels) up to which a light gets the full map


def shadow_map_level(extent_rad: float, tile: int) -> int:
    """How many halvings (0, 1 or 2) of the ``tile``-texel map a light of angular radius
    ``extent_rad`` gets: its typical penumbra, from an occluder half the fitted sphere's depth
    away (0.5 * tile * tan(extent) texels of the full map), brought to about PCF_FINE_TEXELS."""
    typical = 0.5 * tile * np.tan(max(float(extent_rad), 0.0))
    if typical <= PCF_FINE_TEXELS:
        return 0
    return int(np.clip(np.floor(np.log2(typical / PCF_FINE_TEXELS)), 0, 2))


class ShadowMaps:
    """Depth atlas of up to four lights' shadow maps, each ``tile`` x ``tile`` texels."""

    def __init__(self, ctx: moderngl.Context, depth_program: moderngl.Program, tile: int = 1024) -> None:
        self.ctx, self.prog, self.tile = ctx, depth_program, int(tile)
        self.atlas = ctx.depth_texture((2 * self.tile, 2 * self.tile))
        self.atlas.repeat_x = self.atlas.repeat_y = False
        # Two views of one texture: hardware compare for PCF, raw depth for the blocker search.
        self.compare = ctx.sampler(texture=self.atlas, filter=(moderngl.LINEAR, moderngl.LINEAR),
                                   compare_func="<=", repeat_x=False, repeat_y=False)
        self.raw = ctx.sampler(texture=self.atlas, filter=(moderngl.NEAREST, moderngl.NEAREST),
                               compare_func="", repeat_x=False, repeat_y=False)
        self.fbo = ctx.framebuffer(depth_attachment=self.atlas)
        self.n_lights = 0
        self.light_vp = np.zeros((MAX_LIGHTS, 4, 4), np.float32)
        self.tiles = np.zeros((MAX_LIGHTS, 4), np.float32)
        self.depth_range = np.ones(MAX_LIGHTS, np.float32)
        self.texel_m = np.ones(MAX_LIGHTS, np.float32)

    def update(self, vaos: list[moderngl.VertexArray], directions: list[np.ndarray],
               center_m: np.ndarray, radius_m: float, levels=None) -> None:
        """Render the model's depth (``vaos`` built on the depth program) for each light, light
        i's map ``tile >> levels[i]`` texels wide in the corner of its atlas slot."""
        ctx = self.ctx
        self.n_lights = min(len(directions), MAX_LIGHTS)
        self.fbo.use()
        self.fbo.viewport = (0, 0, 2 * self.tile, 2 * self.tile)
        self.fbo.clear(depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        ctx.polygon_offset = (2.0, 4.0)
        for i in range(self.n_lights):
            vp, rng = ortho_light_matrix(directions[i], center_m, radius_m)
            ox, oy = (i % 2) * self.tile, (i // 2) * self.tile
            size = self.tile >> (int(levels[i]) if levels is not None else 0)
            self.fbo.viewport = (ox, oy, size, size)
            self.prog["u_mvp"].write(gl_bytes(vp))
            for vao in vaos:
                vao.render(moderngl.TRIANGLES)
            self.light_vp[i] = vp
            scale = size / (2 * self.tile)
            self.tiles[i] = (ox / (2 * self.tile), oy / (2 * self.tile), scale, scale)
            self.depth_range[i] = rng
            self.texel_m[i] = 2.0 * radius_m / size
        ctx.polygon_offset = (0.0, 0.0)
        self.fbo.viewport = (0, 0, 2 * self.tile, 2 * self.tile)

    def bind(self, prog: moderngl.Program, compare_unit: int, raw_unit: int) -> None:
        """Set the shading program's shadow uniforms and bind the two samplers."""
        self.compare.use(compare_unit)
        self.raw.use(raw_unit)
        values = {"u_shadow": compare_unit, "u_shadow_depth": raw_unit}
        data = {"u_light_vp": np.ascontiguousarray(self.light_vp.transpose(0, 2, 1)).tobytes(),
                "u_light_tile": self.tiles.tobytes(), "u_light_depth_range": self.depth_range.tobytes(),
                "u_light_texel_m": self.texel_m.tobytes()}
        for name, v in values.items():
            if name in prog:  # the compiler drops unused uniforms
                prog[name] = v
        for name, b in data.items():
            if name in prog:
                u = prog[name]
                size = u.array_length * u.dimension * 4
                u.write(b[:size])

    def release(self) -> None:
        for obj in (self.compare, self.raw, self.fbo, self.atlas):
            obj.release()
