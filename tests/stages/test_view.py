"""Stages 1, 2 and 4 (perspective mode), each on a scene built so the expected culling is
exact, plus the stage-1 rule for lights (culled only when the influence volume misses)."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.sampling import sample
from softocc.stages import view
from tests.stages import (
    box,
    camera,
    omni_light,
    on_screen,
    plane,
    quad_light,
    row,
    rows_of,
    scene,
)

# ---------------------------------------------------------------------------------------
# Stage 1: an object behind the camera.


@pytest.fixture(scope="module")
def behind_camera():
    """A camera 3 above a 4 x 4 floor looking straight down; a 2 x 2 sheet at height 5
    (behind the camera) under a 2 x 2 light at height 8 shades the floor below it."""
    floor = plane("floor", (4, 4), subdivisions=4)
    sheet = plane("sheet", (2, 2), center=(0, 0, 5))
    light = quad_light("light", (2, 2), center=(0, 0, 8))
    cam = camera((0, 0, 3), (0, 0, 0), up=(0, 1, 0), fov_y=60, size=(32, 32))
    scn = scene([floor, sheet], [light], cam)
    return scn, {o: sample(scn, resolution=16, occluders=o) for o in ("all", "receivers")}


def test_stage1_culls_the_object_behind_the_camera(behind_camera):
    scn, res = behind_camera
    assert not on_screen(scn.camera, scn.objects[1].positions).any()
    for r in res.values():
        np.testing.assert_array_equal(r.culled_by, [0, 1])
        s1 = r.stats["1 view frustum"]
        assert (s1["objects in"], s1["objects out"]) == (2, 1)
        assert r.stats["2 view occlusion"]["objects in"] == 1
        # The sheet has no sampled vertex: only the floor's 25 are receivers.
        assert r.stats["4 back faces"]["vertices out"] == 25
        assert not r.sampled[rows_of(r, scn, "sheet")].any()
    assert res["all"].stats["3 light frustum"]["occluders"] == 2
    assert res["receivers"].stats["3 light frustum"]["occluders"] == 1


def test_stage1_culled_object_still_shadows_with_all_occluders(behind_camera):
    scn, res = behind_camera
    r = res["all"]
    vis = r.visibility[:, 0]
    # Below the centre the sheet hides the whole light (umbra: |x|, |y| < 1 on the floor).
    assert vis[row(r, (0, 0, 0))] == 0.0
    assert r.counts[row(r, (0, 0, 0)), 0] == 0 and r.unoccluded[row(r, (0, 0, 0)), 0] > 0
    # The floor's edge (|x| or |y| = 2) is in the penumbra: partly lit.
    edge = [row(r, (x, y, 0)) for x in (-2, -1, 0, 1, 2) for y in (-2, 2)]
    assert ((vis[edge] > 0) & (vis[edge] < 1)).all()
    # The seed's behaviour: objects the camera culled cast no shadow at all.
    fr = rows_of(r, scn, "floor")
    rec = res["receivers"]
    np.testing.assert_array_equal(rec.visibility[fr, 0], 1.0)
    np.testing.assert_array_equal(rec.unoccluded, r.unoccluded)
    assert (rec.counts[fr] > r.counts[fr]).sum() >= 9
    # Irradiance is the analytic unshadowed irradiance times the visibility.
    np.testing.assert_allclose(rec.irradiance, rec.unshadowed)
    np.testing.assert_allclose(r.irradiance, r.unshadowed * vis[:, None, None])


# ---------------------------------------------------------------------------------------
# Stage 2: an object hidden behind a wall.


def test_stage2_culls_an_object_hidden_behind_a_wall():
    floor = plane("floor", (8, 8), subdivisions=2)
    wall = box("wall", (6, 0.2, 4), center=(0, -1, 2))
    hidden = box("hidden", (1, 1, 1), center=(0, 2, 0.5))
    cam = camera((0, -6, 1), (0, 0, 1), fov_y=40, size=(32, 24))
    assert on_screen(cam, hidden.positions).all()  # inside the frustum: stage 1 keeps it
    scn = scene([floor, wall, hidden], [quad_light("light", (1, 1), center=(0, 0, 6))], cam)
    r = sample(scn, resolution=8)
    np.testing.assert_array_equal(r.culled_by, [0, 0, 2])
    assert r.stats["1 view frustum"]["objects out"] == 3
    s2 = r.stats["2 view occlusion"]
    assert (s2["objects in"], s2["objects out"], s2["queries"]) == (3, 2, 3)
    assert not r.sampled[rows_of(r, scn, "hidden")].any()
    # Move the box in front of the wall: stage 2 keeps it.
    moved = box("hidden", (1, 1, 1), center=(0, -3, 0.5))
    r2 = sample(scene([floor, wall, moved], [quad_light("light", (1, 1), center=(0, 0, 6))],
                      cam), resolution=8)
    np.testing.assert_array_equal(r2.culled_by, [0, 0, 0])


def test_stage2_direct_view_occlusion():
    wall = box("wall", (6, 0.2, 4), center=(0, -1, 2))
    hidden = box("hidden", (1, 1, 1), center=(0, 2, 0.5))
    cam = camera((0, -6, 1), (0, 0, 1), fov_y=40, size=(32, 24))
    keep = np.array([True, True])
    np.testing.assert_array_equal(view.view_occlusion(cam, [wall, hidden], keep, "soft"),
                                  [True, False])
    # Without the wall drawn (not in the array), the box is seen.
    np.testing.assert_array_equal(
        view.view_occlusion(cam, [wall, hidden], np.array([False, True]), "soft"),
        [False, True])
    # A camera inside an object's box keeps it without a query.
    inside = camera((0, 2, 0.5), (0, 3, 0.5), size=(8, 8))
    assert view.view_occlusion(inside, [hidden], np.array([True]), "soft")[0]


# ---------------------------------------------------------------------------------------
# Stage 4: back faces.


def test_stage4_removes_the_back_faces_of_a_box():
    b = box("box", (1, 1, 1), center=(0, 0, 0.5))
    cam = camera((3, -4, 5), (0, 0, 0.5), size=(32, 24))
    scn = scene([b], [quad_light("light", (1, 1), center=(0, 0, 4))], cam)
    r = sample(scn, resolution=8)
    s4 = r.stats["4 back faces"]
    # The camera sees the +x, -y and +z faces: 6 of 12 triangles, their 12 own vertices.
    assert (s4["faces in"], s4["faces out"], s4["vertices out"], s4["skipped"]) == \
        (12, 6, 12, False)
    seen = {tuple(n) for n in r.normals[r.sampled]}
    assert seen == {(1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)}
    assert r.positions.shape == (24, 3) and r.sampled.sum() == 12
    # Only the top face's 4 vertices see the light's centre: 4 jobs; the box lies wholly
    # below their plane, the light above, so only the 4 unoccluded queries are drawn.
    s = r.stats["5-7 per vertex"]
    assert (s["vertices in"], s["vertex-light pairs lit"], s["jobs"], s["queries"],
            s["queries known without drawing"]) == (12, 4, 4, 4, 4)
    top = r.normals[:, 2] == 1.0
    assert (r.unoccluded[top, 0] > 0).all() and (r.unoccluded[~top, 0] == 0).all()
    # Global mode skips stage 4: every face is kept.
    g = sample(scn, resolution=8, mode="global")
    assert g.stats["4 back faces"]["faces out"] == 12 and g.stats["4 back faces"]["skipped"]
    assert g.sampled.all()


def test_backface_cull_direct():
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    tri = np.array([[0, 1, 2], [0, 2, 1]])
    np.testing.assert_array_equal(view.backface_cull(np.array([0.2, 0.2, 1.0]), pos, tri),
                                  [True, False])
    # A camera in the face's plane sees neither side ("strictly in front").
    np.testing.assert_array_equal(view.backface_cull(np.array([5.0, 5.0, 0.0]), pos, tri),
                                  [False, False])


# ---------------------------------------------------------------------------------------
# Stage 1 for lights.


def test_light_off_screen_that_lights_the_view_is_kept():
    floor = plane("floor", (4, 4), subdivisions=2)
    light = quad_light("light", (1, 1), center=(0, 0, 5))
    cam = camera((0, -5, 1.5), (0, 0, 0), fov_y=40, far=10, size=(32, 24))
    assert not on_screen(cam, light.positions).any()
    r = sample(scene([floor], [light], cam), resolution=8)
    s1 = r.stats["1 view frustum"]
    assert (s1["lights in"], s1["lights out"]) == (1, 1)
    np.testing.assert_array_equal(r.culled_by, [0])
    assert (r.unoccluded[:, 0] > 0).all() and (r.visibility == 1.0).all()
    assert (r.unshadowed[:, 0] > 0).all()


def test_light_whose_influence_misses_the_view_is_culled():
    floor = plane("floor", (4, 4), subdivisions=2)
    # Off screen, behind the camera, lighting only what lies further behind it.
    behind = plane("behind", (2, 2), center=(0, -12, 1), normal=(0, 1, 0))
    light = quad_light("light", (1, 1), center=(0, 0, 5))
    away = quad_light("away", (0.5, 0.5), center=(0, -8, 1), normal=(0, -1, 0), kind="spot",
                      angle=60.0)
    cam = camera((0, -5, 1.5), (0, 0, 0), fov_y=40, far=10, size=(32, 24))
    scn = scene([floor, behind], [light, away], cam)
    r = sample(scn, resolution=8)
    s1 = r.stats["1 view frustum"]
    assert (s1["lights in"], s1["lights out"]) == (2, 1)
    np.testing.assert_array_equal(r.culled_by, [0, 1])
    assert (r.counts[:, 1] == 0).all() and (r.unoccluded[:, 1] == 0).all()
    assert (r.unshadowed[:, 1] == 0).all()
    assert (r.unoccluded[rows_of(r, scn, "floor"), 0] > 0).all()
    # In global mode (no stage 1) the same light does light the object behind.
    g = sample(scn, resolution=8, mode="global")
    hb = rows_of(g, scn, "behind")
    assert (g.unoccluded[hb, 1] > 0).all() and (g.visibility[hb, 1] == 1.0).all()
    assert (g.unoccluded[rows_of(g, scn, "floor"), 1] == 0).all()


def test_omni_lights_are_never_culled_by_stage1():
    floor = plane("floor", (4, 4), subdivisions=2)
    cam = camera((0, -5, 1.5), (0, 0, 0), fov_y=40, far=10, size=(32, 24))
    behind = omni_light("behind", center=(0, -30, 1))
    assert not on_screen(cam, behind.positions).any()
    r = sample(scene([floor], [quad_light("light", (1, 1), center=(0, 0, 5)), behind], cam),
               resolution=8)
    s1 = r.stats["1 view frustum"]
    assert (s1["lights in"], s1["lights out"]) == (2, 2)
    # It lights the floor from far off, near its horizon: tiny but positive.
    assert (r.unshadowed[:, 1] > 0).all() and (r.unoccluded[:, 1] > 0).all()


def test_points_in_frustum_light_volume_rule():
    cam = camera((0, -5, 1.5), (0, 0, 0), fov_y=40, far=10)
    mvp = view.camera_matrix(cam)
    assert view.points_in_frustum(mvp, np.array([[0.0, 0, 0]]))
    assert not view.points_in_frustum(mvp, np.array([[0.0, -8, 1], [1, -9, 0]]))
    # Corners on both sides of the frustum: kept (conservative).
    assert view.points_in_frustum(mvp, np.array([[-50.0, 0, 0], [50, 0, 0]]))
    # The camera's target maps to the image centre, inside the depth range.
    c = mvp @ np.array([0.0, 0, 0, 1])
    np.testing.assert_allclose(c[:2] / c[3], 0.0, atol=1e-12)
    assert -1 < c[2] / c[3] < 1
