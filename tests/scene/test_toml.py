"""TOML scene files: every key read as written, and every bad input a SceneError naming the
file, the key and its line."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import skimage.io

from softocc.scene import SceneError, load, load_toml
from softocc.scene.primitives import build
from softocc.scene.toml import key_lines

FULL = """\
description = "every key"
up = "z"

[camera]
eye = [0, -6, 2]
target = [0, 0, 1]
up = [0, 0, 1]
fov_y = 50.0
near = 0.2
far = 40.0
size = [320, 200]

[[object]]
name = "floor"
primitive = "plane"
size = [10, 8]
subdivisions = [20, 16]
color = [0.5, 0.6, 0.7]
specular = [0.1, 0.2, 0.3]
shininess = 12.5
texture = "tex.png"
two_sided = true

[[object]]
primitive = "box"
extents = [1, 2, 3]
scale = 2
rotate = [0, 0, 90]
translate = [1, 2, 3]

[[object]]
name = "table"
mesh = "table.obj"
translate = [0, 0, 1]
shininess = 3.0

[[object]]
name = "matrix_box"
primitive = "box"
transform = [
  [1, 0, 0, 5],
  [0, 1, 0, 0],
  [0, 0, 1, 0],
  [0, 0, 0, 1],
]

[[light]]
name = "ceiling"
primitive = "quad"
size = [2, 1]
center = [0, 0, 6]
normal = [0, 0, -1]
kind = "area"
two_sided = false
angle = 180.0
intensity = 10.0
color = [1, 0.5, 0.25]

[[light]]
name = "spot"
primitive = "disk"
radius = 0.5
segments = 16
center = [3, 0, 4]
normal = [0, 0, -1]
kind = "spot"
angle = 60.0
two_sided = true

[[light]]
primitive = "sphere"
radius = 0.25
center = [0, 3, 2]
intensity = 5

[[light]]
name = "lamp"
mesh = "table.obj"
kind = "area"
"""

TABLE_OBJ = """\
mtllib table.mtl
o top
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
usemtl wood
f 1 2 3 4
"""
TABLE_MTL = "newmtl wood\nKd 0.6 0.4 0.2\nKs 0.5 0.5 0.5\nNs 90\n"


@pytest.fixture
def scene_dir(tmp_path):
    skimage.io.imsave(tmp_path / "tex.png", np.zeros((8, 4, 3), np.uint8), check_contrast=False)
    (tmp_path / "table.obj").write_text(TABLE_OBJ)
    (tmp_path / "table.mtl").write_text(TABLE_MTL)
    return tmp_path


def _write(d: Path, text: str, name: str = "s.toml") -> Path:
    f = d / name
    f.write_text(text)
    return f


def test_every_key_round_trips(scene_dir):
    s = load_toml(_write(scene_dir, FULL))
    c = s.camera
    assert c.eye.tolist() == [0, -6, 2] and c.target.tolist() == [0, 0, 1]
    assert c.up.tolist() == [0, 0, 1]
    assert (c.fov_y, c.near, c.far, c.size) == (50.0, 0.2, 40.0, (320, 200))
    assert s.mode == "perspective" and s.source == scene_dir / "s.toml"
    floor, box, table, mbox = s.objects
    assert floor.name == "floor" and floor.two_sided
    assert len(floor.positions) == 21 * 17 and len(floor.triangles) == 2 * 20 * 16
    np.testing.assert_array_equal(floor.bounds, [[-5, -4, 0], [5, 4, 0]])
    m = floor.material
    assert m.color.tolist() == [0.5, 0.6, 0.7] and m.specular.tolist() == [0.1, 0.2, 0.3]
    assert m.shininess == 12.5 and m.texture.shape == (8, 4, 3)
    assert m.texture_file == scene_dir / "tex.png"
    # scale 2, then 90 degrees about z, then translate: extents (2, 4, 6) -> (4, 2, 6).
    assert box.name == "box"
    np.testing.assert_allclose(box.bounds, [[-1, 1, 0], [3, 3, 6]], atol=1e-12)
    assert box.material.color.tolist() == [0.8, 0.8, 0.8] and not box.two_sided
    # A mesh file: its material, with the keys the table gives on top.
    assert table.name == "table"
    np.testing.assert_array_equal(table.bounds, [[0, 0, 1], [1, 1, 1]])
    assert table.material.color.tolist() == [0.6, 0.4, 0.2]
    assert table.material.specular.tolist() == [0.5, 0.5, 0.5]
    assert table.material.shininess == 3.0
    np.testing.assert_array_equal(mbox.bounds, [[4.5, -0.5, -0.5], [5.5, 0.5, 0.5]])
    ceiling, spot, bulb, lamp = s.lights
    assert (ceiling.kind, ceiling.two_sided, ceiling.angle, ceiling.intensity) == (
        "area", False, 180.0, 10.0)
    assert ceiling.color.tolist() == [1, 0.5, 0.25] and ceiling.area == 2.0
    np.testing.assert_array_equal(ceiling.center, [0, 0, 6])
    np.testing.assert_array_equal(ceiling.normal, [0, 0, -1])
    assert (spot.kind, spot.angle, spot.two_sided, len(spot.triangles)) == ("spot", 60.0,
                                                                            True, 16)
    np.testing.assert_allclose(spot.center, [3, 0, 4], atol=1e-12)
    assert spot.area == pytest.approx(16 * 0.5 * 0.25 * math.sin(2 * math.pi / 16))
    # kind left out: a closed mesh is an omni light.
    assert bulb.name == "light2" and bulb.kind == "omni" and bulb.intensity == 5.0
    assert lamp.kind == "area" and lamp.area == 1.0 and lamp.color.tolist() == [1, 1, 1]


def test_plane_subdivisions_for_receivers(scene_dir):
    text = ('[[object]]\nprimitive = "plane"\nsize = [10, 10]\nsubdivisions = 64\n'
            '[[light]]\nprimitive = "quad"\nsize = [2, 2]\ncenter = [0, 0, 6]\n'
            'normal = [0, 0, -1]\n')
    s = load_toml(_write(scene_dir, text))
    assert len(s.objects[0].positions) == 65 * 65 and len(s.objects[0].triangles) == 8192
    assert s.mode == "global" and s.camera is None


def test_rotate_order_in_file(scene_dir):
    # rotate = [90, 0, 90]: x first (+y -> +z), then z (+x -> +y); a thin box along y
    # ends up along z.
    text = ('[[object]]\nprimitive = "box"\nextents = [0.1, 4, 0.1]\nrotate = [90, 0, 90]\n'
            '[[light]]\nprimitive = "quad"\ncenter = [0, 0, 6]\nnormal = [0, 0, -1]\n')
    b = load_toml(_write(scene_dir, text)).objects[0].bounds
    np.testing.assert_allclose(b[1] - b[0], [0.1, 0.1, 4], atol=1e-12)


def test_key_lines_map():
    lines = key_lines(FULL)
    assert lines["description"] == 1 and lines["up"] == 2
    assert lines["camera"] == 4 and lines["camera.size"] == 11
    assert lines["object[0]"] == 13 and lines["object[0].two_sided"] == 22
    assert lines["object[3].transform"] == 40
    assert lines["light[0]"] == 47  # after the multi-line matrix, counting stays right
    assert lines["light[3].kind"] == FULL.splitlines().index('kind = "area"', 70) + 1


BASE_OBJECT = '[[object]]\nname = "floor"\nprimitive = "plane"\nsize = [4, 4]\n'
BASE_LIGHT = ('[[light]]\nname = "sun"\nprimitive = "quad"\nsize = [1, 1]\n'
              'center = [0, 0, 5]\nnormal = [0, 0, -1]\n')

# (case, scene text with "# HERE" on the line the error must name, key, detail regex).
BAD = [
    ("unknown top key", BASE_OBJECT + BASE_LIGHT + "[lights]  # HERE\nx = 1\n", "lights",
     "unknown key 'lights'"),
    ("unknown object key", BASE_OBJECT + "colour = [1, 0, 0]  # HERE\n" + BASE_LIGHT,
     "object[0].colour", "unknown key 'colour'"),
    ("unknown light key", BASE_OBJECT + BASE_LIGHT + "radius = 2  # HERE\n",
     "light[0].radius", "unknown key 'radius'"),
    ("unknown primitive", '[[object]]\nprimitive = "teapot"  # HERE\n' + BASE_LIGHT,
     "object[0].primitive", "unknown primitive 'teapot'"),
    ("unknown light kind", BASE_OBJECT + BASE_LIGHT + 'kind = "laser"  # HERE\n',
     "light[0].kind", "unknown light kind"),
    ("color wrong type", BASE_OBJECT + 'color = "red"  # HERE\n' + BASE_LIGHT,
     "object[0].color", "expected 3 numbers"),
    ("color out of range", BASE_OBJECT + "color = [2, 0, 0]  # HERE\n" + BASE_LIGHT,
     "object[0].color", r"in \[0, 1\]"),
    ("size wrong length", '[[object]]\nprimitive = "plane"\nsize = [4]  # HERE\n' + BASE_LIGHT,
     "object[0].size", "expected 2 numbers"),
    ("subdivisions float", BASE_OBJECT + "subdivisions = 2.5  # HERE\n" + BASE_LIGHT,
     "object[0].subdivisions", "integer"),
    ("two_sided not bool", BASE_OBJECT + "two_sided = 1  # HERE\n" + BASE_LIGHT,
     "object[0].two_sided", "true or false"),
    ("name not string", BASE_OBJECT.replace('name = "floor"', "name = 3  # HERE") + BASE_LIGHT,
     "object[0].name", "string"),
    ("intensity negative", BASE_OBJECT + BASE_LIGHT + "intensity = -1  # HERE\n",
     "light[0].intensity", "must lie in"),
    ("shininess negative", BASE_OBJECT + "shininess = -3  # HERE\n" + BASE_LIGHT,
     "object[0].shininess", "must lie in"),
    ("zero scale", BASE_OBJECT + "scale = [1, 0, 1]  # HERE\n" + BASE_LIGHT,
     "object[0].scale", "zero"),
    ("transform with translate", BASE_OBJECT + "translate = [1, 0, 0]\n"
     "transform = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]  # HERE\n" + BASE_LIGHT,
     "object[0].transform", "cannot be combined"),
    ("singular transform", BASE_OBJECT
     + "transform = [[1,0,0,0],[0,1,0,0],[0,0,0,0],[0,0,0,1]]  # HERE\n" + BASE_LIGHT,
     "object[0].transform", "singular"),
    ("transform not 4x4", BASE_OBJECT + "transform = [[1, 0, 0]]  # HERE\n" + BASE_LIGHT,
     "object[0].transform", "4x4"),
    ("mesh and primitive", '[[object]]  # HERE\nmesh = "table.obj"\nprimitive = "box"\n'
     + BASE_LIGHT, "object[0]", "exactly one"),
    ("neither mesh nor primitive", '[[object]]  # HERE\nname = "x"\n' + BASE_LIGHT,
     "object[0]", "exactly one"),
    ("missing mesh file", '[[object]]\nmesh = "nope.obj"  # HERE\n' + BASE_LIGHT,
     "object[0].mesh", "nope.obj: file not found"),
    ("mesh with NaN", '[[object]]\nmesh = "nan.obj"  # HERE\n' + BASE_LIGHT,
     "object[0].mesh", "non-finite"),
    ("mesh with bad faces", '[[object]]\nmesh = "oob.obj"  # HERE\n' + BASE_LIGHT,
     "object[0].mesh", "oob.obj"),
    ("missing texture", BASE_OBJECT + 'texture = "gone.png"  # HERE\n' + BASE_LIGHT,
     "object[0].texture", "gone.png.*not found"),
    ("texture without uvs", '[[object]]\nprimitive = "sphere"\ntexture = "tex.png"  # HERE\n'
     + BASE_LIGHT, "object[0].texture", "no uvs"),
    ("light zero area size", BASE_OBJECT + BASE_LIGHT.replace("size = [1, 1]",
                                                              "size = [0, 1]  # HERE"),
     "light[0].size", "> 0"),
    ("light mesh zero area", BASE_OBJECT + '[[light]]\nmesh = "flat.obj"  # HERE\n',
     "light[0].mesh", "flat.obj: object 'flat' has no area"),
    ("spot angle 180", BASE_OBJECT + BASE_LIGHT + 'kind = "spot"\nangle = 180.0  # HERE\n',
     "light[0].angle", "< 180"),
    ("spot without angle", BASE_OBJECT + BASE_LIGHT + 'kind = "spot"  # HERE\n',
     "light[0].kind", "< 180 degrees, got 180 \\(the default\\)"),
    ("angle too large", BASE_OBJECT + BASE_LIGHT + 'kind = "spot"\nangle = 200  # HERE\n',
     "light[0].angle", "must lie in"),
    ("area with narrow angle", BASE_OBJECT + BASE_LIGHT + "angle = 90  # HERE\n",
     "light[0].angle", "spot"),
    ("omni not closed", BASE_OBJECT + BASE_LIGHT + 'kind = "omni"  # HERE\n', "light[0].kind",
     "not closed"),
    ("omni two-sided", BASE_OBJECT + '[[light]]\nprimitive = "sphere"\ncenter = [0, 0, 4]\n'
     "two_sided = true  # HERE\n", "light[0].two_sided", "two-sided"),
    ("black light", BASE_OBJECT + BASE_LIGHT + "color = [0, 0, 0]  # HERE\n", "light[0].color",
     "black"),
    ("duplicate name", BASE_OBJECT + BASE_LIGHT.replace('"sun"', '"floor"  # HERE'),
     "light[0].name", "already used"),
    ("camera without eye", "[camera]  # HERE\ntarget = [0, 0, 0]\n" + BASE_OBJECT + BASE_LIGHT,
     "camera", "needs eye"),
    ("camera up parallel", "[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n"
     "up = [0, 0, 1]  # HERE\n" + BASE_OBJECT + BASE_LIGHT, "camera.up", "parallel"),
    ("camera far before near", "[camera]\neye = [0, -5, 0]\ntarget = [0, 0, 0]\nnear = 1.0\n"
     "far = 0.5  # HERE\n" + BASE_OBJECT + BASE_LIGHT, "camera.far", "must lie in"),
    ("camera size", "[camera]\neye = [0, -5, 0]\ntarget = [0, 0, 0]\nsize = [640.5, 480]  # HERE\n"
     + BASE_OBJECT + BASE_LIGHT, "camera.size", "width, height"),
    ("camera unknown key", "[camera]\neye = [0, -5, 0]\ntarget = [0, 0, 0]\nfov = 30  # HERE\n"
     + BASE_OBJECT + BASE_LIGHT, "camera.fov", "unknown key 'fov'"),
    ("key after multi-line array", BASE_OBJECT
     + "translate = [\n  1,\n  [2][0],\n]\n".replace("[2][0]", "2") + "zz = 1  # HERE\n"
     + BASE_LIGHT, "object[0].zz", "unknown key"),
    ("object not a table", "object = 3  # HERE\n" + BASE_LIGHT, "object", r"\[\[object\]\]"),
    ("scene up unknown", 'up = "x"  # HERE\n' + BASE_OBJECT + BASE_LIGHT, "up",
     r"expected one of \['z', 'y'\], got 'x'"),
    ("object up unknown", '[[object]]\nmesh = "table.obj"\nup = "Y"  # HERE\n' + BASE_LIGHT,
     "object[0].up", "expected one of"),
    ("object up not a string", '[[object]]\nmesh = "table.obj"\nup = 1  # HERE\n'
     + BASE_LIGHT, "object[0].up", "got 1"),
    ("up on a primitive", BASE_OBJECT + 'up = "y"  # HERE\n' + BASE_LIGHT, "object[0].up",
     "applies to mesh files"),
    ("up on a primitive light", BASE_OBJECT + BASE_LIGHT + 'up = "y"  # HERE\n',
     "light[0].up", "applies to mesh files"),
]


@pytest.mark.parametrize(("case", "text", "key", "detail"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_file_key_and_line(scene_dir, case, text, key, detail):
    (scene_dir / "nan.obj").write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    (scene_dir / "oob.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n")
    (scene_dir / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    f = _write(scene_dir, text)
    want_line = next(i for i, ln in enumerate(text.splitlines(), 1) if "# HERE" in ln)
    with pytest.raises(SceneError) as e:
        load_toml(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: line {want_line}, {key}: "), msg
    assert re.search(detail, msg), msg
    assert e.value.key == key and e.value.line == want_line and e.value.path == f


def test_up_per_object_and_scene_wide(scene_dir):
    # table.obj is a unit quad in z = 0 facing +z.  Read as y-up (the OBJ default) it is
    # rotated +y -> +z: it stands in the plane y = 0 facing -y; placement applies after.
    mesh = '[[object]]\nmesh = "table.obj"\n'
    lamp = '[[light]]\nmesh = "table.obj"\nname = "lamp"\n'
    s = load_toml(_write(scene_dir, mesh + "translate = [0, 0, 1]\n" + lamp))
    (table,), (light,) = s.objects, s.lights
    np.testing.assert_allclose(table.bounds, [[0, 0, 1], [1, 0, 2]], atol=1e-12)
    np.testing.assert_allclose(table.normals, [[0, -1, 0]] * 4, atol=1e-12)
    np.testing.assert_allclose(light.normal, [0, -1, 0], atol=1e-12)
    assert s.up == "z"  # the scene's own world
    # Per object.
    s = load_toml(_write(scene_dir, mesh + 'up = "z"\n' + lamp + 'up = "z"\n'))
    np.testing.assert_array_equal(s.objects[0].bounds, [[0, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(s.lights[0].normal, [0, 0, 1])
    # Scene-wide, and an object's own key over it.
    s = load_toml(_write(scene_dir, 'up = "z"\n' + mesh + 'up = "y"\n' + lamp))
    np.testing.assert_allclose(s.objects[0].bounds, [[0, 0, 0], [1, 0, 1]], atol=1e-12)
    np.testing.assert_array_equal(s.lights[0].normal, [0, 0, 1])


def test_malformed_toml_reports_its_line(tmp_path):
    f = _write(tmp_path, BASE_OBJECT + "color = [0.1, 0.2,, 0.3]\n" + BASE_LIGHT)
    with pytest.raises(SceneError, match="malformed TOML") as e:
        load_toml(f)
    assert e.value.line == 5 and str(e.value).startswith(f"{f}: line 5: ")
    f = _write(tmp_path, "[[object]]\nname = 'a'\nname = 'b'\n")
    with pytest.raises(SceneError, match="malformed TOML") as e:
        load_toml(f)
    assert e.value.line == 3


def test_whole_file_errors(tmp_path):
    for text, detail in ((BASE_OBJECT, "no \\[\\[light\\]\\]"), (BASE_LIGHT, "no \\[\\[object")):
        with pytest.raises(SceneError, match=detail) as e:
            load_toml(_write(tmp_path, text))
        assert e.value.path == tmp_path / "s.toml"
    with pytest.raises(SceneError, match="cannot read"):
        load_toml(tmp_path / "missing.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe[[object]]")
    with pytest.raises(SceneError, match="UTF-8"):
        load_toml(tmp_path / "bin.toml")
    with pytest.raises(SceneError, match="apply to model files"):
        load(_write(tmp_path, BASE_OBJECT + BASE_LIGHT), light_pattern="lamp")
    assert load(_write(tmp_path, BASE_OBJECT + BASE_LIGHT), light_pattern=None).mode == "global"


def test_generated_names_are_unique(tmp_path):
    text = ('[[object]]\nprimitive = "box"\n[[object]]\nprimitive = "box"\n'
            '[[object]]\nname = "box#2"\nprimitive = "box"\n' + BASE_LIGHT)
    s = load_toml(_write(tmp_path, text))
    assert [o.name for o in s.objects] == ["box", "box#3", "box#2"]


def test_primitives_in_files_match_the_builders(tmp_path):
    text = ('[[object]]\nprimitive = "cylinder"\nradius = 0.5\nheight = 2\nsegments = 10\n'
            '[[object]]\nprimitive = "terrain"\nsize = [4, 4]\nsubdivisions = 8\nseed = 3\n'
            + BASE_LIGHT)
    cyl, ter = load_toml(_write(tmp_path, text)).objects
    g = build("cylinder", radius=0.5, height=2, segments=10)
    np.testing.assert_array_equal(cyl.positions, g.positions)
    np.testing.assert_array_equal(cyl.normals, g.normals)
    g = build("terrain", size=[4, 4], subdivisions=8, seed=3)
    np.testing.assert_array_equal(ter.positions, g.positions)
