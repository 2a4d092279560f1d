"""`probelit demo` runs the whole spine on its own synthetic capture and writes what it says."""

from __future__ import annotations

import json

import cv2
import numpy as np

from probelit.apps.cli import main


def test_demo_writes_composites_report_and_lighting(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--frames", "3", "--width", "320", "--height", "240"]) == 0
    printed = capsys.readouterr().out
    for name in ("input.mp4", "composite_pbr.mp4", "composite_seed.mp4", "still_pbr.png", "still_seed.png",
                 "side_by_side_pbr.png", "side_by_side_seed.png", "lighting_report.png", "lighting.json",
                 "environment.hdr", "camera.yml", "rig.yml", "model.glb"):
        assert (out / name).is_file(), name
        assert str(out / name) in printed
    side = cv2.imread(str(out / "side_by_side_pbr.png"))
    assert side.shape == (240, 640, 3)
    # the composite differs from the input where the object stands, and not everywhere
    left, right = side[:, :320].astype(int), side[:, 320:].astype(int)
    changed = np.abs(left - right).max(-1) > 8
    changed[:30] = False  # the labels
    assert 0.01 < changed.mean() < 0.5
    lighting = json.loads((out / "lighting.json").read_text())
    assert lighting["marker_found"] is True and len(lighting["sh"]) == 9 and lighting["lights"]
    # the recovered floor irradiance is close to the truth the demo printed
    ratio = float(printed.split("recovered / true: ")[1].split()[0])
    assert 0.85 < ratio < 1.15
