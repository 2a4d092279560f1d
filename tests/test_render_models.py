"""Loading the real models (placement, materials, errors) and rendering each of them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from probelit.core.errors import ProbelitError
from probelit.core.types import Camera, Pose
from probelit.lighting.types import Light, Lighting
from probelit.render.model import Material, load_model, placement_matrix

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
MODELS = DATA / "models"


def _need(name: str) -> Path:
    p = MODELS / name
    if not p.is_file():
        pytest.skip(f"real test data {p} is absent (../shared/data not checked out)")
    return p


def _lighting() -> Lighting:
    sh = np.zeros((9, 3), np.float32)
    sh[0] = 0.3 / 0.282095  # uniform radiance 0.3
    sh[2] = 0.1  # a little brighter from above
    light = Light(np.array([0.4, -0.3, 0.866]) / np.linalg.norm([0.4, -0.3, 0.866]), np.array([1.0, 0.9, 0.8]), 0.02)
    return Lighting(sh=sh, lights=[light])


def test_teapot_obj_y_up_enters_marker_frame_z_up():
    m = load_model(_need("teapot.obj"))
    lo, hi = m.bounds_m
    # The teapot file is +Y up with its base at y = 0: in M it stands on z = 0.
    assert abs(lo[2]) < 1e-6 and hi[2] > 3.0
    assert m.n_triangles == 6320 and m.triangles_m().shape == (6320, 3, 3)
    # Scale, yaw and offset per CONVENTIONS.
    m2 = load_model(_need("teapot.obj"), scale=0.01, yaw_deg=90.0, offset_m=(0.1, 0.0, 0.0))
    T = placement_matrix("y", 0.01, 90.0, (0.1, 0.0, 0.0))
    np.testing.assert_allclose(m2.parts[0].positions_m, m.parts[0].positions_m @ np.linalg.inv(placement_matrix())[:3, :3].T @ T[:3, :3].T + T[:3, 3], atol=1e-6)
    n = m2.parts[0].normals
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)


def test_fuze_obj_mtl_texture_and_phong_mapping():
    m = load_model(_need("fuze.obj"), up="z")
    mat = m.parts[0].material
    assert mat.base_color_texture is not None and mat.base_color_texture.shape[2] == 4
    assert m.parts[0].uvs is not None
    # Kd 1, Ks 1, Ns 0 in the MTL: white base, roughest, not a metal; seed terms kept.
    np.testing.assert_allclose(mat.base_color[:3], 1.0)
    assert mat.roughness == pytest.approx(1.0) and mat.metallic == 0.0
    np.testing.assert_allclose(mat.kd, 1.0)
    np.testing.assert_allclose(mat.ks, 1.0)
    assert m.bounds_m[0, 2] > 0 and m.bounds_m[1, 2] == pytest.approx(0.219, abs=1e-3)


def test_waterbottle_glb_metallic_roughness():
    m = load_model(_need("WaterBottle.glb"))
    mat = m.parts[0].material
    assert mat.base_color_texture is not None and mat.metallic_roughness_texture is not None
    assert mat.metallic == 1.0 and mat.roughness == 1.0  # factors default to 1, textures modulate
    lo, hi = m.bounds_m
    assert hi[2] - lo[2] == pytest.approx(0.26, abs=0.01)  # the bottle is 26 cm tall, +Y up -> +Z


def test_spot_obj_without_mtl_gets_default_material():
    m = load_model(_need("spot.obj"))
    assert m.n_triangles == 5856
    assert m.parts[0].material.name == "default"


def test_bad_models_raise_probelit_error(tmp_path):
    with pytest.raises(ProbelitError, match="no such model file"):
        load_model(tmp_path / "missing.obj")
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"this is not a glb")
    with pytest.raises(ProbelitError, match="bad.glb"):
        load_model(bad)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(ProbelitError, match="empty.obj"):
        load_model(empty)
    with pytest.raises(ProbelitError, match="--scale"):
        load_model(_need("teapot.obj"), scale=-1.0)


def test_material_mappings():
    m = Material.phong(kd=(0.02, 0.02, 0.02), ks=(0.9, 0.8, 0.5), ns=200)
    assert m.metallic > 0.9 and m.roughness == pytest.approx(np.sqrt(2 / 202))
    g = Material.metallic_roughness((0.5, 0.5, 0.5, 1.0), metallic=0.0, roughness=0.5)
    assert g.ns == pytest.approx(2 / 0.25 - 2) and g.kr == 0.0


@pytest.mark.gl
@pytest.mark.parametrize("name,kw", [
    ("teapot.obj", dict(scale=0.02)),
    ("spot.obj", dict(scale=0.1, offset_m=(0.0, 0.0, 0.0737))),
    ("WaterBottle.glb", dict(scale=0.5)),
    ("fuze.obj", dict(up="z")),
])
def test_render_real_model_stands_on_the_marker(name, kw, tmp_path):
    from probelit.render.renderer import Renderer

    model = load_model(_need(name), **kw)
    lo, hi = model.bounds_m
    assert abs(lo[2]) < 5e-3  # stands on the floor (fuze.obj: 4 mm above it in the file)
    cam = Camera.from_fov(240, 180, 50.0)
    c = (lo + hi) / 2
    pose = Pose.look_at(c + np.array([0.6, -0.9, 0.5]) * np.linalg.norm(hi - lo), c)
    r = Renderer(cam, ao=(name == "teapot.obj"), shadow_size=256)
    r.set_model(model)
    r.set_lighting(_lighting())
    layer = r.render(pose)
    img = layer.read()
    alpha = img[..., 3]
    assert np.isfinite(img).all()
    assert (alpha > 0.5).sum() > 1500
    assert 0.0 < img[..., :3][alpha > 0.99].mean() < 2.0
    # The model's lowest point projects to the lowest covered rows (it stands, not hangs).
    x0, y0, x1, y1 = layer.rect
    rows = np.nonzero(alpha.max(1) > 0.5)[0]
    assert y0 <= rows.min() and rows.max() < y1
    # Premultiplied: colour is zero where nothing is covered.
    assert np.abs(img[..., :3][alpha == 0]).max() == 0.0
    if name == "teapot.obj":
        ao = model.parts[0].ao
        assert ao is not None and 0.0 <= ao.min() < 0.5 < ao.max() <= 1.0
    r.release()


def test_back_face_culling_of_closed_parts_changes_no_pixel():
    """Closed, outward-wound parts are drawn with back faces culled (the projection mirrors y,
    so front faces are clockwise in window space): the image must equal the two-sided one; a
    wrong front face would show the inside instead."""
    import trimesh

    from probelit.render.model import Model
    from probelit.render.renderer import Renderer

    knot = trimesh.creation.torus(0.04, 0.015)  # closed, and it hides parts of itself
    knot.apply_translation((0, 0, 0.015))
    open_box = trimesh.creation.box((0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)  # one triangle missing: not closed
    assert Model.from_trimesh(knot).parts[0].closed and not Model.from_trimesh(open_box).parts[0].closed
    cam = Camera.from_fov(200, 150, 50.0)
    pose = Pose.look_at([0.09, -0.12, 0.1], [0.0, 0.0, 0.015])
    images = []
    for closed in (True, False):
        model = Model.from_trimesh(knot)
        model.parts[0]._closed = closed
        r = Renderer(cam, shadow_size=256, ao=False)
        r.set_model(model)
        r.set_lighting(_lighting())
        images.append(r.render(pose).read())
        r.release()
    assert (images[0][..., 3] > 0.5).sum() > 2000
    assert np.abs(images[0] - images[1]).max() < 2e-3
