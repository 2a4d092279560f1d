"""`probelit lighting` end to end on a synthetic frame, the no-marker path, and the bracket merge."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from probelit.apps.cli import main
from probelit.apps.cmd_lighting import merge_brackets
from probelit.core.color import encode_8bit, luminance
from probelit.core.envmap import read_env
from probelit.core.errors import ProbelitError
from probelit.lighting.json_io import read_lighting_json
from probelit.synth import (DEFAULT_CAMERA_FILE, DEFAULT_RIG_FILE, auto_exposure, default_camera, default_rig,
                            floor_irradiance, orbit_pose, procedural_room_env, render_frame)


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    env = procedural_room_env(256, 128)
    pose = orbit_pose(0.45, 50.0, -100.0)
    exposure = auto_exposure(env)
    fr = render_frame(default_camera(), default_rig(), pose, env, exposure=exposure, supersample=1, seed=2)
    d = tmp_path_factory.mktemp("lighting_cli")
    cv2.imwrite(str(d / "frame.png"), fr.image_bgr)
    dark = encode_8bit(fr.linear_rgb / 8.0)  # a bracket 3 stops darker
    cv2.imwrite(str(d / "dark.png"), dark)
    return dict(dir=d, fr=fr, pose=pose, E=floor_irradiance(env) * exposure)


def _args(frame, *extra):
    return ["lighting", str(frame["dir"] / "frame.png"), "--camera", str(DEFAULT_CAMERA_FILE),
            "--rig", str(DEFAULT_RIG_FILE), *extra]


def test_lighting_command_writes_json_env_and_report(frame, capsys):
    d = frame["dir"]
    rc = main(_args(frame, "--json", str(d / "L.json"), "--env", str(d / "env.hdr"), "--report", str(d / "R.png")))
    assert rc == 0
    out = capsys.readouterr().out
    assert "ball r =" in out and "not recovered" not in out
    lighting, raw = read_lighting_json(d / "L.json")
    assert raw["marker_found"] is True
    R = np.asarray(raw["pose"]["R"])
    angle = np.degrees(np.arccos(np.clip((np.trace(R @ frame["pose"].R.T) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert np.linalg.norm(np.asarray(raw["pose"]["t"]) - frame["pose"].t) < 0.005
    assert raw["probe"]["radius_px"] == pytest.approx(frame["fr"].truth.probe_radius_px, rel=0.05)
    assert np.linalg.norm(np.asarray(raw["probe"]["center_px"]) - frame["fr"].truth.probe_center_px) < 1.5
    assert raw["env"] == str(d / "env.hdr")
    assert lighting.lights and all(L.direction[2] > 0 for L in lighting.lights)
    # The floor's irradiance from the JSON's SH matches the truth within 3 %.
    from probelit.core.sh import sh_irradiance

    e = sh_irradiance(lighting.sh, np.array([0, 0, 1], np.float32))
    assert float(luminance(e)) == pytest.approx(float(luminance(frame["E"].astype(np.float32))), rel=0.03)
    env = read_env(d / "env.hdr")
    assert env.shape == (128, 256, 3)
    report = cv2.imread(str(d / "R.png"))
    assert report is not None and report.shape[1] == 1280 and report.shape[0] > 300


def test_a_rig_file_with_the_ball_off_is_reported(frame, capsys):
    """The ball 2.5 mm off where the rig file says: the lighting is still read (the edge
    search finds the ball) and the command says how far off it is; with the true rig it says
    nothing of the kind."""
    import dataclasses

    from probelit.io.rig_file import load_rig, save_rig

    rig = load_rig(DEFAULT_RIG_FILE)
    moved = dataclasses.replace(rig.probe, center_m=np.asarray(rig.probe.center_m) + (0.0025, 0.0, 0.0))
    save_rig(frame["dir"] / "rig_off.yml", dataclasses.replace(rig, probe=moved))
    args = ["lighting", str(frame["dir"] / "frame.png"), "--camera", str(DEFAULT_CAMERA_FILE),
            "--rig", str(frame["dir"] / "rig_off.yml"), "--json", str(frame["dir"] / "L_off.json")]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "check the probe centre in the rig file" in out
    mm = float(out.split(" mm) from where")[0].rsplit("(", 1)[1])
    assert 1.5 < mm < 3.0  # the image-plane part of 2.5 mm
    _, raw = read_lighting_json(frame["dir"] / "L_off.json")
    assert np.linalg.norm(np.asarray(raw["probe"]["center_px"]) - frame["fr"].truth.probe_center_px) < 0.5
    assert main(_args(frame)) == 0
    assert "check the probe centre" not in capsys.readouterr().out


def test_seed_lights_option(frame):
    d = frame["dir"]
    assert main(_args(frame, "--json", str(d / "seed.json"), "--lights", "seed")) == 0
    raw = json.loads((d / "seed.json").read_text())
    assert len(raw["lights"]) == 1
    assert raw["lighting_meta"]["method"] == "seed"


def test_no_marker_exits_2_and_still_writes_json(tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 128, np.uint8))
    out = tmp_path / "L.json"
    rc = main(["lighting", str(blank), "--camera", str(DEFAULT_CAMERA_FILE), "--rig", str(DEFAULT_RIG_FILE),
               "--json", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "blank.png" in err and "marker" in err and len(err.strip().splitlines()) == 1
    assert json.loads(out.read_text())["marker_found"] is False


def test_unreadable_frame_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    rc = main(["lighting", str(bad), "--camera", str(DEFAULT_CAMERA_FILE), "--rig", str(DEFAULT_RIG_FILE)])
    assert rc == 2
    assert "bad.png" in capsys.readouterr().err


def test_brackets_merge_to_the_linear_frame(frame):
    fr = frame["fr"]
    img = cv2.imread(str(frame["dir"] / "frame.png"))
    dark = cv2.imread(str(frame["dir"] / "dark.png"))
    merged = merge_brackets([img, dark], ["frame.png", "dark.png"])
    truth = fr.linear_rgb
    ok = (truth > 0.05) & (truth < 6.0)  # above the 8-bit noise floor, below the dark frame's clip
    rel = np.abs(merged[ok] / truth[ok] - 1)
    print(f"\nbracket merge: median relative error {100 * np.median(rel):.2f} %, "
          f"clipped texels recovered up to {truth[ok].max():.1f} x the clip level")
    assert np.median(rel) < 0.02
    over = ok & (truth > 1.2)  # clipped in the frame, seen in the dark bracket
    assert over.any() and np.median(np.abs(merged[over] / truth[over] - 1)) < 0.05
    with pytest.raises(ProbelitError, match="dark.png"):
        merge_brackets([img, dark[:100]], ["frame.png", "dark.png"])


def test_brackets_option_runs(frame):
    d = frame["dir"]
    assert main(_args(frame, "--json", str(d / "B.json"), "--brackets", str(d / "dark.png"))) == 0
    raw = json.loads((d / "B.json").read_text())
    assert raw["marker_found"] is True and raw["lights"]


def test_ball_out_of_frame_exits_2_with_marker_in_json(frame, tmp_path, capsys):
    rig = DEFAULT_RIG_FILE.read_text().replace("center: [0.0, 0.11, 0.035]", "center: [0.0, 2.0, 0.035]")
    assert "2.0, 0.035" in rig
    (tmp_path / "rig.yml").write_text(rig)
    out = tmp_path / "L.json"
    rc = main(["lighting", str(frame["dir"] / "frame.png"), "--camera", str(DEFAULT_CAMERA_FILE),
               "--rig", str(tmp_path / "rig.yml"), "--json", str(out)])
    assert rc == 2
    assert "frame.png" in capsys.readouterr().err
    raw = json.loads(out.read_text())
    assert raw["marker_found"] is True and raw["pose"] is not None and raw["sh"] is None


def test_lighting_command_says_when_the_paper_is_clipped(tmp_path, capsys):
    """Overexposed so that the paper itself clips: the clipped lamps' light cannot be recovered,
    and the command says so (and why) instead of lighting the object too dark in silence."""
    env = procedural_room_env(256, 128)
    pose = orbit_pose(0.45, 50.0, -100.0)
    fr = render_frame(default_camera(), default_rig(), pose, env, exposure=4.0 * auto_exposure(env), supersample=1,
                      seed=2)
    cv2.imwrite(str(tmp_path / "bright.png"), fr.image_bgr)
    rc = main(["lighting", str(tmp_path / "bright.png"), "--camera", str(DEFAULT_CAMERA_FILE), "--rig",
               str(DEFAULT_RIG_FILE)])
    assert rc == 0
    assert "not recovered; lower the exposure" in capsys.readouterr().out
