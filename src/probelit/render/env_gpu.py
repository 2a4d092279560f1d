"""The environment on the GPU: equirect upload, cube map, GGX prefilter and DFG table.

Cube maps are sampled with directions in the marker frame M: GL face +X looks along M +X,
-X along M -X, +Y along M +Y, -Y along M -Y, +Z (up, the zenith) along M +Z, -Z along M -Z.

Per lighting change (cheap enough for every frame on llvmpipe at the default sizes):
1. the equirect map is area-resized on the CPU to 4S x 2S and uploaded (RGB32F);
2. it is drawn into a source cube of face size S (the main lights' cones replaced by the
   ambient SH radiance, so the lights' highlights come only from the direct term), whose mip
   chain is built, and in the same pass into mip 0 of the specular cube;
3. a specular cube of face size S with ``levels`` mips is filled: mip k holds the GGX
   prefiltered radiance for roughness k / (levels - 1) (mip 0: the mirror image), from
   ``samples`` importance samples with filtered importance sampling.
The DFG table (64 x 64, RG16F) is computed once per context.
"""

from __future__ import annotations

import math

import cv2
import moderngl
import numpy as np

from probelit.core.sh import SH_BAND_FACTORS
from probelit.render.context import attach_cube_layers, can_copy_images, copy_atlas_to_cube, program

MAX_LIGHTS = 4


def ggx_samples(roughness: float, n: int, source_size: int) -> np.ndarray:
    """(m, 4) float32 prefilter samples for N = V: L in the tangent frame (z = N) and the
    source-cube mip that filtered importance sampling reads (m <= n: samples below the
    horizon dropped). Hammersley points, GGX half vectors, alpha = roughness^2."""
    alpha = max(float(roughness), 1e-3) ** 2
    i = np.arange(n)
    bits = i.astype(np.uint32)
    bits = ((bits << 16) | (bits >> 16)) & 0xFFFFFFFF
    bits = ((bits & 0x55555555) << 1) | ((bits & 0xAAAAAAAA) >> 1)
    bits = ((bits & 0x33333333) << 2) | ((bits & 0xCCCCCCCC) >> 2)
    bits = ((bits & 0x0F0F0F0F) << 4) | ((bits & 0xF0F0F0F0) >> 4)
    bits = ((bits & 0x00FF00FF) << 8) | ((bits & 0xFF00FF00) >> 8)
    xi1, xi2 = i / n, bits.astype(np.float64) * 2.3283064365386963e-10
    phi = 2 * np.pi * xi1
    cos_t = np.sqrt((1 - xi2) / (1 + (alpha**2 - 1) * xi2))
    sin_t = np.sqrt(1 - cos_t**2)
    H = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], 1)
    L = 2 * H[:, 2:3] * H - np.array([0.0, 0.0, 1.0])
    keep = L[:, 2] > 0
    d = cos_t**2 * (alpha**2 - 1) + 1
    pdf = alpha**2 / (np.pi * d * d) * 0.25  # D NdotH / (4 VdotH) with V = N
    omega_s = 1.0 / (n * pdf + 1e-6)
    omega_p = 4 * np.pi / (6 * source_size**2)
    lod = np.maximum(0.5 * np.log2(omega_s / omega_p) + 1.0, 0.0)
    return np.c_[L, lod][keep].astype(np.float32)


def light_extent_rad(light) -> float:
    """Angular radius of a light's region: ``extent_rad`` or, when 0, from its solid angle."""
    ext = float(getattr(light, "extent_rad", 0.0) or 0.0)
    if ext <= 0.0:
        omega = float(max(light.solid_angle, 0.0))
        ext = math.acos(max(-1.0, 1.0 - omega / (2 * math.pi)))
    return ext


def ambient_sh(lighting) -> np.ndarray:
    """(9, 3) radiance SH of the environment without the main lights.

    ``Lighting.sh_ambient`` when given; else ``Lighting.sh`` minus each light as a delta of
    integrated radiance ``color`` (L_lm -= color Y_lm(direction))."""
    from probelit.core.sh import sh_basis

    if lighting.sh_ambient is not None:
        return np.asarray(lighting.sh_ambient, np.float32).reshape(9, 3)
    sh = np.asarray(lighting.sh, np.float32).reshape(9, 3).copy()
    for light in lighting.lights:
        sh -= sh_basis(light.direction.astype(np.float32))[:, None] * light.color.astype(np.float32)[None, :]
    return sh


def irradiance_sh(sh_radiance: np.ndarray) -> np.ndarray:
    """(9, 3) coefficients whose SH reconstruction is the irradiance E(n) (band factors applied)."""
    return (np.asarray(sh_radiance, np.float32).reshape(9, 3) * SH_BAND_FACTORS[:, None]).astype(np.float32)


class EnvironmentGPU:
    """Source and prefiltered specular cube maps plus the DFG table, on one context."""

    def __init__(self, ctx: moderngl.Context, *, size: int = 64, levels: int = 5, samples: int = 24) -> None:
        self.ctx, self.size, self.levels, self.samples = ctx, int(size), int(levels), int(samples)
        self._tri = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
        self._mip = program(ctx, "fullscreen.vert.glsl", "env_mip.frag.glsl", "cube_layers.geom.glsl")
        self._vao_mip = ctx.vertex_array(self._mip, [(self._tri, "2f", "in_pos")])
        S = self.size
        self.source = ctx.texture_cube((S, S), 4, dtype="f2")
        self.source.build_mipmaps()
        self.source.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self.specular = ctx.texture_cube((S, S), 4, dtype="f2")
        self.specular.build_mipmaps(0, self.levels - 1)
        self.specular.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        ctx.enable_direct(0x884F)  # GL_TEXTURE_CUBE_MAP_SEAMLESS: filter across face edges
        self._n_source_levels = S.bit_length()  # S, S/2, ..., 1
        # One FBO per mip size; its own 2-D texture only sets the viewport size.
        self._mip_fbos = [None] + [ctx.framebuffer([ctx.texture((max(1, S >> k),) * 2, 4, dtype="f2")])
                                   for k in range(1, self._n_source_levels)]
        self._equirect: moderngl.Texture | None = None
        self.dfg = dfg_lut(ctx)
        # One pass per specular level k: level 0 draws the equirect into the source cube and the
        # specular cube's mirror level at once; level k >= 1 prefilters for roughness
        # k / (levels - 1), its samples compiled into its own program. All six faces of a level
        # in one draw: per-draw and per-FBO-change costs dominate on llvmpipe at these sizes.
        # Levels with faces of 16 texels or more are drawn into a 2-D atlas (the faces side by
        # side) and copied into the cube, where GL can copy images: a layered draw puts all
        # six faces in the same 64 x 64 tile's bins, which llvmpipe rasterises on one thread.
        atlas_ok = can_copy_images(ctx)
        self._passes = []
        for k in range(self.levels):
            s = max(1, S >> k)
            atlas = atlas_ok and s >= 16
            shader, defines = ("env_to_cube.frag.glsl", {}) if k == 0 else \
                ("prefilter.frag.glsl", self._prefilter_defines(k))
            geometry = None if atlas else "cube_layers.geom.glsl"
            prog = program(ctx, "fullscreen.vert.glsl", shader, geometry, ATLAS=int(atlas), **defines)
            n_targets = 1 if atlas or k > 0 else 2  # layered level 0: source and specular at once
            tex = [ctx.texture((6 * s if atlas else s, s), 4, dtype="f2") for _ in range(n_targets)]
            self._passes.append({"prog": prog, "vao": ctx.vertex_array(prog, [(self._tri, "2f", "in_pos")]),
                                 "fbo": ctx.framebuffer(tex), "tex": tex, "atlas": tex[0] if atlas else None})

    def _prefilter_defines(self, k: int) -> dict:
        """Shader defines of level k's prefilter: its GGX samples as constants."""
        smp = ggx_samples(k / (self.levels - 1), min(self.samples, 64), self.size)
        consts = ", ".join("vec4(" + ", ".join(f"{v:.8g}" for v in row) + ")" for row in smp)
        return {"N_SAMPLES": len(smp), "SAMPLES": f"vec4[{len(smp)}]({consts})"}

    @property
    def max_lod(self) -> float:
        """Mip index of roughness 1 in :attr:`specular`."""
        return float(self.levels - 1)

    def update(self, equirect: np.ndarray, lights=(), sh_ambient_radiance: np.ndarray | None = None) -> None:
        """Upload ``equirect`` (H, W, 3) float linear, in M) and rebuild both cubes."""
        S = self.size
        env = np.asarray(equirect, np.float32)
        if env.shape[:2] != (2 * S, 4 * S):
            env = cv2.resize(env, (4 * S, 2 * S), interpolation=cv2.INTER_AREA)
        # The cubes are half floats: keep the radiance finite and within their range.
        env = np.ascontiguousarray(np.clip(np.nan_to_num(env[..., :3], nan=0.0, posinf=6e4), 0.0, 6e4))
        if self._equirect is None:
            self._equirect = self.ctx.texture((4 * S, 2 * S), 3, dtype="f4")
            self._equirect.repeat_y = False
            self._equirect.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self._equirect.write(env.tobytes())
        cones = np.zeros((MAX_LIGHTS, 4), np.float32)
        cones[:, 3] = 2.0  # never inside
        lights = list(lights)[:MAX_LIGHTS] if sh_ambient_radiance is not None else []
        for i, light in enumerate(lights):
            cones[i, :3] = light.direction / np.linalg.norm(light.direction)
            cones[i, 3] = math.cos(light_extent_rad(light))
        sh_amb = np.zeros((9, 3), np.float32) if sh_ambient_radiance is None else np.asarray(sh_ambient_radiance, np.float32)
        p = self._passes[0]["prog"]
        p["u_equirect"] = 0
        p["u_size"] = float(S)
        p["u_light_cone"].write(cones.tobytes())
        p["u_sh_ambient"].write(sh_amb.tobytes())
        self._equirect.use(0)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        self._draw_level(0, (self.source, self.specular))
        self._source_mips()
        self._prefilter_all()

    def _source_mips(self) -> None:
        """The source cube's mip chain (as build_mipmaps: 2 x 2 box averages), one layered
        draw per level instead of Mesa's one blit per face and level."""
        p = self._mip
        p["u_source"] = 0
        self.source.use(0)
        # Nearest mip selection while a level is written: only level k - 1 is read.
        self.source.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
        for k in range(1, self._n_source_levels):
            attach_cube_layers(self._mip_fbos[k], self.source, k)
            p["u_size"] = float(max(1, self.size >> k))
            p["u_lod"] = float(k)
            self._vao_mip.render(moderngl.TRIANGLES)
        self.source.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)

    def _prefilter_all(self) -> None:
        self.source.use(0)
        for k in range(1, self.levels):  # mip 0 was written with the source cube
            p = self._passes[k]["prog"]
            p["u_source"] = 0
            p["u_size"] = float(max(1, self.size >> k))
            self._draw_level(k, (self.specular,))

    def _draw_level(self, k: int, cubes) -> None:
        """Run level k's pass (uniforms set) into mip k of each of ``cubes``."""
        pas, s = self._passes[k], max(1, self.size >> k)
        if pas["atlas"] is not None:
            pas["fbo"].use()
            pas["vao"].render(moderngl.TRIANGLES)
            for cube in cubes:
                copy_atlas_to_cube(pas["atlas"], cube, k, s)
        else:
            for i, cube in enumerate(cubes):
                attach_cube_layers(pas["fbo"], cube, k, attachment=i)
            pas["vao"].render(moderngl.TRIANGLES)

    def release(self) -> None:
        passes = [o for pas in self._passes for o in (pas["vao"], pas["prog"], pas["fbo"], *pas["tex"])]
        for obj in [self.source, self.specular, self._equirect, self._tri, *passes,
                    self._vao_mip, self._mip, *self._mip_fbos[1:]]:
            if obj is not None:
                obj.release()


_DFG: dict[int, moderngl.Texture] = {}


def dfg_lut(ctx: moderngl.Context, size: int = 64, samples: int = 256) -> moderngl.Texture:
    """The split-sum DFG table (size x size RG16F; x = NdotV, y = roughness), once per context."""
    key = id(ctx)
    if key not in _DFG:
        prog = program(ctx, "fullscreen.vert.glsl", "dfg.frag.glsl")
        tri = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
        vao = ctx.vertex_array(prog, [(tri, "2f", "in_pos")])
        tex = ctx.texture((size, size), 2, dtype="f2")
        tex.repeat_x = tex.repeat_y = False
        fbo = ctx.framebuffer([tex])
        fbo.use()
        prog["u_samples"] = samples
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        vao.render(moderngl.TRIANGLES)
        for obj in (fbo, vao, tri, prog):
            obj.release()
        _DFG[key] = tex
    return _DFG[key]
