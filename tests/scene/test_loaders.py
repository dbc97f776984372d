"""Model files as scenes (OBJ + MTL with textures, PLY, STL, GLB via trimesh): lights from
emission or name patterns, never "the first object"; up axes; truncated files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skimage.io
import trimesh

from softocc.geometry import signed_volume
from softocc.scene import SceneError, load, load_mesh_file, load_model_scene
from softocc.scene.loaders import as_texture, model_up

OBJ = """\
mtllib room.mtl
o floor
v -2 -2 0
v 2 -2 0
v 2 2 0
v -2 2 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl checker
f 1/1 2/2 3/3 4/4
o ceiling_lamp
v -0.5 -0.5 3
v 0.5 -0.5 3
v 0.5 0.5 3
v -0.5 0.5 3
usemtl glow
f 5 8 7 6
o crate
v 0 0 0
v 1 0 0
v 0 1 0
v 0 0 1
usemtl plain
f 9 11 10
f 9 10 12
f 9 12 11
f 10 11 12
"""

MTL = """\
newmtl checker
Kd 0.9 0.8 0.7
Ks 0.25 0.25 0.25
Ns 30
map_Kd -s 1 1 1 textures/check.png
newmtl glow
Kd 1 1 1
Ke 4 2 1
newmtl plain
Kd 0.5 0.5 0.5
"""


@pytest.fixture
def room(tmp_path):
    (tmp_path / "textures").mkdir()
    img = np.zeros((2, 3, 3), np.uint8)
    img[0, 0] = [255, 0, 0]  # top-left pixel red
    skimage.io.imsave(tmp_path / "textures" / "check.png", img, check_contrast=False)
    (tmp_path / "room.obj").write_text(OBJ)
    (tmp_path / "room.mtl").write_text(MTL)
    return tmp_path / "room.obj"


def test_obj_mtl_with_texture_and_emissive_light(room):
    s = load_model_scene(room, up="z")  # the room is written z-up
    assert s.mode == "global" and s.source == room and s.up == "z"
    assert s.notes == ("up axis z (given): coordinates as stored",
                       "lights from emissive materials: 'ceiling_lamp_glow' (material 'glow')")
    names = sorted(o.name for o in s.objects)
    assert names == ["crate_plain", "floor_checker"]
    floor = next(o for o in s.objects if o.name.startswith("floor"))
    m = floor.material
    assert m.name == "checker" and m.color.tolist() == [0.9, 0.8, 0.7]
    assert m.specular.tolist() == [0.25, 0.25, 0.25] and m.shininess == 30.0
    assert m.texture.shape == (2, 3, 3) and m.texture[0, 0].tolist() == [255, 0, 0]
    assert m.texture_file == room.parent / "textures" / "check.png"
    assert floor.uvs is not None
    # Each corner keeps its uv (trimesh may reorder vertices).
    by_pos = {tuple(p[:2]): tuple(uv) for p, uv in zip(floor.positions, floor.uvs, strict=True)}
    assert by_pos == {(-2, -2): (0, 0), (2, -2): (1, 0), (2, 2): (1, 1), (-2, 2): (0, 1)}
    np.testing.assert_allclose(floor.normals, [[0, 0, 1]] * 4)
    (lamp,) = s.lights
    assert lamp.name == "ceiling_lamp_glow" and lamp.kind == "area"
    assert lamp.intensity == 4.0 and lamp.color.tolist() == [1.0, 0.5, 0.25]
    assert lamp.area == pytest.approx(1.0)
    np.testing.assert_allclose(lamp.normal, [0, 0, -1])
    crate = next(o for o in s.objects if o.name.startswith("crate"))
    # Area-weighted vertex normals of a tetrahedron: unit, pointing away from its centre.
    c = crate.positions.mean(axis=0)
    assert (np.einsum("ij,ij->i", crate.normals, crate.positions - c) > 0).all()


def test_lights_from_name_pattern(room):
    s = load_model_scene(room, light_pattern=r"^crate", light_intensity=2.5)
    assert sorted(lt.name for lt in s.lights) == ["ceiling_lamp_glow", "crate_plain"]
    crate = next(lt for lt in s.lights if lt.name.startswith("crate"))
    assert crate.kind == "omni"  # a closed mesh
    assert crate.intensity == 2.5 and crate.color.tolist() == [1, 1, 1]
    assert [o.name for o in s.objects] == ["floor_checker"]
    with pytest.raises(SceneError, match="not a valid regular expression") as e:
        load_model_scene(room, light_pattern="(")
    assert e.value.key == "light_pattern"


def test_light_kind_override_and_two_sided(room):
    s = load_model_scene(room, two_sided_lights=True)
    assert s.lights[0].two_sided
    with pytest.raises(SceneError, match="spot light needs light_angle") as e:
        load_model_scene(room, light_kind="spot")
    assert e.value.key == "light_angle"
    (spot,) = load_model_scene(room, light_kind="spot", light_angle=60).lights
    assert (spot.kind, spot.angle) == ("spot", 60.0)
    with pytest.raises(SceneError, match="angle must be 180"):
        load_model_scene(room, light_angle=60)  # an area light with a cone


def test_no_light_says_how_to_mark_one(tmp_path):
    f = tmp_path / "box.ply"
    trimesh.creation.box().export(f)
    s = load(f)  # a default light, and a note saying how to mark the model's own
    assert [lt.name for lt in s.lights] == ["default_light"]
    assert "no light in the model" in s.notes[1] and "Ke" in s.notes[1]
    with pytest.raises(SceneError) as e:
        load(f, default_light=False)
    msg = str(e.value)
    assert msg.startswith(str(f)) and "no light" in msg
    assert "Ke" in msg and "light_pattern" in msg and "'box'" in msg


def test_every_object_a_light_is_an_error(tmp_path):
    f = tmp_path / "lamp.stl"
    trimesh.creation.box().export(f)
    with pytest.raises(SceneError, match="nothing receives"):
        load_model_scene(f, light_pattern="lamp")


def test_glb_emissive_material_and_node_transform(tmp_path):
    # Built y-up, as glTF is: the lamp 2 above the floor along +y.
    floor = trimesh.creation.box(extents=[4, 0.1, 4])
    lamp = trimesh.creation.icosphere(subdivisions=1, radius=0.2)
    lamp.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
        name="bulb", baseColorFactor=[255, 255, 255, 255], emissiveFactor=[3.0, 3.0, 1.5]))
    sc = trimesh.Scene()
    sc.add_geometry(floor, node_name="floor", geom_name="floor")
    sc.add_geometry(lamp, node_name="bulb", geom_name="bulb",
                    transform=trimesh.transformations.translation_matrix([0, 2, 0]))
    f = tmp_path / "scene.glb"
    sc.export(f)
    s = load(f)
    assert s.up == "y"
    (light,) = s.lights
    assert light.name == "bulb" and light.kind == "omni"
    assert light.intensity == pytest.approx(3.0)
    np.testing.assert_allclose(light.color, [1, 1, 0.5], rtol=1e-6)
    np.testing.assert_allclose(light.center, [0, 0, 2], atol=1e-6)  # the node's, then +y -> +z
    assert [o.name for o in s.objects] == ["floor"]


def test_ply_vertex_colours_average(tmp_path):
    m = trimesh.creation.box()
    m.visual.face_colors = [255, 0, 0, 255]
    f = tmp_path / "red.ply"
    m.export(f)
    objects, camera = load_mesh_file(f)
    assert camera is None and objects[0].name == "red"
    np.testing.assert_allclose(objects[0].material.color, [1, 0, 0])


def test_missing_assets(room):
    (room.parent / "textures" / "check.png").unlink()
    with pytest.raises(SceneError, match="check.png.*not found") as e:
        load(room)
    assert e.value.path == room.parent / "room.mtl" and e.value.line == 5
    (room.parent / "room.mtl").unlink()
    with pytest.raises(SceneError, match="room.mtl.*not found") as e:
        load(room)
    assert e.value.path == room and e.value.line == 1


def test_bad_mtl_values(room):
    (room.parent / "room.mtl").write_text("newmtl a\nKd 2 0 0\n")
    with pytest.raises(SceneError, match="color") as e:
        load(room)
    assert e.value.line == 1 and e.value.key == "newmtl a"
    (room.parent / "room.mtl").write_text("newmtl a\nKd red\n")
    with pytest.raises(SceneError, match="Kd needs") as e:
        load(room)
    assert e.value.line == 2


def test_bad_mesh_files(tmp_path):
    f = tmp_path / "bad.obj"
    f.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(SceneError, match="cannot load") as e:
        load_mesh_file(f)
    assert e.value.path == f
    f.write_text("v 0 0 0\nv 1 0 inf\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(SceneError, match="non-finite"):
        load_mesh_file(f)
    with pytest.raises(SceneError, match="not found"):
        load_mesh_file(tmp_path / "none.ply")
    (tmp_path / "x.xyzzy").write_text("hello")
    with pytest.raises(SceneError, match="cannot load"):
        load(tmp_path / "x.xyzzy")


def test_as_texture_conversions():
    assert as_texture(np.zeros((2, 2), np.uint8)).shape == (2, 2, 3)
    assert as_texture(np.zeros((2, 2, 2), np.uint8)).shape == (2, 2, 4)
    assert as_texture(np.full((1, 1, 3), 65535, np.uint16))[0, 0].tolist() == [255] * 3
    assert as_texture(np.full((1, 1, 3), 0.5))[0, 0].tolist() == [128] * 3
    with pytest.raises(SceneError):
        as_texture(np.zeros((2, 2, 5), np.uint8))


# ---------------------------------------------------------------------------------------
# Up axes.


def _figure() -> trimesh.Scene:
    """A y-up figure as glTF has it: a 1 x 2 x 0.5 box standing on y = 0, with a small
    marker box at its front (+z) and one to its right (+x)."""
    body = trimesh.creation.box(extents=[1, 2, 0.5])
    body.apply_translation([0, 1, 0])
    front = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    front.apply_translation([0, 1, 0.5])
    right = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    right.apply_translation([0.7, 1, 0])
    sc = trimesh.Scene()
    for name, m in (("body", body), ("front", front), ("right", right)):
        sc.add_geometry(m, node_name=name, geom_name=name)
    return sc


def test_gltf_is_y_up(tmp_path):
    f = tmp_path / "figure.glb"
    _figure().export(f)
    s = load(f)
    assert s.up == "y" and s.notes[0] == ("up axis y (the default for .glb files): rotated "
                                          "+y -> +z into the z-up world")
    body, front, right = (next(o for o in s.objects if o.name == n)
                          for n in ("body", "front", "right"))
    # The top ends up at max z, the front (+z) at -y, the right stays +x: a rotation.
    np.testing.assert_allclose(body.bounds, [[-0.5, -0.25, 0], [0.5, 0.25, 2]], atol=1e-6)
    np.testing.assert_allclose(front.bounds.mean(axis=0), [0, -0.5, 1], atol=1e-6)
    np.testing.assert_allclose(right.bounds.mean(axis=0), [0.7, 0, 1], atol=1e-6)
    assert signed_volume(body.positions, body.triangles) == pytest.approx(1.0)  # outward
    # Normals still point out of the box: the top face's up.
    top = body.positions[:, 2] > 1.999
    assert (body.normals[top, 2] > 0).all()
    # --up z keeps the file's coordinates.
    s = load(f, up="z")
    assert s.up == "z" and s.notes[0] == "up axis z (given): coordinates as stored"
    b = next(o for o in s.objects if o.name == "body").bounds
    np.testing.assert_allclose(b, [[-0.5, 0, -0.25], [0.5, 2, 0.25]], atol=1e-6)


@pytest.mark.parametrize(("suffix", "up"), [(".obj", "y"), (".ply", "y"), (".stl", "z"),
                                             (".off", "z")])
def test_default_up_by_format(tmp_path, suffix, up):
    m = trimesh.creation.box(extents=[1, 2, 3])
    m.apply_translation([0, 1, 1.5])  # y in [0, 2], z in [0, 3]
    f = tmp_path / f"box{suffix}"
    m.export(f)
    assert model_up(f) == up
    (o,), _ = load_mesh_file(f)
    want = [[-0.5, -3, 0], [0.5, 0, 2]] if up == "y" else [[-0.5, 0, 0], [0.5, 2, 3]]
    np.testing.assert_allclose(o.bounds, want, atol=1e-6)
    (o,), _ = load_mesh_file(f, up="z")
    np.testing.assert_allclose(o.bounds, [[-0.5, 0, 0], [0.5, 2, 3]], atol=1e-6)
    with pytest.raises(SceneError, match=r"up must be one of \['z', 'y'\], got 'x'") as e:
        load_mesh_file(f, up="x")
    assert e.value.key == "up" and e.value.path == f


def test_3ds_y_up_rotates_the_camera_with_the_model():
    f = Path(__file__).resolve().parents[2] / "scenes" / "model3ds.3ds"
    z = load(f)
    y = load(f, up="y")
    assert (z.up, y.up) == ("z", "y")
    r = np.eye(4)
    r[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    for a, b in zip(z.objects, y.objects, strict=True):
        np.testing.assert_allclose(b.positions, a.positions @ r[:3, :3].T, atol=1e-6)
        np.testing.assert_allclose(b.normals, a.normals @ r[:3, :3].T, atol=1e-6)
    # The same picture: the rotated camera sees the rotated scene as the first saw it.
    np.testing.assert_allclose(y.camera.view_matrix() @ r, z.camera.view_matrix(), atol=1e-9)
    np.testing.assert_allclose(y.camera.projection_matrix(), z.camera.projection_matrix())


# ---------------------------------------------------------------------------------------
# Truncated files: where they end, not "holds no triangle meshes".


def _cut(src: Path, dst: Path, n: int) -> Path:
    dst.write_bytes(src.read_bytes()[:n])
    return dst


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_truncated_ply_says_where_it_ends(tmp_path, encoding):
    sphere = trimesh.creation.icosphere(subdivisions=2)  # 162 vertices, 320 faces
    full = tmp_path / "full.ply"
    full.write_bytes(trimesh.exchange.ply.export_ply(sphere, encoding=encoding))
    (o,), _ = load_mesh_file(full)  # complete: no false alarm
    assert len(o.triangles) == 320
    raw = full.read_bytes()
    data = raw.index(b"end_header\n") + len(b"end_header\n")
    for frac, where in ((0.3, "vertex"), (0.7, "face"), (0.999, "face")):
        n = data + int((len(raw) - data) * frac)
        f = _cut(full, tmp_path / "cut.ply", n)
        with pytest.raises(SceneError) as e:
            load_mesh_file(f)
        msg = str(e.value)
        assert e.value.path == f and "the file is truncated" in msg, msg
        assert "162 vertex, 320 face rows" in msg and f"data ends in {where} row " in msg, msg
        if frac == 0.999:
            assert "face row 320 of 320" in msg, msg  # only the last row is cut
        if encoding == "binary":
            # The byte offset of the row it ends in: within a row's size of the end.
            assert e.value.offset is not None and 0 <= n - e.value.offset < 13, msg
            assert f"the file has {n} bytes" in msg
        else:
            assert e.value.line == f.read_bytes().rstrip().count(b"\n") + 1, msg
    # Cut between rows: the first missing row is named.
    if encoding == "ascii":
        cut = raw[:data + sum(len(r) + 1 for r in raw[data:].split(b"\n")[:162 + 100])]
    else:
        cut = raw[:data + 162 * 12 + 100 * 13]  # float32 xyz vertices, uchar + 3 int32 faces
    (tmp_path / "cut.ply").write_bytes(cut)
    with pytest.raises(SceneError, match="data ends in face row 101 of 320"):
        load_mesh_file(tmp_path / "cut.ply")


def test_truncated_obj_says_where_it_ends(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    text = trimesh.exchange.obj.export_obj(sphere)
    lines = text.splitlines(keepends=True)
    full = tmp_path / "full.obj"
    full.write_text(text)
    assert len(load_mesh_file(full)[0][0].triangles) == 320
    faces = [i for i, ln in enumerate(lines) if ln.startswith("f ")]
    verts = [i for i, ln in enumerate(lines) if ln.startswith("v ")]
    for line, cut in ((faces[10], lines[faces[10]][:5]),  # "f 17 " : a face cut short
                      (faces[10], lines[faces[10]].rsplit(" ", 1)[0]),  # two vertices
                      (verts[30], lines[verts[30]][:8])):  # "v 0.5000": one coordinate
        f = tmp_path / "cut.obj"
        f.write_text("".join(lines[:line]) + cut)
        with pytest.raises(SceneError) as e:
            load_mesh_file(f)
        msg = str(e.value)
        assert e.value.line == line + 1 and "the file is truncated" in msg, msg
        assert f"incomplete statement {cut.strip()!r}" in msg, msg
    # A face cut at a slash is incomplete too.
    f.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/")
    with pytest.raises(SceneError, match=r"line 4: the file is truncated.*'f 1/1 2/'"):
        load_mesh_file(f)
