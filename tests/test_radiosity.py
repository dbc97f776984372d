"""The radiosity version: hemicube form factors and gathered interreflection."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from softocc import load_scene
from softocc.gi_meshes import element_objects, uses_solve_meshes
from softocc.radiosity import (
    form_factors,
    global_illumination,
    hemicube_frusta,
    hemicube_weights,
    triangle_albedo,
)
from softocc.refine import split_edges, subdivide
from softocc.sampling import sample
from softocc.scene.model import Material

from .stages import box, plane, quad_light, scene

ROOT = Path(__file__).resolve().parents[1]


def closed_room(albedo=0.8, two_sided_light=False, light_size=1.0, light_z=3.9,
                subdivisions=None):
    up, down = (0, 0, 1), (0, 0, -1)
    walls = [
        plane("floor", (4, 4), center=(0, 0, 0), normal=up, subdivisions=subdivisions or 4),
        plane("ceiling", (4, 4), center=(0, 0, 4), normal=down, subdivisions=subdivisions or 2),
        plane("w1", (4, 4), center=(2, 0, 2), normal=(-1, 0, 0), subdivisions=subdivisions or 2),
        plane("w2", (4, 4), center=(-2, 0, 2), normal=(1, 0, 0), subdivisions=subdivisions or 2),
        plane("w3", (4, 4), center=(0, 2, 2), normal=(0, -1, 0), subdivisions=subdivisions or 2),
        plane("w4", (4, 4), center=(0, -2, 2), normal=(0, 1, 0), subdivisions=subdivisions or 2),
    ]
    for w in walls:
        object.__setattr__(w.material, "color", np.full(3, albedo))
    return scene(walls, [quad_light("light", size=(light_size, light_size),
                                    center=(0, 0, light_z), two_sided=two_sided_light,
                                    normal=(0, 0, -1 if light_z < 4 else 1))])


def planes_through(r) -> np.ndarray:
    """How many of the 4 x 4 x 4 room's six wall planes pass through each result row: 1
    inside a wall, 2 on an edge of the room, 3 in a corner."""
    p = r.positions
    on = np.isclose(np.abs(p[:, 0]), 2) * 1 + np.isclose(np.abs(p[:, 1]), 2)
    return on + (np.isclose(p[:, 2], 0) | np.isclose(p[:, 2], 4))


@pytest.mark.parametrize("normal", [(0, 0, 1), (0.6, 0, 0.8), (-0.3, 0.5, -0.8)])
def test_hemicube_weights_sum_to_one(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    w = hemicube_weights(hemicube_frusta(np.zeros(3), n, 0.01, 10.0, 0.0), n, 64)
    assert abs(w.astype(np.float64).sum() - 1.0) < 2e-3  # the hemisphere, up to pixels
    # Cohen & Greenberg's closed forms on the top face and a side face (rows bottom-up).
    c = (np.arange(64) + 0.5) / 64 * 2 - 1
    X, Y = np.meshgrid(c, c)
    dA = (2.0 / 64) ** 2
    np.testing.assert_allclose(w[0], dA / (np.pi * (X * X + Y * Y + 1) ** 2), rtol=1e-5)
    side = np.where(Y > 0, Y * dA / (np.pi * (X * X + Y * Y + 1) ** 2), 0.0)
    np.testing.assert_allclose(w[1], side, rtol=1e-5, atol=1e-12)


def room_result(scn, resolution=8):
    return sample(scn, mode="global", resolution=resolution)


def test_form_factors_of_a_closed_room_sum_to_one_at_every_vertex():
    # Any point of a closed room sees the room all round: sum F = 1 inside a wall and on
    # its edges and corners alike (the hemicube's eye moves into the face, so the wall
    # beside an edge is seen face-on).  The light is two-sided here, so that its back
    # (seen from the ceiling above it) is a patch too.
    scn = closed_room(two_sided_light=True)
    r = room_result(scn)
    F, patches, light_rows, _, _ = form_factors(scn, r, resolution=32)
    sums = np.asarray(F.sum(axis=1)).ravel()
    kinds = planes_through(r)
    for k in (1, 2, 3):  # inside a wall, on an edge, in a corner
        assert (kinds == k).any()
        assert np.abs(sums[:len(r.positions)][kinds == k] - 1.0).max() < 0.01, k
    assert np.abs(sums[np.concatenate(light_rows)] - 1.0).max() < 0.01
    assert F.shape == (len(r.positions) + 4, len(patches.corners))
    assert (F.data >= 0).all()


def test_hemicubes_draw_the_lights():
    # A one-sided light just below the ceiling hides the ceiling above it: its back is
    # black, so the ceiling vertices right above it see (almost) nothing but it.
    scn = closed_room()
    r = room_result(scn)
    F, patches, light_rows, _, _ = form_factors(scn, r, resolution=32)
    sums = np.asarray(F.sum(axis=1)).ravel()
    above = np.flatnonzero((np.abs(r.positions[:, :2]).max(axis=1) < 0.4)
                           & np.isclose(r.positions[:, 2], 4))
    assert len(above) and (sums[above] < 0.05).all()
    # ... and the floor sees the light's front as patches (it reflects).
    floor = np.flatnonzero(np.isclose(r.positions[:, 2], 0))
    light_patches = np.flatnonzero(patches.mesh == len(scn.objects))
    assert (F[floor][:, light_patches].sum(axis=1) > 0.004).all()


def test_every_surface_is_gathered_whatever_the_camera_sees():
    scn = load_scene(ROOT / "scenes" / "cornell.toml")
    gi = global_illumination(scn, resolution=16, bounces=2, direct={"resolution": 8})
    ceiling = gi.result.object_vertices[[o.name for o in scn.objects].index("ceiling")]
    assert gi.result.mode == "global"
    assert (gi.direct[ceiling] == 0).all()  # it lies in the light's plane ...
    # ... and is lit by the room, but above the light, whose back hides the room from it
    assert (gi.total[ceiling] > 0.1).mean() > 0.9
    assert gi.total[ceiling].mean() > 0.3 * gi.total.mean()
    assert (gi.indirect >= 0).all() and (gi.total[gi.light_vertices[0]] > 0).all()
    # Color bleeding: the red wall reddens the floor beside it more than the green side.
    floor = gi.result.object_vertices[0]
    p = gi.positions[floor]
    red_side = floor[p[:, 0] < -0.8]
    green_side = floor[p[:, 0] > 0.8]
    ratio = gi.indirect[:, 0] / np.maximum(gi.indirect[:, 1], 1e-12)
    assert ratio[red_side].mean() > 1.2 * ratio[green_side].mean()
    # The display keeps the direct pass's rows, now with the total.
    shown = gi.sample_result()
    assert np.array_equal(shown.irradiance[:, 0], gi.total[:len(gi.result.positions)])


def test_bounces_converge_to_the_closed_room_limit():
    # Energy conservation: in a closed room of albedo a the reflections sum to a geometric
    # series, and the area-weighted mean irradiance converges to E_direct / (1 - a) (a
    # small light: its black back absorbs a little of the light that falls on it).  The
    # vertices sample each patch's form factors over the receivers' area: 3 % short on
    # 2 m quads, 0.15 % on these 0.5 m ones (measured).
    a = 0.5
    scn = closed_room(albedo=a, light_size=0.2, subdivisions=8)
    r = room_result(scn, 16)
    gi = global_illumination(scn, resolution=32, bounces="auto", tolerance=1e-6,
                             result=r, light_albedo=a)
    area = np.zeros(len(gi.positions))
    p = gi.patches.positions
    tri_area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1) / 2
    np.add.at(area, gi.patches.corners.reshape(-1), np.repeat(tri_area / 3, 3))
    mean = lambda e: (area[:, None] * e).sum(axis=0) / area.sum()  # noqa: E731
    np.testing.assert_allclose(mean(gi.total), mean(gi.direct) / (1 - a), rtol=0.005)
    assert gi.changes[-1] < 1e-6 and gi.bounces < 40
    assert all(x > y for x, y in zip(gi.changes, gi.changes[1:], strict=False))
    # bounces=N stops at N; 0 is the direct light
    gi0 = global_illumination(scn, resolution=16, bounces=0, result=r)
    assert gi0.bounces == 0 and np.array_equal(gi0.total, gi0.direct)
    for bad in (-1, 1.5, "many"):
        with pytest.raises(ValueError, match="bounces"):
            global_illumination(scn, bounces=bad, result=r)
    with pytest.raises(ValueError, match="global"):
        global_illumination(scn, result=sample(scn, receivers=["floor"], resolution=4))


def test_furnace_every_vertex_converges_to_the_geometric_series():
    # Uniform direct irradiance 1 on every wall of a closed room of albedo a (its light
    # outside, facing away): every vertex, on edges and in corners too, converges to
    # 1 / (1 - a).
    a = 0.7
    scn = closed_room(albedo=a, light_z=4.5)
    r = room_result(scn)
    uniform = dataclasses.replace(r, irradiance=np.ones_like(r.irradiance[:, :1]))
    gi = global_illumination(scn, resolution=32, bounces="auto", tolerance=1e-7,
                             result=uniform)
    room = np.arange(len(r.positions))
    np.testing.assert_allclose(gi.total[room], 1 / (1 - a), rtol=0.01)


def test_one_bounce_of_uniform_light_in_a_closed_room():
    # Uniform direct irradiance E0 on every surface of albedo rho: one bounce brings every
    # vertex (which sees surfaces all round, sum F = 1), edges and corners too, E0 (1 + rho).
    rho = 0.6
    scn = closed_room(albedo=rho, two_sided_light=True)
    r = room_result(scn)
    uniform = dataclasses.replace(r, irradiance=np.ones_like(r.irradiance[:, :1]))
    gi = global_illumination(scn, resolution=32, bounces=1, result=uniform, light_albedo=rho)
    rows = np.arange(len(r.positions))
    far_from_light = np.abs(gi.positions[rows, 2] - 4) > 0.5  # the light's vertices get 0
    assert np.abs(gi.total[rows[far_from_light]] - (1 + rho)).max() < 0.01 * (1 + rho)


def test_albedo_is_the_mean_of_the_texture_over_each_triangle():
    g = plane("t", (2, 2), subdivisions=1)
    tex = np.zeros((2, 2, 3), np.uint8)
    tex[:, 0] = 255  # left half white (sRGB 1 = linear 1), right half black
    mat = Material(color=(0.3, 0.3, 0.3), texture=tex)
    o = dataclasses.replace(g, material=mat)
    alb = triangle_albedo(o, samples=12)
    assert alb.shape == (len(o.triangles), 3)
    # Either diagonal splits the square into triangles a quarter and three quarters white.
    np.testing.assert_allclose(np.sort(alb[:, 0]), [0.25, 0.75], atol=0.03)
    assert np.array_equal(alb[:, 0], alb[:, 2])
    assert np.array_equal(triangle_albedo(g), np.full((len(g.triangles), 3), 0.8))


def test_refine_splits_long_edges_without_cracks():
    g = plane("p", (2, 2), subdivisions=1)
    r = subdivide(g, 0.6)  # edges 2 and 2.8: two levels -> 0.5 and 0.71 ... three: 0.35
    edges = np.linalg.norm(r.positions[r.triangles] - r.positions[np.roll(r.triangles, 1, 1)],
                           axis=2)
    assert edges.max() <= 0.6 and len(r.triangles) == len(g.triangles) * 4 ** 3
    np.testing.assert_allclose(r.area, g.area)
    # crack-free: every interior edge is shared by exactly two triangles
    e = np.sort(np.concatenate([r.triangles[:, [0, 1]], r.triangles[:, [1, 2]],
                                r.triangles[:, [2, 0]]]), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    assert set(count) == {1, 2} and (count == 1).sum() == 4 * 2 ** 3
    assert subdivide(g, 5.0) is g


def test_cli_bounces(tmp_path, capsys):
    from softocc.cli import main

    scene_file = ROOT / "scenes" / "cornell.toml"
    out = tmp_path / "gi.png"
    assert main(["render", str(scene_file), "--resolution", "8", "--bounces", "1",
                 "--quiet", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    before, after = (float(x) for x in text.split("mean irradiance ")[1].split(",")[0]
                     .split(" -> "))
    assert after > before > 0 and out.stat().st_size > 1000
    assert main(["render", str(scene_file), "--bounces", "-2", "--quiet"]) == 2
    assert main(["render", str(scene_file), "--resolution", "8", "--bounces", "auto",
                 "--quiet"]) == 0
    with pytest.raises(SystemExit, match="2"):  # argparse's usage error
        main(["render", str(scene_file), "--bounces", "x", "--quiet"])


def test_exports_keep_direct_and_indirect(tmp_path):
    """A GI bake's PLY, GLB and npz carry the direct and indirect parts beside the total,
    per vertex of each object in its own order (direct + indirect = total)."""
    import trimesh

    from softocc.cli import main

    scene_file = ROOT / "scenes" / "cornell.toml"
    ply, glb, npz = tmp_path / "gi.ply", tmp_path / "gi.glb", tmp_path / "gi.npz"
    assert main(["render", str(scene_file), "--resolution", "8", "--bounces", "2", "--quiet",
                 "--mesh-out", str(ply), "--vertex-data", str(npz)]) == 0
    assert main(["render", str(scene_file), "--resolution", "8", "--bounces", "2", "--quiet",
                 "--mesh-out", str(glb)]) == 0
    raw = trimesh.load(ply, process=False).metadata["_ply_raw"]["vertex"]["data"]
    part = {q: np.stack([raw[f"{q}_{c}"] for c in "rgb"], axis=1)
            for q in ("irradiance", "direct", "indirect")}
    assert (part["indirect"] > 0).any() and (part["direct"] > 0).any()
    np.testing.assert_allclose(part["direct"] + part["indirect"], part["irradiance"],
                               rtol=1e-6, atol=1e-9)
    data = np.load(npz)
    names = [str(n) for n in data["object_names"]]
    got = np.concatenate([data[f"objects/{n}/indirect"] for n in names])
    np.testing.assert_array_equal(got.astype(np.float32), part["indirect"])
    # Every surface takes part: the ceiling, which the camera's stages drop, is lit from
    # below (but where the light hangs under it and hides the room).
    lit = (data["objects/ceiling/indirect"] > 0).all(axis=1)
    assert lit.mean() > 0.8, lit.mean()
    g = trimesh.load(glb, process=False)
    for n in names:
        attrs = g.geometry[n].vertex_attributes
        np.testing.assert_array_equal(attrs["_INDIRECT"],
                                      data[f"objects/{n}/indirect"].astype(np.float32))
        np.testing.assert_array_equal(attrs["_DIRECT"],
                                      data[f"objects/{n}/direct"].astype(np.float32))


def edge_counts(positions, triangles):
    """Each geometric edge (by its ends' positions) and how many triangles hold it."""
    _, where = np.unique(positions, axis=0, return_inverse=True)
    t = where.reshape(-1)[triangles]
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)


def test_split_edges_is_crack_free():
    rng = np.random.default_rng(3)
    g = plane("p", (2, 2), subdivisions=2)
    o = g
    for _ in range(4):  # random edges, four levels: 1-to-2 and 1-to-4 splits mixed
        o, parents = split_edges(o, rng.random(o.triangles.shape) < 0.15)
        assert parents.shape[1] == 2
    assert len(o.triangles) > 4 * len(g.triangles)
    edges, count = edge_counts(o.positions, o.triangles)
    # crack-free: every interior edge is shared by exactly two triangles, and the edges
    # held once are the square's boundary (a T-junction would add an interior one)
    assert set(count) == {1, 2}
    p = np.unique(o.positions, axis=0)
    ends = p[edges[count == 1]]
    assert np.isclose(np.linalg.norm(ends[:, 0] - ends[:, 1], axis=1).sum(), 8.0)
    np.testing.assert_allclose(o.area, g.area)
    cross = np.cross(o.positions[o.triangles[:, 1]] - o.positions[o.triangles[:, 0]],
                     o.positions[o.triangles[:, 2]] - o.positions[o.triangles[:, 0]])
    assert (cross[:, 2] > 0).all()  # orientation kept
    # A box holds separate vertices per face (split normals): an edge split on one face
    # is split on the face beside it too, so the box stays closed.
    b = box("b")
    marked = np.zeros(b.triangles.shape, dtype=bool)
    marked[0, 0] = True
    s, _ = split_edges(b, marked)
    assert len(s.triangles) > len(b.triangles)
    assert set(edge_counts(s.positions, s.triangles)[1]) == {2}


def shadowed_floor(subdivisions=8):
    """A 4 x 4 floor, a 1 x 1 plate 1 above it, a 2 x 2 light 8 above: a penumbra ring
    0.3 wide around the plate's shadow, a floor otherwise lit almost evenly."""
    return scene([plane("floor", (4, 4), subdivisions=subdivisions),
                  box("plate", (1, 1, 0.05), center=(0, 0, 1))],
                 [quad_light("light", size=(2, 2), center=(0, 0, 8))])


def test_refinement_goes_where_the_light_changes():
    scn = shadowed_floor()
    gi = global_illumination(scn, resolution=8, bounces=1, refine=(0.2, 3),
                             direct={"resolution": 16})
    counts = gi.stats["refine vertices"]
    assert len(counts) == 4 and counts[0] < counts[1] < counts[2] < counts[3]
    assert len(gi.result.positions) == counts[-1] and len(gi.scene.objects[0].triangles) > 128
    floor = gi.result.object_vertices[0]
    new = floor[len(scn.objects[0].positions):]
    vis = gi.result.visibility[:, 0]
    penumbra = gi.positions[floor[(vis[floor] > 0.01) & (vis[floor] < 0.99)], :2]
    near = np.linalg.norm(gi.positions[new, None, :2] - penumbra[None], axis=2).min(axis=1)
    # every new floor vertex within one coarse edge (0.5) of the penumbra ...
    assert near.max() < 0.5, near.max()
    # ... and none in the outer floor, lit almost evenly
    assert (np.abs(gi.positions[new, :2]).max(axis=1) < 1.6).all()
    # the exports' mesh is the refined one, its rows the result's
    assert gi.scene.objects[0].positions.shape[0] == len(gi.scene.objects[0].normals)
    shown = gi.sample_result()
    assert shown.irradiance.shape[0] == len(gi.result.positions)
    for bad in (0.0, (0.2, -1), (0.2, 1.5)):
        with pytest.raises(ValueError, match="refine"):
            global_illumination(scn, bounces=0, refine=bad)


def floor_field(gi, points):
    """The floor's total irradiance (summed over the channels) interpolated linearly
    across its triangles at ``points`` (N, 2)."""
    import matplotlib.tri as mtri

    o = gi.scene.objects[0]
    values = gi.total[gi.result.object_vertices[0]].sum(axis=1)
    t = mtri.Triangulation(o.positions[:, 0], o.positions[:, 1], o.triangles)
    return np.asarray(mtri.LinearTriInterpolator(t, values)(points[:, 0], points[:, 1]))


def test_refinement_reaches_the_uniform_error_with_far_fewer_vertices():
    # Direct light (the sharp part): the floor's interpolated field against that of a
    # uniformly dense floor (0.04 edges), refined vs uniform subdivision of the floor.
    scn = shadowed_floor()

    def floor_split(max_edge):
        return scene([subdivide(scn.objects[0], max_edge), scn.objects[1]], list(scn.lights))

    kw = {"bounces": 0, "direct": {"resolution": 32}}
    dense = global_illumination(floor_split(0.04), **kw)
    pts = dense.positions[dense.result.object_vertices[0], :2]
    truth = dense.total[dense.result.object_vertices[0]].sum(axis=1)

    def run(**options):
        gi = global_illumination(**options, **kw)
        return (len(gi.scene.objects[0].positions),
                np.abs(floor_field(gi, pts) - truth).mean() / truth.mean())

    # Measured: uniform 1,089 vertices 3.9e-3, 4,225 (3 levels) 1.3e-3; refined 3 levels
    # (the same finest edges) at tolerance 0.1: 603 vertices 2.9e-3, at 0.02: 1,619, 1.4e-3.
    n_u1, e_u1 = run(scene=floor_split(0.18))
    n_u, e_u = run(scene=floor_split(0.09))
    n_c, e_c = run(scene=scn, refine=(0.1, 3))
    n_r, e_r = run(scene=scn, refine=(0.02, 3))
    assert n_c < 0.6 * n_u1 and e_c < 0.8 * e_u1, (n_c, e_c, n_u1, e_u1)
    assert n_r < 0.4 * n_u and e_r < 1.15 * e_u, (n_r, e_r, n_u, e_u)


def test_cli_refine_writes_the_refined_mesh(tmp_path, capsys):
    import trimesh

    from softocc.cli import main

    toml = tmp_path / "shadow.toml"
    toml.write_text('[[object]]\nname = "floor"\nprimitive = "plane"\nsize = [4, 4]\n'
                    'subdivisions = 8\n\n[[object]]\nname = "plate"\nprimitive = "box"\n'
                    'extents = [1, 1, 0.05]\ntranslate = [0, 0, 1]\n\n[[light]]\n'
                    'name = "light"\nprimitive = "quad"\nsize = [2, 2]\ncenter = [0, 0, 8]\n'
                    'normal = [0, 0, -1]\nkind = "area"\n')
    ply = tmp_path / "refined.ply"
    assert main(["render", str(toml), "--resolution", "8", "--bounces", "1", "--refine",
                 "0.2", "--quiet", "--mesh-out", str(ply)]) == 0
    assert "refined 105 -> " in capsys.readouterr().out
    assert len(trimesh.load(ply, process=False).vertices) > 81 + 24  # floor and plate
    assert main(["render", str(toml), "--refine", "-1", "--quiet"]) == 2


def vertex_areas(scn, gi) -> np.ndarray:
    """A third of the area of each of its triangles per output row (the scene's own
    triangles: sub-patches and hidden elements are the solve's, not the output's)."""
    area = np.zeros(len(gi.positions))
    for k, o in enumerate(scn.objects):
        p = np.asarray(o.positions)[np.asarray(o.triangles)]
        a = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1) / 2
        np.add.at(area, gi.result.object_vertices[k][np.asarray(o.triangles)].reshape(-1),
                  np.repeat(a / 3, 3))
    return area


def test_sub_patches_and_hidden_elements_conserve_energy():
    # The same closed-room limit E_direct / (1 - a) through the solve's own meshes: every
    # patch split into four sub-patches lit by their sampled direct light and the
    # interpolated indirect light, and the long edges split into hidden receivers.
    a = 0.5
    scn = closed_room(albedo=a, light_size=0.2, subdivisions=4)
    gi = global_illumination(scn, resolution=32, bounces="auto", tolerance=1e-6,
                             light_albedo=a, elements=0.6, emitter_split=0,
                             direct={"resolution": 16})
    elements = element_objects(scn, 0.6)
    assert sum(len(o.triangles) for o in elements) > sum(len(o.triangles) for o in scn.objects)
    assert gi.stats["sub-patches"] == 4 * sum(len(o.triangles) for o in elements) + 2
    assert gi.stats["receivers"] > len(gi.positions)  # the hidden element vertices
    assert gi.form_factors.shape == (gi.stats["receivers"], gi.stats["sub-patches"])
    area = vertex_areas(scn, gi)[:len(gi.result.positions)]
    rows = np.arange(len(area))
    mean = lambda e: (area[:, None] * e[rows]).sum(axis=0) / area.sum()  # noqa: E731
    # measured +0.24 % (-0.78 % on the scene's own 1 m patches, without the solve's meshes)
    np.testing.assert_allclose(mean(gi.total), mean(gi.direct) / (1 - a), rtol=0.005)
    # Sums of form factors stay 1 at every receiver of the closed room, hidden ones too,
    # but for the ceiling above the light (its black back).
    sums = np.asarray(gi.form_factors.sum(axis=1)).ravel()
    assert np.median(sums) > 0.99 and (sums < 1.01).all()


def test_the_solve_meshes_options_are_checked():
    # The defaults solve on meshes of their own up to 65,536 triangles (the CLI then lets
    # them run their own direct pass); the 205k-triangle terrain, uniform, is solved as is.
    assert uses_solve_meshes(load_scene(ROOT / "scenes" / "cornell.toml"))
    assert not uses_solve_meshes(load_scene(ROOT / "scenes" / "large.toml"))
    scn = closed_room()
    for kw in ({"elements": -1.0}, {"elements": "fine"}, {"emitter_split": -0.1},
               {"emitter_split": True}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            global_illumination(scn, **kw)


def test_gather_at_a_subset_interpolates_the_rest():
    # Only about 120 of the room's 294 rows gather (154: the lattice's cells and normal
    # axes); the others' indirect light is interpolated from their nearest gathering rows
    # that face their way.
    scn = closed_room(albedo=0.6, light_size=0.5, subdivisions=6)
    r = room_result(scn, 16)
    full = global_illumination(scn, resolution=16, bounces=3, result=r)
    part = global_illumination(scn, resolution=16, bounces=3, result=r, gather_at=120)
    n = len(r.positions)
    assert 100 < part.stats["receivers"] - 4 < 0.6 * n  # + the light's 4 vertices
    assert part.form_factors.shape[0] == part.stats["receivers"]
    assert np.array_equal(part.direct, full.direct)
    err = np.abs(part.total - full.total).mean() / np.abs(full.total).mean()
    # measured 2.3e-2 of the total, 4.0e-2 of the indirect light (57 % of the total here;
    # 200 gathering: 8.4e-3 and 1.5e-2)
    assert 0 < err < 0.03, err
    ind = np.abs(part.indirect - full.indirect).mean() / np.abs(full.indirect).mean()
    assert ind < 0.05, ind
    with pytest.raises(ValueError, match="gather_at"):
        global_illumination(scn, gather_at=0, result=r)
