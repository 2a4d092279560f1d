"""Shading against ground truth: a diffuse sphere vs analytic SH irradiance, a mirror sphere
vs analytic reflection directions, self-shadow and AO on simple geometry."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from probelit.core.envmap import equirect_directions, equirect_solid_angles, read_env
from probelit.core.sh import project_sh, sh_irradiance
from probelit.core.types import Camera, Pose
from probelit.lighting.types import Light, Lighting
from probelit.probe.environment import Environment
from probelit.render.model import Material, Model
from probelit.render.renderer import Renderer

pytestmark = pytest.mark.gl

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CENTER = np.array([0.0, 0.0, 1.0])  # sphere centre, metres: far above the floor
RADIUS = 0.05


def _sphere_model(material: Material, subdivisions: int = 5) -> Model:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=RADIUS)
    mesh.apply_translation(CENTER)
    return Model.from_trimesh(mesh, material)


def _camera_pose():
    cam = Camera.from_fov(320, 240, 40.0)
    pose = Pose.look_at(CENTER + np.array([0.12, -0.25, 0.1]), CENTER)
    return cam, pose


def _sphere_hits(cam: Camera, pose: Pose):
    """Per pixel: mask of rays that hit the analytic sphere, the hit normal and view ray (M)."""
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    rays_c = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1)
    rays = rays_c @ pose.R  # to M (R^T applied to row vectors)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    o = pose.camera_center_m
    oc = o - CENTER
    b = rays @ oc
    disc = b * b - (oc @ oc - RADIUS**2)
    hit = disc > 0
    t = -b - np.sqrt(np.maximum(disc, 0))
    p = o + t[..., None] * rays
    n = (p - CENTER) / RADIUS
    return hit, n, rays


def _env_lighting(env: np.ndarray, lights=()) -> Lighting:
    h, w = env.shape[:2]
    sh = project_sh(env, equirect_directions(w, h), equirect_solid_angles(w, h))
    e = Environment(env.astype(np.float32), np.ones((h, w), np.float32), np.zeros((h, w), bool))
    return Lighting(sh=sh, lights=list(lights), env=e)


def _synthetic_env(w=256, h=128) -> np.ndarray:
    """A smooth, clearly directional environment (sky above, warm side, dark floor)."""
    d = equirect_directions(w, h)
    env = 0.3 + 0.5 * np.clip(d[..., 2:3], 0, 1) * np.array([0.6, 0.8, 1.0])
    env = env + 0.4 * np.clip(d[..., 0:1], 0, 1) * np.array([1.0, 0.7, 0.4])
    return env.astype(np.float32)


@pytest.mark.parametrize("shading", ["pbr", "seed"])
def test_diffuse_sphere_matches_sh_irradiance(shading):
    """pbr: base colour, no specular; seed: Kd with no lights and Kr = 0."""
    albedo = np.array([0.7, 0.5, 0.3])
    mat = Material.metallic_roughness((*albedo, 1.0), 0.0, 1.0)
    mat.specular = 0.0  # purely Lambertian: the analytic reference has no specular term
    if (DATA / "hdri/polyhaven_1k/lebombo_1k.hdr").is_file():
        env = cv2.resize(read_env(DATA / "hdri/polyhaven_1k/lebombo_1k.hdr"), (256, 128), interpolation=cv2.INTER_AREA)
    else:
        env = _synthetic_env()
    lighting = _env_lighting(env)
    cam, pose = _camera_pose()
    r = Renderer(cam, ao=False, shadow_size=0, msaa=4, shading=shading)
    r.set_model(_sphere_model(mat))
    r.set_lighting(lighting)
    img = r.render(pose).read()
    r.release()
    hit, n, rays = _sphere_hits(cam, pose)
    interior = hit & (-(n * rays).sum(-1) > 0.3)  # away from the silhouette
    expected = albedo / np.pi * sh_irradiance(lighting.sh, n[interior].astype(np.float32))
    got = img[..., :3][interior]
    assert interior.sum() > 3000
    assert np.all(img[..., 3][interior] > 0.999)
    rel = np.abs(got - expected) / np.maximum(expected, 1e-6)
    assert np.percentile(rel, 99) < 0.02, np.percentile(rel, 99)
    assert np.median(rel) < 0.01


def _spot_env(spots, w=512, h=256, radius_deg=3.0) -> np.ndarray:
    d = equirect_directions(w, h)
    env = np.zeros((h, w, 3), np.float32)
    for direction, color in spots:
        ang = np.degrees(np.arccos(np.clip(d @ direction, -1, 1)))
        env += np.exp(-0.5 * (ang / (radius_deg / 2)) ** 2)[..., None] * np.asarray(color, np.float32)
    return env


@pytest.mark.parametrize("shading", ["pbr", "seed"])
def test_mirror_sphere_reflects_spots_within_one_degree(shading):
    """pbr: metallic 1, roughness 0; seed: Kr = 1, Kd = Ks = 0."""
    cam, pose = _camera_pose()
    to_cam = pose.camera_center_m - CENTER
    to_cam /= np.linalg.norm(to_cam)
    # Spots 30-50 degrees from the direction to the camera: reflected near the sphere's middle.
    basis_x = np.cross(to_cam, [0, 0, 1.0])
    basis_x /= np.linalg.norm(basis_x)
    basis_y = np.cross(to_cam, basis_x)
    spots = []
    for k, (ang, rot) in enumerate([(35, 10), (45, 130), (30, 250)]):
        a, b = np.radians(ang), np.radians(rot)
        d = np.cos(a) * to_cam + np.sin(a) * (np.cos(b) * basis_x + np.sin(b) * basis_y)
        color = np.zeros(3)
        color[k] = 5.0
        spots.append((d / np.linalg.norm(d), color))
    lighting = _env_lighting(_spot_env(spots))
    if shading == "pbr":
        mat = Material.metallic_roughness((1, 1, 1, 1), metallic=1.0, roughness=0.0)
    else:
        mat = Material.phong(kd=(0, 0, 0), ks=(0, 0, 0), ns=10, kr=1.0)
    r = Renderer(cam, ao=False, shadow_size=0, msaa=4, env_size=64, shading=shading)
    r.set_model(_sphere_model(mat))
    r.set_lighting(lighting)
    img = r.render(pose).read()
    r.release()
    hit, n, rays = _sphere_hits(cam, pose)
    refl = rays - 2 * (rays * n).sum(-1, keepdims=True) * n
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    for k, (direction, _) in enumerate(spots):
        others = [c for c in range(3) if c != k]
        wgt = np.clip(img[..., k] - img[..., others].max(-1), 0, None) * hit
        wgt = np.where(wgt > 0.3 * wgt.max(), wgt, 0)  # the spot's core
        assert wgt.sum() > 0
        cu, cv = (wgt * u).sum() / wgt.sum(), (wgt * v).sum() / wgt.sum()
        # Reflection direction at the spot's image centroid (bilinear in the per-pixel map).
        r_dir = cv2.remap(refl.astype(np.float32), np.float32([[cu]]), np.float32([[cv]]), cv2.INTER_LINEAR)[0, 0]
        r_dir /= np.linalg.norm(r_dir)
        err = np.degrees(np.arccos(np.clip(r_dir @ direction, -1, 1)))
        assert err < 1.0, (k, err)


def _box(extents, center) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(center)
    m.unmerge_vertices()  # flat faces: each corner gets its face's normal
    return m


@pytest.mark.parametrize("kind", ["pcss", "pcf"])
def test_self_shadow_under_a_plate(kind):
    """A plate above a slab, light from straight above: the slab under the plate gets only the
    ambient light; beside it ambient + albedo/pi * E_light. ``pcf``: the light from above is
    the second light, whose shadow is the plain PCF one (the first shines from below, on
    nothing the camera sees)."""
    slab = _box((0.3, 0.3, 0.02), (0, 0, 0.01))
    plate = _box((0.1, 0.1, 0.01), (0, 0, 0.10))
    mesh = trimesh.util.concatenate([slab, plate])
    albedo = 0.6
    mat = Material.metallic_roughness((albedo, albedo, albedo, 1), 0.0, 1.0)
    mat.specular = 0.0
    sh = np.zeros((9, 3), np.float32)
    sh[0] = 0.05 / 0.282095  # uniform ambient radiance 0.05
    light = Light(np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0]), solid_angle=1e-3)
    lights = [light] if kind == "pcss" else [Light(np.array([0.0, 0.0, -1.0]), np.array([2.0, 2.0, 2.0]), 1e-3), light]
    lighting = Lighting(sh=sh, lights=lights, sh_ambient=sh)
    cam = Camera.from_fov(320, 240, 50)
    pose = Pose.look_at((0.0, -0.25, 0.45), (0, 0, 0.02))
    r = Renderer(cam, ao=False, msaa=1, shadow_size=1024, shadow_lights=2, pcss_lights=1)
    r.set_model(Model.from_trimesh(mesh, mat))
    r.set_lighting(lighting)
    img = r.render(pose).read()
    r.release()

    def px(p):
        x = pose.to_camera(np.asarray(p, float))
        return int(round(cam.fx * x[0] / x[2] + cam.cx)), int(round(cam.fy * x[1] / x[2] + cam.cy))

    ambient = albedo / np.pi * np.pi * 0.05  # albedo/pi * E, E = pi L for uniform L
    lit = ambient + albedo / np.pi * 1.0
    # A point on the slab top beside the plate's shadow, and one under the plate (visible
    # between the plate and the slab from this view):
    u1, v1 = px((0.11, 0.05, 0.02))
    u2, v2 = px((0.02, -0.02, 0.02))
    assert abs(img[v1, u1, 0] - lit) / lit < 0.03, (img[v1, u1, 0], lit)
    # The point under the plate must not be hidden by the plate in this view; check alpha too.
    assert img[v2, u2, 3] > 0.99
    assert abs(img[v2, u2, 0] - ambient) / ambient < 0.05, (img[v2, u2, 0], ambient)


def test_ao_darkens_floor_contact_and_creases():
    from probelit.render.ao import bake_vertex_ao
    from probelit.render.context import gl_context

    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    mesh.apply_translation((0, 0, 0.05))  # resting on the floor
    model = Model.from_trimesh(mesh, Material())
    ao = bake_vertex_ao(gl_context(), model)[0]
    z = model.parts[0].positions_m[:, 2]
    nz = model.parts[0].normals[:, 2]
    top = ao[nz > 0.9]
    bottom = ao[(z < 0.01)]
    assert top.mean() > 0.95  # nothing above the top
    assert bottom.mean() < 0.3  # the floor closes the lower hemisphere at the contact
    # A sphere high above the floor is open all round.
    mesh2 = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    mesh2.apply_translation((0, 0, 1.0))
    ao2 = bake_vertex_ao(gl_context(), Model.from_trimesh(mesh2, Material()))[0]
    assert ao2.min() > 0.95


def _dfg_reference(n_dot_v: float, rough: float, n: int = 400_000) -> tuple[float, float]:
    """Monte-Carlo split-sum terms A, B (uniform hemisphere sampling of L, NumPy)."""
    rng = np.random.default_rng(3)
    u1, u2 = rng.random(n), rng.random(n)
    cos_l = u1
    sin_l = np.sqrt(1 - cos_l**2)
    phi = 2 * np.pi * u2
    L = np.stack([sin_l * np.cos(phi), sin_l * np.sin(phi), cos_l], 1)
    V = np.array([np.sqrt(1 - n_dot_v**2), 0.0, n_dot_v])
    H = L + V
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    a = rough**2
    a2 = a * a
    nh = H[:, 2]
    D = a2 / (np.pi * (nh * nh * (a2 - 1) + 1) ** 2)
    nl = cos_l
    vis = 0.5 / (nl * np.sqrt(n_dot_v**2 * (1 - a2) + a2) + n_dot_v * np.sqrt(nl**2 * (1 - a2) + a2))
    fc = (1 - np.clip(H @ V, 0, 1)) ** 5
    f = D * vis * nl * 2 * np.pi  # / pdf (1 / 2 pi)
    return float(np.mean(f * (1 - fc))), float(np.mean(f * fc))


def test_dfg_table_matches_monte_carlo():
    from probelit.render.context import gl_context
    from probelit.render.env_gpu import dfg_lut

    tex = dfg_lut(gl_context())
    size = tex.size[0]
    lut = np.frombuffer(tex.read(), np.float16).reshape(size, size, 2).astype(np.float64)
    for i, j in [(31, 31), (57, 19), (12, 51)]:  # (NdotV index, roughness index)
        n_dot_v, rough = (i + 0.5) / size, (j + 0.5) / size
        a_ref, b_ref = _dfg_reference(n_dot_v, rough)
        a, b = lut[j, i]
        assert abs(a - a_ref) < 0.02 and abs(b - b_ref) < 0.01, (n_dot_v, rough, a, a_ref, b, b_ref)


def test_specular_environment_leaves_out_the_main_lights():
    """A light's cone in the map is replaced by the ambient SH radiance in the specular cube,
    so its highlight comes only from the direct term."""
    from probelit.render.context import gl_context
    from probelit.render.env_gpu import EnvironmentGPU

    d_light = np.array([0.0, 0.0, 1.0])
    env = 0.2 + _spot_env([(d_light, (50.0, 50.0, 50.0))], radius_deg=6.0)
    sh_amb = np.zeros((9, 3), np.float32)
    sh_amb[0] = 0.2 / 0.282095
    light = Light(d_light, np.array([1.0, 1.0, 1.0]), solid_angle=0.05)
    gpu = EnvironmentGPU(gl_context(), size=32, levels=4, samples=16)
    gpu.update(env, [light], sh_amb)
    top = np.frombuffer(gpu.source.read(4), np.float16).reshape(32, 32, 4)  # face +Z (zenith)
    assert np.allclose(top[15:17, 15:17, :3], 0.2, atol=0.01)  # texels inside the 7.2-degree cone
    gpu.update(env, [], None)  # without the light list the spot stays
    top = np.frombuffer(gpu.source.read(4), np.float16).reshape(32, 32, 4)
    assert top[15:17, 15:17, :3].min() > 10.0
    gpu.release()


def test_prefiltered_cube_from_the_face_atlas_equals_the_layered_one(monkeypatch):
    """The large cube levels are drawn as six faces side by side in a 2-D atlas and copied in
    (llvmpipe then shares them among its threads); the result must be the layered draw's, texel
    for texel: a face put in the wrong place or orientation would show on rough spheres."""
    import probelit.render.env_gpu as env_gpu

    env = _synthetic_env()
    d = equirect_directions(256, 128)
    env = env + (10.0 * (d @ np.array([0.6, -0.5, 0.62]) > 0.97))[..., None].astype(np.float32)  # a spot
    cam, pose = _camera_pose()
    images = []
    for atlas in (True, False):
        monkeypatch.setattr(env_gpu, "can_copy_images", lambda ctx, a=atlas: a)
        row = []
        for rough in (0.02, 0.3, 0.6):
            r = Renderer(cam, shadow_size=0, ao=False)
            assert any(p["atlas"] is not None for p in r.env._passes) == atlas
            r.set_model(_sphere_model(Material.metallic_roughness((0.9, 0.9, 0.9, 1), 1.0, rough), 4))
            r.set_lighting(_env_lighting(env))
            row.append(r.render(pose).read())
            r.release()
        images.append(row)
    for a, b in zip(*images):
        assert (a[..., 3] > 0.99).sum() > 5000
        assert np.array_equal(a, b)


def test_depth_prepass_is_chosen_by_overdraw_and_does_not_change_the_image():
    """'auto' measures the model's depth complexity: a single closed blob is drawn about once
    per pixel (no pre-pass), eight interpenetrating spheres several times (pre-pass); with or
    without the pre-pass the rendered layer is the same."""
    cam, pose = _camera_pose()
    lighting = _env_lighting(_synthetic_env(), [Light(np.array([0.3, 0.2, 0.93]), np.ones(3), 1e-3)])
    mat = Material.metallic_roughness((0.7, 0.6, 0.5, 1), 0.0, 0.5)
    blob = _sphere_model(mat, subdivisions=4)
    spheres = trimesh.util.concatenate([trimesh.creation.icosphere(3, radius=RADIUS * 0.6).apply_translation(
        CENTER + [0.0, 0.012 * (i - 3.5), 0.0]) for i in range(8)])
    stack = Model.from_trimesh(spheres, mat)
    layers = {}
    for prepass in ("auto", True, False):
        r = Renderer(cam, ao=False, msaa=1, depth_prepass=prepass)
        r.set_lighting(lighting)
        r.set_model(blob)
        if prepass == "auto":
            assert r.overdraw < 1.1 and not r.depth_prepass, r.overdraw
        r.set_model(stack)
        if prepass == "auto":
            assert r.overdraw > 2.0 and r.depth_prepass, r.overdraw
        layers[prepass] = r.render(pose).read().copy()
        r.release()
    assert layers[True][..., 3].sum() > 1000  # the stack is in view
    np.testing.assert_allclose(layers[False], layers[True], atol=2e-3)


def _moved_poses(cam: Camera):
    """Two views of the sphere that put it in different parts of the frame."""
    _, pose = _camera_pose()
    shifted = Pose.look_at(CENTER + np.array([0.12, -0.25, 0.1]), CENTER + np.array([0.03, 0.0, 0.02]))
    return pose, shifted


def test_coverage_aa_gives_the_msaa_silhouette():
    """aa='coverage' (multisampled coverage, one-sample shading) against hardware MSAA with the
    same sample count: the same alpha on every pixel, and at the partly covered pixels colour
    within a few per cent of MSAA's (far closer than no anti-aliasing gets)."""
    cam, _ = _camera_pose()
    lighting = _env_lighting(_synthetic_env(), [Light(np.array([0.3, 0.2, 0.93]), np.ones(3), 1e-3)])
    model = _sphere_model(Material.metallic_roughness((0.7, 0.6, 0.5, 1), 0.0, 0.5), subdivisions=3)
    pose = _moved_poses(cam)[1]
    layers = {}
    for aa, msaa in (("coverage", 4), ("msaa", 4), ("none", 1)):
        r = Renderer(cam, ao=False, shadow_size=256, msaa=msaa, aa="auto" if aa == "none" else aa)
        r.set_model(model)
        r.set_lighting(lighting)
        layers[aa] = r.render(pose).read().copy()
        r.release()
    cov, ms, none = layers["coverage"], layers["msaa"], layers["none"]
    edge = (ms[..., 3] > 0.01) & (ms[..., 3] < 0.99)
    assert edge.sum() > 200 and (ms[..., 3] > 0.99).sum() > 3000
    np.testing.assert_allclose(cov[..., 3], ms[..., 3], atol=1e-3)
    err_cov = np.abs(cov[edge, :3] - ms[edge, :3]).mean()
    err_none = np.abs(none[edge, :3] - ms[edge, :3]).mean()
    scale = ms[edge, :3].mean()
    assert err_cov < 0.05 * scale and err_cov < 0.25 * err_none, (err_cov / scale, err_none / scale)
    inside = (ms[..., 3] > 0.999) & (cov[..., 3] > 0.999)
    # Inside, both shade each pixel once: the same but for a few pixels where MSAA mixes two
    # triangles' shading.
    off = np.abs(cov[inside, :3] - ms[inside, :3]).max(-1) > 0.01 * scale
    assert off.mean() < 1e-3, off.mean()


@pytest.mark.parametrize("aa", ["coverage", "msaa", "fxaa"])
def test_moving_object_leaves_nothing_behind(aa):
    """Targets are cleared and resolved only inside the last and the current object rectangle:
    after a frame elsewhere, the layer equals that of a renderer that only drew this frame."""
    cam, _ = _camera_pose()
    lighting = _env_lighting(_synthetic_env())
    model = _sphere_model(Material.metallic_roughness((0.7, 0.6, 0.5, 1), 0.0, 0.5), subdivisions=3)
    first, second = _moved_poses(cam)
    out = []
    for poses in ((first, second), (second,)):
        r = Renderer(cam, ao=False, shadow_size=0, msaa=4, aa=aa)
        r.set_model(model)
        r.set_lighting(lighting)
        for p in poses:
            layer = r.render(p)
        out.append(layer.read().copy())
        r.release()
    a0 = (out[0][..., 3] > 0)
    assert a0.sum() > 1000
    np.testing.assert_array_equal(out[0], out[1])
