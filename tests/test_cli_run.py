"""End to end: `probelit run`, `composite` and `live` on a short synthetic capture."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
import trimesh

from probelit.apps.cli import main
from probelit.io.video import VideoWriter, read_video, video_info

pytestmark = pytest.mark.gl

N_FRAMES = 4
BALL_R = 0.03


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """Frames of the synthetic rig seen from a slow orbit, camera/rig files, a ball model."""
    from probelit.synth import DEFAULT_CAMERA_FILE, DEFAULT_RIG_FILE, orbit_sequence

    d = tmp_path_factory.mktemp("capture")
    (d / "frames").mkdir()
    truths = []
    for i, f in enumerate(orbit_sequence(N_FRAMES, azimuth_span_deg=15, supersample=1)):
        cv2.imwrite(str(d / "frames" / f"frame_{i:03d}.png"), f.image_bgr)
        truths.append(f.truth)
    shutil.copy(DEFAULT_CAMERA_FILE, d / "camera.yml")
    shutil.copy(DEFAULT_RIG_FILE, d / "rig.yml")
    ball = trimesh.creation.icosphere(3, BALL_R)
    ball.apply_translation((0, 0, BALL_R))
    ball.export(d / "ball.obj")
    return d, truths


def common(d):
    return ["--camera", str(d / "camera.yml"), "--rig", str(d / "rig.yml"), "--model", str(d / "ball.obj"),
            "--up", "z"]


def around_object_mask(truth, radius_m: float) -> np.ndarray:
    """(H, W) bool: pixels whose floor point lies within ``radius_m`` of the ball's contact, or
    that see the ball's bounding box."""
    cam, pose = truth.camera, truth.pose
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    pts = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2).astype(np.float64), cam.K, cam.dist)
    d = np.concatenate([pts.reshape(-1, 2), np.ones((pts.shape[0], 1))], 1) @ pose.R
    eye = pose.camera_center_m
    t = -eye[2] / d[:, 2]
    hit = eye[:2] + d[:, :2] * t[:, None]
    mask = ((t > 0) & (np.linalg.norm(hit, axis=1) < radius_m)).reshape(cam.height, cam.width)
    corners = np.array([[x, y, z] for x in (-BALL_R, BALL_R) for y in (-BALL_R, BALL_R) for z in (0, 2 * BALL_R)])
    uv, _ = cv2.projectPoints(corners, pose.rvec, pose.t, cam.K, cam.dist)
    hull = cv2.convexHull(uv.reshape(-1, 2).astype(np.float32)).astype(np.int32)
    box = np.zeros(mask.shape, np.uint8)
    cv2.fillConvexPoly(box, hull, 1)
    return mask | cv2.dilate(box, np.ones((5, 5), np.uint8)).astype(bool)


def ball_pixels(truth) -> np.ndarray:
    """(2, 2) pixel positions of the ball's centre and a point halfway up its front."""
    uv, _ = cv2.projectPoints(np.array([[0, 0, BALL_R], [0, 0, 1.5 * BALL_R]]), truth.pose.rvec, truth.pose.t,
                              truth.camera.K, truth.camera.dist)
    return np.round(uv.reshape(-1, 2)).astype(int)


def test_run_writes_a_video_changed_only_around_the_object(capture, capsys):
    d, truths = capture
    out = d / "out.mp4"
    assert main(["run", str(d / "frames"), *common(d), "-o", str(out), "--no-progress", "--crf", "0"]) == 0
    assert f"{N_FRAMES} frames" in capsys.readouterr().out
    info = video_info(out)
    assert (info["width"], info["height"]) == (640, 480)
    frames = list(read_video(out))
    assert len(frames) == N_FRAMES
    # The input through the same (lossless) encoder: only the 4:2:0 colour conversion.
    src = [cv2.imread(str(d / "frames" / f"frame_{i:03d}.png")) for i in range(N_FRAMES)]
    with VideoWriter(d / "input.mp4", fps=30, crf=0) as w:
        for f in src:
            w.write(f)
    coded = list(read_video(d / "input.mp4"))
    for f, c, s, truth in zip(frames, coded, src, truths):
        diff = np.abs(f.astype(int) - c.astype(int)).max(-1)
        # Chroma is shared by 2 x 2 pixels: a change reaches one pixel further.
        far = ~cv2.dilate(around_object_mask(truth, 0.2).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        # Away from the object and its shadow, exactly the input.
        assert far.mean() > 0.3 and np.all(diff[far] == 0)
        # The ball is there: its pixels changed a lot.
        for x, y in ball_pixels(truth):
            assert np.abs(f[y, x].astype(int) - s[y, x].astype(int)).max() > 20


def test_composite_png_is_bit_exact_outside_object_and_shadow(capture, capsys):
    d, truths = capture
    out = d / "still.png"
    js = d / "still.json"
    assert main(["composite", str(d / "frames" / "frame_000.png"), *common(d), "-o", str(out),
                 "--json", str(js)]) == 0
    src = cv2.imread(str(d / "frames" / "frame_000.png"))
    res = cv2.imread(str(out))
    changed = np.any(res != src, -1)
    around = around_object_mask(truths[0], 0.2)
    assert not np.any(changed & ~around)
    assert changed.sum() > 1000  # the ball and its shadow
    # A visible contact shadow: the floor right beside the ball on the camera's side is darker.
    import json

    lighting = json.loads(js.read_text())
    assert lighting["marker_found"] and len(lighting["sh"]) == 9
    pose = truths[0].pose
    toward = np.r_[pose.camera_center_m[:2], 0.0]
    toward = toward / np.linalg.norm(toward) * (BALL_R * 0.55)
    (q,), _ = cv2.projectPoints(toward[None], pose.rvec, pose.t, truths[0].camera.K, truths[0].camera.dist)
    x, y = np.round(q.ravel()).astype(int)
    assert res[y, x].astype(int).sum() < src[y, x].astype(int).sum()


def test_live_runs_headless_on_a_fake_source(capture, capsys, monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    d, _ = capture
    assert main(["live", *common(d), "--source", str(d / "frames"), "--max-frames", "2"]) == 0
    assert "live: 2 frames" in capsys.readouterr().out
    # Darker frames for the probe need a camera to ask: a file goes on without them.
    assert main(["live", *common(d), "--source", str(d / "frames"), "--max-frames", "2", "--probe-exposure", "16"]) == 0
    out = capsys.readouterr().out
    assert "--probe-exposure needs a camera" in out and "live: 2 frames" in out


def test_live_takes_darker_frames_for_the_probe_and_does_not_show_them(capture, capsys, monkeypatch):
    """`probelit live --probe-exposure 16` on a camera (a fake one, V4L2's properties, that
    renders nothing new: its darker frames are the same frames at 1/16 of the light): one
    frame in four comes darker, and the window shows the frame before it instead."""
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    from test_probe_exposure import FakeCamera, _Frame

    import probelit.io.frames as frames_io
    from probelit.core.color import decode_8bit, encode_8bit

    d, _ = capture
    bright = [cv2.imread(str(p)) for p in sorted((d / "frames").glob("*.png"))]
    cam = FakeCamera({1.0: [_Frame(f) for f in bright], 1 / 16: [_Frame(encode_8bit(decode_8bit(f) / 16)) for f in bright]},
                     latency=0)
    shown = []

    def open_camera(index, *, width=None, height=None, max_frames=None):
        frames = (cam.read()[1] for _ in range(8))
        return frames_io.FrameSource(frames, name="fake camera", max_frames=max_frames,
                                     exposure=frames_io.CameraExposure(cam))

    monkeypatch.setattr(frames_io, "open_camera", open_camera)
    make_surface = pygame.surfarray.make_surface
    monkeypatch.setattr(pygame.surfarray, "make_surface", lambda a: (shown.append(np.array(a)), make_surface(a))[1])
    assert main(["live", *common(d), "--probe-exposure", "16"]) == 0
    assert "live: 8 frames, 1 of them darker for the probe" in capsys.readouterr().out
    assert len(shown) == 8 and np.array_equal(shown[4], shown[3])  # the 5th came darker: the 4th stays up
    assert cam.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 3.0  # the camera's own exposure given back


@pytest.mark.parametrize("case", ["camera", "model", "empty", "output", "no_marker", "frames", "brackets"])
def test_bad_input_exits_2_with_one_line(capture, capsys, tmp_path, case):
    d, _ = capture
    args = ["run", str(d / "frames"), *common(d), "-o", str(tmp_path / "o.mp4"), "--no-progress"]
    if case == "camera":
        args[args.index("--camera") + 1] = str(tmp_path / "missing.yml")
        expect = "missing.yml"
    elif case == "model":
        (tmp_path / "junk.obj").write_text("this is not a model\n")
        args[args.index("--model") + 1] = str(tmp_path / "junk.obj")
        expect = "junk.obj"
    elif case == "empty":
        (tmp_path / "none").mkdir()
        args[1] = str(tmp_path / "none")
        expect = "holds no images"
    elif case == "output":
        args[args.index("-o") + 1] = str(tmp_path / "o.txt")
        expect = "o.txt"
    elif case == "no_marker":
        cv2.imwrite(str(tmp_path / "grey.png"), np.full((480, 640, 3), 128, np.uint8))
        args = ["composite", str(tmp_path / "grey.png"), *common(d), "-o", str(tmp_path / "o.png")]
        expect = "no marker"
    elif case == "frames":
        args[1] = str(tmp_path / "nowhere")
        expect = "nowhere"
    else:
        args += ["--brackets", "a.png", "b.png"]
        expect = "--brackets"
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err and "error" in err


def test_pipeline_passes_frames_through_when_the_marker_is_lost(capture):
    from probelit.apps.pipeline import ARPipeline
    from probelit.io.camera_file import load_camera
    from probelit.io.rig_file import load_rig
    from probelit.render.model import load_model

    d, truths = capture
    pipe = ARPipeline(load_camera(d / "camera.yml"), load_rig(d / "rig.yml"), load_model(d / "ball.obj", up="z"),
                      hold_frames=0)
    frame = cv2.imread(str(d / "frames" / "frame_000.png"))
    out, info = pipe.process(frame)
    assert info.found and info.composited and info.renderer_relit and info.shadow_rebuilt
    assert set(info.timings_ms) == {"tracking", "lighting", "render", "floor_shadow", "composite"}
    assert np.allclose(info.pose.t, truths[0].pose.t, atol=0.005)
    # The marker covered: the frame passes through untouched.
    covered = frame.copy()
    covered[150:400, 150:500] = 128
    out2, info2 = pipe.process(covered)
    assert not info2.found and not info2.composited and np.array_equal(out2, covered)
    # Seen again: the cached shadow is reused (same lighting), the object is back.
    out3, info3 = pipe.process(frame)
    assert info3.composited and not info3.shadow_rebuilt
    assert np.abs(out3.astype(int) - out.astype(int)).max() <= 2
    pipe.release()


def test_composite_reads_the_probe_from_brackets(capture, capsys, tmp_path):
    from probelit.synth import default_rig, render_frame

    d, truths = capture
    t = truths[0]
    dark = render_frame(t.camera, default_rig(), t.pose, t.env, exposure=t.exposure / 4, supersample=1)
    cv2.imwrite(str(tmp_path / "dark.png"), dark.image_bgr)
    out = tmp_path / "hdr.png"
    js = tmp_path / "hdr.json"
    assert main(["composite", str(d / "frames" / "frame_000.png"), *common(d), "-o", str(out), "--json", str(js),
                 "--brackets", str(tmp_path / "dark.png")]) == 0
    res, src = cv2.imread(str(out)), cv2.imread(str(d / "frames" / "frame_000.png"))
    for x, y in ball_pixels(t):
        assert np.abs(res[y, x].astype(int) - src[y, x].astype(int)).max() > 20
    assert js.is_file()
