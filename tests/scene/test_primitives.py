"""Primitives (counts, bounds, outward unit normals) and transforms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softocc.geometry import compose, is_closed, rotation_xyz, signed_volume, triangle_cross
from softocc.scene import SceneError
from softocc.scene.primitives import (
    PRIMITIVES,
    Geometry,
    apply_transform,
    build,
)


def _face_normals(g: Geometry) -> np.ndarray:
    c = triangle_cross(g.positions, g.triangles)
    return c / np.linalg.norm(c, axis=1, keepdims=True)


def _check_outward(g: Geometry, center=(0.0, 0.0, 0.0)) -> None:
    """Unit normals; every face and vertex normal points away from ``center``."""
    np.testing.assert_allclose(np.linalg.norm(g.normals, axis=1), 1.0, atol=1e-12)
    fc = g.positions[g.triangles].mean(axis=1) - center
    assert (np.einsum("ij,ij->i", _face_normals(g), fc) > 0).all()
    assert (np.einsum("ij,ij->i", g.normals, g.positions - center) > 0).all()
    # Vertex normals agree with the winding of every face that uses them.
    corner = g.normals[g.triangles]
    assert (np.einsum("ijk,ik->ij", corner, _face_normals(g)) > 0).all()


@pytest.mark.parametrize(("name", "params", "nv", "nt"), [
    ("box", {}, 24, 12),
    ("plane", {}, 4, 2),
    ("plane", {"subdivisions": 64, "size": [10, 10]}, 65 * 65, 2 * 64 * 64),
    ("plane", {"subdivisions": [3, 5]}, 4 * 6, 30),
    ("quad", {"size": [2, 2]}, 4, 2),
    ("disk", {"segments": 12}, 13, 12),
    ("sphere", {"subdivisions": 0}, 12, 20),
    ("sphere", {}, 162, 320),
    ("sphere", {"subdivisions": 3}, 642, 1280),
    ("cylinder", {"segments": 16}, 66, 64),
    ("terrain", {"subdivisions": 10}, 121, 200),
    ("terrain", {}, 321 * 321, 204_800),
])
def test_counts(name, params, nv, nt):
    g = build(name, **params)
    assert g.positions.shape == (nv, 3) and g.triangles.shape == (nt, 3)
    assert g.triangles.dtype == np.int32
    assert g.triangles.min() == 0 and g.triangles.max() == nv - 1  # every vertex used
    np.testing.assert_allclose(np.linalg.norm(g.normals, axis=1), 1.0, atol=1e-12)


def test_box_bounds_normals_uvs():
    g = build("box", extents=[1, 2, 4], center=[1, 1, 1])
    np.testing.assert_array_equal(g.positions.min(axis=0), [0.5, 0, -1])
    np.testing.assert_array_equal(g.positions.max(axis=0), [1.5, 2, 3])
    _check_outward(g, (1.0, 1.0, 1.0))
    assert is_closed(g.positions, g.triangles)
    assert signed_volume(g.positions, g.triangles) == pytest.approx(8.0)
    # Flat faces: each vertex normal is its face's axis.
    assert set(map(tuple, np.abs(g.normals).astype(int))) == {(1, 0, 0), (0, 1, 0), (0, 0, 1)}
    assert g.uvs.shape == (24, 2) and set(g.uvs.ravel()) == {0.0, 1.0}


def test_sphere_and_cylinder_closed_outward():
    s = build("sphere", radius=2.0, subdivisions=2)
    np.testing.assert_allclose(np.linalg.norm(s.positions, axis=1), 2.0)
    _check_outward(s)
    assert is_closed(s.positions, s.triangles)
    assert signed_volume(s.positions, s.triangles) == pytest.approx(4 / 3 * math.pi * 8,
                                                                   rel=0.05)
    c = build("cylinder", radius=0.5, height=3.0, segments=32)
    np.testing.assert_allclose(c.positions.min(axis=0), [-0.5, -0.5, -1.5], atol=1e-12)
    np.testing.assert_allclose(c.positions.max(axis=0), [0.5, 0.5, 1.5], atol=1e-12)
    assert is_closed(c.positions, c.triangles)
    assert signed_volume(c.positions, c.triangles) > 0
    fc = c.positions[c.triangles].mean(axis=1)
    assert (np.einsum("ij,ij->i", _face_normals(c), fc) > 0).all()
    assert (np.einsum("ijk,ik->ij", c.normals[c.triangles], _face_normals(c)) > 0).all()


def test_plane_grid_layout_and_orientation():
    g = build("plane", size=[10, 10], subdivisions=64)
    np.testing.assert_array_equal(g.positions.min(axis=0), [-5, -5, 0])
    np.testing.assert_array_equal(g.positions.max(axis=0), [5, 5, 0])
    np.testing.assert_allclose(_face_normals(g), np.tile([0, 0, 1.0], (8192, 1)))
    assert g.uvs.min() == 0 and g.uvs.max() == 1
    np.testing.assert_allclose(g.positions[1] - g.positions[0], [10 / 64, 0, 0])
    # Oriented: a ceiling quad facing down, its u axis along world x.
    q = build("quad", size=[2, 1], center=[0, 0, 3], normal=[0, 0, -1])
    np.testing.assert_allclose(_face_normals(q), [[0, 0, -1]] * 2, atol=1e-12)
    np.testing.assert_allclose(q.normals, [[0, 0, -1]] * 4, atol=1e-12)
    np.testing.assert_allclose(q.positions.min(axis=0), [-1, -0.5, 3], atol=1e-12)
    np.testing.assert_allclose(q.positions.max(axis=0), [1, 0.5, 3], atol=1e-12)
    w = build("quad", size=[4, 3], normal=[1, 0, 0], tangent=[0, 1, 0])
    np.testing.assert_allclose(w.positions.max(axis=0) - w.positions.min(axis=0), [0, 4, 3],
                               atol=1e-12)
    d = build("disk", radius=2, segments=8, center=[0, 0, 1], normal=[0, 1, 0])
    np.testing.assert_allclose(_face_normals(d), [[0, 1, 0]] * 8, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d.positions[1:] - [0, 0, 1], axis=1), 2.0)


def test_terrain_is_deterministic_and_bounded():
    a = build("terrain", size=[20, 10], subdivisions=[40, 20], height=3.0, seed=5)
    b = build("terrain", size=[20, 10], subdivisions=[40, 20], height=3.0, seed=5)
    c = build("terrain", size=[20, 10], subdivisions=[40, 20], height=3.0, seed=6)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    assert a.positions[:, 2].min() == pytest.approx(-1.5)
    assert a.positions[:, 2].max() == pytest.approx(1.5)
    assert (a.normals[:, 2] > 0).all()  # a heightfield faces up everywhere
    assert (_face_normals(a)[:, 2] > 0).all()


def test_rotation_order_x_then_y_then_z():
    r = rotation_xyz(np.array([90.0, 90.0, 0.0]))
    # x first: +y -> +z; then y: +z -> +x.
    np.testing.assert_allclose(r @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rotation_xyz(np.array([0, 0, 90.0])) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-12)
    np.testing.assert_allclose(rotation_xyz(np.array([90.0, 0, 0])) @ [0, 1, 0], [0, 0, 1],
                               atol=1e-12)
    np.testing.assert_allclose(rotation_xyz(np.array([0, 90.0, 0])) @ [0, 0, 1], [1, 0, 0],
                               atol=1e-12)


def test_compose_scale_rotate_translate():
    m = compose(np.array([1.0, 2, 3]), np.array([0, 0, 90.0]), np.array([2.0, 1, 1]))
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1], atol=1e-12)  # (2,0,0)->(0,2,0)
    np.testing.assert_allclose(m @ [0, 1, 0, 1], [0, 2, 3, 1], atol=1e-12)


def test_apply_transform_normals_and_mirror():
    g = build("box")
    m = compose(scale=np.array([1.0, 1, 4]))
    t = apply_transform(g, m)
    np.testing.assert_allclose(t.positions.max(axis=0), [0.5, 0.5, 2.0])
    np.testing.assert_allclose(t.normals, g.normals)  # axis normals survive a stretch
    # A shear: normals follow the inverse transpose, stay unit and face the winding.
    shear = np.eye(4)
    shear[0, 2] = 1.0
    s = apply_transform(build("sphere"), shear)
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    assert (np.einsum("ijk,ik->ij", s.normals[s.triangles], _face_normals(s)) > 0).all()
    # A mirror reverses the winding so the mesh still faces outwards.
    mirror = compose(scale=np.array([-1.0, 1, 1]))
    r = apply_transform(g, mirror)
    assert signed_volume(r.positions, r.triangles) == pytest.approx(1.0)
    _check_outward(r)
    for bad in (np.zeros((4, 4)), np.diag([1.0, 1, 0, 1]), np.full((4, 4), np.nan)):
        with pytest.raises(SceneError):
            apply_transform(g, bad)
    proj = np.eye(4)
    proj[3, 2] = 1
    with pytest.raises(SceneError, match="affine"):
        apply_transform(g, proj)


def test_bad_parameters_name_the_key():
    cases = [("box", {"extents": [1, 0, 1]}, "extents"), ("plane", {"size": [1]}, "size"),
             ("plane", {"subdivisions": 0}, "subdivisions"),
             ("plane", {"subdivisions": 1.5}, "subdivisions"),
             ("sphere", {"radius": -1}, "radius"), ("sphere", {"subdivisions": 9}, "subdivisions"),
             ("disk", {"segments": 2}, "segments"), ("quad", {"normal": [0, 0, 0]}, "normal"),
             ("quad", {"tangent": [0, 0, 1]}, "tangent"),
             ("terrain", {"subdivisions": [5000, 5000]}, "subdivisions"),
             ("box", {"radius": 1}, "radius"), ("teapot", {}, "primitive")]
    for name, params, key in cases:
        with pytest.raises(SceneError) as e:
            build(name, **params)
        assert e.value.key == key, (name, params, e.value)
    assert sorted(PRIMITIVES) == ["box", "cylinder", "disk", "plane", "quad", "sphere",
                                  "terrain"]
