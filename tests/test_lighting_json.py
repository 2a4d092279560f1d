"""The lighting JSON (CONVENTIONS.md "Lighting JSON"): exact keys, round trip, bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from probelit.core.envmap import equirect_directions, write_env
from probelit.core.errors import ProbelitError
from probelit.core.types import Pose
from probelit.lighting.estimate import lighting_from_env
from probelit.lighting.json_io import read_lighting_json, write_lighting_json
from probelit.probe.environment import ProbeObservation
from probelit.synth import Lamp, add_lamps


def _lighting():
    z = equirect_directions(128, 64)[..., 2:3]
    env = add_lamps(np.repeat(0.2 + 0.1 * z, 3, axis=2).astype(np.float32),
                    [Lamp([0.3, 0.2, 0.93], [2.0, 1.9, 1.7], 0.05), Lamp([-0.6, 0.1, 0.5], 1.2, 0.05)])
    return lighting_from_env(env)


def test_round_trip_and_contract_keys(tmp_path):
    lighting = _lighting()
    pose = Pose.look_at([0.3, -0.2, 0.4], [0, 0, 0])
    obs = ProbeObservation(np.array([320.0, 200.0]), 31.5, 1.0, 0.8)
    p = tmp_path / "L.json"
    write_lighting_json(p, lighting, pose, obs, True, "ENV.hdr")
    d = json.loads(p.read_text())
    assert {"marker_found", "pose", "probe", "sh", "lights", "env"} <= set(d)
    assert d["marker_found"] is True
    assert set(d["pose"]) == {"R", "t"} and np.shape(d["pose"]["R"]) == (3, 3) and len(d["pose"]["t"]) == 3
    assert {"center_px", "radius_px", "visible_fraction"} <= set(d["probe"])
    assert np.shape(d["sh"]) == (9, 3)
    assert d["env"] == "ENV.hdr"
    assert len(d["lights"]) == len(lighting.lights) >= 2
    for L in d["lights"]:
        assert {"direction", "color", "solid_angle"} <= set(L)
    irr = [np.dot(L["color"], [0.2126, 0.7152, 0.0722]) for L in d["lights"]]
    assert irr == sorted(irr, reverse=True)  # strongest first

    back, raw = read_lighting_json(p)
    assert raw["probe"]["radius_px"] == 31.5
    np.testing.assert_allclose(back.sh, lighting.sh, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(back.sh_ambient, lighting.sh_ambient, rtol=1e-6, atol=1e-9)
    for a, b in zip(back.lights, lighting.lights):
        np.testing.assert_allclose(a.direction, b.direction, atol=1e-8)
        np.testing.assert_allclose(a.color, b.color, rtol=1e-8)
        assert a.solid_angle == pytest.approx(b.solid_angle)
        assert a.extent_rad == pytest.approx(b.extent_rad)
    np.testing.assert_allclose(raw["pose"]["R"], pose.R, atol=1e-8)


def test_no_marker_json_has_every_key(tmp_path):
    p = tmp_path / "none.json"
    write_lighting_json(p, None, None, None, False, None)
    d = json.loads(p.read_text())
    assert d["marker_found"] is False
    assert {"pose", "probe", "sh", "lights", "env"} <= set(d)
    lighting, raw = read_lighting_json(p)
    assert lighting is None and raw["marker_found"] is False


def test_reads_the_conventions_example_with_extra_keys(tmp_path):
    d = {"marker_found": True, "pose": {"R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.5]},
         "probe": {"center_px": [320.0, 200.0], "radius_px": 31.5, "visible_fraction": 1.0},
         "sh": [[0.1, 0.1, 0.1]] * 9,
         "lights": [{"direction": [0.3, 0.2, 0.93], "color": [2.0, 1.9, 1.7], "solid_angle": 0.02}],
         "env": "ENV.hdr", "something_new": 42}
    p = tmp_path / "ex.json"
    p.write_text(json.dumps(d))
    lighting, raw = read_lighting_json(p)
    assert raw["something_new"] == 42
    assert np.linalg.norm(lighting.lights[0].direction) == pytest.approx(1.0)
    assert lighting.sh_ambient is None and lighting.lights[0].extent_rad == 0.0


def test_env_is_loaded_relative_to_the_json(tmp_path):
    lighting = _lighting()
    write_env(tmp_path / "env.hdr", lighting.env.equirect)
    write_lighting_json(tmp_path / "L.json", lighting, None, None, True, "env.hdr")
    back, _ = read_lighting_json(tmp_path / "L.json", load_env=True)
    np.testing.assert_allclose(back.env.equirect, lighting.env.equirect, rtol=0.02, atol=1e-4)


@pytest.mark.parametrize("text,msg", [
    ("not json", "not a lighting JSON"),
    ('{"marker_found": true}', "lacks"),
    ('{"marker_found": true, "pose": null, "probe": null, "sh": [[1, 2]], "lights": [], "env": null}', "sh"),
    ('{"marker_found": true, "pose": null, "probe": null, "sh": ' + json.dumps([[0, 0, 0]] * 9)
     + ', "lights": [{"direction": [0, 0, 1]}], "env": null}', "lights[0]"),
])
def test_bad_files_raise_probelit_error(tmp_path, text, msg):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(ProbelitError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        read_lighting_json(p)
    with pytest.raises(ProbelitError, match="no such file"):
        read_lighting_json(tmp_path / "missing.json")
