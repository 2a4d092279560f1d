"""Rig files: the CONVENTIONS example, every validation error, round trips."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from probelit.core.errors import ProbelitError
from probelit.io.rig_file import load_rig, save_rig

EXAMPLE = {
    "marker": {"family": "aruco", "dictionary": "DICT_4X4_50", "id": 7, "size": 0.10},
    "probe": {"center": [0.0, 0.11, 0.035], "radius": 0.025, "reflectance": 0.8},
}


def _write(tmp_path, data, name="rig.yml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _pattern(tmp_path, name="marker.patt", values=None):
    rng = np.random.default_rng(0)
    vals = rng.integers(0, 256, 4 * 3 * 16 * 16) if values is None else values
    path = tmp_path / name
    path.write_text("\n".join(" ".join(str(v) for v in vals[i:i + 16]) for i in range(0, len(vals), 16)))
    return path


def _with(marker=None, probe=None, **top):
    data = {"marker": dict(EXAMPLE["marker"]), "probe": dict(EXAMPLE["probe"])}
    for key, value in (marker or {}).items():
        if value is None:
            data["marker"].pop(key, None)
        else:
            data["marker"][key] = value
    for key, value in (probe or {}).items():
        if value is None:
            data["probe"].pop(key, None)
        else:
            data["probe"][key] = value
    data.update(top)
    return data


def test_conventions_example(tmp_path):
    rig = load_rig(_write(tmp_path, EXAMPLE))
    m, p = rig.marker, rig.probe
    assert (m.family, m.dictionary, m.id, m.size_m, m.pattern) == ("aruco", "DICT_4X4_50", 7, 0.10, None)
    np.testing.assert_allclose(p.center_m, [0.0, 0.11, 0.035])
    assert p.radius_m == 0.025
    np.testing.assert_allclose(p.reflectance, [0.8, 0.8, 0.8])
    assert rig.paper_albedo == 0.85
    assert rig.source.name == "rig.yml"


def test_defaults_and_rgb_reflectance(tmp_path):
    rig = load_rig(_write(tmp_path, _with(probe={"reflectance": None})))
    np.testing.assert_allclose(rig.probe.reflectance, [1, 1, 1])
    rig = load_rig(_write(tmp_path, _with(probe={"reflectance": [0.7, 0.75, 0.8]}, paper={"albedo": 0.9})))
    np.testing.assert_allclose(rig.probe.reflectance, [0.7, 0.75, 0.8])
    assert rig.paper_albedo == 0.9


def test_apriltag(tmp_path):
    rig = load_rig(_write(tmp_path, _with(marker={"family": "apriltag", "dictionary": "DICT_APRILTAG_36h11",
                                                  "id": 76, "size": 0.065})))
    assert rig.marker.dictionary == "DICT_APRILTAG_36h11" and rig.marker.id == 76


def test_artoolkit_pattern_relative_to_rig_file(tmp_path):
    (tmp_path / "patterns").mkdir()
    patt = _pattern(tmp_path / "patterns", "hiro.patt")
    rig_path = _write(tmp_path, _with(marker={"family": "artoolkit", "dictionary": None, "id": None,
                                              "pattern": "patterns/hiro.patt", "size": 0.08}))
    rig = load_rig(rig_path)
    assert rig.marker.family == "artoolkit" and rig.marker.pattern == patt.resolve()
    assert rig.marker.dictionary is None


@pytest.mark.parametrize("data, field", [
    (_with(marker={"family": "qr"}), "marker.family"),
    (_with(marker={"size": -0.1}), "marker.size"),
    (_with(marker={"size": 0}), "marker.size"),
    (_with(marker={"size": "big"}), "marker.size"),
    (_with(marker={"dictionary": "DICT_5X5_3"}), "marker.dictionary"),
    (_with(marker={"dictionary": "DICT_APRILTAG_36h11"}), "marker.dictionary"),  # aruco family
    (_with(marker={"family": "apriltag", "dictionary": "DICT_4X4_50"}), "marker.dictionary"),
    (_with(marker={"id": None}), "marker.id"),
    (_with(marker={"id": -1}), "marker.id"),
    (_with(marker={"id": 50}), "marker.id"),  # DICT_4X4_50 has ids 0..49
    (_with(marker={"id": "seven"}), "marker.id"),
    (_with(marker={"family": "artoolkit", "dictionary": None, "id": None}), "marker.pattern"),
    (_with(marker={"family": "artoolkit", "pattern": "missing.patt"}), "marker.pattern"),
    (_with(probe={"radius": 0}), "probe.radius"),
    (_with(probe={"radius": -0.02}), "probe.radius"),
    (_with(probe={"radius": None}), "probe.radius"),
    (_with(probe={"center": [0, 0.1]}), "probe.center"),
    (_with(probe={"center": None}), "probe.center"),
    (_with(probe={"reflectance": 1.2}), "probe.reflectance"),
    (_with(probe={"reflectance": 0}), "probe.reflectance"),
    (_with(probe={"reflectance": [0.8, 0.8]}), "probe.reflectance"),
    (_with(probe={"reflectance": [0.8, 0.8, -0.1]}), "probe.reflectance"),
    (_with(paper={"albedo": 1.5}), "paper.albedo"),
    (_with(paper={"albedo": [0.8, 0.8, 0.8]}), "paper.albedo"),
    ({"probe": EXAMPLE["probe"]}, "marker"),
    ({"marker": EXAMPLE["marker"]}, "probe"),
    (["not", "a", "mapping"], "top level"),
])
def test_bad_field_names_file_and_field(tmp_path, data, field):
    path = _write(tmp_path, data)
    with pytest.raises(ProbelitError) as err:
        load_rig(path)
    msg = str(err.value)
    assert str(path.resolve()) in msg or str(path) in msg
    assert f"{field}:" in msg and "\n" not in msg


def test_unreadable_pattern_file(tmp_path):
    _pattern(tmp_path, "short.patt", values=np.arange(100))
    path = _write(tmp_path, _with(marker={"family": "artoolkit", "pattern": "short.patt"}))
    with pytest.raises(ProbelitError, match="marker.pattern.*short.patt"):
        load_rig(path)


def test_not_yaml_and_missing(tmp_path):
    bad = tmp_path / "bad.yml"
    bad.write_text("marker: [unclosed\n")
    with pytest.raises(ProbelitError, match="not readable as YAML"):
        load_rig(bad)
    with pytest.raises(ProbelitError, match="not found"):
        load_rig(tmp_path / "none.yml")


def test_round_trip(tmp_path):
    (tmp_path / "p").mkdir()
    _pattern(tmp_path / "p", "m.patt")
    src = _write(tmp_path / "p", _with(marker={"family": "artoolkit", "dictionary": None, "id": None,
                                               "pattern": "m.patt"},
                                       probe={"reflectance": [0.7, 0.75, 0.8]}, paper={"albedo": 0.8}))
    rig = load_rig(src)
    out = tmp_path / "elsewhere" / "rig.yml"
    save_rig(out, rig)
    back = load_rig(out)
    assert back.marker == rig.marker
    np.testing.assert_allclose(back.probe.center_m, rig.probe.center_m)
    np.testing.assert_allclose(back.probe.reflectance, rig.probe.reflectance)
    assert back.probe.radius_m == rig.probe.radius_m and back.paper_albedo == 0.8
    assert "../p/m.patt" in out.read_text()  # stored relative to the new file
    aruco = load_rig(_write(tmp_path, EXAMPLE))
    save_rig(tmp_path / "a.yml", aruco)
    assert load_rig(tmp_path / "a.yml").marker == aruco.marker
