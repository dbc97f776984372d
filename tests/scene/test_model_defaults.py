"""What a bare model gets: a default light above it, a floor under it, a three-quarter
camera framing it; ``from_trimesh`` for meshes in memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import softocc
from softocc.geometry import is_closed
from softocc.lighting import polygon_irradiance
from softocc.scene import SceneError, from_trimesh, load
from softocc.scene.model_scene import (
    FLOOR_CELLS,
    FLOOR_SCALE,
    FRAME_FILL,
    ground_plane,
    overhead_light,
    three_quarter_camera,
)
from tests.helpers import figure_glb

# Bounds of several shapes: a cube, a tall tower, a flat slab, a long bar off the origin.
BOUNDS = [np.array(b, dtype=np.float64) for b in (
    [[-1, -1, -1], [1, 1, 1]],
    [[0, 0, 0], [0.5, 0.5, 10]],
    [[-5, -3, 0], [5, 3, 0.2]],
    [[100, 20, -3], [108, 21, -2]],
)]


def _corners(b: np.ndarray) -> np.ndarray:
    return np.array([[b[i, 0], b[j, 1], b[k, 2]] for i in (0, 1) for j in (0, 1)
                     for k in (0, 1)])


def _ndc(camera, points: np.ndarray) -> np.ndarray:
    clip = np.hstack([points, np.ones((len(points), 1))]) @ (
        camera.projection_matrix() @ camera.view_matrix()).T
    return clip[:, :3] / clip[:, 3:]


@pytest.mark.parametrize("b", BOUNDS, ids=["cube", "tower", "slab", "bar"])
@pytest.mark.parametrize("size", [(640, 480), (200, 400)])
def test_default_camera_sees_every_corner(b, size):
    cam = three_quarter_camera(b, size)
    ndc = _ndc(cam, _corners(b))
    assert (np.abs(ndc) < 1).all()  # inside the frustum, depth included
    # Framed tightly: the widest corner reaches FRAME_FILL of the image, none beyond.
    reach = np.abs(ndc[:, :2]).max()
    assert reach <= FRAME_FILL + 1e-9
    assert reach == pytest.approx(FRAME_FILL) or np.linalg.norm(cam.eye - cam.target) == \
        pytest.approx(1.1 * np.linalg.norm(b[1] - b[0]) / 2)
    # Three-quarter view: from the front (-y) right (+x) and above, z up on screen.
    d = cam.eye - b.mean(axis=0)
    assert d[0] > 0 and d[1] < 0 and d[2] > 0
    np.testing.assert_allclose(d[0], -d[1])
    np.testing.assert_allclose(d[2] / np.linalg.norm(d), 0.5)  # 30 degrees up
    np.testing.assert_array_equal(cam.target, b.mean(axis=0))
    assert cam.size == size and cam.up.tolist() == [0, 0, 1]


def test_default_camera_far_covers_the_whole_scene():
    b = BOUNDS[0]
    scene = np.array([[-8.0, -8, -1], [8, 8, 4]])  # a floor and a light around it
    cam = three_quarter_camera(b, scene_bounds=scene)
    ndc = _ndc(cam, _corners(scene))
    ahead = (_corners(scene) - cam.eye) @ (cam.target - cam.eye) > 0
    assert (ndc[ahead, 2] < 1).all()  # nothing in front of the camera is beyond far
    assert cam.near <= cam.far / 1000


@pytest.mark.parametrize("b", BOUNDS, ids=["cube", "tower", "slab", "bar"])
def test_default_light_above_the_model_gives_irradiance_pi(b):
    light = overhead_light(b)
    ext = b[1, :2] - b[0, :2]
    s = ext.max()
    assert light.name == "default_light" and light.kind == "area" and not light.two_sided
    np.testing.assert_array_equal(light.normal, [0, 0, -1])  # facing down at the model
    np.testing.assert_allclose(light.center, [*b.mean(axis=0)[:2], b[1, 2] + s])
    assert light.bounds[0, 2] > b[1, 2]  # wholly above the top
    np.testing.assert_allclose(light.bounds[1, :2] - light.bounds[0, :2],
                               np.maximum(ext, s / 4))
    top = np.array([[*b.mean(axis=0)[:2], b[1, 2]]])
    e = polygon_irradiance(top, np.array([[0.0, 0, 1]]), light.positions, light.triangles,
                           light.intensity)
    assert e[0] == pytest.approx(np.pi, rel=1e-9)  # a white surface there: radiance 1
    assert overhead_light(b, intensity=3.0).intensity == 3.0


def test_default_light_kinds():
    b = BOUNDS[0]
    spot = overhead_light(b, "spot", 60.0)
    assert (spot.kind, spot.angle) == ("spot", 60.0)
    np.testing.assert_array_equal(spot.normal, [0, 0, -1])
    omni = overhead_light(b, "omni")
    assert omni.kind == "omni" and is_closed(omni.positions, omni.triangles)
    np.testing.assert_allclose(omni.center, [0, 0, 3], atol=1e-12)
    e = polygon_irradiance(np.array([[0.0, 0, 1]]), np.array([[0.0, 0, 1]]), omni.positions,
                           omni.triangles, omni.intensity)
    assert e[0] == pytest.approx(np.pi, rel=0.05)  # an icosphere is a little smaller


def test_floor_under_the_model():
    b = np.array([[1.0, 2, 0.5], [3, 3, 4]])
    floor = ground_plane(b)
    assert floor.name == "floor" and floor.material.name == "floor"
    assert len(floor.positions) == (FLOOR_CELLS + 1) ** 2
    side = FLOOR_SCALE * 2
    np.testing.assert_allclose(floor.bounds, [[2 - side / 2, 2.5 - side / 2, 0.5],
                                              [2 + side / 2, 2.5 + side / 2, 0.5]])
    np.testing.assert_array_equal(np.unique(floor.normals, axis=0), [[0, 0, 1]])



def test_bare_model_gets_light_floor_and_camera(tmp_path):
    f = figure_glb(tmp_path)
    s = load(f, floor=True, default_camera=True, camera_size=(320, 240))
    model = next(o for o in s.objects if o.name == "figure")
    np.testing.assert_allclose(model.bounds, [[-0.5, -0.25, 0], [0.5, 0.25, 2]], atol=1e-6)
    (light,) = s.lights
    # Everything along the model's up axis (y in the file, z in the world).
    assert light.name == "default_light" and light.center[2] == pytest.approx(2 + 1)
    floor = next(o for o in s.objects if o.name == "floor")
    assert floor.bounds[0, 2] == pytest.approx(0, abs=1e-6)
    assert floor.bounds[1, 0] - floor.bounds[0, 0] == pytest.approx(FLOOR_SCALE * 1.0)
    ndc = _ndc(s.camera, _corners(model.bounds))
    assert (np.abs(ndc) < 1).all() and s.camera.size == (320, 240)
    assert s.mode == "perspective"
    notes = "\n".join(s.notes)
    assert "up axis y (the default for .glb files)" in notes
    assert "added the default area light 'default_light'" in notes
    assert "added the floor 'floor'" in notes and "added the default camera" in notes
    # Without the options: a global scene of the model and its default light.
    s = load(f)
    assert s.camera is None and [o.name for o in s.objects] == ["figure"]


def test_names_of_defaults_do_not_clash(tmp_path):
    sc = trimesh.Scene()
    for name in ("floor", "default_light"):
        sc.add_geometry(trimesh.creation.box(), node_name=name, geom_name=name)
    s = from_trimesh(sc, floor=True)
    assert [o.name for o in s.objects] == ["floor", "default_light", "floor#2"]
    assert [lt.name for lt in s.lights] == ["default_light#2"]


def test_a_file_camera_wins_over_the_default():
    s = load(Path(__file__).resolve().parents[2] / "scenes" / "model3ds.3ds",
             default_camera=True)
    assert s.camera.eye.tolist() == [0, -5, 2.5]
    assert not any("default camera" in n for n in s.notes)


def test_floor_receives_light_when_every_object_is_one(tmp_path):
    lamp = trimesh.creation.icosphere(radius=0.5)
    with pytest.raises(SceneError, match="nothing receives light"):
        from_trimesh(lamp, name="lamp", light_pattern="lamp")
    s = from_trimesh(lamp, name="lamp", light_pattern="lamp", floor=True)
    assert [o.name for o in s.objects] == ["floor"] and s.lights[0].kind == "omni"


def test_from_trimesh_matches_the_file_loader(tmp_path):
    sc = trimesh.Scene()
    body = trimesh.creation.box(extents=[1, 2, 0.5])
    bulb = trimesh.creation.icosphere(subdivisions=1, radius=0.2)
    bulb.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
        name="bulb", baseColorFactor=[255, 255, 255, 255], emissiveFactor=[2.0, 2.0, 2.0]))
    sc.add_geometry(body, node_name="body", geom_name="body")
    sc.add_geometry(bulb, node_name="bulb", geom_name="bulb",
                    transform=trimesh.transformations.translation_matrix([0, 3, 0]))
    f = tmp_path / "s.glb"
    sc.export(f)
    a = from_trimesh(sc, up="y")
    b = load(f)
    assert repr(a).removesuffix(")") == repr(b).split(", source")[0]
    for x, y in zip(a.objects, b.objects, strict=True):
        np.testing.assert_allclose(x.positions, y.positions, atol=1e-6)
    np.testing.assert_allclose(a.lights[0].center, [0, 0, 3], atol=1e-6)  # +y -> +z
    assert a.lights[0].intensity == pytest.approx(2.0) and a.source is None
    assert a.notes[:2] == ("up axis y (given): rotated +y -> +z into the z-up world",
                           "lights from emissive materials: 'bulb' (material 'bulb')")
    # The package exports it lazily, like load_scene.
    assert softocc.from_trimesh is from_trimesh


def test_from_trimesh_bare_mesh_and_options():
    s = from_trimesh(trimesh.creation.box(), name="crate", light_pattern="^nothing$",
                     default_camera=True)
    assert [o.name for o in s.objects] == ["crate"] and s.up == "z"
    assert s.notes[0] == "up axis z (the default): coordinates as stored"
    assert s.lights[0].name == "default_light" and s.camera is not None
    (lt,) = from_trimesh(trimesh.creation.box(), name="lamp", light_pattern="lamp",
                         floor=True, light_intensity=4.0).lights
    assert lt.kind == "omni" and lt.intensity == 4.0
    with pytest.raises(SceneError, match="needs a trimesh.Trimesh or trimesh.Scene, got "
                                         "ndarray"):
        from_trimesh(np.zeros((3, 3)))
    with pytest.raises(SceneError, match="up must be one of"):
        from_trimesh(trimesh.creation.box(), up="x")
    with pytest.raises(SceneError, match="no light"):
        from_trimesh(trimesh.creation.box(), default_light=False)


def test_floor_shadow_under_the_model():
    # A box on the floor, lit by the default light: the floor under the box's edge is in
    # its shadow, the floor far out is lit.
    from softocc.sampling import sample

    s = from_trimesh(trimesh.creation.box(extents=[1, 1, 1]), floor=True)
    r = sample(s, resolution=16, mode="global")
    k = [o.name for o in s.objects].index("floor")
    floor = s.objects[k]
    e = r.irradiance.sum(axis=(1, 2))[r.object_vertices[k]]
    p = floor.positions
    under = np.argmin(np.linalg.norm(p[:, :2] - [0.5, 0.0], axis=1))  # the box's side edge
    far = np.argmin(np.linalg.norm(p[:, :2] - [1.5, 0.0], axis=1))
    inside = np.abs(p[:, :2]).max(axis=1) < 0.45
    assert e[under] < 0.7 * e[far], (e[under], e[far])
    assert e[inside].max() < 0.05 * e[far]  # covered by the box
    assert e[far] > 0
