"""Differential compositing (Debevec 1998) of the object and its floor shadow into a frame.

The real floor keeps its own colour and texture: each frame pixel that sees the floor inside
the shadow's square is decoded to linear camera units (sRGB, or the camera response), multiplied
by the floor-shadow ratio (irradiance with / without the object), the renderer's premultiplied
object layer is blended over, and the result is encoded back to 8 bits. Pixels with neither
object nor shadow are copied through bit-exact.

The floor point each pixel sees is found by casting the pixel's ray (undistorted with the
camera's distortion, so it matches the renderer, which distorts its result) onto z = 0: the
same as drawing the floor-shadow square with the camera's projection and view, in one pass.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import moderngl
import numpy as np

from probelit.core.color import _SRGB_LUT
from probelit.core.types import Camera, Pose
from probelit.render.camera import gl_bytes, gl_projection, gl_view
from probelit.render.context import gl_context, program

_HERE = Path(__file__).resolve().parent
_GL_FRAMEBUFFER_SRGB = 0x8DB9


def pixel_rays(camera: Camera) -> np.ndarray:
    """(H, W, 2) float32 undistorted normalised camera coordinates (x/z, y/z) of every pixel
    centre (OpenCV: integer pixel coordinates)."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    if camera.has_distortion:
        pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
        xy = cv2.undistortPoints(pts, camera.K, camera.dist).reshape(camera.height, camera.width, 2)
        return xy.astype(np.float32)
    Kinv = np.linalg.inv(camera.K)
    p = np.stack([u, v, np.ones_like(u)], -1) @ Kinv.T
    return (p[..., :2] / p[..., 2:3]).astype(np.float32)


def _around(rect, width: int, height: int) -> list[tuple[int, int, int, int]]:
    """The (up to four, non-empty) rectangles that tile the frame outside ``rect`` (x0, y0,
    x1, y1; exclusive end): the bands above and below it, and left and right of it."""
    x0, y0, x1, y1 = rect
    bands = [(0, 0, width, y0), (0, y1, width, height), (0, y0, x0, y1), (x1, y0, width, y1)]
    return [b for b in bands if b[2] > b[0] and b[3] > b[1]]


def _union(boxes) -> tuple[int, int, int, int]:
    b = np.array(boxes)
    return (int(b[:, 0].min()), int(b[:, 1].min()), int(b[:, 2].max()), int(b[:, 3].max()))


class Compositor:
    """Composites into frames of one camera on a GL context.

    ``response``: optional (256, 3) or (256,) inverse camera response (linear value of each
    8-bit code, RGB, increasing); default sRGB. Frames are BGR uint8 (H, W, 3) at the camera's
    size.
    """

    def __init__(self, camera: Camera, ctx: moderngl.Context | None = None, *,
                 response: np.ndarray | None = None) -> None:
        if ctx is None:
            ctx = gl_context()
        self.ctx, self.camera = ctx, camera
        W, H = camera.width, camera.height
        self._K_inv = np.linalg.inv(camera.K)  # pixel -> camera ray (no distortion)
        self._progs: dict[tuple, moderngl.Program] = {}
        self._quad_vaos: dict[tuple, moderngl.VertexArray] = {}
        # sRGB frames: sRGB textures, so that GL decodes on fetch and encodes on write (far
        # cheaper on llvmpipe than the curve in the shader). BGRA, as 4-byte rows upload and
        # read back faster than 3-byte ones.
        self._srgb = response is None
        fmt = {"internal_format": 0x8C43} if self._srgb else {}  # GL_SRGB8_ALPHA8
        self._frame = ctx.texture((W, H), 4, dtype="f1", **fmt)
        # Without distortion the floor point of a pixel comes from a homography in the shader,
        # and the shadow is drawn as its active cells on z = 0 through the camera.
        self._rays = (ctx.texture((W, H), 2, pixel_rays(camera).tobytes(), dtype="f4")
                      if camera.has_distortion else None)
        lut = _SRGB_LUT if response is None else np.asarray(response, np.float32)
        lut = np.repeat(lut[:, None], 3, 1) if lut.ndim == 1 else lut
        self._lut = ctx.texture((256, 1), 3, np.ascontiguousarray(lut, np.float32).tobytes(), dtype="f4")
        self._layer_np = None  # texture for layers handed over as arrays
        self._dummy = ctx.texture((1, 1), 4, np.zeros(4, np.float32).tobytes(), dtype="f4")
        for t in (self._frame, self._rays, self._lut, self._dummy):
            if t is not None:
                t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        # The output holds the frame where nothing is drawn: frames are uploaded to it as well.
        self._out = ctx.texture((W, H), 4, dtype="f1", **fmt)
        self._fbo = ctx.framebuffer([self._out])
        self._cells_key = None  # (floor shadow, its cells' vertex buffer and arrays)

    def _program(self, has_layer: bool, has_shadow: bool, mesh: bool, coverage_samples: int = 0) -> moderngl.Program:
        """The differential program for one pass (see differential_fs.glsl's variants);
        ``coverage_samples`` > 0: the layer is resolved here from its multisampled coverage."""
        key = (has_layer, has_shadow, mesh, coverage_samples)
        if key not in self._progs:
            vs = "differential_floor_vs.glsl" if mesh else "differential_vs.glsl"
            self._progs[key] = program(self.ctx, vs, "differential_fs.glsl", directory=_HERE,
                                       HAS_LAYER=int(has_layer), HAS_SHADOW=int(has_shadow),
                                       RAYS=int(self._rays is not None), ENCODE_LUT=int(not self._srgb),
                                       FLOOR_UV=int(mesh), COVERAGE=int(coverage_samples > 0),
                                       COVERAGE_SAMPLES=max(int(coverage_samples), 1))
        return self._progs[key]

    def _full_quad(self, prog: moderngl.Program) -> moderngl.VertexArray:
        key = id(prog)
        if key not in self._quad_vaos:
            self._quad_vaos[key] = self.ctx.vertex_array(prog, [])
        return self._quad_vaos[key]

    def _cells_vao(self, prog: moderngl.Program, floor_shadow) -> moderngl.VertexArray | None:
        """Two triangles per active cell run of ``floor_shadow`` on z = 0 (cached per shadow)."""
        if self._cells_key is not None and self._cells_key[0] is floor_shadow:
            return self._cells_key[2]
        if self._cells_key is not None:
            for obj in self._cells_key[1:]:
                if obj is not None:
                    obj.release()
            self._cells_key = None
        r = floor_shadow.active_cells_m()
        if len(r) == 0:
            self._cells_key = (floor_shadow, None, None)
            return None
        x0, y0, x1, y1 = r.T
        tri = np.stack([np.c_[x0, y0], np.c_[x1, y0], np.c_[x1, y1],
                        np.c_[x0, y0], np.c_[x1, y1], np.c_[x0, y1]], 1).astype(np.float32)
        buf = self.ctx.buffer(tri.tobytes())
        vao = self.ctx.vertex_array(prog, [(buf, "2f", "in_xy_m")])
        self._cells_key = (floor_shadow, buf, vao)
        return vao

    def _layer_texture(self, object_layer) -> moderngl.Texture | None:
        """The texture of an ObjectLayer, a moderngl texture or an (H, W, 4) array (row 0 = top)."""
        if object_layer is None:
            return None
        tex = getattr(object_layer, "texture", object_layer)
        if isinstance(tex, moderngl.Texture):
            return tex
        a = np.ascontiguousarray(np.asarray(tex, np.float32))
        H, W = self.camera.height, self.camera.width
        if a.shape != (H, W, 4):
            raise ValueError(f"object layer must be ({H}, {W}, 4) premultiplied RGBA, not {a.shape}")
        if self._layer_np is None:
            self._layer_np = self.ctx.texture((W, H), 4, dtype="f4")
            self._layer_np.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._layer_np.write(a.tobytes())
        return self._layer_np

    def composite(self, frame_bgr: np.ndarray, pose: Pose | None, object_layer=None,
                  floor_shadow=None, *, layer_gain: float = 1.0) -> np.ndarray:
        """The composited BGR uint8 frame (H, W, 3).

        ``pose`` marker-to-camera; ``object_layer`` the renderer's ObjectLayer (``.texture``
        premultiplied linear RGBA at frame size, row 0 = top; one with ``.coverage`` is
        resolved here as it is composited) or an (H, W, 4) float array;
        ``floor_shadow`` a :class:`probelit.render.floor_shadow.FloorShadow`. Either may be None.
        ``layer_gain``: the object's radiance is multiplied by it (the frame's exposure
        relative to the lighting the layer was rendered with; the floor shadow, a ratio, needs
        none), so that a camera's exposure change does not need the object re-lit.
        """
        frame = np.ascontiguousarray(frame_bgr, np.uint8)
        H, W = self.camera.height, self.camera.width
        if frame.shape != (H, W, 3):
            raise ValueError(f"frame must be ({H}, {W}, 3) BGR uint8 like the camera, not {frame.shape}")
        if pose is None:
            return frame.copy()
        boxes = self._boxes(pose, object_layer, floor_shadow)
        out = frame.copy()
        if not boxes:
            return out
        union = _union(boxes)
        # The object's and the shadow's rectangles separately when their bounding box is much
        # larger than both (the pixels in neither would only be copied through).
        area = lambda b: (b[2] - b[0]) * (b[3] - b[1])  # noqa: E731
        if len(boxes) == 1 or sum(area(b) for b in boxes) > 0.8 * area(union):
            boxes = [union]
        for x0, y0, x1, y1 in boxes:  # only the shaded part of the frame is uploaded
            data = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2BGRA)
            for tex in (self._frame, self._out):
                tex.write(data, viewport=(x0, y0, x1 - x0, y1 - y0))
        layer = self._layer_texture(object_layer)
        coverage = getattr(object_layer, "coverage", None) if layer is not None else None
        if coverage is not None and (self._rays is not None or coverage.size != layer.size):
            object_layer.resolved()  # (a renderer's layer for this camera never gets here)
            layer, coverage = self._layer_texture(object_layer), None
        self._frame.use(0)
        if self._rays is not None:
            self._rays.use(1)
        (layer or self._dummy).use(2)
        (floor_shadow.texture if floor_shadow is not None else self._dummy).use(3)
        self._lut.use(4)
        if coverage is not None:
            coverage.use(5)
        self.ctx.clear_samplers(0, 6)  # a sampler object left on a unit would override our textures' filters
        self.ctx.enable_only(moderngl.NOTHING)
        if self._srgb:
            self.ctx.enable_direct(_GL_FRAMEBUFFER_SRGB)
        self._fbo.use()
        if self._rays is None:
            # Shadow: only its active cells, drawn on the floor through the camera, outside the
            # object's rectangle (four scissored bands around it); the rectangle itself is
            # shaded once, with the layer and the shadow under it.
            passes = self._boxes(pose, object_layer, None) if layer is not None else []
            if floor_shadow is not None:
                prog = self._program(False, True, mesh=True)
                self._bind(prog, pose, floor_shadow, layer_gain)
                vao = self._cells_vao(prog, floor_shadow)
                if vao is not None:
                    prog["u_mvp"].write(gl_bytes(gl_projection(self.camera) @ gl_view(pose)))
                    bands = _around(passes[0], self.camera.width, self.camera.height) if passes else [None]
                    for b in bands:
                        self._fbo.scissor = None if b is None else (b[0], b[1], b[2] - b[0], b[3] - b[1])
                        vao.render(moderngl.TRIANGLES)
                    self._fbo.scissor = None
        else:
            passes = boxes
        if passes:
            prog = self._program(layer is not None, floor_shadow is not None, mesh=False,
                                 coverage_samples=coverage.samples if coverage is not None else 0)
            self._bind(prog, pose, floor_shadow, layer_gain)
            for x0, y0, x1, y1 in passes:
                self._fbo.scissor = (x0, y0, x1 - x0, y1 - y0)
                self._full_quad(prog).render(moderngl.TRIANGLES, vertices=3)
            self._fbo.scissor = None
        if self._srgb:
            self.ctx.disable_direct(_GL_FRAMEBUFFER_SRGB)
        for x0, y0, x1, y1 in boxes:
            data = self._fbo.read(viewport=(x0, y0, x1 - x0, y1 - y0), components=4)
            rgba = np.frombuffer(data, np.uint8).reshape(y1 - y0, x1 - x0, 4)
            cv2.cvtColor(rgba, cv2.COLOR_BGRA2BGR, dst=out[y0:y1, x0:x1])  # into the view: 15x NumPy's speed
        return out

    def _bind(self, prog: moderngl.Program, pose: Pose, floor_shadow, layer_gain: float = 1.0) -> None:
        for name, unit in (("u_frame", 0), ("u_rays", 1), ("u_layer", 2), ("u_ratio", 3), ("u_lut", 4),
                           ("u_coverage", 5)):
            if name in prog:
                prog[name].value = unit
        Rcm = pose.R.T
        uniforms = {"u_cam_to_m": Rcm, "u_pix_to_m": Rcm @ self._K_inv}
        for name, M in uniforms.items():
            if name in prog:
                prog[name].write(np.ascontiguousarray(np.asarray(M, np.float32).T).tobytes())  # column-major
        if "u_layer_gain" in prog:
            prog["u_layer_gain"].value = float(layer_gain)
        if "u_eye" in prog:
            prog["u_eye"].value = tuple(float(v) for v in pose.camera_center_m)
        if "u_rect" in prog:
            rect = floor_shadow.rect_m if floor_shadow is not None else (0.0, 0.0, 1.0, 1.0)
            prog["u_rect"].value = tuple(float(v) for v in rect)

    def region(self, pose: Pose, object_layer=None, floor_shadow=None) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (x0, y0, x1, y1), exclusive end, that can change: the object layer's
        rectangle and the floor-shadow square's image; None when nothing can."""
        boxes = self._boxes(pose, object_layer, floor_shadow)
        return _union(boxes) if boxes else None

    def _boxes(self, pose: Pose, object_layer=None, floor_shadow=None) -> list[tuple[int, int, int, int]]:
        """The object layer's and the floor shadow's pixel rectangles (clipped, non-empty)."""
        W, H = self.camera.width, self.camera.height
        boxes = []
        if object_layer is not None:
            rect = getattr(object_layer, "rect", "unknown")
            if rect == "unknown":  # an array or bare texture: anywhere
                boxes.append((0, 0, W, H))
            elif rect is not None:
                boxes.append(tuple(int(v) for v in rect))
        if floor_shadow is not None:
            # Only where the ratio can differ from 1: elsewhere the pixel passes through.
            active = getattr(floor_shadow, "active_rect_m", floor_shadow.rect_m)
            if active is not None:
                boxes.append(self._floor_rect_box(pose, active))
        out = []
        for b in boxes:
            if b is None:
                continue
            x0, y0, x1, y1 = max(int(b[0]), 0), max(int(b[1]), 0), min(int(b[2]), W), min(int(b[3]), H)
            if x1 > x0 and y1 > y0:
                out.append((x0, y0, x1, y1))
        return out

    def _floor_rect_box(self, pose: Pose, rect_m) -> tuple[int, int, int, int] | None:
        """Pixel bounds of the floor square (z = 0) through the camera, with distortion."""
        W, H = self.camera.width, self.camera.height
        x0, y0, x1, y1 = (float(v) for v in rect_m)
        s = np.linspace(0.0, 1.0, 17)
        edge = np.concatenate([np.c_[x0 + (x1 - x0) * s, np.full_like(s, y0)],
                               np.c_[x0 + (x1 - x0) * s, np.full_like(s, y1)],
                               np.c_[np.full_like(s, x0), y0 + (y1 - y0) * s],
                               np.c_[np.full_like(s, x1), y0 + (y1 - y0) * s]])
        P = np.c_[edge, np.zeros(len(edge))]
        if np.any(pose.to_camera(P)[:, 2] <= 1e-3):  # partly behind the camera: anywhere
            return (0, 0, W, H)
        uv, _ = cv2.projectPoints(P, pose.rvec, pose.t, self.camera.K, self.camera.dist)
        uv = uv.reshape(-1, 2)
        if not np.all(np.isfinite(uv)):
            return (0, 0, W, H)
        lo, hi = np.floor(uv.min(0)) - 2, np.ceil(uv.max(0)) + 3
        if hi[0] <= 0 or hi[1] <= 0 or lo[0] >= W or lo[1] >= H:
            return None
        return (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))

    def release(self) -> None:
        cells = list(self._cells_key[1:]) if self._cells_key is not None else []
        for obj in [*cells, *self._quad_vaos.values(), *self._progs.values(), self._fbo, self._out, self._frame,
                    self._rays, self._lut, self._dummy, self._layer_np]:
            if obj is not None:
                obj.release()
