"""Stages 5-7: hq visibility on configurations with known answers, lq and lq5 (shapes,
agreement with hq, the lq5 camera selection rule, the hq fallback), and lights beyond the
180 - C degree cone."""

from __future__ import annotations

import numpy as np
import pytest

from softocc import geometry
from softocc.sampling import sample
from softocc.stages import light as light_stage
from softocc.stages import vertex as vx
from tests.stages import (
    DOWN,
    blocked_beside_straddling,
    box,
    plane,
    quad_light,
    row,
    rows_of,
    scene,
)


def _floor(size=2.0, subdivisions=2):
    return plane("floor", (size, size), subdivisions=subdivisions)


def _light(**kw):
    return quad_light("light", (2, 2), center=(0, 0, 4), **kw)


def _half(edge_x: float = 0.0):
    """A sheet at z = 2, parallel to the light, covering x < ``edge_x``."""
    return plane("half", (6, 6), center=(edge_x - 3, 0, 2), normal=DOWN)


# ---------------------------------------------------------------------------------------
# hq


@pytest.mark.parametrize("resolution", [1, 7, 16])
def test_hq_unoccluded_light_is_exactly_one(resolution):
    floor = plane("floor", (6, 6), subdivisions=6)
    scn = scene([floor, box("box", (0.5, 0.5, 0.5), center=(2.5, 2.5, 0.25))], [_light()])
    r = sample(scn, resolution=resolution)
    fr = rows_of(r, scn, "floor")
    # The box (x, y in [2.25, 2.75], z <= 0.5) can only block the light from the floor's
    # corner (3, 3), and there it blocks all of it: every ray to the light crosses z = 0.5
    # at x, y in [2.5, 2.75].
    corner = row(r, (3, 3, 0))
    free = fr[fr != corner]
    assert len(free) == 48
    assert r.visibility[corner, 0] == 0.0 and r.unoccluded[corner, 0] > 0
    assert (r.unoccluded[free, 0] > 0).all()
    np.testing.assert_array_equal(r.visibility[free, 0], 1.0)
    np.testing.assert_array_equal(r.counts[free, 0], r.unoccluded[free, 0])
    np.testing.assert_allclose(r.irradiance[free], r.unshadowed[free])


def test_hq_light_fully_behind_a_wall_is_zero():
    wall = plane("wall", (6, 6), center=(0, 0, 2), normal=DOWN)
    scn = scene([_floor(), wall], [quad_light("light", (1, 1), center=(0, 0, 4))])
    r = sample(scn, resolution=16)
    fr = rows_of(r, scn, "floor")
    assert (r.unoccluded[fr, 0] > 0).all()
    np.testing.assert_array_equal(r.counts[fr, 0], 0)
    np.testing.assert_array_equal(r.visibility[fr, 0], 0.0)
    np.testing.assert_array_equal(r.irradiance[fr], 0.0)
    assert (r.unshadowed[fr, 0] > 0).all()
    # The wall faces down (towards the floor): the light's centre is behind its plane.
    wr = rows_of(r, scn, "wall")
    assert (r.unoccluded[wr, 0] == 0).all()


@pytest.mark.parametrize("resolution", [4, 5, 8, 15, 16, 31, 32, 33, 64, 65])
def test_hq_half_covered_light(resolution):
    """An occluder parallel to the light whose edge lies in the plane x = 0 through the
    light's centre and the vertices at x = 0: it hides exactly half of the light as seen
    from each of them.  Measured: exactly 0.5 for even R (the edge runs between pixel
    rows); for odd R the middle row of pixel centres lies on the edge and counts as
    visible, 0.5 < v <= 0.5 + 1/R (at the centre vertex exactly (R + 1) / 2R)."""
    scn = scene([_floor(), _half()], [_light()])
    r = sample(scn, resolution=resolution)
    mid = [row(r, (0, y, 0)) for y in (-1, 0, 1)]
    v = r.visibility[mid, 0]
    if resolution % 2 == 0:
        np.testing.assert_array_equal(v, 0.5)
    else:
        assert ((v > 0.5) & (v <= 0.5 + 1 / resolution)).all(), v
        assert v[1] == pytest.approx((resolution + 1) / (2 * resolution), abs=1e-12)
    # The vertices at x = -1 are in the umbra, those at x = 1 see the whole light.
    np.testing.assert_array_equal(r.visibility[[row(r, (-1, y, 0)) for y in (-1, 0, 1)], 0], 0)
    np.testing.assert_array_equal(r.visibility[[row(r, (1, y, 0)) for y in (-1, 0, 1)], 0], 1)


def test_hq_range_and_lit_vertices_on_a_cluttered_scene():
    objects = [plane("floor", (6, 6), subdivisions=12)]
    rng = np.random.default_rng(2005)
    for k in range(6):
        c = rng.uniform(-2.5, 2.5, 2)
        h = rng.uniform(0.3, 1.5)
        objects.append(box(f"box{k}", (0.6, 0.6, h), center=(c[0], c[1], h / 2)))
    lights = [_light(), quad_light("low", (1, 1), center=(3, 0, 1.5), normal=(-1, 0, -0.3))]
    r = sample(scene(objects, lights), resolution=12)
    lit = np.zeros(r.unoccluded.shape, dtype=bool)
    for i, lt in enumerate(lights):
        lit[:, i] = light_stage.lit_sides(lt, r.positions, r.normals) >= 0
    assert lit.sum() == r.stats["5-7 per vertex"]["vertex-light pairs lit"]
    assert (r.unoccluded[lit] > 0).all()
    assert (r.unoccluded[~lit] == 0).all() and (r.counts[~lit] == 0).all()
    assert ((r.visibility >= 0) & (r.visibility <= 1)).all()
    assert (r.counts <= r.unoccluded).all()
    # Some shadows, some full light.
    assert 0 < (r.visibility[lit] == 0).mean() < 0.5
    assert (r.visibility[lit] == 1).mean() > 0.3
    np.testing.assert_allclose(r.irradiance, r.unshadowed * r.visibility[:, :, None])


# ---------------------------------------------------------------------------------------
# lq and lq5


def _three_lights():
    """Seen from a tiny floor at the origin: one light overhead (the lq5 front camera),
    one at 45 degrees straddling the front and +x cameras (no camera holds it: hq
    fallback), one low on the +x side (the +x camera)."""
    d = tuple(np.array([-1, 0, -1]) / np.sqrt(2))
    return [quad_light("above", (1, 1), center=(0, 0, 3)),
            quad_light("diag", (1, 1), center=(3, 0, 3), normal=d),
            quad_light("side", (0.5, 0.5), center=(4, 0, 0.5), normal=(-1, 0, 0))]


def test_lq_and_lq5_shapes_and_names():
    scn = scene([_floor()], _three_lights())
    for method, ncol in (("hq", 3), ("lq", 1), ("lq5", 3)):
        r = sample(scn, method=method, resolution=16)
        V = len(r.positions)
        assert r.counts.shape == r.unoccluded.shape == r.visibility.shape == (V, ncol)
        assert r.irradiance.shape == (V, ncol, 3)
        assert r.unshadowed.shape == (V, 3, 3)
        assert r.method == method and r.resolution == 16
        assert r.light_names == (["above+diag+side"] if method == "lq"
                                 else ["above", "diag", "side"])
        assert r.counts.dtype == r.unoccluded.dtype == np.int64
    # lq's one column: the combined irradiance of every light times the one visibility.
    r = sample(scn, method="lq", resolution=256)
    np.testing.assert_allclose(r.irradiance[:, 0], r.unshadowed.sum(axis=1) * r.visibility)


def test_lq_at_high_resolution_agrees_with_hq():
    """Unoccluded: exactly 1 for both.  An occluder edge at x = 0.3, z = 2 under a 2 x 2
    light at z = 4: from the floor's centre it hides x < 0.6 of the light, visibility
    0.2 by area (both frusta see the light face-on from there).  lq's 170-degree frustum
    gives the light w = R tan(14 deg) / tan(85 deg) ~ 22 pixels across at R = 1024,
    hq's R = 64: |lq - hq| <= 1/w + 1/64 over the floor (measured max 0.022)."""
    unocc = scene([_floor()], [_light()])
    for method, res in (("hq", 64), ("lq", 1024)):
        np.testing.assert_array_equal(sample(unocc, method=method, resolution=res)
                                      .visibility, 1.0)
    scn = scene([_floor(), _half(0.3)], [_light()])
    hq = sample(scn, resolution=64)
    lq = sample(scn, method="lq", resolution=1024)
    fr = rows_of(hq, scn, "floor")
    w = 1024 * 0.25 / np.tan(np.radians(85))
    assert 20 < w < 25
    assert np.abs(lq.visibility[fr, 0] - hq.visibility[fr, 0]).max() <= 1 / w + 1 / 64
    c = row(hq, (0, 0, 0))
    assert hq.visibility[c, 0] == pytest.approx(0.2, abs=1 / 64)
    assert lq.visibility[c, 0] == pytest.approx(0.2, abs=1 / w)
    # The umbra agrees exactly.
    left = [row(hq, (-1, y, 0)) for y in (-1, 0, 1)]
    np.testing.assert_array_equal(hq.visibility[left, 0], 0.0)
    np.testing.assert_array_equal(lq.visibility[left, 0], 0.0)


def test_lq_weighs_its_lights_by_solid_angle_and_cosine_not_by_pixels():
    """At (-1, 0, 0) the only real light is hidden by the slab; a light beside the floor
    is seen near the rim of lq's view, where a pixel spans ~1/cos^3 less solid angle than
    on the axis: its sliver has 98.7 % of the raw counts but gives 2.4 % of the unshadowed
    irradiance.  lq's visibility is the solid angle x cosine fraction (measured 0.019;
    the counts' ratio, lq's visibility before, 0.987)."""
    scn = blocked_beside_straddling()
    r = sample(scn, method="lq", resolution=1024, receivers=["floor"])
    i = row(r, (-1, 0, 0))
    assert r.counts[i, 0] / r.unoccluded[i, 0] > 0.95  # the raw counts, as they are
    assert r.visibility[i, 0] == r.weighted[i, 0] / r.weighted_unoccluded[i, 0] < 0.03
    np.testing.assert_allclose(r.irradiance[i, 0], r.unshadowed[i].sum(axis=0)
                               * r.visibility[i, 0])
    # The truth is about the side light's unshadowed irradiance (the slab hides the other
    # wholly); lq misses the side light's strip within 5 degrees of the horizon (measured
    # 0.80 of it).
    side = r.unshadowed[i, 1, 0]
    assert 0.6 * side < r.irradiance[i, 0, 0] < side


def test_lq_misses_a_light_too_small_for_its_pixels():
    """lq's one 170-degree frustum gives a 2 x 2 light 4 above ~0.35 pixel at R = 16: no
    pixel centre is covered, unoccluded = 0, visibility 0 (documented: 0 where nothing
    was counted).  hq sees it whole at any R."""
    scn = scene([_floor()], [_light()])
    lq = sample(scn, method="lq", resolution=16)
    np.testing.assert_array_equal(lq.unoccluded, 0)
    np.testing.assert_array_equal(lq.visibility, 0.0)
    hq = sample(scn, resolution=1)
    np.testing.assert_array_equal(hq.unoccluded, 1)


def _receivers(r):
    scale = 1.0
    return vx.Receivers(r.positions, r.normals, r.positions + r.normals * 1e-5 * scale,
                        np.full(len(r.positions), 1e-4 * scale))


def test_lq5_selection_each_light_counted_by_exactly_one_camera():
    lights = _three_lights()
    scn = scene([plane("floor", (0.02, 0.02))], lights)
    r = sample(scn, method="lq5", resolution=64)
    rec = _receivers(r)
    sides = np.stack([light_stage.lit_sides(lt, rec.points, rec.normals) for lt in lights], 1)
    assert (sides == 0).all()
    corners, centers = vx.light_boxes(lights)
    far = np.full(len(rec.points), 10.0)
    cam, mvps = vx.lq5_assign(rec, sides, corners, centers, far)
    # Cameras: 0 = the normal (+z), then +-t1, +-t2 with t2 = robust_up(+z) = +x: 3 = +x.
    axes = geometry.cube_axes(rec.normals)
    np.testing.assert_allclose(axes[:, 3], [[1, 0, 0]] * 4, atol=1e-15)
    np.testing.assert_array_equal(cam, [[0, -1, 3]] * 4)
    p, jc = vx.lq5_pass(rec, sides, cam, mvps)
    assert len(p.groups) == 3
    for lo in range(3):
        on = np.zeros(len(p.vertex), dtype=bool)
        for light, _side, enabled in p.groups[lo]:
            assert light == lo
            on |= enabled
        for v in range(len(rec.points)):
            n = int(on[p.vertex == v].sum())
            assert n == (1 if cam[v, lo] >= 0 else 0)
            if n:
                assert jc[(p.vertex == v) & on][0] == cam[v, lo]
    # Through sample(): 4 vertices x 2 cameras, plus the 4 hq fallbacks of "diag".
    s = r.stats["5-7 per vertex"]
    assert (s["hq fallbacks"], s["jobs"]) == (4, 12)
    assert s["queries"] + s["queries known without drawing"] == 2 * 8 * 3 + 2 * 4
    np.testing.assert_array_equal(r.visibility, 1.0)
    hq = sample(scn, resolution=64)
    np.testing.assert_array_equal(r.unoccluded[:, 1], hq.unoccluded[:, 1])  # the fallback
    assert hq.stats["5-7 per vertex"]["hq fallbacks"] == 0


def test_lq5_shadows_agree_with_hq():
    scn = scene([_floor(), _half()], [_light()])
    hq = sample(scn, resolution=32)
    lq5 = sample(scn, method="lq5", resolution=256)
    fr = rows_of(hq, scn, "floor")
    assert lq5.stats["5-7 per vertex"]["hq fallbacks"] == 0
    np.testing.assert_array_equal(lq5.visibility[fr, 0] == 0, hq.visibility[fr, 0] == 0)
    assert np.abs(lq5.visibility[fr, 0] - hq.visibility[fr, 0]).max() < 0.05


def test_light_outside_the_180_minus_c_cone_is_missed_by_lq_only():
    """A light 1-5 degrees above the horizon of a floor vertex lies outside lq's
    170-degree frustum (C = 10): lq counts nothing (a documented limitation of the
    approach); hq and lq5's side camera find it."""
    grazing = quad_light("grazing", (0.3, 0.3), center=(5, 0, 0.25), normal=(-1, 0, 0))
    scn = scene([plane("floor", (0.02, 0.02))], [grazing])
    lq = sample(scn, method="lq", resolution=256)
    assert lq.stats["5-7 per vertex"]["vertex-light pairs lit"] == 4
    np.testing.assert_array_equal(lq.unoccluded, 0)
    np.testing.assert_array_equal(lq.irradiance, 0.0)
    assert (lq.unshadowed > 0).all()
    for method in ("hq", "lq5"):
        r = sample(scn, method=method, resolution=256)
        assert (r.unoccluded > 0).all(), method
        np.testing.assert_array_equal(r.visibility, 1.0)
        np.testing.assert_allclose(r.irradiance, r.unshadowed)
    # A smaller C widens lq's frustum to 178 degrees: then it is found.
    wide = sample(scn, method="lq", resolution=256, c_deg=2.0)
    assert (wide.unoccluded > 0).all()
