"""Frustum geometry: the seed's wrong formulas are not used (field of view from a width, up
vectors), frusta fitted around boxes contain them, box-versus-frustum tests."""

from __future__ import annotations

import numpy as np
import pytest

from softocc import geometry
from softocc.stages import light as light_stage
from tests.stages import quad_light


def test_fov_from_width_is_two_atan_half_width_over_distance():
    assert geometry.fov_from_width(2.0, 1.0) == pytest.approx(np.pi / 2, abs=1e-15)
    assert geometry.fov_from_width(2.0 * np.sqrt(3.0), 3.0) == pytest.approx(np.pi / 3)
    w = np.array([0.1, 1.0, 4.0, 50.0])
    d = np.array([2.0, 0.5, 4.0, 1.0])
    np.testing.assert_allclose(geometry.fov_from_width(w, d), 2 * np.arctan(w / (2 * d)),
                               rtol=1e-15)
    # Not the seed's "theta = tan(Fw / 2) * 2 * D" (which is not even an angle).
    seed = np.tan(w / 2) * 2 * d
    assert not np.allclose(geometry.fov_from_width(w, d), seed)
    # An angle below pi for any width, and the width it spans is the width given.
    fov = geometry.fov_from_width(w, d)
    assert (fov > 0).all() and (fov < np.pi).all()
    np.testing.assert_allclose(2 * d * np.tan(fov / 2), w, rtol=1e-12)


def _check_up(forward: np.ndarray) -> None:
    up = geometry.robust_up(forward)
    assert up.shape == forward.shape
    assert np.isfinite(up).all()
    np.testing.assert_allclose(np.linalg.norm(up, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("...i,...i->...", up, forward), 0.0, atol=1e-12)


def test_robust_up_along_axes_and_the_seed_degenerate_case():
    axes = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    _check_up(axes)
    # The seed's up = light position x light normal vanishes for a light straight above
    # the origin facing down; robust_up does not.
    light = quad_light("l", center=(0.0, 0.0, 5.0))
    seed_up = np.cross(light.center, light.normal)
    assert np.linalg.norm(seed_up) == 0.0
    _check_up(np.asarray(light.normal)[None])
    m = light_stage.light_frustum(light, np.asarray(light.normal), 10.0, 10.0)
    assert np.isfinite(m).all() and abs(np.linalg.det(m)) > 0


def test_robust_up_random_directions_and_batch_shapes():
    rng = np.random.default_rng(7)
    f = rng.normal(size=(5000, 3))
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    _check_up(f)
    # Nearly axis-aligned directions.
    g = np.eye(3)[rng.integers(0, 3, 1000)] * rng.choice([-1, 1], (1000, 1)) \
        + rng.normal(scale=1e-9, size=(1000, 3))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    _check_up(g)
    _check_up(f.reshape(50, 100, 3))


def test_look_at_maps_eye_to_origin_and_forward_to_minus_z():
    rng = np.random.default_rng(3)
    eye = rng.normal(size=(200, 3))
    f = rng.normal(size=(200, 3))
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    v = geometry.look_at(eye, f)
    np.testing.assert_allclose(np.einsum("jab,jb->ja", v[:, :3, :3], eye) + v[:, :3, 3], 0.0,
                               atol=1e-12)
    np.testing.assert_allclose(np.einsum("jab,jb->ja", v[:, :3, :3], f), [[0, 0, -1]] * 200,
                               atol=1e-12)
    # Orthonormal rotation, determinant +1 (right-handed).
    np.testing.assert_allclose(v[:, :3, :3] @ v[:, :3, :3].transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), (200, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(v[:, :3, :3]), 1.0, atol=1e-12)


def test_perspective_maps_near_and_far_to_minus_one_and_one():
    p = geometry.perspective(0.5, 2.0, 10.0, aspect=2.0)
    for z, ndc in ((-2.0, -1.0), (-10.0, 1.0)):
        c = p @ np.array([0.0, 0.0, z, 1.0])
        assert c[2] / c[3] == pytest.approx(ndc, abs=1e-12)
    # The corner of the image at depth d is at (aspect t d, t d).
    c = p @ np.array([2.0 * 0.5 * 4.0, 0.5 * 4.0, -4.0, 1.0])
    np.testing.assert_allclose(c[:2] / c[3], [1.0, 1.0], atol=1e-12)


def test_fit_frusta_contains_the_box_and_flags_clamping():
    rng = np.random.default_rng(11)
    J = 300
    centers = rng.uniform(-5, 5, (J, 3))
    half = rng.uniform(0.05, 1.0, (J, 3))
    bounds = np.stack([centers - half, centers + half], axis=1)
    corners = geometry.box_corners(bounds)
    eyes = centers + rng.normal(size=(J, 3)) * 3
    far_enough = np.linalg.norm(eyes - centers, axis=1) > 2 * np.linalg.norm(half, axis=1)
    eyes, centers, corners = eyes[far_enough], centers[far_enough], corners[far_enough]
    near = np.full(len(eyes), 1e-3)
    mvp, half_tan, clamped = geometry.fit_frusta(eyes, centers, corners, near, 100.0)
    assert not clamped.any()
    homo = np.concatenate([corners, np.ones(corners.shape[:-1] + (1,))], axis=-1)
    clip = np.einsum("jab,jkb->jka", mvp, homo)
    w = clip[..., 3:]
    assert (w > 0).all()
    assert (np.abs(clip[..., :3]) <= w * (1 + 1e-9)).all()
    # Tight: some corner is within the 1e-3 margin of a side plane.
    side = np.max(np.abs(clip[..., :2]) / w, axis=(1, 2))
    assert (side > 0.99).all()
    # An eye inside the box cannot contain it: clamped to max_half_tan.
    inside = geometry.box_corners(np.array([[[-1.0, -1, -1], [1, 1, 1]]]))
    _, t, c = geometry.fit_frusta(np.zeros((1, 3)), np.array([[0.0, 0, 0.5]]), inside,
                                np.array([1e-3]), 11.0)
    assert c[0] and t[0] == 11.0


def test_boxes_in_frusta_is_conservative_and_culls_by_one_plane():
    view = geometry.look_at(np.zeros(3), np.array([0.0, 0.0, -1.0]))
    mvp = (geometry.perspective(1.0, 1.0, 10.0) @ view)[None]
    boxes = np.array([
        [[-0.5, -0.5, -5.5], [0.5, 0.5, -4.5]],   # inside
        [[-0.5, -0.5, 4.5], [0.5, 0.5, 5.5]],     # behind the eye
        [[20.0, -0.5, -5.5], [21.0, 0.5, -4.5]],  # right of the frustum
        [[-0.5, -0.5, -30.0], [0.5, 0.5, -20.0]],  # beyond the far plane
        [[4.0, -0.5, -5.5], [6.0, 0.5, -4.5]],    # straddling the right plane
        [[-50.0, -50.0, -0.5], [50.0, 50.0, -0.2]],  # in front of the near plane
    ])
    np.testing.assert_array_equal(geometry.boxes_in_frusta(mvp, boxes)[0],
                                  [True, False, False, False, True, False])


def _fit_frusta_numpy(eyes, targets, corners, near, max_half_tan):
    """The vectorised numpy formulation (the compiled kernel's reference)."""
    f = targets - eyes
    f = f / np.linalg.norm(f, axis=1, keepdims=True)
    view = geometry.look_at(eyes, f)
    local = np.einsum("jab,jkb->jka", view[:, :3, :3], corners) + view[:, None, :3, 3]
    depth = -local[..., 2]
    ok = depth > near[:, None] * 1.0001
    spread = np.max(np.maximum(np.abs(local[..., 0]), np.abs(local[..., 1]))
                    / np.where(ok, depth, np.inf), axis=1)
    half_tan = spread * (1.0 + 1e-3) + 1e-9
    clamped = ~ok.all(axis=1) | (half_tan > max_half_tan)
    half_tan = np.where(clamped, max_half_tan, half_tan)
    far = np.max(depth, axis=1) * 2.0 + near
    return geometry.perspective(half_tan, near, far) @ view, half_tan, clamped


def test_compiled_fit_frusta_matches_the_numpy_formulation():
    rng = np.random.default_rng(9)
    J = 500
    eyes = rng.normal(size=(J, 3))
    targets = eyes + rng.normal(size=(J, 3)) * rng.choice([1e-3, 1.0, 50.0], (J, 1))
    targets[:20] = eyes[:20] + [0.0, 0.0, 1.0]  # axis-aligned: robust_up's ties
    corners = targets[:, None] + rng.uniform(-0.5, 0.5, (J, 8, 3))
    near = rng.uniform(1e-4, 0.1, J)
    got = geometry.fit_frusta(eyes, targets, corners, near, 20.0)
    want = _fit_frusta_numpy(eyes, targets, corners, near, 20.0)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12)
    np.testing.assert_array_equal(got[2], want[2])
    assert got[2].any() and not got[2].all()


def test_clusters_partition_the_mesh():
    """Every triangle lands in exactly one cluster of at most max_triangles, re-indexed
    onto its own vertices, inside its cluster's bounds; a small mesh is one cluster, as is."""
    rng = np.random.default_rng(2)
    pos = rng.uniform(-5, 5, (600, 3))
    tris = rng.integers(0, 600, (1000, 3))
    parts = geometry.clusters(pos, tris, 64)
    assert all(len(t) <= 64 for _, t, _ in parts) and sum(len(t) for _, t, _ in parts) == 1000
    got = sorted(map(tuple, np.concatenate([np.sort(p[t].reshape(-1, 9), axis=1)
                                            for p, t, _ in parts])))
    want = sorted(map(tuple, np.sort(pos[tris].reshape(-1, 9), axis=1)))
    assert got == want
    for p, t, b in parts:
        assert (p[t] >= b[0] - 1e-12).all() and (p[t] <= b[1] + 1e-12).all()
    (one,) = geometry.clusters(pos, tris[:50], 64)
    np.testing.assert_array_equal(one[1], tris[:50])
    np.testing.assert_array_equal(one[2], [pos.min(axis=0), pos.max(axis=0)])
