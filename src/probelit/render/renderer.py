"""The real-time renderer: the virtual object, lit by the recovered room light, as a layer.

``Renderer(camera).set_model(model)``, ``.set_lighting(lighting)``, then ``.render(pose)``
returns an :class:`ObjectLayer`: premultiplied linear RGB in camera units (the lighting's
units; 1.0 = sensor clip) with alpha = coverage, resolved from MSAA, at the camera's size,
row 0 = the top image row (see :mod:`probelit.render.camera`). The compositing stage applies
the camera response afterwards.

Per frame: a depth pre-pass where the model's depth complexity makes it pay (see
``depth_prepass``), one shaded pass of the model into an RGBA16F target (multisampled on a
GPU, resolved by a blit; on llvmpipe, where a multisampled shaded pass costs about twice a
one-sample one, a one-sample shaded pass plus a multisampled coverage-only pass, resolved
together by the compositor as it composites: see ``aa`` and :class:`ObjectLayer`), all of it
only inside the object's rectangle, and, for a camera with distortion,
a distortion pass (rendered undistorted, then warped with a map computed once). Per lighting
change: the environment cubes are rebuilt (:mod:`probelit.render.env_gpu`) and the lights'
shadow maps redrawn when a light moved more than SHADOW_REDRAW_DEG
(:mod:`probelit.render.self_shadow`). Per model: buffers, textures and the
baked per-vertex AO (:mod:`probelit.render.ao`).

Shading ``pbr`` (default): GGX split sum + SH9 diffuse + shadowed main lights; ``seed``: the
original system's Phong-style model (see the .frag.glsl files for the formulas).
Energy: the diffuse SH is the ambient SH (lights taken out), and the specular environment has
the lights' cones replaced by the ambient SH radiance, so no light is counted twice.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import moderngl
import numpy as np

from probelit.core.envmap import equirect_directions
from probelit.core.errors import ProbelitError
from probelit.core.sh import sh_radiance
from probelit.core.types import Camera, Pose
from probelit.render.ao import bake_vertex_ao
from probelit.render.camera import gl_bytes, gl_projection, gl_view
from probelit.render.context import gl_context, program
from probelit.render.env_gpu import MAX_LIGHTS, EnvironmentGPU, ambient_sh, irradiance_sh, light_extent_rad
from probelit.render.model import Material, Model
from probelit.render.self_shadow import ShadowMaps, shadow_map_level

SHADINGS = ("pbr", "seed")
AA_MODES = ("auto", "msaa", "coverage", "fxaa")
# Texture units.
_U_SPECULAR, _U_DFG, _U_SHADOW, _U_SHADOW_RAW, _U_BASE, _U_MR = range(6)
_FLOATS_PER_VERTEX = 13  # position 3, normal 3, uv 2, ao 1, colour 4


@dataclass
class ObjectLayer:
    """The rendered object for one frame.

    ``texture``: RGBA16F, premultiplied linear RGB in camera units, alpha = coverage, camera
    width x height, texture row 0 = top image row. ``depth``: the resolved depth texture (of the
    undistorted render; None when the camera has distortion and no resolve depth exists).
    ``rect``: (x0, y0, x1, y1) pixel bounds (exclusive end) that hold the whole object, or None
    when it is off-screen.

    ``coverage`` (aa = 'coverage' without lens distortion): the layer is not resolved yet.
    ``texture`` is then the one-sample shaded pass (alpha 1 where a pixel's centre is covered)
    and ``coverage`` the model's multisampled coverage (R8, ``coverage.samples`` a pixel); the
    layer is their resolve (``coverage_resolve.glsl``), which the compositor does as it
    composites (a pass over the object's rectangle saved), and :meth:`resolved`, :meth:`read`
    and :meth:`read_rect` otherwise.
    """

    texture: moderngl.Texture
    depth: moderngl.Texture | None
    rect: tuple[int, int, int, int] | None
    _fbo: moderngl.Framebuffer
    coverage: moderngl.Texture | None = None
    _resolve: Callable[[], tuple[moderngl.Texture, moderngl.Framebuffer]] | None = field(default=None, repr=False)

    @property
    def size(self) -> tuple[int, int]:
        return self.texture.size

    def resolved(self) -> ObjectLayer:
        """This layer with ``texture`` the resolved premultiplied RGBA (itself when it has no
        ``coverage``); runs the resolve pass once."""
        if self.coverage is None:
            return self
        tex, fbo = self._resolve()
        self.texture, self._fbo, self.coverage, self._resolve = tex, fbo, None, None
        return self

    def read(self) -> np.ndarray:
        """(H, W, 4) float32: premultiplied RGB + coverage, row 0 = top of the image."""
        self.resolved()
        w, h = self.texture.size
        data = self._fbo.read(viewport=(0, 0, w, h), components=4, dtype="f4")
        return np.frombuffer(data, np.float32).reshape(h, w, 4)

    def read_rect(self) -> tuple[np.ndarray, tuple[int, int]]:
        """Only the object's bounding rectangle: ((h, w, 4) float32, (x0, y0)); cheaper than
        :meth:`read`. An empty (0, 0, 4) array when the object is off-screen."""
        if self.rect is None:
            return np.zeros((0, 0, 4), np.float32), (0, 0)
        self.resolved()
        x0, y0, x1, y1 = self.rect
        data = self._fbo.read(viewport=(x0, y0, x1 - x0, y1 - y0), components=4, dtype="f4")
        return np.frombuffer(data, np.float32).reshape(y1 - y0, x1 - x0, 4), (x0, y0)


class _PartGPU:
    """Buffers and textures of one mesh part."""

    def __init__(self, ctx: moderngl.Context, part, ao: np.ndarray | None) -> None:
        n = len(part.positions_m)
        data = np.zeros((n, _FLOATS_PER_VERTEX), np.float32)
        data[:, 0:3] = part.positions_m
        data[:, 3:6] = part.normals
        if part.uvs is not None:
            data[:, 6] = part.uvs[:, 0]
            data[:, 7] = 1.0 - part.uvs[:, 1]  # textures are stored with row 0 = image top
        data[:, 8] = 1.0 if ao is None else ao
        data[:, 9:13] = 1.0 if part.colors is None else part.colors
        self.vbo = ctx.buffer(data.tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(part.indices, np.uint32).tobytes())
        self.material: Material = part.material
        self.closed = part.closed  # back faces may be culled
        self.base_tex = _texture(ctx, part.material.base_color_texture, 4) if part.uvs is not None else None
        self.mr_tex = _texture(ctx, part.material.metallic_roughness_texture, 3) if part.uvs is not None else None
        self.vaos: dict[int, moderngl.VertexArray] = {}

    def vao(self, ctx: moderngl.Context, prog: moderngl.Program, depth_only: bool = False) -> moderngl.VertexArray:
        key = id(prog)
        if key not in self.vaos:
            if depth_only:
                fmt = [(self.vbo, "3f 40x", "in_pos")]
            else:
                fmt = [(self.vbo, "3f 3f 2f 1f 4f", "in_pos", "in_normal", "in_uv", "in_ao", "in_color")]
            self.vaos[key] = ctx.vertex_array(prog, fmt, index_buffer=self.ibo, index_element_size=4)
        return self.vaos[key]

    def release(self) -> None:
        for obj in [*self.vaos.values(), self.vbo, self.ibo, self.base_tex, self.mr_tex]:
            if obj is not None:
                obj.release()


def _texture(ctx: moderngl.Context, img: np.ndarray | None, components: int) -> moderngl.Texture | None:
    if img is None:
        return None
    img = np.ascontiguousarray(img[..., :components], np.uint8)
    tex = ctx.texture((img.shape[1], img.shape[0]), components, img.tobytes())
    tex.build_mipmaps()
    tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    return tex


def _set(prog: moderngl.Program, name: str, value) -> None:
    """Set a uniform unless the compiler removed it as unused."""
    if name in prog:
        prog[name] = value


def _write(prog: moderngl.Program, name: str, data: bytes) -> None:
    """Write raw uniform bytes; arrays the compiler shortened get their leading elements."""
    if name in prog:
        u = prog[name]
        size = u.array_length * u.dimension * 4
        u.write(data[:size] if len(data) > size else data)


def _hull_points(model: Model) -> np.ndarray:
    """(K, 3) float64 vertices of the model's convex hull (its bounding-box corners when the
    hull is degenerate, e.g. a flat model)."""
    from scipy.spatial import ConvexHull, QhullError

    p = np.concatenate([part.positions_m for part in model.parts]).astype(np.float64)
    lo, hi = p.min(0), p.max(0)
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if len(p) < 5:
        return box
    try:
        return p[ConvexHull(p).vertices]
    except (QhullError, ValueError):
        return box


def _clip_rect(lo_px, hi_px, cam: Camera) -> tuple[int, int, int, int] | None:
    x0, y0 = np.floor(lo_px).astype(int)
    x1, y1 = np.ceil(hi_px).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cam.width), min(y1, cam.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return (int(x0), int(y0), int(x1), int(y1))


def sh_equirect(sh: np.ndarray, width: int = 64, height: int = 32) -> np.ndarray:
    """(H, W, 3) float32 equirect of the radiance an SH (9, 3) describes (clamped at 0)."""
    return np.maximum(sh_radiance(sh, equirect_directions(width, height)), 0.0).astype(np.float32)


def _cull(ctx: moderngl.Context, on: bool) -> None:
    (ctx.enable if on else ctx.disable)(moderngl.CULL_FACE)


def _xywh(rect) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), exclusive end -> GL's (x, y, width, height)."""
    return rect[0], rect[1], rect[2] - rect[0], rect[3] - rect[1]


def _bounding_rect(a, b):
    """The rectangle holding rectangles ``a`` and ``b`` (each None, "all" or (x0, y0, x1, y1))."""
    if a is None or b is None:
        return b if a is None else a
    if a == "all" or b == "all":
        return "all"
    return min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])


def _clear_rects(fbo: moderngl.Framebuffer, rects) -> None:
    """Clear ``fbo`` (colour 0, depth 1) inside each of ``rects`` (None: nothing, "all": all)."""
    for r in set(rects) - {None}:
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0, viewport=None if r == "all" else _xywh(r))


def _glsl_disc(n: int) -> str:
    """A GLSL ``vec3[n]`` constructor of golden-angle disc taps (x, y, radius), radius
    sqrt((i + 0.5) / n) <= 1: evenly spread over the unit disc (Vogel's spiral)."""
    i = np.arange(n)
    r = np.sqrt((i + 0.5) / n)
    a = i * 2.39996323
    taps = ", ".join(f"vec3({x:.8f}, {y:.8f}, {rr:.8f})" for x, y, rr in zip(r * np.cos(a), r * np.sin(a), r))
    return f"vec3[{n}]({taps})"


class Renderer:
    """Renders one model under one lighting for a camera; see the module docstring.

    Options: ``shading`` 'pbr' | 'seed'; ``msaa`` samples (1 = no anti-aliasing); ``aa`` how
    edges are anti-aliased when ``msaa`` > 1: 'msaa' (hardware multisampling of the shaded
    pass), 'coverage' (the silhouette multisampled: a coverage-only pass with ``msaa`` samples
    a pixel gives the alpha, exactly MSAA's, and the one-sample shaded pass the colour; edges
    of the model over itself are not smoothed), 'fxaa' (a post-process on the layer) or 'auto'
    (default: coverage on software rasterisers such as llvmpipe, where a multisampled shaded
    pass costs twice a one-sample one, msaa on a GPU); ``env_size``/``env_levels``
    /``env_samples`` of the prefiltered cube; ``shadow_size`` texels per light map (0 = no
    self-shadows); ``pcf_taps``; ``shadow_lights``: how many of the strongest lights cast
    self-shadows (the others light the model unshadowed: the estimator's third and fourth
    lights carry a few per cent); ``pcss_lights``: how many of those get PCSS (a blocker
    search, so the penumbra widens away from the contact), the others a plain PCF of
    ``secondary_taps`` taps with a fixed penumbra (a weaker light's shadow for 40 % of the
    cost); ``ao`` bakes per-vertex AO in :meth:`set_model`; ``depth_prepass`` True, False or
    'auto' (default: measured per model in :meth:`set_model`, on where the model's mean
    depth complexity exceeds PREPASS_OVERDRAW, see :attr:`overdraw`).
    """

    def __init__(self, camera: Camera, *, shading: str = "pbr", msaa: int = 4, ctx: moderngl.Context | None = None,
                 env_size: int = 64, env_levels: int = 5, env_samples: int = 16, shadow_size: int = 512,
                 pcf_taps: int = 6, shadow_lights: int = 2, pcss_lights: int = 1, secondary_taps: int = 4,
                 ao: bool = True, near: float = 0.01,
                 far: float = 20.0,
                 aa: str = "auto", depth_prepass: bool | str = "auto") -> None:
        if shading not in SHADINGS:
            raise ProbelitError(f"--shading {shading!r}: must be one of {', '.join(SHADINGS)}")
        self.camera, self.shading, self.ao, self.pcf_taps = camera, shading, bool(ao), int(pcf_taps)
        self.shadow_lights = max(1, int(shadow_lights))
        self.pcss_lights, self.secondary_taps = max(0, int(pcss_lights)), max(1, int(secondary_taps))
        self.near, self.far = float(near), float(far)
        if depth_prepass not in (True, False, "auto"):
            raise ProbelitError(f"depth_prepass {depth_prepass!r}: must be True, False or 'auto'")
        self._prepass_option = depth_prepass
        self.overdraw: float | None = None  # the model's measured depth complexity ('auto')
        self.depth_prepass = depth_prepass is True  # 'auto': decided per model in set_model
        self.ctx = ctx or gl_context()
        ctx = self.ctx
        W, H = camera.width, camera.height
        self.msaa = max(1, min(int(msaa), ctx.max_samples))
        if aa not in AA_MODES:
            raise ProbelitError(f"aa {aa!r}: must be one of {', '.join(AA_MODES)}")
        software = any(k in ctx.info.get("GL_RENDERER", "").lower() for k in ("llvmpipe", "softpipe", "swrast"))
        self.aa = "none" if self.msaa == 1 else ("coverage" if software else "msaa") if aa == "auto" else aa
        self._progs: dict[tuple, moderngl.Program] = {}
        self._depth_prog = program(ctx, "depth.vert.glsl", "depth.frag.glsl")
        self._overdraw_prog: moderngl.Program | None = None  # made on the first 'auto' set_model
        self.env = EnvironmentGPU(ctx, size=env_size, levels=env_levels, samples=env_samples)
        self.shadows = ShadowMaps(ctx, self._depth_prog, tile=max(shadow_size, 16)) if shadow_size > 0 else None
        # Targets: multisampled colour + depth, resolved into textures.
        self.color = ctx.texture((W, H), 4, dtype="f2")
        self.color.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.color.repeat_x = self.color.repeat_y = False
        self.depth = ctx.depth_texture((W, H))
        self.resolve_fbo = ctx.framebuffer([self.color], self.depth)
        if self.aa == "msaa":
            self._ms_color = ctx.renderbuffer((W, H), 4, samples=self.msaa, dtype="f2")
            self._ms_depth = ctx.depth_renderbuffer((W, H), samples=self.msaa)
            self.ms_fbo = ctx.framebuffer([self._ms_color], self._ms_depth)
        else:
            self.ms_fbo = self.resolve_fbo
        self._distort = self._make_distortion() if camera.has_distortion else None
        self._fxaa = self._make_post("fxaa.frag.glsl") if self.aa == "fxaa" else None
        self._coverage = self._make_coverage() if self.aa == "coverage" else None
        self._parts: list[_PartGPU] = []
        self.model: Model | None = None
        self.lighting = None
        self._lights: list = []
        self._sh_irr = np.zeros((9, 3), np.float32)
        self._env_ready = False
        self._drawn_rect = "all"  # what of resolve_fbo may not be clear: None, "all" or a rect

    # ------------------------------------------------------------------ set-up
    def _make_distortion(self):
        ctx, cam = self.ctx, self.camera
        W, H = cam.width, cam.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
        und = cv2.undistortPoints(pts, cam.K, cam.dist, P=cam.K).reshape(H, W, 2).astype(np.float32)
        map_tex = ctx.texture((W, H), 2, np.ascontiguousarray(und).tobytes(), dtype="f4")
        map_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        stage = self._make_post("distort.frag.glsl")
        stage["map"] = map_tex
        return stage

    def _make_post(self, fragment: str, **defines) -> dict:
        """A full-screen pass into a new RGBA16F layer texture (see :meth:`_post`)."""
        ctx, cam = self.ctx, self.camera
        out = ctx.texture((cam.width, cam.height), 4, dtype="f2")
        out.filter = (moderngl.LINEAR, moderngl.LINEAR)
        out.repeat_x = out.repeat_y = False
        prog = program(ctx, "fullscreen.vert.glsl", fragment, **defines)
        tri = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
        return {"out": out, "fbo": ctx.framebuffer([out]), "prog": prog, "tri": tri,
                "vao": ctx.vertex_array(prog, [(tri, "2f", "in_pos")])}

    def _make_coverage(self) -> dict:
        """aa = 'coverage': the multisampled coverage target, its program and the resolve pass."""
        ctx, cam = self.ctx, self.camera
        stage = self._make_post("coverage_resolve.frag.glsl", COVERAGE_SAMPLES=self.msaa)
        stage["coverage"] = ctx.texture((cam.width, cam.height), 1, samples=self.msaa, dtype="f1")
        stage["coverage_fbo"] = ctx.framebuffer([stage["coverage"]])
        stage["coverage_prog"] = program(ctx, "depth.vert.glsl", "coverage.frag.glsl")
        stage["coverage_drawn"] = "all"
        return stage

    def set_model(self, model: Model) -> None:
        """Upload ``model`` (in M) and, when AO is on, bake its per-vertex ambient occlusion."""
        if not model.parts:
            raise ProbelitError("model: no triangles to render")
        for p in self._parts:
            p.release()
        aos = bake_vertex_ao(self.ctx, model) if self.ao else [p.ao for p in model.parts]
        for part, ao in zip(model.parts, aos):
            part.ao = ao
        self._parts = [_PartGPU(self.ctx, part, ao) for part, ao in zip(model.parts, aos)]
        self.model = model
        self._hull_m = _hull_points(model)
        if self._prepass_option == "auto":
            self.overdraw = self._measure_overdraw()
            self.depth_prepass = self.overdraw > self.PREPASS_OVERDRAW
        self._update_shadows(force=True)

    def set_lighting(self, lighting) -> None:
        """Use ``lighting`` (probelit.lighting.types.Lighting): uploads the environment,
        recomputes the prefiltered cube and redraws the shadow maps."""
        self.lighting = lighting
        self._lights = list(lighting.lights)[:MAX_LIGHTS]
        sh_amb = ambient_sh(lighting)
        self._sh_irr = irradiance_sh(sh_amb)
        if lighting.env is not None and lighting.env.equirect is not None:
            equirect = lighting.env.equirect
        else:  # no map: the specular environment is the ambient SH's radiance
            equirect = sh_equirect(sh_amb)
        self.env.update(equirect, self._lights, sh_amb)
        self._env_ready = True
        self._update_shadows()

    # A depth pre-pass costs about a tenth of the shaded pass here; it pays off when the visible
    # surface is drawn over more than this many times on average (measured: the 23k-triangle
    # benchmark model, overdraw 1.1, renders 2-4 ms faster at 1280x720 without it).
    PREPASS_OVERDRAW = 1.25

    def _measure_overdraw(self, size: int = 96) -> float:
        """Mean depth complexity of the model as render() draws it (closed parts back-face
        culled): fragments per covered pixel, over six views from around and above."""
        ctx = self.ctx
        cam = Camera.from_fov(size, size, 40.0)
        lo, hi = self.model.bounds_m
        center, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)
        if self._overdraw_prog is None:
            self._overdraw_prog = program(ctx, "depth.vert.glsl", "overdraw.frag.glsl")
        prog = self._overdraw_prog
        target = ctx.texture((size, size), 1, dtype="f4")
        fbo = ctx.framebuffer([target])
        vaos = [(p, p.vao(ctx, prog, depth_only=True)) for p in self._parts]
        fragments = covered = 0.0
        fbo.use()
        ctx.disable(moderngl.DEPTH_TEST)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        ctx.front_face, ctx.cull_face = "cw", "back"  # as in render(): the projection mirrors y
        dist = radius / np.sin(np.radians(20.0)) * 1.05
        for az in np.radians([0, 60, 120, 180, 240, 300]):
            eye = center + dist * np.array([np.cos(az) * np.cos(0.5), np.sin(az) * np.cos(0.5), np.sin(0.5)])
            mvp = gl_projection(cam, self.near, self.far).astype(np.float64) @ gl_view(Pose.look_at(eye, center))
            prog["u_mvp"].write(gl_bytes(mvp))
            fbo.clear(0.0)
            for part, vao in vaos:
                _cull(ctx, part.closed)
                vao.render(moderngl.TRIANGLES)
            counts = np.frombuffer(fbo.read(components=1, dtype="f4"), np.float32)
            fragments += float(counts.sum())
            covered += float(np.count_nonzero(counts))
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        ctx.front_face = "ccw"
        ctx.blend_func = moderngl.DEFAULT_BLENDING
        for obj in (fbo, target):
            obj.release()
        return fragments / covered if covered else 1.0

    # Shadow maps depend only on the model and the light directions: redraw them only when a
    # direction moved by more than this (frame-to-frame jitter of the estimate is smaller).
    SHADOW_REDRAW_DEG = 0.25

    def _update_shadows(self, force: bool = False) -> None:
        if self.shadows is None or self.model is None or not self._lights:
            return
        casting = self._lights[:self.shadow_lights]
        dirs = np.array([l.direction / np.linalg.norm(l.direction) for l in casting])
        levels = tuple(shadow_map_level(light_extent_rad(l), self.shadows.tile) for l in casting)
        last = getattr(self, "_shadow_key", None)
        if (not force and last is not None and last[0] is self.model and last[1].shape == dirs.shape
                and last[2] == levels
                and np.all(np.sum(last[1] * dirs, axis=1) > np.cos(np.radians(self.SHADOW_REDRAW_DEG)))):
            return
        self._shadow_key = (self.model, dirs, levels)
        lo, hi = self.model.bounds_m
        center, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2) * 1.02 + 1e-6
        vaos = [p.vao(self.ctx, self._depth_prog, depth_only=True) for p in self._parts]
        self.shadows.update(vaos, [l.direction for l in casting], center, radius, levels)

    # ------------------------------------------------------------------ per frame
    def object_rect(self, pose: Pose) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (x0, y0, x1, y1), exclusive end, that holds the whole rendered model
        in the layer for ``pose`` (with lens distortion when the camera has it; padded, clipped
        to the frame); None when the model is off-screen."""
        return self._rects(pose)[1]

    def _rects(self, pose: Pose):
        """(undistorted rectangle, layer rectangle) of the model's bounding box, or Nones."""
        cam = self.camera
        full = (0, 0, cam.width, cam.height)
        corners = self._hull_m  # the model's convex-hull vertices: a tight image rectangle
        Xc = pose.to_camera(corners)
        if np.any(Xc[:, 2] <= self.near):
            return full, full
        uv = (Xc @ cam.K.T)[:, :2] / Xc[:, 2:3]
        und = _clip_rect(uv.min(0) - 3, uv.max(0) + 4, cam)
        if self._distort is None:
            return und, und
        uvd = cv2.projectPoints(corners, pose.rvec, pose.t, cam.K, cam.dist)[0].reshape(-1, 2)
        pad = 3 + 0.02 * max(cam.width, cam.height)  # edges bulge between the corners
        lo_px = np.minimum(uv.min(0), uvd.min(0)) - pad
        hi_px = np.maximum(uv.max(0), uvd.max(0)) + pad + 1
        return und, _clip_rect(lo_px, hi_px, cam)

    def render(self, pose: Pose) -> ObjectLayer:
        """Render the model seen from ``pose`` (marker -> camera) into an :class:`ObjectLayer`."""
        if self.model is None:
            raise ProbelitError("renderer: no model set (call set_model first)")
        if not self._env_ready:
            raise ProbelitError("renderer: no lighting set (call set_lighting first)")
        ctx = self.ctx
        rect_und, rect = self._rects(pose)
        fbo = self.ms_fbo
        fbo.use()
        # Only what the last frame drew (its object rectangle) and what this one draws need
        # clearing and resolving: the rest of the target is still clear (a full-frame clear
        # or resolve is a full-frame pass on a software rasteriser).
        stale = _bounding_rect(self._drawn_rect, rect_und)
        _clear_rects(fbo, (self._drawn_rect, rect_und))
        self._drawn_rect = rect_und
        if rect_und is not None:
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
            prog = self._program()
            mvp = self._bind_frame(prog, pose)
            # Closed parts: back faces culled (half the triangles to set up and rasterise). The
            # projection mirrors y (camera.py), so outward faces are clockwise in window space.
            ctx.front_face, ctx.cull_face = "cw", "back"
            if self.depth_prepass:
                # Depth first with an empty fragment shader, so the costly shading runs once
                # per visible pixel instead of once per overlapping fragment.
                self._depth_prog["u_mvp"].write(gl_bytes(mvp))
                for part in self._parts:
                    _cull(ctx, part.closed)
                    part.vao(ctx, self._depth_prog, depth_only=True).render(moderngl.TRIANGLES)
                ctx.depth_func = "<="
            for part in self._parts:
                _cull(ctx, part.closed)
                self._bind_material(prog, part)
                part.vao(ctx, prog).render(moderngl.TRIANGLES)
            ctx.depth_func = "<"
            if self._coverage is not None:
                self._draw_coverage(rect_und)
            ctx.disable(moderngl.CULL_FACE)
            ctx.front_face = "ccw"
            # Unbind the shadow maps' sampler objects: left bound, they override the filtering
            # (and depth compare) of any texture later used on these units by other stages.
            ctx.clear_samplers(_U_SHADOW, _U_SHADOW_RAW + 1)
        if self.ms_fbo is not self.resolve_fbo and stale is not None:
            # The blit obeys the scissor: resolve only the rectangles that changed.
            self.resolve_fbo.scissor = None if stale == "all" else _xywh(stale)
            self.resolve_fbo.use()
            ctx.copy_framebuffer(self.resolve_fbo, self.ms_fbo)
            self.resolve_fbo.scissor = None
        layer_tex, layer_fbo = self.color, self.resolve_fbo
        coverage = None
        if rect_und is not None:
            if self._fxaa is not None:
                layer_tex, layer_fbo = self._post(self._fxaa, layer_tex, rect_und)
            elif self._coverage is not None and self._distort is None:
                coverage = self._coverage["coverage"]  # resolved by the compositor (or on read)
            elif self._coverage is not None:  # resolved before the distortion warps it
                layer_tex, layer_fbo = self._post(self._coverage, layer_tex, rect_und)
        if self._distort is not None:
            if rect is None:
                self._distort["fbo"].scissor = None
                self._distort["fbo"].clear(0.0, 0.0, 0.0, 0.0)
                self._distort["drawn"] = None
                layer_tex, layer_fbo = self._distort["out"], self._distort["fbo"]
            else:
                layer_tex, layer_fbo = self._post(self._distort, layer_tex, rect)
        if coverage is not None:
            return ObjectLayer(layer_tex, self.depth, rect, layer_fbo, coverage,
                               lambda: self._post(self._coverage, self.color, rect_und))
        return ObjectLayer(layer_tex, self.depth, rect, layer_fbo)

    def _draw_coverage(self, rect) -> None:
        """aa = 'coverage': the model's coverage of each sample inside ``rect``. No depth test:
        the union of its faces is its silhouette (culling as in the shaded pass, which the
        caller has set up)."""
        ctx, stage = self.ctx, self._coverage
        fbo = stage["coverage_fbo"]
        fbo.use()
        _clear_rects(fbo, (stage["coverage_drawn"], rect))
        stage["coverage_drawn"] = rect
        ctx.disable(moderngl.DEPTH_TEST)
        prog = stage["coverage_prog"]
        prog["u_mvp"].write(gl_bytes(self._mvp))
        for part in self._parts:
            _cull(ctx, part.closed)
            part.vao(ctx, prog, depth_only=True).render(moderngl.TRIANGLES)

    def _post(self, stage: dict, source: moderngl.Texture, rect) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        """Run a full-screen pass (fxaa, coverage resolve or distortion) from ``source``, only
        inside ``rect``."""
        ctx = self.ctx
        fbo = stage["fbo"]
        fbo.scissor = None
        fbo.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        if rect is not None:  # clear what the last pass wrote, then shade only the object's rectangle
            last = stage.get("drawn", "all")
            if last == "all":
                fbo.clear(0.0, 0.0, 0.0, 0.0)
            elif last is not None and last != rect:
                fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=_xywh(last))
            stage["drawn"] = rect
            fbo.scissor = _xywh(rect)
            fbo.use()
        source.use(0)
        prog = stage["prog"]
        _set(prog, "u_image", 0)
        if "map" in stage:
            stage["map"].use(1)
            _set(prog, "u_map", 1)
        if "coverage" in stage:
            stage["coverage"].use(1)
            _set(prog, "u_coverage", 1)
        stage["vao"].render(moderngl.TRIANGLES)
        fbo.scissor = None
        return stage["out"], fbo

    def _program(self) -> moderngl.Program:
        """The shading program for the current shading, light count and shadow setting."""
        n = len(self._lights)
        shadows = int(self.shadows is not None and n > 0)
        shadowed = min(n, self.shadow_lights)
        key = (self.shading, n, shadows, self.pcf_taps, shadowed, self.pcss_lights, self.secondary_taps)
        if key not in self._progs:
            self._progs[key] = program(self.ctx, "object.vert.glsl", f"shading_{self.shading}.frag.glsl",
                                       N_LIGHTS=n, SHADOWS=shadows, SHADOWED_LIGHTS=shadowed,
                                       PCSS_LIGHTS=min(shadowed, self.pcss_lights), PCF_TAPS=self.pcf_taps,
                                       BLOCKER_TAPS=4, SECONDARY_TAPS=self.secondary_taps,
                                       PCF_DISC=_glsl_disc(self.pcf_taps), BLOCKER_DISC=_glsl_disc(4),
                                       SECONDARY_DISC=_glsl_disc(self.secondary_taps))
        return self._progs[key]

    def _bind_frame(self, prog: moderngl.Program, pose: Pose) -> None:
        mvp = gl_projection(self.camera, self.near, self.far).astype(np.float64) @ gl_view(pose).astype(np.float64)
        _write(prog, "u_mvp", gl_bytes(mvp))
        self._mvp = mvp
        _set(prog, "u_eye", tuple(float(x) for x in pose.camera_center_m))
        _write(prog, "u_sh_irr", self._sh_irr.tobytes())
        self.env.specular.use(_U_SPECULAR)
        _set(prog, "u_specular", _U_SPECULAR)
        _set(prog, "u_specular_max_lod", self.env.max_lod)
        self.env.dfg.use(_U_DFG)
        _set(prog, "u_dfg", _U_DFG)
        n = len(self._lights)
        dirs = np.zeros((MAX_LIGHTS, 3), np.float32)
        cols = np.zeros((MAX_LIGHTS, 3), np.float32)
        exts = np.zeros(MAX_LIGHTS, np.float32)
        for i, light in enumerate(self._lights):
            dirs[i] = light.direction / np.linalg.norm(light.direction)
            cols[i] = light.color
            exts[i] = light_extent_rad(light)
        _write(prog, "u_light_dir", dirs.tobytes())
        _write(prog, "u_light_color", cols.tobytes())
        _write(prog, "u_light_ext", exts.tobytes())
        _write(prog, "u_light_t2", (np.tan(exts / 2) ** 2).astype(np.float32).tobytes())
        tan_ext = np.tan(np.maximum(exts, 0.002)).astype(np.float32)
        _write(prog, "u_light_tan_ext", tan_ext.tobytes())
        if self.shadows is not None and n > 0:
            sm = self.shadows
            # Blocker search: the penumbra of an occluder half the depth range away, in texels.
            search = np.clip(0.5 * sm.depth_range * tan_ext / sm.texel_m, 1.0, 40.0).astype(np.float32)
            _write(prog, "u_light_search", search.tobytes())
            sm.bind(prog, _U_SHADOW, _U_SHADOW_RAW)
        return mvp

    def _bind_material(self, prog: moderngl.Program, part: _PartGPU) -> None:
        m = part.material
        _set(prog, "u_base_color", tuple(float(x) for x in np.asarray(m.base_color, np.float32)[:4]))
        _set(prog, "u_metallic", float(m.metallic))
        _set(prog, "u_roughness", float(m.roughness))
        _set(prog, "u_specular_level", float(getattr(m, "specular", 1.0)))
        _set(prog, "u_kd", tuple(float(x) for x in m.kd[:3]))
        _set(prog, "u_ks", tuple(float(x) for x in m.ks[:3]))
        _set(prog, "u_ns", float(m.ns))
        _set(prog, "u_kr", float(m.kr))
        _set(prog, "u_has_base_tex", 1 if part.base_tex is not None else 0)
        _set(prog, "u_has_mr_tex", 1 if part.mr_tex is not None else 0)
        if part.base_tex is not None:
            part.base_tex.use(_U_BASE)
        _set(prog, "u_base_tex", _U_BASE)
        if part.mr_tex is not None:
            part.mr_tex.use(_U_MR)
        _set(prog, "u_mr_tex", _U_MR)

    def release(self) -> None:
        """Free the GL objects (the context stays)."""
        for p in self._parts:
            p.release()
        self._parts = []
        self.env.release()
        if self.shadows is not None:
            self.shadows.release()
