"""The shaded image and the debugging views: sizes, and the colors expected at chosen
pixels; the lit mesh export read back with trimesh."""

from __future__ import annotations

import numpy as np
import pytest

from softocc import shade
from softocc.geometry import camera_matrix
from softocc.lighting import reinhard, to_srgb8
from softocc.sampling import sample
from tests.stages import DOWN, box, camera, pixel, plane, quad_light, row, rows_of, scene

ALBEDO = (0.5, 0.6, 0.7)
GREEN, RED, WHITE, BLACK = (0, 200, 0), (200, 0, 0), (255, 255, 255), (0, 0, 0)


@pytest.fixture(scope="module")
def shadowed():
    """A floor under a 1 x 1 sheet at z = 1.5 and a 1 x 1 light at z = 4 (radiance 10): the
    umbra is |x|, |y| <= 0.5 on the floor, full light beyond |x| or |y| >= 1.1."""
    floor = plane("floor", (4, 4), subdivisions=8, color=ALBEDO)
    sheet = plane("sheet", (1, 1), center=(0, 0, 1.5))
    light = quad_light("light", (1, 1), center=(0, 0, 4), intensity=10.0)
    cam = camera((0, -7, 3), (0, 0, 1.5), fov_y=50, size=(48, 36))
    scn = scene([floor, sheet], [light], cam)
    return scn, sample(scn, resolution=16)


def _expected_floor_pixel(scn, r, rc):
    """The shaded color of pixel ``rc`` (row from the top, column) on the floor (z = 0),
    computed independently: the camera ray through the pixel centre meets the floor at P,
    P's barycentrics in the floor triangle that holds it weigh the vertices' irradiance,
    albedo x E / pi, Reinhard, sRGB.  Also returns the smallest barycentric weight."""
    cam = scn.camera
    w, h = cam.size
    ndc = np.array([(rc[1] + 0.5) / w * 2 - 1, (h - 1 - rc[0] + 0.5) / h * 2 - 1])
    inv = np.linalg.inv(camera_matrix(cam))
    a = inv @ np.array([*ndc, -1.0, 1.0])
    b = inv @ np.array([*ndc, 1.0, 1.0])
    a, b = a[:3] / a[3], b[:3] / b[3]
    p = a + (b - a) * (a[2] / (a[2] - b[2]))
    floor = scn.objects[0]
    for t in floor.triangles:
        q = floor.positions[t][:, :2]
        m = np.array([q[1] - q[0], q[2] - q[0]]).T
        u, v = np.linalg.solve(m, p[:2] - q[0])
        bary = np.array([1 - u - v, u, v])
        if (bary >= -1e-12).all():
            e = bary @ r.irradiance.sum(axis=1)[r.object_vertices[0][t]]
            return to_srgb8(reinhard(np.asarray(ALBEDO) * e / np.pi)), bary.min()
    raise AssertionError("the pixel does not see the floor")


def test_render_size_and_pixels(shadowed):
    scn, r = shadowed
    img = shade.render(scn, r)
    assert img.shape == (36, 48, 3) and img.dtype == np.uint8
    # The light: reinhard(10) = 10 / 11 -> sRGB 245 (it is white).
    assert tuple(img[pixel(scn.camera, (0, 0, 4))]) == (245, 245, 245)
    assert to_srgb8(reinhard(np.array([10.0])))[0] == 245
    # Background.
    assert tuple(img[0, 0]) == BLACK
    # Floor pixels, lit and in the umbra, against an independent interpolation.
    checked = 0
    for point in [(1.5, 1.5, 0), (-1.5, -1.2, 0), (1.7, -0.3, 0), (0.1, 0.05, 0),
                  (-0.3, 0.2, 0)]:
        rc = pixel(scn.camera, point)
        want, margin = _expected_floor_pixel(scn, r, rc)
        if margin < 0.02:
            continue  # too close to a triangle edge to be sure which triangle the ID saw
        np.testing.assert_allclose(img[rc].astype(int), want.astype(int), atol=1)
        checked += 1
    assert checked >= 3
    lit = img[pixel(scn.camera, (1.5, 1.5, 0))].astype(int)
    dark = img[pixel(scn.camera, (0.1, 0.05, 0))].astype(int)
    assert (lit > 40).all() and (dark < lit // 2).all()
    # Blue-ish albedo: the channels keep its order.
    assert lit[0] < lit[1] < lit[2]
    # Exposure brightens.
    brighter = shade.render(scn, r, exposure=4.0)
    assert (brighter[pixel(scn.camera, (1.5, 1.5, 0))].astype(int) > lit).all()


def test_render_needs_a_camera(shadowed):
    scn, r = shadowed
    with pytest.raises(ValueError, match="camera"):
        shade.render(scene(scn.objects, scn.lights), r)


def test_lit_map_green_lit_red_shadowed(shadowed):
    scn, r = shadowed
    img = shade.lit_map(scn, r)
    assert img.shape == (36, 48, 3) and img.dtype == np.uint8
    assert r.counts[row(r, (0, 0, 0)), 0] == 0
    cam = scn.camera
    assert tuple(img[pixel(cam, (0.05, 0.05, 0))]) == RED
    assert tuple(img[pixel(cam, (1.5, 1.5, 0))]) == GREEN
    assert tuple(img[pixel(cam, (-1.6, -1.5, 0))]) == GREEN
    assert tuple(img[pixel(cam, (0, 0, 4))]) == WHITE
    assert tuple(img[0, 0]) == BLACK
    # The sheet's top is lit.
    assert tuple(img[pixel(cam, (0.2, 0.2, 1.5))]) == GREEN
    colors = {tuple(c) for c in img.reshape(-1, 3)}
    assert colors <= {GREEN, RED, WHITE, BLACK}


def test_culling_view_colors_per_stage():
    floor = plane("floor", (4, 4), subdivisions=2)
    spot = quad_light("spot", (0.4, 0.4), center=(0, 0, 3), kind="spot", angle=40.0)
    outside = box("outside", (1, 1, 1), center=(3, 1, 0.5))  # outside the cone: stage 3
    wall = box("wall", (1.2, 0.2, 1.5), center=(-1.2, -1, 0.75))
    hidden = box("hidden", (0.4, 0.4, 0.4), center=(-1.2, 0, 0.2))  # behind it: stage 2
    cam = camera((0, -6, 2), (0, 0, 0.8), size=(64, 48))
    scn = scene([floor, outside, wall, hidden], [spot], cam)
    r = sample(scn, resolution=8)
    np.testing.assert_array_equal(r.culled_by, [0, 3, 0, 2])
    img = shade.culling_view(scn, r)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    ids = shade.id_buffer(scn)[::-1]
    fill = {k: shade.STAGE_COLORS[int(c)] for k, c in enumerate(r.culled_by)}
    outlines = {tuple(np.array(c) // 2) for c in fill.values()}
    base = 1
    seen = []
    for k, o in enumerate(scn.objects):
        mine = (ids >= base) & (ids < base + len(o.triangles))
        seen.append(int(mine.sum()))
        got = {tuple(c) for c in img[mine]}
        # Every pixel of an object is its stage's color or a bounding-box outline.
        assert got <= {fill[k]} | outlines, (o.name, got)
        assert (img[mine] == fill[k]).all(axis=1).sum() >= min(10, seen[-1]), o.name
        base += len(o.triangles)
    colors = {tuple(c) for c in img.reshape(-1, 3)}
    assert seen[0] > 100 and seen[1] > 10 and seen[2] > 10
    assert (170, 170, 170) in colors and (230, 220, 60) in colors
    # The hidden box cannot be seen, but its orange outline is drawn over the wall.
    assert seen[3] == 0
    assert (120, 80, 20) in colors
    # Nothing was culled by stage 1.
    assert (110, 30, 30) not in colors and (220, 60, 60) not in colors
    assert tuple(img[0, 0]) == BLACK


def test_debug_vertex_half_covered_light():
    """From the floor's centre under a 2 x 2 light half covered (x < 0) by a sheet: the hq
    frustum looks up with up = +x, so the light (blue) fills the top half, the sheet
    (green) the bottom half, exactly at an even resolution."""
    floor = plane("floor", (2, 2), subdivisions=2)
    half = plane("half", (6, 6), center=(-3, 0, 2), normal=DOWN)
    scn = scene([floor, half], [quad_light("light", (2, 2), center=(0, 0, 4))])
    r = sample(scn, resolution=8)
    img = shade.debug_vertex(scn, r, row(r, (0, 0, 0)), resolution=32)
    assert img.shape == (32, 32, 3) and img.dtype == np.uint8
    blue, green = (51, 102, 255), (0, 204, 0)
    assert (img[:16] == blue).all()
    assert (img[16:] == green).all()
    # From a vertex at x = 1 the sheet (which ends at x = 0) hides none of the light.
    # The blue pixels are the fragments the hq query counted at the same resolution.
    r16 = sample(scn, resolution=16)
    for v in np.flatnonzero(r16.unoccluded[:, 0] > 0):
        img = shade.debug_vertex(scn, r16, int(v), resolution=16)
        assert (img == blue).all(axis=2).sum() == r16.counts[v, 0], v
    with pytest.raises(ValueError, match="out of range"):
        shade.debug_vertex(scn, r, len(r.positions))
    with pytest.raises(ValueError, match="out of range"):
        shade.debug_vertex(scn, r, 0, light=1)
    # The sheet's own vertices face down, away from the light's centre.
    with pytest.raises(ValueError, match="does not see"):
        shade.debug_vertex(scn, r, rows_of(r, scn, "half")[0])


def test_lit_mesh_ply_and_gltf_round_trip(shadowed, tmp_path):
    """The PLY and glTF bakes, read back with trimesh: each object's own vertices and faces
    in order, tone-mapped colors (8-bit sRGB in the PLY, linear float COLOR_0 in glTF),
    and the linear irradiance summed over the lights, exact in float32."""
    import trimesh  # a runtime dependency of softocc

    scn, r = shadowed
    irr = r.irradiance.sum(axis=1)
    linear = [reinhard(np.asarray(o.material.color) * irr[r.object_vertices[k]] / np.pi)
              for k, o in enumerate(scn.objects)]
    want = [np.concatenate([to_srgb8(c), np.full((len(c), 1), 255, np.uint8)], axis=1)
            for c in linear]
    e = [irr[v].astype(np.float32) for v in r.object_vertices]
    ply = tmp_path / "lit.ply"
    assert shade.lit_mesh(scn, r, str(ply)) == ply
    m = trimesh.load(ply, process=False)
    assert len(m.vertices) == sum(len(o.positions) for o in scn.objects) == 81 + 4
    np.testing.assert_array_equal(m.faces, np.concatenate(
        [scn.objects[0].triangles, scn.objects[1].triangles + 81]))
    np.testing.assert_array_equal(m.vertices, np.concatenate(
        [o.positions for o in scn.objects]).astype(np.float32))
    np.testing.assert_array_equal(m.visual.vertex_colors, np.concatenate(want))
    raw = m.metadata["_ply_raw"]["vertex"]["data"]
    got = np.stack([raw[f"irradiance_{c}"] for c in "rgb"], axis=1)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, np.concatenate(e))
    # The umbra's centre is black and gets no light; the corner (-2, -2, 0), unshadowed,
    # gets about L A cos^2 / r^2 = 10 (16 / 24) / 24 from the small light 4 above.
    centre = int(np.flatnonzero((scn.objects[0].positions == 0).all(axis=1))[0])
    assert tuple(m.visual.vertex_colors[centre]) == (0, 0, 0, 255) and (got[centre] == 0).all()
    assert (m.visual.vertex_colors[0, :3] > 0).all()
    np.testing.assert_allclose(got[0], 10 * (16 / 24) / 24, rtol=0.01)
    for suffix in (".glb", ".gltf"):
        path = shade.lit_mesh(scn, r, tmp_path / f"lit{suffix}")
        g = trimesh.load(path, process=False)
        assert sorted(g.geometry) == ["floor", "sheet"]
        for k, o in enumerate(scn.objects):
            x = g.geometry[o.name]
            np.testing.assert_array_equal(x.faces, o.triangles)
            # glTF is y-up: the z-up world's +z is the file's +y, its -y the file's +z.
            want_v = np.stack([o.positions[:, 0], o.positions[:, 2], -o.positions[:, 1]], 1)
            np.testing.assert_array_equal(x.vertices, want_v.astype(np.float32))
            np.testing.assert_array_equal(x.vertex_attributes["_IRRADIANCE"], e[k])
            color = x.visual.vertex_attributes["color"]
            assert color.dtype == np.float32
            np.testing.assert_array_equal(color, linear[k].astype(np.float32))
    with pytest.raises(ValueError, match=r"\.ply, \.glb, \.gltf"):
        shade.lit_mesh(scn, r, tmp_path / "lit.obj")


def test_glb_layout_follows_the_specification(shadowed, tmp_path):
    """The .glb's header, chunk lengths and alignment, the accessors' types and the
    unlit material, read with struct and json (no loader's leniency)."""
    import json
    import struct

    scn, r = shadowed
    data = shade.lit_mesh(scn, r, tmp_path / "lit.glb").read_bytes()
    magic, version, length = struct.unpack("<III", data[:12])
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    n_json, kind = struct.unpack("<II", data[12:20])
    assert kind == 0x4E4F534A and n_json % 4 == 0
    doc = json.loads(data[20:20 + n_json])
    n_bin, kind = struct.unpack("<II", data[20 + n_json:28 + n_json])
    assert kind == 0x004E4942 and 28 + n_json + n_bin == len(data)
    assert doc["buffers"] == [{"byteLength": n_bin}]
    assert [n["name"] for n in doc["nodes"]] == ["floor", "sheet"]
    assert doc["materials"][0]["extensions"] == {"KHR_materials_unlit": {}}
    assert doc["materials"][0]["pbrMetallicRoughness"]["metallicFactor"] == 0.0
    for mesh, o in zip(doc["meshes"], scn.objects, strict=True):
        prim = mesh["primitives"][0]
        acc = {k: doc["accessors"][i] for k, i in prim["attributes"].items()}
        assert set(acc) == {"POSITION", "NORMAL", "COLOR_0", "_IRRADIANCE"}
        for a in acc.values():
            assert (a["componentType"], a["type"], a["count"]) == (5126, "VEC3",
                                                                   len(o.positions))
        y_up = np.stack([o.positions[:, 0], o.positions[:, 2], -o.positions[:, 1]], 1)
        np.testing.assert_allclose(acc["POSITION"]["min"], y_up.min(axis=0), atol=1e-6)
        np.testing.assert_allclose(acc["POSITION"]["max"], y_up.max(axis=0), atol=1e-6)
        idx = doc["accessors"][prim["indices"]]
        assert (idx["componentType"], idx["count"]) == (5125, 3 * len(o.triangles))
    assert all(v["byteOffset"] % 4 == 0 for v in doc["bufferViews"])


def test_debug_vertex_honours_occluders_receivers():
    """BUG: ``debug_vertex`` takes ``occluders`` ("all" / "receivers", as ``sample``) but
    ignores it and always draws every object.  A sheet behind the camera (culled by stage
    1) hides the light from the floor's centre; with occluders="receivers" sample() counts
    the whole light there (256 of 256 at R = 16), but the debug view still draws the sheet
    over all of it (0 blue pixels); an unknown value is not refused either."""
    floor = plane("floor", (4, 4), subdivisions=4)
    sheet = plane("sheet", (2, 2), center=(0, 0, 5))
    light = quad_light("light", (2, 2), center=(0, 0, 8))
    cam = camera((0, 0, 3), (0, 0, 0), up=(0, 1, 0), fov_y=60, size=(32, 32))
    scn = scene([floor, sheet], [light], cam)
    r = sample(scn, resolution=16, occluders="receivers")
    np.testing.assert_array_equal(r.culled_by, [0, 1])
    i = row(r, (0, 0, 0))
    assert r.counts[i, 0] == r.unoccluded[i, 0] == 256
    img = shade.debug_vertex(scn, r, i, resolution=16, occluders="receivers")
    assert (img == (51, 102, 255)).all(axis=2).sum() == r.counts[i, 0]
    with pytest.raises(ValueError, match="occluders"):
        shade.debug_vertex(scn, r, i, resolution=16, occluders="bogus")


def test_render_specular_adds_highlights(shadowed):
    from softocc.scene.model import Material, Object

    scn, r = shadowed
    base = shade.render(scn, r)
    assert np.array_equal(shade.render(scn, r, specular=False), base)  # ks = 0: no lobe
    f = scn.objects[0]
    shiny = Object(f.name, f.positions, f.triangles, f.normals, f.uvs,
                   material=Material(color=ALBEDO, specular=(0.5, 0.5, 0.5), shininess=8.0))
    scn2 = scene([shiny, scn.objects[1]], scn.lights, scn.camera)
    img = shade.render(scn2, r)
    assert (img.astype(int) >= base.astype(int)).all()
    assert (img.astype(int) > base.astype(int)).any()
    assert np.array_equal(shade.render(scn2, r, specular=False), base)
    # lq results carry no per-light visibility: diffuse only.
    lq = sample(scn2, method="lq", resolution=256)
    assert np.array_equal(shade.render(scn2, lq), shade.render(scn2, lq, specular=False))


def test_render_texture_orientation():
    """A 2 x 2 checker texture (row 0 = top of the image = v near 1) on a floor whose uvs
    run u along x, v along y: white where (x < 0) == (y > 0), black elsewhere."""
    from softocc.scene.model import Material, Object

    f = plane("floor", (4, 4), subdivisions=4)
    tex = np.array([[[255, 255, 255], [0, 0, 0]], [[0, 0, 0], [255, 255, 255]]], np.uint8)
    floor = Object("floor", f.positions, f.triangles, f.normals, f.uvs,
                   material=Material(color=(0.5, 0.5, 0.5), texture=tex))
    cam = camera((0, -6, 5), (0, 0, 0), size=(64, 48))
    scn = scene([floor], [quad_light("light", (1, 1), center=(0, 0, 4), intensity=20.0)], cam)
    img = shade.render(scn, sample(scn, resolution=8))
    for point, white in (((-1, 1, 0), True), ((1, 1, 0), False), ((1, -1, 0), True),
                         ((-1, -1, 0), False)):
        px = img[pixel(cam, point)]
        if white:
            assert (px > 100).all() and px[0] == px[1] == px[2], point
        else:
            assert tuple(px) == BLACK, point
    # The two white quadrants are lit alike (the lighting is symmetric under x, y -> -x,
    # -y; the pixel centres are not exactly at the points).
    np.testing.assert_allclose(img[pixel(cam, (-1, 1, 0))].astype(int),
                               img[pixel(cam, (1, -1, 0))].astype(int), atol=2)


def _checker(n: int) -> np.ndarray:
    """An n x n black and white checker texture of one-texel squares (sRGB 0 / 255)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.repeat((((i + j) % 2) * 255).astype(np.uint8)[:, :, None], 3, axis=2)


def test_mip_levels_halve_and_keep_the_linear_mean():
    rng = np.random.default_rng(5)
    tex = rng.integers(0, 256, (5, 7, 4), dtype=np.uint8)  # odd sizes, with alpha
    levels = shade.mip_levels(tex)
    assert [lv.shape for lv in levels] == [(5, 7, 3), (2, 3, 3), (1, 1, 3)]
    assert levels[0].dtype == np.uint8 and levels[1].dtype == np.float32
    linear = shade._linear(tex[..., :3])
    for lv in levels[1:]:
        # Area averages: every level keeps the texture's linear mean.
        np.testing.assert_allclose(shade._linear(lv).mean(axis=(0, 1)),
                                   linear.mean(axis=(0, 1)), rtol=1e-6)
    # A checker's 2 x 2 blocks average to linear 0.5 exactly.
    np.testing.assert_array_equal(shade.mip_levels(_checker(8))[1], 0.5)


def test_albedo_magnified_is_the_nearest_texel_and_minified_the_mean():
    """Filtering of _albedo on a 16 x 16 checker over one triangle whose uvs span the
    texture: a footprint under a texel reads the texel holding the uv, as before (sRGB
    decoded); a footprint of 2 texels or more reads the checker's mean, linear 0.5."""
    from softocc.scene.model import Material, Object

    tex = _checker(16)
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    o = Object("t", pos, np.array([[0, 1, 2]]), uvs=pos[:, :2],
               material=Material(texture=tex))
    rng = np.random.default_rng(2)
    bary = rng.dirichlet([1, 1, 1], 200)
    corners = np.zeros((200, 3), int) + [0, 1, 2]
    uv = bary[:, 1:]  # the uvs are the positions' x, y
    texel = tex[np.minimum(((1 - uv[:, 1]) * 16).astype(int), 15),
                np.minimum((uv[:, 0] * 16).astype(int), 15), 0] / 255.0
    for step, want in ((0.2 / 16, texel), (2.0 / 16, 0.5), (40.0 / 16, 0.5)):
        steps = [bary + [-step, step, 0], bary + [-step, 0, step]]  # du, dv = step
        got = shade._albedo(o, corners, bary, steps, {})
        np.testing.assert_allclose(got, np.repeat(np.broadcast_to(want, (200,))[:, None], 3,
                                                  axis=1), atol=1e-6)
    # In between (1.4 texels: lod 0.5), a blend of level 0 bilinear and level 1.
    steps = [bary + [-1.4 / 16, 1.4 / 16, 0], bary + [-1.4 / 16, 0, 1.4 / 16]]
    got = shade._albedo(o, corners, bary, steps, {})[:, 0]
    assert (got >= 0.25 - 1e-9).all() and (got <= 0.75 + 1e-9).all() and got.std() > 0.05


def test_render_distant_checker_is_its_mean_grey():
    """A 512 x 512 one-texel checker on a floor seen far away (574 pixels, 26 to 34 texels
    a pixel): the textured image equals the image of a plain linear 0.5 albedo, pixel
    for pixel (a nearest lookup, as before, fails this: black and white noise)."""
    from softocc.scene.model import Material, Object

    f = plane("floor", (4, 4), subdivisions=4)
    light = quad_light("light", (1, 1), center=(0, 0, 4), intensity=20.0)
    cam = camera((0, -20, 12), (0, 0, 0), fov_y=14, size=(64, 48))
    images = []
    for material in (Material(texture=_checker(512)), Material(color=(0.5, 0.5, 0.5))):
        floor = Object("floor", f.positions, f.triangles, f.normals, f.uvs, material=material)
        scn = scene([floor], [light], cam)
        images.append(shade.render(scn, sample(scn, resolution=8)).astype(int))
    textured, plain = images
    ids = shade.id_buffer(scn)[::-1]
    on_floor = (ids >= 1) & (ids <= len(f.triangles))
    assert on_floor.sum() > 400 and plain[on_floor].min() > 40
    assert np.abs(textured - plain)[on_floor].max() <= 1


def test_baked_meshes_keep_the_models_axes(tmp_path):
    """A y-up model baked to glTF comes back y-up (the specification's axes) and to PLY in
    its own axes: the baked vertices are the file's vertices, bit for bit."""
    import trimesh

    import softocc

    box = trimesh.creation.box((1.0, 2.0, 0.5))
    box.apply_translation((0.3, 1.0, -0.2))  # y-up: it stands on y = 0
    src = tmp_path / "model.glb"
    box.export(src)
    want = trimesh.load(src, force="mesh", process=False).vertices.astype(np.float32)
    scn = softocc.load_scene(src)
    assert scn.up == "y" and np.isclose(scn.objects[0].bounds[0][2], 0.0)  # now z-up
    r = softocc.sample(scn, resolution=8, mode="global")
    for suffix in (".glb", ".ply"):
        out = shade.lit_mesh(scn, r, tmp_path / f"baked{suffix}")
        got = trimesh.load(out, force="mesh", process=False).vertices
        np.testing.assert_array_equal(got, want)
        if suffix == ".ply":  # the vertex data lies over the model's file too
            data = np.load(r.save_npz(tmp_path / "baked.npz", scn))
            assert str(data["up"]) == "y"
            np.testing.assert_array_equal(
                data[f"objects/{scn.objects[0].name}/positions"].astype(np.float32), want)
