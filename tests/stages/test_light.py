"""Stage 3 (light source frusta) and the per-vertex light tests of stages 5-7: which lights
enter the stage, objects outside every light frustum, vertices behind a light's plane,
two-sided lights."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.geometry import box_corners
from softocc.sampling import sample
from softocc.stages import light as light_stage
from softocc.stages.light import frustum_corners, light_frustum
from tests.stages import DOWN, box, omni_light, plane, quad_light, row, rows_of, scene


def _spot() -> object:
    return quad_light("spot", (0.4, 0.4), center=(0, 0, 5), kind="spot", angle=30.0)


def test_stage3_culls_an_object_outside_a_spot_cone():
    floor = plane("floor", (1, 1))  # its corners 8 degrees off the spot's axis
    far = box("far", (0.5, 0.5, 0.5), center=(4, 0, 0.25))
    scn = scene([floor, far], [_spot()])
    r = sample(scn, resolution=8)
    assert r.mode == "global" and "1 view frustum" not in r.stats
    np.testing.assert_array_equal(r.culled_by, [0, 3])
    s3 = r.stats["3 light frustum"]
    assert (s3["objects in"], s3["objects out"], s3["occluders"]) == (2, 1, 1)
    assert not r.sampled[rows_of(r, scn, "far")].any()
    assert r.sampled[rows_of(r, scn, "floor")].all()
    # The floor (inside the cone) is lit; 4 vertices, 4 jobs.
    assert r.stats["5-7 per vertex"]["jobs"] == 4
    assert (r.visibility[rows_of(r, scn, "floor"), 0] == 1.0).all()


def test_an_omni_light_disables_stage3_culling():
    floor = plane("floor", (2, 2))
    far = box("far", (0.5, 0.5, 0.5), center=(4, 0, 0.25))
    scn = scene([floor, far], [_spot(), omni_light("omni", center=(4, 0, 2))])
    r = sample(scn, resolution=8)
    np.testing.assert_array_equal(r.culled_by, [0, 0])
    s3 = r.stats["3 light frustum"]
    assert (s3["objects in"], s3["objects out"]) == (2, 2)
    # The box's top is lit by the omni light above it, not by the spot.
    top = [row(r, p, (0.0, 0.0, 1.0)) for p in box_corners(far.bounds) if p[2] == 0.5]
    assert (r.unoccluded[top, 1] > 0).all() and (r.visibility[top, 1] == 1.0).all()
    assert (r.unoccluded[top, 0] == 0).all()
    assert not light_stage.enters_stage3(scn.lights[1])
    assert light_stage.light_sides(scn.lights[1]) == []


def test_an_area_light_culls_what_is_behind_its_plane():
    floor = plane("floor", (2, 2))
    above = box("above", (0.5, 0.5, 0.5), center=(0, 0, 7))
    r = sample(scene([floor, above], [quad_light("area", (0.4, 0.4), center=(0, 0, 5))]),
               resolution=8)
    np.testing.assert_array_equal(r.culled_by, [0, 3])
    # Two-sided: its back side lights the box above, which stays.
    r2 = sample(scene([floor, above], [quad_light("area", (0.4, 0.4), center=(0, 0, 5),
                                                  two_sided=True)]), resolution=8)
    np.testing.assert_array_equal(r2.culled_by, [0, 0])


def test_light_frustum_geometry():
    """The frustum's axis is the light normal through the centre, its near plane just in
    front of the geometry, its far plane ``depth`` beyond, its opening the angle (180 - C
    for an area light)."""
    spot = _spot()
    depth = 7.0
    m = light_frustum(spot, np.asarray(spot.normal), depth, 10.0)
    c = frustum_corners(m)
    near, far = c[[0, 2, 4, 6]], c[[1, 3, 5, 7]]
    np.testing.assert_allclose(near.mean(axis=0)[:2], 0.0, atol=1e-9)
    np.testing.assert_allclose(far.mean(axis=0)[:2], 0.0, atol=1e-9)
    assert 5 - 1e-3 < near[0, 2] < 5  # just in front of the light (below, it faces down)
    assert far[0, 2] == pytest.approx(near[0, 2] - depth)
    # Every light corner lies behind the near plane (outside the frustum).
    homo = np.concatenate([spot.positions, np.ones((4, 1))], axis=1) @ m.T
    assert (homo[:, 2] < -homo[:, 3]).all()
    # Opening: each corner ray makes atan(sqrt(2) tan(fov / 2)) with the axis: 30 degrees
    # for the spot, 180 - C = 170 for an area light.
    area = quad_light("area", (0.4, 0.4), center=(0, 0, 5))
    for lt, fov in ((spot, 30.0), (area, 170.0)):
        c = frustum_corners(light_frustum(lt, np.asarray(lt.normal), depth, 10.0))
        d = c[[1, 3, 5, 7]] - c[[0, 2, 4, 6]]
        ang = np.arctan(np.hypot(d[:, 0], d[:, 1]) / -d[:, 2])
        np.testing.assert_allclose(ang, np.arctan(np.sqrt(2) * np.tan(np.radians(fov / 2))),
                                   rtol=1e-9)
    assert light_stage.enters_stage3(area) and light_stage.enters_stage3(spot)


def test_lit_sides_plane_and_cone_tests():
    spot = quad_light("spot", (0.4, 0.4), center=(0, 0, 2), kind="spot", angle=60.0)
    area = quad_light("area", (0.4, 0.4), center=(0, 0, 2))
    two = quad_light("two", (0.4, 0.4), center=(0, 0, 2), two_sided=True)
    pts = np.array([[0, 0, 0], [3, 0, 0], [0, 0, 0], [0, 0, 4], [0, 0, 4], [0, 0, 2]],
                   dtype=float)
    nrm = np.array([[0, 0, 1], [0, 0, 1], [0, 0, -1], [0, 0, -1], [0, 0, 1], [1, 0, 0]],
                   dtype=float)
    # Below, facing up | outside the 60-degree cone | facing away | above, facing down
    # (behind the plane of a one-sided light) | above facing away | in the light's plane.
    np.testing.assert_array_equal(light_stage.lit_sides(spot, pts, nrm), [0, -1, -1, -1, -1, -1])
    np.testing.assert_array_equal(light_stage.lit_sides(area, pts, nrm), [0, 0, -1, -1, -1, -1])
    np.testing.assert_array_equal(light_stage.lit_sides(two, pts, nrm), [0, 0, -1, 1, -1, -1])
    omni = omni_light("omni", center=(0, 0, 2))
    # The last point sits at the omni light's centre facing +x: half of the light's box is
    # in front of it, so the pair is kept (the whole box behind the plane drops it).
    np.testing.assert_array_equal(light_stage.lit_sides(omni, pts, nrm), [0, 0, -1, 0, -1, 0])
    # A quad cutting through a receiver's plane, its centre below it: still lit.
    cut = quad_light("cut", (1.0, 1.0), center=(0, 0, -0.2), normal=(-1, 0, 0))
    assert light_stage.lit_sides(cut, np.array([[-2.0, 0, 0]]), np.array([[0, 0, 1.0]])) == [0]
    low = quad_light("low", (1.0, 1.0), center=(0, 0, -0.6), normal=(-1, 0, 0))
    assert light_stage.lit_sides(low, np.array([[-2.0, 0, 0]]), np.array([[0, 0, 1.0]])) == [-1]
    # The cone belongs to each point of the spot: 1.25 off the axis is outside the centre's
    # cone (its rim at 2 tan 30 = 1.15) but inside the cones of the points at x = 0.2 (up
    # to 1.35); 1.6 is outside every point's cone.
    up = np.tile([0, 0, 1.0], (2, 1))
    np.testing.assert_array_equal(
        light_stage.lit_sides(spot, np.array([[1.25, 0, 0], [1.6, 0, 0]]), up), [0, -1])


def test_a_vertex_behind_the_light_plane_gets_no_query():
    # A wall facing -x at x = 2, from z = 0 to 2; the light at z = 1 faces down: the wall's
    # top vertices (z = 2) are behind the light's plane, its bottom ones (z = 0) in front.
    wall = plane("wall", (2, 2), center=(2, 0, 1), normal=(-1, 0, 0))
    scn = scene([wall], [quad_light("light", (0.5, 0.5), center=(0, 0, 1))])
    r = sample(scn, resolution=8)
    s = r.stats["5-7 per vertex"]
    # The two lit jobs draw only the unoccluded query: the wall, their only occluder, lies
    # in their own plane with the light wholly in front of it (the receiver-plane cull).
    assert (s["vertices in"], s["vertex-light pairs lit"], s["vertex-light pairs unlit"],
            s["jobs"], s["queries"], s["queries known without drawing"]) == (4, 2, 2, 2, 2, 2)
    top = r.positions[:, 2] == 2.0
    assert top.sum() == 2
    np.testing.assert_array_equal(r.counts[top, 0], 0)
    np.testing.assert_array_equal(r.unoccluded[top, 0], 0)
    np.testing.assert_array_equal(r.visibility[top, 0], 0.0)
    np.testing.assert_array_equal(r.unshadowed[top, 0], 0.0)
    assert (r.unoccluded[~top, 0] > 0).all() and (r.visibility[~top, 0] == 1.0).all()
    assert (r.unshadowed[~top, 0] > 0).all()


@pytest.mark.parametrize("method", ["hq", "lq5"])
def test_two_sided_light_lights_both_sides(method):
    floor = plane("floor", (2, 2), subdivisions=2)
    ceiling = plane("ceiling", (2, 2), subdivisions=2, center=(0, 0, 4), normal=DOWN)
    one = scene([floor, ceiling], [quad_light("light", (1, 1), center=(0, 0, 2))])
    two = scene([floor, ceiling], [quad_light("light", (1, 1), center=(0, 0, 2),
                                              two_sided=True)])
    r1, r2 = sample(one, method=method, resolution=32), sample(two, method=method,
                                                              resolution=32)
    f, c = rows_of(r1, one, "floor"), rows_of(r1, one, "ceiling")
    np.testing.assert_array_equal(r1.culled_by, [0, 3])
    assert (r1.unoccluded[c] == 0).all() and (r1.unshadowed[c] == 0).all()
    np.testing.assert_array_equal(r2.culled_by, [0, 0])
    # Mirror images: the ceiling sees the back side exactly as the floor sees the front.
    fz = r2.positions[f].copy()
    cz = r2.positions[c].copy()
    cz[:, 2] = 0.0
    np.testing.assert_array_equal(fz[np.lexsort(fz.T)], cz[np.lexsort(cz.T)])
    np.testing.assert_array_equal(np.sort(r2.unoccluded[f, 0]), np.sort(r2.unoccluded[c, 0]))
    np.testing.assert_allclose(np.sort(r2.unshadowed[f, 0, 0]), np.sort(r2.unshadowed[c, 0, 0]),
                               rtol=1e-12)
    assert (r2.visibility[np.r_[f, c], 0] == 1.0).all()
    np.testing.assert_array_equal(r2.unoccluded[f], r1.unoccluded[f])
