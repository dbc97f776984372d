"""The scene model: validation on construction and the derived light properties."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from softocc.geometry import area_weighted_normals, is_closed
from softocc.scene import Camera, Light, Material, Object, Scene, SceneError
from softocc.scene.model import unique_names
from softocc.scene.primitives import build

QUAD = np.array([[0.0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]])
QUAD_TRIS = np.array([[0, 1, 2], [0, 2, 3]])


def test_quad_light_centre_normal_area_exact():
    light = Light("q", QUAD + [1, 2, 3], QUAD_TRIS)
    assert light.area == 2.0
    np.testing.assert_array_equal(light.center, [2.0, 2.5, 3.0])
    np.testing.assert_array_equal(light.normal, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(light.bounds, [[1, 2, 3], [3, 3, 3]])
    assert light.kind == "area" and light.angle == 180.0 and not light.two_sided


def test_light_centre_is_area_weighted():
    # A big and a small triangle: the centroid weighs them by area, not by vertex.
    pos = np.array([[0.0, 0, 0], [4, 0, 0], [0, 4, 0], [10, 0, 0], [11, 0, 0], [10, 1, 0]])
    light = Light("l", pos, [[0, 1, 2], [3, 4, 5]])
    assert light.area == pytest.approx(8.5)
    want = (8 * np.array([4 / 3, 4 / 3, 0]) + 0.5 * np.array([31 / 3, 1 / 3, 0])) / 8.5
    np.testing.assert_allclose(light.center, want)


def test_light_validation():
    with pytest.raises(SceneError, match="zero area"):
        Light("z", [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    with pytest.raises(SceneError, match="kind"):
        Light("k", QUAD, QUAD_TRIS, kind="point")
    with pytest.raises(SceneError, match="spot light"):
        Light("s", QUAD, QUAD_TRIS, kind="spot", angle=180.0)
    with pytest.raises(SceneError, match="narrower cone"):
        Light("a", QUAD, QUAD_TRIS, kind="area", angle=90.0)
    with pytest.raises(SceneError, match="not closed"):
        Light("o", QUAD, QUAD_TRIS, kind="omni")
    with pytest.raises(SceneError, match="no net direction"):
        g = build("sphere")
        Light("a", g.positions, g.triangles, kind="area")
    with pytest.raises(SceneError, match="intensity"):
        Light("i", QUAD, QUAD_TRIS, intensity=0.0)
    with pytest.raises(SceneError, match="black"):
        Light("c", QUAD, QUAD_TRIS, color=(0, 0, 0))
    with pytest.raises(SceneError, match="out of range"):
        Light("r", QUAD, [[0, 1, 4]])
    with pytest.raises(SceneError, match="non-finite"):
        Light("n", [[0, 0, 0], [1, 0, np.nan], [0, 1, 0]], [[0, 1, 2]])


def test_omni_light_closed_and_outward():
    g = build("sphere", radius=0.5, center=[1, 2, 3])
    light = Light("bulb", g.positions, g.triangles, kind="omni")
    assert light.normal is None
    np.testing.assert_allclose(light.center, [1, 2, 3], atol=1e-12)
    with pytest.raises(SceneError, match="inwards"):
        Light("inside_out", g.positions, g.triangles[:, ::-1], kind="omni")
    with pytest.raises(SceneError, match="two-sided"):
        Light("two", g.positions, g.triangles, kind="omni", two_sided=True)


def test_spot_and_two_sided_lights():
    spot = Light("s", QUAD, QUAD_TRIS, kind="spot", angle=60.0, two_sided=True)
    assert spot.angle == 60.0 and spot.two_sided
    np.testing.assert_array_equal(spot.normal, [0, 0, 1])


def test_object_normals_and_validation():
    o = Object("quad", QUAD, QUAD_TRIS)
    assert o.positions.dtype == np.float64 and o.triangles.dtype == np.int32
    np.testing.assert_array_equal(o.normals, np.tile([0.0, 0, 1], (4, 1)))
    assert o.area == 2.0
    np.testing.assert_array_equal(o.bounds, [[0, 0, 0], [2, 1, 0]])
    assert not o.positions.flags.writeable
    with pytest.raises(SceneError, match="unit vectors"):
        Object("n", QUAD, QUAD_TRIS, normals=np.tile([0.0, 0, 2], (4, 1)))
    with pytest.raises(SceneError, match="no area"):
        Object("d", [[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[0, 1, 2]])
    with pytest.raises(SceneError, match="texture"):
        tex = np.zeros((2, 2, 3), np.uint8)
        Object("t", QUAD, QUAD_TRIS, material=Material(texture=tex))
    with pytest.raises(SceneError, match="uvs"):
        Object("u", QUAD, QUAD_TRIS, uvs=np.zeros((3, 2)))
    with pytest.raises(SceneError, match="out of range"):
        Object("f", QUAD, [[0, 1, -1]])
    with pytest.raises(SceneError, match="integer"):
        Object("f", QUAD, [[0, 1, 2.5]])


def test_area_weighted_normals():
    # A vertex shared by a large face in z = 0 and a small face in x = 0.
    pos = np.array([[0.0, 0, 0], [3, 0, 0], [0, 3, 0], [0, -1, 0], [0, 0, 1]])
    tri = np.array([[0, 1, 2], [0, 3, 4]])
    n = area_weighted_normals(pos, tri)
    want = np.array([0.0, 0, 9]) + np.array([-1.0, 0, 0])  # cross products: 2 x area
    np.testing.assert_allclose(n[0], want / np.linalg.norm(want))
    np.testing.assert_allclose(n[1], [0, 0, 1])
    np.testing.assert_allclose(n[4], [-1, 0, 0])


def test_material_validation():
    m = Material("m", color=(0.1, 0.2, 0.3), emission=(0, 5, 0))
    assert m.emissive and m.color.tolist() == [0.1, 0.2, 0.3]
    assert not Material().emissive
    for kw in ({"color": (1.5, 0, 0)}, {"specular": (-0.1, 0, 0)}, {"shininess": -1.0},
               {"emission": (-1, 0, 0)}, {"texture": np.zeros((2, 2), np.uint8)},
               {"texture": np.zeros((2, 2, 3), np.float32)}, {"name": ""}):
        with pytest.raises(SceneError):
            Material(**kw)


def test_camera_matrices_and_validation():
    cam = Camera([0, -5, 1], [0, 0, 1], [0, 0, 1], 90.0, 0.5, 50.0, (200, 100))
    v = cam.view_matrix()
    np.testing.assert_allclose(v @ [0, -5, 1, 1], [0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(v @ [0, 0, 1, 1], [0, 0, -5, 1], atol=1e-12)
    np.testing.assert_allclose(v @ [0, -5, 2, 1], [0, 1, 0, 1], atol=1e-12)  # up is +y
    p = cam.projection_matrix()
    near = p @ [0, 0, -0.5, 1]
    far = p @ [0, 0, -50, 1]
    assert near[2] / near[3] == pytest.approx(-1) and far[2] / far[3] == pytest.approx(1)
    edge = p @ [0, 0.5, -0.5, 1]  # fov_y 90: y = near at the top edge
    assert edge[1] / edge[3] == pytest.approx(1)
    assert cam.aspect == 2.0
    for kw in ({"eye": [0, 0, 1]}, {"up": [0, 1, 0]}, {"fov_y": 180.0}, {"near": 0.0},
               {"far": 0.01}, {"size": (0, 10)}, {"size": (1.5, 10)}):
        args = {"eye": [0, -5, 1], "target": [0, 0, 1], "up": [0, 0, 1], **kw}
        with pytest.raises(SceneError):
            Camera(**args)


def test_scene_mode_bounds_and_names():
    o = Object("floor", QUAD, QUAD_TRIS)
    light = Light("light", QUAD + [0, 0, 5], QUAD_TRIS[:, ::-1])
    s = Scene([o], [light])
    assert s.mode == "global"
    np.testing.assert_array_equal(s.bounds, [[0, 0, 0], [2, 1, 5]])
    assert s.triangle_count == 2 and s.vertex_count == 4
    cam = Camera([0, -5, 1], [0, 0, 1])
    assert Scene([o], [light], cam).mode == "perspective"
    assert "1 area" in s.summary()
    with pytest.raises(SceneError, match="twice"):
        Scene([o], [Light("floor", QUAD, QUAD_TRIS)])
    with pytest.raises(SceneError, match="no lights"):
        Scene([o], [])
    with pytest.raises(SceneError, match="no objects"):
        Scene([], [light])


def test_is_closed_welds_split_vertices():
    box = build("box")  # 24 vertices, split per face
    assert is_closed(box.positions, box.triangles)
    assert not is_closed(box.positions, box.triangles[:-1])
    flipped = box.triangles.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_closed(box.positions, flipped)


def test_scene_error_message_and_pickle():
    e = SceneError("bad value", path="a/b.toml", key="object[1].color", line=7)
    assert str(e) == "a/b.toml: line 7, object[1].color: bad value"
    e = SceneError("truncated", path="m.3ds", chunk=0x4110, offset=123)
    assert str(e) == "m.3ds: chunk 0x4110, offset 123: truncated"
    assert isinstance(e, ValueError)
    e2 = pickle.loads(pickle.dumps(e))
    assert str(e2) == str(e) and e2.chunk == 0x4110
    nested = SceneError("not found", path="mesh.obj").located("s.toml", "object[0].mesh", 3)
    assert str(nested) == "s.toml: line 3, object[0].mesh: mesh.obj: not found"


def test_unique_names():
    assert unique_names(["a", "b", "a", "a", "a#2"]) == ["a", "b", "a#2", "a#3", "a#2#2"]


def test_arrays_are_read_only_and_copied():
    pos = QUAD.copy()
    o = Object("q", pos, QUAD_TRIS)
    pos[0] = 99
    assert o.positions[0, 0] == 0
    with pytest.raises(ValueError):
        o.normals[0, 0] = 1
    assert math.isclose(np.linalg.norm(o.normals[0]), 1.0)


def test_reprs_are_short_and_typed():
    terrain = build("terrain", size=[4, 4], subdivisions=200)  # 40,401 vertices
    tex = np.zeros((8, 16, 3), np.uint8)
    floor = Object("floor", terrain.positions, terrain.triangles, terrain.normals, terrain.uvs,
                   Material("grass", color=(0.2, 0.5, 0.1), texture=tex))
    lamp = Light("lamp", QUAD + [0, 0, 5], QUAD_TRIS[:, ::-1], intensity=10.0)
    boxes = [Object(f"box{i}", build("box").positions, build("box").triangles)
             for i in range(6)]
    cam = Camera([0, -5, 1], [0, 0, 1], size=(320, 200))
    s = Scene([floor, *boxes], [lamp], cam, "scenes/x.toml", notes=("a note",))
    r = repr(s)
    assert r.startswith("Scene(7 objects ['floor', 'box0', 'box1', 'box2', ...], 1 lights "
                        "['lamp'], 80072 triangles, 40545 vertices, camera 320x200, up z, "
                        "bounds [-2, -2, ")
    assert r.endswith("source 'scenes/x.toml')") and len(r) < 250
    assert repr(floor).startswith("Object('floor', 40401 vertices, 80000 triangles, material "
                                  "'grass', textured, bounds [-2, -2, ")
    assert repr(lamp) == ("Light('lamp', area, 2 triangles, area 2, intensity 10, color "
                          "[1, 1, 1], centre [1, 0.5, 5], normal [0, 0, -1])")
    assert repr(Light("s", QUAD, QUAD_TRIS, "spot", True, 40.0)).startswith(
        "Light('s', spot two-sided 40 deg, ")
    assert repr(cam) == ("Camera(eye [0, -5, 1], target [0, 0, 1], up [0, 0, 1], fov_y 45, "
                         "near 0.05, far 100, 320x200)")
    assert repr(floor.material) == "Material('grass', color [0.2, 0.5, 0.1], texture 16x8)"
    assert repr(Material("glow", emission=(4, 2, 1))) == (
        "Material('glow', color [0.8, 0.8, 0.8], emission [4, 2, 1])")
    for x in (s, floor, lamp, cam, floor.material):
        assert "array" not in repr(x) and "\n" not in repr(x)


def test_scene_up_and_notes_are_checked():
    o = Object("floor", QUAD, QUAD_TRIS)
    light = Light("light", QUAD + [0, 0, 5], QUAD_TRIS[:, ::-1])
    assert Scene([o], [light], up="y", notes=["x"]).notes == ("x",)
    with pytest.raises(SceneError, match="scene up must be one of"):
        Scene([o], [light], up="x")
    with pytest.raises(SceneError, match="notes must be strings"):
        Scene([o], [light], notes=[1])
