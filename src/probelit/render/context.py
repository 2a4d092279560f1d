"""The process's OpenGL context and the few GL helpers moderngl does not expose.

One headless context per process (EGL; Mesa llvmpipe on machines without a GPU). The GL
objects made by the renderer do not depend on how the context was made, so the same code can
draw into a window's context (pass ``ctx=`` to :class:`probelit.render.renderer.Renderer`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from pathlib import Path

import moderngl

from probelit.core.errors import ProbelitError

_CTX: moderngl.Context | None = None
_SHADER_DIR = Path(__file__).resolve().parent

# GL enums used through the raw entry points below.
GL_FRAMEBUFFER = 0x8D40
GL_COLOR_ATTACHMENT0 = 0x8CE0
GL_TEXTURE_CUBE_MAP_POSITIVE_X = 0x8515
GL_TEXTURE_2D = 0x0DE1
GL_TEXTURE_CUBE_MAP = 0x8513


def gl_context() -> moderngl.Context:
    """The process's shared moderngl context (standalone, EGL, OpenGL >= 3.3 core).

    llvmpipe runs shaders on the CPU with ``LP_NUM_THREADS`` threads; it defaults to the core
    count, which we keep unless the user set it.
    """
    global _CTX
    if _CTX is None:
        os.environ.setdefault("LP_NUM_THREADS", str(os.cpu_count() or 2))
        try:
            _CTX = moderngl.create_context(standalone=True, backend="egl", require=330)
        except Exception as err:  # no EGL / no GL driver: a set-up problem the user can fix
            raise ProbelitError(f"OpenGL: cannot create a headless EGL context ({err})") from err
    return _CTX


def load_shader_source(name: str, directory: Path | None = None) -> str:
    """The text of a ``.glsl`` file in ``directory`` (default: next to this module)."""
    return ((directory or _SHADER_DIR) / name).read_text()


def program(ctx: moderngl.Context, vertex: str, fragment: str, geometry: str | None = None, *,
            directory: Path | None = None, **defines) -> moderngl.Program:
    """A program from two (three with ``geometry``) ``.glsl`` files in ``directory`` (default:
    next to this module; other stages pass their own), with ``#define`` lines inserted after
    the ``#version`` line (``defines`` name -> value)."""

    def prep(src: str) -> str:
        src = _resolve_includes(src, directory)
        if not defines:
            return src
        head, _, rest = src.partition("\n")
        lines = "".join(f"#define {k} {v}\n" for k, v in defines.items())
        return f"{head}\n{lines}{rest}"

    def source(name: str) -> str:
        return prep(load_shader_source(name, directory))

    return ctx.program(vertex_shader=source(vertex), fragment_shader=source(fragment),
                       geometry_shader=source(geometry) if geometry else None)


def _resolve_includes(src: str, directory: Path | None = None, depth: int = 0) -> str:
    """Replace ``#include "name.glsl"`` lines with that file's text (GLSL has no includes),
    looked up in ``directory``, then next to this module (the renderer's shared GLSL)."""
    out = []
    for line in src.splitlines():
        stripped = line.strip()
        if stripped.startswith("#include") and depth < 4:
            name = stripped.split('"')[1]
            where = directory if directory is not None and (directory / name).is_file() else None
            out.append(_resolve_includes(load_shader_source(name, where), where, depth + 1))
        else:
            out.append(line)
    return "\n".join(out) + "\n"


class _RawGL:
    """glFramebufferTexture2D, which moderngl 5.12 lacks for cube faces and mip levels."""

    def __init__(self) -> None:
        lib = None
        for name in ("libOpenGL.so.0", "libGL.so.1", ctypes.util.find_library("GL") or ""):
            if not name:
                continue
            try:
                lib = ctypes.CDLL(name)
                break
            except OSError:
                continue
        if lib is None:
            raise ProbelitError("OpenGL: cannot load libOpenGL/libGL for cube-map rendering")
        self.fb_tex2d = lib.glFramebufferTexture2D
        self.fb_tex2d.argtypes = [ctypes.c_uint, ctypes.c_uint, ctypes.c_uint, ctypes.c_uint, ctypes.c_int]
        self.fb_tex2d.restype = None
        self.fb_tex = lib.glFramebufferTexture
        self.fb_tex.argtypes = [ctypes.c_uint, ctypes.c_uint, ctypes.c_uint, ctypes.c_int]
        self.fb_tex.restype = None
        self.copy_image = getattr(lib, "glCopyImageSubData", None)  # GL 4.3
        if self.copy_image is not None:
            self.copy_image.argtypes = [ctypes.c_uint, ctypes.c_uint, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_int, ctypes.c_uint, ctypes.c_uint, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int]
            self.copy_image.restype = None


_RAW: _RawGL | None = None


def _raw() -> _RawGL:
    """The raw GL entry points, loaded on first use."""
    global _RAW
    if _RAW is None:
        _RAW = _RawGL()
    return _RAW


def attach_cube_face(fbo: moderngl.Framebuffer, cube: moderngl.TextureCube, face: int, level: int,
                     attachment: int = 0) -> None:
    """Bind ``fbo`` and make mip ``level`` of cube ``face`` (0..5 = +X -X +Y -Y +Z -Z) its
    colour ``attachment``, so that drawing renders into that face.

    ``fbo`` should have been made with a 2-D colour texture of the level's size, so moderngl's
    viewport matches; only the attachment is swapped here.
    """
    fbo.use()
    _raw().fb_tex2d(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + attachment, GL_TEXTURE_CUBE_MAP_POSITIVE_X + face,
                  cube.glo, level)


def attach_cube_layers(fbo: moderngl.Framebuffer, cube: moderngl.TextureCube, level: int,
                       attachment: int = 0) -> None:
    """Bind ``fbo`` and make mip ``level`` of ``cube``, all six faces (layers 0..5 = +X -X +Y
    -Y +Z -Z), its layered colour ``attachment``: one draw through a geometry shader that sets
    ``gl_Layer`` (cube_layers.geom.glsl) fills every face. ``fbo`` as for
    :func:`attach_cube_face`."""
    fbo.use()
    _raw().fb_tex(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + attachment, cube.glo, level)


def can_copy_images(ctx: moderngl.Context) -> bool:
    """Whether :func:`copy_atlas_to_cube` works here (GL 4.3's glCopyImageSubData)."""
    return _raw().copy_image is not None and ctx.version_code >= 430


def copy_atlas_to_cube(atlas: moderngl.Texture, cube: moderngl.TextureCube, level: int, size: int) -> None:
    """Copy the six ``size`` x ``size`` faces laid side by side in the 2-D ``atlas`` (face f at
    x = f size, the order +X -X +Y -Y +Z -Z) into mip ``level`` of ``cube``, texel for texel."""
    copy = _raw().copy_image
    for f in range(6):
        copy(atlas.glo, GL_TEXTURE_2D, 0, f * size, 0, 0,
                        cube.glo, GL_TEXTURE_CUBE_MAP, level, 0, 0, f, size, size, 1)
