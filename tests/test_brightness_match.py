"""End to end: a virtual sheet of the paper's own albedo, composited beside the real paper,
is as bright as the real paper.

This is what makes a composite look real: the lamps clip in the 8-bit frame and carry most of
the light; lit with the clipped ball alone the object would render several times too dark. The
whole spine runs (tracking, probe, clipped-energy recovery, lighting, renderer, composite).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from probelit import synth
from probelit.apps.pipeline import ARPipeline
from probelit.core.color import decode_8bit
from probelit.render.model import Material, Model

CAM = synth.default_camera()
RIG = synth.default_rig()


def _mean_linear(img: np.ndarray, p: np.ndarray) -> np.ndarray:
    x, y = np.rint(p).astype(int)
    return decode_8bit(img[y - 1:y + 2, x - 1:x + 2]).reshape(-1, 3).mean(0)


@pytest.mark.parametrize("shading", ["pbr", "seed"])
def test_virtual_paper_matches_real_paper(shading):
    env = synth.procedural_room_env()
    pose = synth.orbit_pose(0.45, 55, -100)
    fr = synth.render_frame(CAM, RIG, pose, env, exposure=synth.auto_exposure(env), ball_shadow=True, blur_px=0.5)
    assert synth.lamp_share(env, exposure=synth.auto_exposure(env) * 0.8) > 0.5  # most light clips
    sheet = trimesh.creation.box(extents=(0.03, 0.03, 0.002))
    sheet.apply_translation((0.075, 0.0, 0.001))
    paper = Material.metallic_roughness([RIG.paper_albedo] * 3, metallic=0.0, roughness=1.0, name="paper")
    paper.specular = 0.0  # Lambertian, like the synthetic paper
    pipe = ARPipeline(CAM, RIG, Model.from_trimesh(sheet, paper), shading=shading)
    out, info = pipe.process(fr.image_bgr)
    pipe.release()
    assert info.composited
    on_sheet = synth.project_points(CAM, pose, np.array([[0.075, 0.0, 0.002]]))[0]
    real_paper = _mean_linear(fr.image_bgr, on_sheet)  # the real paper the sheet now covers
    virtual = _mean_linear(out, on_sheet)
    np.testing.assert_allclose(virtual, real_paper, rtol=0.03)


def test_virtual_paper_follows_the_cameras_exposure_without_a_relight():
    """A video whose exposure changes (a frame at a quarter of it, then an auto exposure
    settling at half): on every frame the virtual sheet is as bright as the real paper beside
    it, and the exposure changes re-light nothing (the renderer keeps the lighting in the
    first frame's units; the exposure is applied as the object is composited). Before, the
    quarter frame was held as a possible change of light, its sheet drawn 4 x too bright, and
    the settling exposure lagged behind in the filter."""
    env = synth.procedural_room_env()
    exposure = synth.auto_exposure(env)
    sheet = trimesh.creation.box(extents=(0.03, 0.03, 0.002))
    sheet.apply_translation((0.075, 0.0, 0.001))
    paper = Material.metallic_roughness([RIG.paper_albedo] * 3, metallic=0.0, roughness=1.0, name="paper")
    paper.specular = 0.0
    pipe = ARPipeline(CAM, RIG, Model.from_trimesh(sheet, paper), hold_frames=0)
    relit, ratios, exposures = [], [], []
    for i, k in enumerate([1.0, 1.0, 0.25, 1.0, 0.7, 0.5, 0.5]):
        pose = synth.orbit_pose(0.45, 55, -100)  # (a still camera: only the exposure changes)
        fr = synth.render_frame(CAM, RIG, pose, env, exposure=exposure * k, ball_shadow=True, blur_px=0.5, seed=i)
        out, info = pipe.process(fr.image_bgr)
        assert info.composited
        on_sheet = synth.project_points(CAM, pose, np.array([[0.075, 0.0, 0.002]]))[0]
        ratios.append(float((_mean_linear(out, on_sheet) / _mean_linear(fr.image_bgr, on_sheet)).mean()))
        relit.append(info.renderer_relit)
        exposures.append(info.lighting.meta["filter"]["exposure"])
    pipe.release()
    print(f"\nvirtual / real paper per frame: {np.round(ratios, 3)}; re-lit: {relit}")
    np.testing.assert_allclose(exposures, [1.0, 1.0, 0.25, 1.0, 0.7, 0.5, 0.5], rtol=0.03)
    np.testing.assert_allclose(ratios, 1.0, atol=0.04)
    assert not any(relit[1:])
