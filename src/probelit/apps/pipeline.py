"""The per-frame pipeline: tracking -> lighting -> renderer -> floor shadow -> composite.

    pipe = ARPipeline(camera, rig, model)
    for frame in frames:
        out, info = pipe.process(frame)

Per frame: the marker tracker gives the pose (filtered; held a few frames when lost); the
lighting is estimated from the mirror ball every frame and folded into a temporal filter; the
renderer's lighting is replaced only when the filtered lighting has changed beyond a tolerance
(it rebuilds environment cubes and shadow maps); the floor shadow is cached the same way
(:class:`~probelit.render.floor_shadow.FloorShadowCaster`); then the object and its shadow are
composited into the frame. When the marker is missing, or no lighting has been seen yet, the
frame passes through untouched. Where the camera's exposure changes (the probe's exposure
memory measures each frame's step from the paper), the filter works in its first frame's
units, the renderer keeps the lighting in them, and the compositor multiplies the object by
the frame's exposure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from probelit.core.color import luminance
from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, Pose, Rig
from probelit.lighting.types import Lighting


@dataclass
class FrameInfo:
    """What happened to one frame.

    ``pose``: the tracked pose (None when missing); ``found``: marker seen in
    this frame (``held``: the last pose was reused); ``lighting``: the filtered lighting used;
    ``lighting_error``: why this frame's probe gave no lighting (None when it did);
    ``renderer_relit`` / ``shadow_rebuilt``: whether this frame replaced the renderer's lighting
    / rebuilt the floor shadow; ``composited``: the object was drawn; ``timings_ms`` per stage.
    """

    index: int
    pose: Pose | None = None
    found: bool = False
    held: bool = False
    lighting: Lighting | None = None
    lighting_error: str | None = None
    renderer_relit: bool = False
    shadow_rebuilt: bool = False
    composited: bool = False
    timings_ms: dict = field(default_factory=dict)


def lighting_changed(a: Lighting | None, b: Lighting | None, *, sh_tol: float = 0.03,
                     direction_tol_deg: float = 3.0, color_tol: float = 0.15, group_deg: float = 15.0) -> bool:
    """Whether ``a`` differs from ``b`` enough to re-light the renderer and recast the shadow:
    relative SH irradiance change above ``sh_tol``, or, around any significant light (at least
    a tenth of the strongest) of either, the lights within ``group_deg`` of it: none in one of
    the two, their luminance-weighted mean direction moved by more than ``direction_tol_deg``,
    or their summed colour changed by more than ``color_tol`` (relative). Lights are compared
    in such groups, not one by one: median cut splits one lamp into two or three lights whose
    shares trade from frame to frame (and two lights of about equal strength swap ranks)
    without the light that reaches the object changing."""
    if a is None or b is None:
        return a is not b
    from probelit.lighting.temporal import irradiance_change

    if irradiance_change(a.sh, b.sh) > sh_tol:
        return True
    la_s, lb_s = _significant(a.lights), _significant(b.lights)
    if not la_s or not lb_s:
        return bool(la_s) != bool(lb_s)
    cos_g, cos_tol = np.cos(np.radians(group_deg)), np.cos(np.radians(direction_tol_deg))
    for centre in la_s + lb_s:
        (da, ca), (db, cb) = _group(la_s, centre.direction, cos_g), _group(lb_s, centre.direction, cos_g)
        if da is None or db is None or float(da @ db) < cos_tol:
            return True
        if np.linalg.norm(ca - cb) > color_tol * max(np.linalg.norm(cb), 1e-9):
            return True
    return False


def _group(lights: list, direction: np.ndarray, cos_g: float):
    """(luminance-weighted mean unit direction, summed colour) of the ``lights`` within the cone
    cos >= ``cos_g`` around ``direction``; (None, 0) when none is."""
    near = [L for L in lights if float(L.direction @ direction) >= cos_g]
    if not near:
        return None, np.zeros(3)
    w = np.maximum(luminance(np.array([L.color for L in near])), 1e-12)
    d = (w[:, None] * np.array([L.direction for L in near])).sum(0)
    return d / max(np.linalg.norm(d), 1e-12), np.sum([L.color for L in near], axis=0)


def _significant(lights: list, share: float = 0.1) -> list:
    """The lights with at least ``share`` of the strongest one's luminance: the faint ones come
    and go with noise and change neither the shading nor the shadow visibly."""
    lum = [float(luminance(L.color)) for L in lights]
    top = max(lum, default=0.0)
    return [L for L, v in zip(lights, lum) if v >= share * top]


_KERNELS_READY = False


def warm_up_kernels() -> None:
    """Compile the probe's and the lighting stage's numba kernels, or load them from numba's
    on-disk cache (under a second), once per process: the first run after an install compiles
    them, which takes tens of seconds."""
    global _KERNELS_READY
    if not _KERNELS_READY:
        from probelit.lighting import kernels as lighting_kernels
        from probelit.probe import kernels as probe_kernels

        probe_kernels.warm_up()
        lighting_kernels.warm_up()
        _KERNELS_READY = True


class ARPipeline:
    """Composites ``model`` into frames of ``camera`` showing ``rig``.

    ``model``: a :class:`probelit.render.model.Model` already placed in M. ``shading``: 'pbr' or
    'seed'. ``lighting``: a fixed Lighting to use instead of estimating it from the probe.
    ``light_grid``/``ambient_grid``/``shadow_resolution``/``lights_per_frame``: floor shadow
    (see :class:`~probelit.render.floor_shadow.FloorShadowCaster`). ``response``: inverse camera
    response (256, 3) for decoding/encoding; default sRGB. ``fps``: frame rate for the filters.
    Frames of another size than the camera's get the camera rescaled to them.
    """

    def __init__(self, camera: Camera, rig: Rig, model, *, shading: str = "pbr", msaa: int = 4,
                 ctx=None, lighting: Lighting | None = None, light_grid: int = 5, ambient_grid: int = 8,
                 shadow_resolution: int = 384, lights_per_frame: int | None = None,
                 response: np.ndarray | None = None, fps: float = 30.0, hold_frames: int = 5,
                 lighting_kw: dict | None = None) -> None:
        from probelit.lighting.temporal import LightingFilter
        from probelit.probe.capture import ClipLevelMemory, CompressionVote
        from probelit.probe.exposure_memory import ExposureMemory
        from probelit.probe.shadow_memory import ShadowMemory
        from probelit.render.context import gl_context
        from probelit.render.floor_shadow import FloorShadowCaster

        self.camera, self.rig, self.model = camera, rig, model
        self.ctx = ctx or gl_context()
        self.shading, self.msaa, self.response, self.fps = shading, msaa, response, fps
        self.hold_frames = hold_frames
        self.fixed_lighting = lighting
        self.lighting_kw = dict(lighting_kw or {})
        self.lighting_filter = LightingFilter()
        self.shadow_memory = ShadowMemory()  # the lamps' shadows seen on earlier frames
        self.compression = CompressionVote()  # whether the video went through a codec, once
        self.clip_memory = ClipLevelMemory()  # the sensor's clip level, where under code 255
        self.exposure_memory = ExposureMemory()  # the lamps as darker frames saw them
        self.shadow_caster = FloorShadowCaster(self.ctx, light_grid=light_grid, ambient_grid=ambient_grid,
                                               resolution=shadow_resolution, lights_per_frame=lights_per_frame)
        self.shadow_caster.set_model(model)
        self.renderer = None
        self.compositor = None
        self.tracker = None
        self._frame_size: tuple[int, int] | None = None
        self._renderer_lighting: Lighting | None = None
        self.lighting: Lighting | None = None  # the filtered lighting, latest
        self.frames = 0
        self._setup(camera)
        if lighting is None:
            warm_up_kernels()  # so that the first frame does not compile them

    def _setup(self, camera: Camera) -> None:
        """Camera-dependent stages (rebuilt when the frame size changes)."""
        from probelit.composite.differential import Compositor
        from probelit.render.renderer import Renderer
        from probelit.tracking.tracker import MarkerTracker

        for stage in (self.renderer, self.compositor):
            if stage is not None:
                stage.release()
        self.camera = camera
        self.tracker = MarkerTracker(camera, self.rig.marker, hold_frames=self.hold_frames, fps=self.fps)
        self.renderer = Renderer(camera, shading=self.shading, msaa=self.msaa, ctx=self.ctx)
        self.renderer.set_model(self.model)
        self.compositor = Compositor(camera, self.ctx, response=self.response)
        self._renderer_lighting = None
        self._frame_size = (camera.width, camera.height)

    def _check_frame(self, frame_bgr: np.ndarray) -> np.ndarray:
        f = np.asarray(frame_bgr)
        if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
            raise ProbelitError(f"frame {self.frames}: a BGR 8-bit image is needed, not {f.dtype} {f.shape}")
        if (f.shape[1], f.shape[0]) != self._frame_size:
            from probelit.io.camera_file import camera_for_frame

            self._setup(camera_for_frame(self.camera, f.shape[1], f.shape[0]))
        return f

    def estimate(self, frame_bgr: np.ndarray, pose: Pose) -> tuple[Lighting | None, str | None]:
        """This frame's raw lighting from the probe (None and the reason when unusable);
        ``frame_bgr`` may also be linear RGB float32 (e.g. merged brackets)."""
        from probelit.lighting.estimate import estimate_lighting

        try:
            # the filter weighs the frame down while the camera moves (pose_stable there), once
            raw = estimate_lighting(frame_bgr, self.camera, self.rig, pose, shadow_memory=self.shadow_memory,
                                    compressed=self.compression.decision, clip_level=self.clip_memory.level,
                                    exposure_memory=self.exposure_memory, **self.lighting_kw)
            self.compression.add(raw.meta)
            self.clip_memory.add(raw.meta)
            return raw, None
        except ProbelitError as err:  # the ball is cut, too small, blurred...: keep the last
            return None, str(err)

    def process(self, frame_bgr: np.ndarray, timestamp_s: float | None = None, *,
                probe_linear: np.ndarray | None = None, lighting_only: bool = False) -> tuple[np.ndarray, FrameInfo]:
        """Composite one BGR uint8 frame; returns (the frame out, its FrameInfo).

        ``probe_linear``: linear RGB (H, W, 3) of the same view to read the probe from instead
        of the frame (an HDR merge of exposure brackets). ``lighting_only``: track and take the
        frame's lighting in, but draw nothing (a frame taken darker for the probe, not shown):
        the frame comes back as it is."""
        frame = self._check_frame(frame_bgr)
        info = FrameInfo(self.frames)
        self.frames += 1
        t = {}
        t0 = time.perf_counter()
        tracked = self.tracker.update(frame, timestamp_s)
        t["tracking"] = 1e3 * (time.perf_counter() - t0)
        info.found, info.held = bool(tracked.found), bool(tracked.held)
        pose = info.pose = tracked.pose
        if pose is None:
            info.timings_ms = t
            return frame.copy(), info

        t0 = time.perf_counter()
        if self.fixed_lighting is not None:
            self.lighting = self.fixed_lighting
        elif tracked.found:
            src = frame if probe_linear is None else probe_linear
            raw, err = self.estimate(src, tracked.raw_pose or pose)
            info.lighting_error = err
            if raw is not None:
                # the exposure's change since the last frame, as the probe measured it (the
                # paper's brightness, checked against the map's): the filter divides it out
                fill = (raw.env.meta.get("exposure_memory") if raw.env is not None else None) or {}
                self.lighting = self.lighting_filter.update(raw, pose_stable=bool(tracked.stable),
                                                            exposure_step=fill.get("exposure_step"))
        t["lighting"] = 1e3 * (time.perf_counter() - t0)
        info.lighting = self.lighting
        if self.lighting is None or lighting_only:  # nothing to light the object with yet, or not wanted
            info.timings_ms = t
            return frame.copy(), info

        t0 = time.perf_counter()
        # The renderer's lighting in the filter's units (its first frame's exposure) and the
        # frame's exposure applied as the object is composited: an exposure change re-lights
        # nothing.
        gain = 1.0 if self.fixed_lighting is not None else float(
            self.lighting.meta.get("filter", {}).get("exposure", 1.0))
        if self._renderer_lighting is None or lighting_changed(self.lighting.scaled(1.0 / gain, env=False),
                                                               self._renderer_lighting):
            reference = self.lighting.scaled(1.0 / gain)
            self.renderer.set_lighting(reference)
            self._renderer_lighting = reference
            info.renderer_relit = True
        layer = self.renderer.render(pose)
        t["render"] = 1e3 * (time.perf_counter() - t0)

        t0 = time.perf_counter()
        before = self.shadow_caster.rebuilds
        # the shadow follows the lighting the object is drawn with (recast only on a re-light)
        shadow = self.shadow_caster.update(self._renderer_lighting)
        info.shadow_rebuilt = self.shadow_caster.rebuilds != before
        t["floor_shadow"] = 1e3 * (time.perf_counter() - t0)

        t0 = time.perf_counter()
        out = self.compositor.composite(frame, pose, layer, shadow, layer_gain=gain)
        t["composite"] = 1e3 * (time.perf_counter() - t0)
        info.composited = True
        info.timings_ms = t
        return out, info

    def release(self) -> None:
        for stage in (self.renderer, self.compositor, self.shadow_caster):
            if stage is not None:
                stage.release()
