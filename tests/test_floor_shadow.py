"""Floor shadows against geometry: planar shadows of a box, and the lighting's darkness."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from probelit.lighting.types import Light, Lighting
from probelit.render.floor_shadow import (FloorShadowCaster, area_light_samples, hemisphere_samples,
                                          shadow_samples, subtexel_jitter)

pytestmark = pytest.mark.gl

SIDE = 0.08  # cube side, metres


# A point light: extent 0 with a solid angle too small to spread (a light's extent falls back
# to its solid angle's cone, as for the self-shadows).
POINT_SR = 1e-10

def box_triangles(side=SIDE, lift=0.0, center_xy=(0.0, 0.0)) -> np.ndarray:
    m = trimesh.creation.box((side, side, side))
    m.apply_translation((center_xy[0], center_xy[1], side / 2 + lift))
    return np.asarray(m.triangles, np.float32)


def uniform_sh(irradiance: float) -> np.ndarray:
    """SH of a constant radiance whose irradiance on +Z is ``irradiance``."""
    sh = np.zeros((9, 3))
    sh[0] = irradiance / np.pi / 0.282095
    return sh


def lighting(lights, ambient_irradiance=0.0) -> Lighting:
    sh = uniform_sh(ambient_irradiance)
    return Lighting(sh=sh, lights=lights, sh_ambient=sh)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def caster():
    return FloorShadowCaster(resolution=256, light_grid=5, ambient_grid=8)


def extent_along(shadow, axis: int, threshold: float, offset=0.0) -> tuple[float, float]:
    """(lo, hi) metres of the texels darker than ``threshold`` on the line through
    ``offset`` along ``axis`` (0 = x, 1 = y)."""
    xs, ys = shadow.texel_centers_m()
    r = shadow.read()[..., 0]
    if axis == 0:
        row = r[int(np.argmin(np.abs(ys - offset)))]
        coords = xs
    else:
        row = r[:, int(np.argmin(np.abs(xs - offset)))]
        coords = ys
    dark = coords[row < threshold]
    return float(dark.min()), float(dark.max())


def assert_border_unshadowed(shadow):
    """Nothing falls outside the square: its outermost texels are exactly 1."""
    r = shadow.read()
    for edge in (r[0], r[-1], r[:, 0], r[:, -1]):
        assert np.all(edge == 1.0)


def test_overhead_point_light_shadow_is_the_footprint(caster):
    caster.set_model(box_triangles(lift=0.004))
    s = caster.build(lighting([Light([0, 0, 1], [1.0, 1.0, 1.0], POINT_SR, 0.0)]))
    t = s.texel_m
    for axis in (0, 1):
        lo, hi = extent_along(s, axis, 0.5)
        # Texel centres inside the footprint: the extent is the side less one texel, to a texel.
        assert abs((hi - lo) - (SIDE - t)) <= 1.5 * t
        assert abs(lo + SIDE / 2) <= t and abs(hi - SIDE / 2) <= t
    # No ambient: the umbra gets none of the light.
    assert s.sample(np.array([[0.0, 0.0]]))[0, 0] == pytest.approx(0.0, abs=1e-6)
    # Outside the footprint nothing changes, exactly.
    assert np.all(s.sample(np.array([[SIDE, 0.0], [0.0, -SIDE], [0.2, 0.2]])) == 1.0)


def test_light_at_45_degrees_offsets_the_shadow(caster):
    lift = 0.01
    caster.set_model(box_triangles(lift=lift))
    s = caster.build(lighting([Light(unit([1, 0, 1]), [1.0, 1.0, 1.0], POINT_SR, 0.0)]))
    t = s.texel_m
    lo, hi = extent_along(s, 0, 0.5)
    # Top far corner lands at x = -s/2 - z_top / tan 45, bottom near one at s/2 - z_bottom.
    assert lo == pytest.approx(-SIDE / 2 - (lift + SIDE), abs=1.5 * t)
    assert hi == pytest.approx(SIDE / 2 - lift, abs=1.5 * t)
    ylo, yhi = extent_along(s, 1, 0.5, offset=-0.05)
    assert yhi - ylo == pytest.approx(SIDE - t, abs=1.5 * t)
    assert_border_unshadowed(s)


def test_two_lights_each_shadow_is_as_dark_as_its_share_and_offset_by_h_over_tan(caster):
    lift = 0.06  # floating: the two shadows are apart
    caster.set_model(box_triangles(lift=lift))
    el = np.radians(35.0)
    d2 = np.array([0.0, np.cos(el), np.sin(el)])  # from +Y, 35 deg up
    c1, c2 = 0.7, 0.9  # colours; irradiance on the floor = colour * d_z
    e1, e2 = c1 * 1.0, c2 * np.sin(el)
    s = caster.build(lighting([Light([0, 0, 1], [c1] * 3, POINT_SR, 0.0), Light(d2, [c2] * 3, POINT_SR, 0.0)]))
    # Light 1's shadow under the cube, light 2's thrown towards -Y.
    assert s.sample(np.array([[0.0, 0.0]]))[0, 0] == pytest.approx(e2 / (e1 + e2), abs=1e-4)
    h_center = lift + SIDE / 2
    offset = h_center / np.tan(el)
    assert s.sample(np.array([[0.0, -offset]]))[0, 0] == pytest.approx(e1 / (e1 + e2), abs=1e-4)
    # Centroid of light 2's shadow = the projected centre (the cube is centrally symmetric).
    r = s.read()[..., 0]
    xs, ys = s.texel_centers_m()
    X, Y = np.meshgrid(xs, ys)
    m = np.abs(r - e1 / (e1 + e2)) < 1e-3
    assert abs(X[m].mean()) < s.texel_m
    assert Y[m].mean() == pytest.approx(-offset, abs=s.texel_m)
    assert_border_unshadowed(s)


def box_visible_fraction(point_xy, lo, hi, cut_deg, n=400) -> float:
    """Ground truth: the cosine-weighted fraction of the sky a floor point sees past an
    axis-aligned box [lo, hi], counting directions above ``cut_deg`` of elevation as blockable
    (the rest open), by slab ray tests on an n x n midpoint grid of the projected disc."""
    u = (np.arange(n) + 0.5) / n * 2 - 1
    x, y = np.meshgrid(u, u)
    inside = x * x + y * y < 1
    x, y = x[inside], y[inside]
    z = np.sqrt(1 - x * x - y * y)  # uniform on the disc = cosine-weighted on the hemisphere
    d = np.stack([x, y, z], 1)
    o = np.array([point_xy[0], point_xy[1], 0.0])
    with np.errstate(divide="ignore"):
        t1 = (np.asarray(lo) - o) / d
        t2 = (np.asarray(hi) - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= np.maximum(tmin, 0)) & (z > np.sin(np.radians(cut_deg)))
    return 1.0 - hit.mean()


@pytest.mark.parametrize("cut_deg", [20.0, 2.0])
def test_ambient_occlusion_under_a_lifted_cube_matches_ray_casting(cut_deg):
    lift = 0.02
    c = FloorShadowCaster(resolution=256, ambient_grid=24, ambient_min_elevation_deg=cut_deg)
    c.set_model(box_triangles(lift=lift))
    e_a, e_l = 0.4, 1.0
    s = c.build(lighting([Light([0, 0, 1], [e_l] * 3, POINT_SR, 0.0)], ambient_irradiance=e_a))
    lo, hi = np.array([-SIDE / 2, -SIDE / 2, lift]), np.array([SIDE / 2, SIDE / 2, lift + SIDE])
    # In the light's umbra, only the ambient it still sees lights the floor.
    vis = box_visible_fraction((0.0, 0.0), lo, hi, cut_deg)
    assert s.sample(np.zeros((1, 2)))[0, 0] == pytest.approx(vis * e_a / (e_a + e_l), abs=0.015)
    if cut_deg == 2.0:  # the analytic form factor of the bottom face (parallel square above)
        a = (SIDE / 2) / lift
        q = a / np.sqrt(1 + a * a) * np.arctan(a / np.sqrt(1 + a * a)) / np.pi
        assert vis == pytest.approx(1 - 4 * q, abs=2e-3)


def test_ambient_darkens_the_contact_of_a_standing_cube():
    c = FloorShadowCaster(resolution=256, ambient_grid=16)
    c.set_model(box_triangles(lift=0.0))
    e_a = 0.5
    s = c.build(lighting([], ambient_irradiance=e_a))
    lo, hi = np.array([-SIDE / 2, -SIDE / 2, 0.0]), np.array([SIDE / 2, SIDE / 2, SIDE])
    for p in [(SIDE / 2 + 0.004, 0.0), (SIDE / 2 + 0.02, 0.01), (0.0, -SIDE / 2 - 0.04), (0.15, 0.15)]:
        truth = box_visible_fraction(p, lo, hi, 20.0)
        assert s.sample(np.array([p]))[0, 0] == pytest.approx(truth, abs=0.05), p
    assert_border_unshadowed(s)
    near = s.sample(np.array([[SIDE / 2 + 0.004, 0.0]]))[0, 0]
    assert near < 0.7  # a real contact shadow under diffuse light alone


def test_colored_lights_shadow_is_colored(caster):
    caster.set_model(box_triangles(lift=0.0))
    # A warm lamp above and bluish ambient: its umbra keeps the ambient's colour.
    sh = np.zeros((9, 3))
    sh[0] = np.array([0.1, 0.2, 0.4]) / np.pi / 0.282095
    L = Lighting(sh=sh, lights=[Light(unit([0.3, 0, 1]), [1.0, 0.8, 0.5], 1e-3, 0.0)], sh_ambient=sh)
    s = caster.build(L)
    p = np.array([[-SIDE / 2 - 0.01, 0.0]])  # in the lamp's shadow beside the cube
    r = s.sample(p)[0]
    assert r[2] > r[1] > r[0]  # blue survives best


def test_samples_cover_the_light_disc_and_hemisphere():
    rng = np.random.default_rng(1)
    d = area_light_samples(unit([0.2, 0.1, 1]), 0.1, 8, rng)
    assert d.shape == (64, 3)
    ang = np.arccos(np.clip(d @ unit([0.2, 0.1, 1]), -1, 1))
    assert ang.max() <= 0.1 + 1e-9 and ang.max() > 0.08
    assert np.allclose(d.mean(0) / np.linalg.norm(d.mean(0)), unit([0.2, 0.1, 1]), atol=0.01)
    h = hemisphere_samples(16, rng)
    assert np.all(h[:, 2] > 0)
    # Cosine-distributed: E[z] = 2/3.
    assert h[:, 2].mean() == pytest.approx(2 / 3, abs=0.01)
    s = shadow_samples(lighting([Light([0, 0, 1], [1, 1, 1], 0.01, 0.05)], 0.3), 0.05)
    assert s.total[0] == pytest.approx(1.0 * np.mean(np.clip(area_light_samples([0, 0, 1], 0.05, 5, np.random.default_rng(0))[:, 2], 0, 1)) + 0.3, rel=1e-3)
    assert s.weights[s.kind == 1].sum(0)[0] <= 0.3 + 1e-9


def test_area_light_gives_a_penumbra_wider_far_from_the_contact(caster):
    caster.set_model(box_triangles(lift=0.0))
    s = caster.build(lighting([Light(unit([1, 0, 1]), [1, 1, 1], 0.05, 0.12)]))
    # Along the shadow's side edge (y = -s/2), the soft band widens with distance from the cube.
    xs, ys = s.texel_centers_m()
    r = s.read()[..., 0]

    def band(x):
        col = r[:, int(np.argmin(np.abs(xs - x)))]
        soft = (col > 0.1) & (col < 0.9) & (ys < 0)
        return soft.sum() * s.texel_m

    near, far = band(-SIDE / 2 - 0.005), band(-SIDE / 2 - 0.06)
    assert far > near * 1.5
    assert_border_unshadowed(s)
    assert s.read().min() < 0.05  # still a full umbra at the contact


def test_cache_and_progressive_rebuild():
    c = FloorShadowCaster(resolution=128, ambient_grid=4, lights_per_frame=10)
    c.set_model(box_triangles())
    L1 = lighting([Light(unit([0.3, 0.2, 1]), [1, 1, 1], 0.01, 0.05)], 0.2)
    s1 = c.update(L1)
    assert c.rebuilds == 1
    # Within tolerance: same shadow, no work.
    L1b = lighting([Light(unit([0.3, 0.205, 1]), [1.01, 1, 1], 0.01, 0.05)], 0.2)
    assert c.update(L1b) is s1 and c.rebuilds == 1
    # A real change: the old shadow stays up while the new one accumulates 10 samples a frame.
    L2 = lighting([Light(unit([-0.5, 0.2, 1]), [1, 1, 1], 0.01, 0.05)], 0.2)
    n = len(shadow_samples(L2, 0.04, ambient_grid=4).directions)
    shown = [c.update(L2) for _ in range(int(np.ceil(n / 10)))]
    assert all(s is s1 for s in shown[:-1]) and shown[-1] is not s1
    assert c.rebuilds == 2
    progressive = shown[-1].read().copy()
    full = FloorShadowCaster(resolution=128, ambient_grid=4)
    full.set_model(box_triangles())
    assert np.allclose(full.build(L2).read(), progressive, atol=1e-5)
    # Moving the model rebuilds at once.
    c.set_model(box_triangles(center_xy=(0.05, 0.0)))
    s3 = c.update(L2)
    assert c.rebuilds == 3 and s3.sample(np.array([[0.05, 0.0]]))[0, 0] < 0.5


def test_decimated_caster_casts_the_same_shadow():
    pytest.importorskip("fast_simplification")
    sphere = trimesh.creation.icosphere(4, 0.04)  # 5120 triangles
    sphere.apply_translation((0, 0, 0.04))
    L = lighting([Light(unit([0.4, 0.2, 1]), [1, 1, 1], 0.01, 0.06)], 0.3)
    exact = FloorShadowCaster(resolution=192, ambient_grid=6, max_triangles=None)
    exact.set_model(sphere.triangles)
    small = FloorShadowCaster(resolution=192, ambient_grid=6, max_triangles=600)
    small.set_model(sphere.triangles)
    assert len(small._triangles) <= 700
    a, b = exact.build(L), small.build(L)
    assert np.allclose(a.rect_m, b.rect_m, atol=2 * a.texel_m)
    ra, rb = a.read(), b.read()
    # The same shadow; its edges move by under a texel where the silhouette was simplified.
    d = np.abs(ra - rb)
    assert np.mean(d) < 0.002 and np.percentile(d, 99) < 0.03
    assert abs((ra < 0.5).sum() - (rb < 0.5).sum()) < 0.02 * (ra < 0.5).sum()


def test_subtexel_jitter_spreads_each_light_over_a_texel_without_moving_it():
    j = subtexel_jitter((25, 1, 64))
    assert j.shape == (90, 2) and np.all(np.abs(j) < 1.0)
    for a, b in ((0, 25), (25, 26), (26, 90)):
        assert np.allclose(j[a:b].mean(0), 0.0, atol=1e-12)  # the shadow's centroid stays put
    assert np.all(j[25] == 0.0)  # one sample: not moved
    # The 25 offsets cover the texel: every quarter of it in x and y holds some.
    q = np.floor((j[:25] - j[:25].min(0)) / np.ptp(j[:25], 0) * 3.999).astype(int)
    assert len(set(map(tuple, q))) >= 10
