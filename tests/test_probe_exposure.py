"""Darker frames for the probe in a live stream (apps.probe_exposure, io.frames.CameraExposure),
with a fake camera that renders the synthetic room at the exposure it was last set to."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probelit import synth
from probelit.apps.probe_exposure import ProbeExposure
from probelit.core.color import encode_8bit
from probelit.io.frames import CameraExposure

CAM = synth.default_camera()
RIG = synth.default_rig()
BASE = 156.0  # V4L2's exposure_absolute, 100 us units


@pytest.fixture(scope="module")
def room():
    """The benchmark's recipe on courtyard.exr (its sky clips wide at auto exposure, with the
    sun and an added lamp in it), seen from one still view: three noisy frames at the exposure
    and three at 1/16 of it."""
    from test_exposure_memory import courtyard_scene

    env, exposure = courtyard_scene()
    pose = synth.orbit_pose(0.45, 50, -60, (0, 0.05, 0))
    frames = {k: [synth.render_frame(CAM, RIG, pose, env, exposure=exposure * k, seed=s, ball_shadow=True,
                                     blur_px=0.5, noise_std=0.002) for s in range(3)] for k in (1.0, 1 / 16)}
    return env, exposure, pose, frames


class _Frame:
    def __init__(self, image_bgr):
        self.image_bgr = image_bgr


def _flat_frames():
    """Frames a camera's schedule needs no more than the brightness of: a textured grey at the
    exposure and at 1/16 of it (linear 0.4 and 0.025, with noise)."""
    rng = np.random.default_rng(0)
    out = {}
    for k in (1.0, 1 / 16):
        lin = np.clip(0.4 * k * (1 + 0.2 * rng.standard_normal((3, 48, 64, 3))), 0, 1)
        out[k] = [_Frame(encode_8bit(x.astype(np.float32))) for x in lin]
    return out


class FakeCamera:
    """cv2.VideoCapture's get/set/read as V4L2 has them (auto exposure 3, manual 1, the
    exposure in 100 us units), a new setting reaching the frames ``latency`` frames later;
    ``ignores``: a camera that accepts the settings and does nothing."""

    def __init__(self, frames, latency: int = 1, ignores: bool = False) -> None:
        self.frames, self.latency, self.ignores = frames, latency, ignores
        self.props = {cv2.CAP_PROP_AUTO_EXPOSURE: 3.0, cv2.CAP_PROP_EXPOSURE: BASE}
        self.pipeline = [BASE] * latency  # exposures of the frames already on their way
        self.n = 0
        self.delivered: list[float] = []

    def get(self, prop):
        return self.props.get(prop, 0.0)

    def set(self, prop, value):
        self.props[prop] = float(value)
        return True

    def read(self):
        exposure = BASE if self.ignores else self.props[cv2.CAP_PROP_EXPOSURE]
        self.pipeline.append(exposure)
        now = self.pipeline.pop(0)
        self.delivered.append(now)
        k = 1.0 if now >= BASE / 2 else 1 / 16
        frame = self.frames[k][self.n % len(self.frames[k])].image_bgr
        self.n += 1
        return True, frame


def _run(camera, n, pipe=None):
    probe = ProbeExposure(CameraExposure(camera), 16, 4)
    assert probe.start()
    hidden, infos = [], []
    for _ in range(n):
        _, frame = camera.read()
        hidden.append(probe.frame_done(frame))
        if pipe is not None:  # (as probelit live: a darker frame's lighting only)
            infos.append(pipe.process(frame, lighting_only=hidden[-1])[1])
        if probe.message:
            break
    return probe, hidden, infos


def test_one_frame_in_four_comes_darker_and_is_told_apart():
    """Asked for 1/16 on every 4th frame, a camera whose settings reach the frames one frame
    late delivers the darker ones a frame later: those, and only those, are the darker ones.
    At the end the camera gets its exposure and its auto exposure back."""
    cam = FakeCamera(_flat_frames(), latency=1)
    probe, hidden, _ = _run(cam, 14)
    darker = [e < BASE for e in cam.delivered]
    assert hidden == darker and sum(darker) == 3
    assert darker.index(True) == 5  # asked for after the 4th frame, arrived a frame late
    assert cam.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 1.0 and probe.running
    probe.stop()
    assert cam.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 3.0 and cam.props[cv2.CAP_PROP_EXPOSURE] == BASE


def test_a_camera_that_ignores_the_setting_is_given_up_on():
    cam = FakeCamera(_flat_frames(), ignores=True)
    probe, hidden, _ = _run(cam, 100)
    assert not any(hidden) and not probe.running and len(hidden) == probe.give_up
    assert "does not take the exposure" in probe.message
    assert cam.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 3.0  # given back
    log2 = CameraExposure(type("Dshow", (), {"get": lambda self, p: -6.0, "set": lambda self, p, v: True})())
    assert log2.start() and log2.value_for(16) == -10.0  # a log2 scale where the backend reads negative values


def test_the_darker_frames_give_the_shown_frames_lamps_their_light(room):
    """Through the video pipeline: the frames after the first darker one take the lamps'
    radiance it measured (the exposure memory fills their clipped texels), and their SH
    irradiance comes closer to the truth than with the camera left alone; the darker frames'
    own lighting is at their exposure (measured from the paper)."""
    import trimesh

    from probelit.apps.pipeline import ARPipeline
    from probelit.core.envmap import equirect_directions, resize_equirect
    from probelit.core.sh import sh_irradiance
    from probelit.lighting.sh import irradiance_sh
    from probelit.render.model import Model

    env, exposure, _, frames = room
    up = equirect_directions(32, 16)[:8].reshape(-1, 3)
    truth = sh_irradiance(irradiance_sh(resize_equirect(env, 256, 128) * np.float32(exposure)), up)

    def sh_error(lighting, k=1.0):
        e = sh_irradiance(lighting.sh, up) / np.float32(k)
        return float(np.sqrt(((e - truth) ** 2).sum() / (truth ** 2).sum()))

    errors = {}
    for mode in ("probe", "alone"):
        pipe = ARPipeline(CAM, RIG, Model.from_trimesh(trimesh.creation.box((0.02, 0.02, 0.02))), hold_frames=0)
        cam = FakeCamera(frames, latency=1, ignores=mode == "alone")
        probe, hidden, infos = _run(cam, 11, pipe)
        pipe.release()
        shown = [i for i, h in zip(infos, hidden) if not h]
        errors[mode] = sh_error(shown[-1].lighting)
        if mode == "probe":
            dark = [i for i, h in zip(infos, hidden) if h]
            assert len(dark) == 2 and not any(d.composited for d in dark)  # (lighting only: nothing drawn)
            assert all(d.lighting.meta["filter"]["exposure"] == pytest.approx(1 / 16, rel=0.05) for d in dark)
            assert sh_error(dark[-1].lighting, 1 / 16) < 0.1
            assert shown[-1].lighting.env.meta["exposure_memory"]["filled"] > 20
    print(f"\nSH irradiance error of the last shown frame: {100 * errors['alone']:.1f} % with the camera "
          f"left alone, {100 * errors['probe']:.1f} % with a darker frame in every four")
    assert errors["probe"] < 0.7 * errors["alone"]
