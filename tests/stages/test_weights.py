"""The weighted queries' per-pixel weights (solid angle x receiver cosine) against
Lambert's analytic formula, and the receiver-plane occluder cull against drawing
everything."""

from __future__ import annotations

import numpy as np
import pytest

import softocc
from softocc.geometry import form_factor_weights, look_at, perspective
from softocc.lighting import polygon_irradiance
from softocc.stages import vertex as vx

SQUARE = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]], float)
SQUARE_TRIS = np.array([[0, 1, 2], [0, 2, 3]])  # facing +z, towards the origin


def _frustum(forward, half_tan: float = 1.0) -> np.ndarray:
    view = look_at(np.zeros(3), np.asarray(forward, float))
    return (perspective(np.array(half_tan), np.array(0.1), np.array(10.0)) @ view)[None]


@pytest.mark.parametrize("normal", [(0, 0, -1), (0.3, 0, -1), (0.6, -0.5, -0.4), (1, 0, 0)])
def test_weights_sum_to_the_cosine_weighted_solid_angle_of_the_image(normal) -> None:
    """A 90-degree frustum looking down -z sees exactly the square z = -1, |x|, |y| <= 1:
    its weights must sum to Lambert's integral of the cosine over that square (clipped
    to the receiver's hemisphere), to the midpoint rule's O(1/R^2)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    exact = polygon_irradiance(np.zeros((1, 3)), n[None], SQUARE, SQUARE_TRIS)[0]
    errors = []
    for R in (32, 128):
        w = form_factor_weights(_frustum((0, 0, -1)), n[None], R)
        assert w.shape == (1, R, R) and w.dtype == np.float32 and (w >= 0).all()
        errors.append(abs(w.astype(np.float64).sum() - exact) / exact)
    # The clamped cosine has a kink where the receiver's plane cuts the image: O(1/R) there.
    assert errors[1] < 2e-3 and errors[1] < errors[0]


@pytest.mark.parametrize("axis, angle", [((0, 0, 1), 60.0), ((0.3, -0.2, 1), 70.0),
                                         ((0, 0, 1), 80.0)])
def test_spot_weights_sum_to_the_part_of_the_image_in_each_point_s_cone(axis, angle) -> None:
    """The square z = -1 as a spot emitting along ``axis`` (towards the eye): the weights
    with its cone are the plain weights where the pixel's reversed direction lies within
    ``angle`` / 2 of the axis and 0 elsewhere, and they sum to the analytic partial-cone
    irradiance (polygon_irradiance with the cone), to the rim's O(1/R)."""
    n = np.array([0.3, 0.1, -1]) / np.linalg.norm([0.3, 0.1, -1])
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    cos_c = np.cos(np.radians(angle) / 2)
    exact = polygon_irradiance(np.zeros((1, 3)), n[None], SQUARE, SQUARE_TRIS, 1.0, False,
                               a, angle)[0]
    full = polygon_irradiance(np.zeros((1, 3)), n[None], SQUARE, SQUARE_TRIS)[0]
    assert 0.05 * full < exact < 0.95 * full  # the cone cuts the image
    cones = np.array([[*a, cos_c]])
    errors = []
    for R in (32, 256):
        plain = form_factor_weights(_frustum((0, 0, -1)), n[None], R)
        w = form_factor_weights(_frustum((0, 0, -1)), n[None], R, cones)
        # look_at((0, 0, -1)): view x = world -y, view y = world +x (see the test below).
        c = (np.arange(R) + 0.5) / R * 2 - 1
        d = np.stack([c[:, None] + 0 * c[None], -c[None] + 0 * c[:, None],
                      -np.ones((R, R))], axis=-1)  # world direction of pixel [y, x]
        inside = -(d @ a) >= cos_c * np.linalg.norm(d, axis=-1)
        np.testing.assert_array_equal(w[0], np.where(inside, plain[0], 0))
        errors.append(abs(w.astype(np.float64).sum() - exact) / exact)
    assert errors[1] < 3e-3 and errors[1] < errors[0], errors


def test_weights_layout_rows_are_bottom_up_and_tilted_frusta_rotate() -> None:
    """look_at((0, 0, -1)) has view up = world +x and view right = world -y: a receiver
    tilted towards +x weighs the top rows more, one tilted towards +y the left columns; a
    frustum looking along the normal gives the radially symmetric hemicube weights."""
    R = 16
    f = _frustum((0, 0, -1))
    w = form_factor_weights(f, np.array([[0.5, 0, -1]]) / np.sqrt(1.25), R)[0]
    assert w[R - 1].sum() > 1.5 * w[0].sum()
    np.testing.assert_allclose(w, w[:, ::-1], rtol=1e-6)
    w = form_factor_weights(f, np.array([[0, 0.5, -1]]) / np.sqrt(1.25), R)[0]
    assert w[:, 0].sum() > 1.5 * w[:, R - 1].sum()
    sym = form_factor_weights(_frustum((0.2, 0.3, -1)),
                                 np.array([[0.2, 0.3, -1]]) / np.sqrt(1.13), R)[0]
    np.testing.assert_allclose(sym, sym[::-1], rtol=1e-6)
    np.testing.assert_allclose(sym, sym.T, rtol=1e-6)
    # the centre pixel: solid angle (2t/R)^2 / r^3 times cos = 1/r, r^2 = 1 + 2 (t/R)^2
    r2 = 1 + 2 * (1 / R) ** 2
    assert sym[R // 2, R // 2] == pytest.approx((2 / R) ** 2 / r2 ** 2, rel=1e-6)


def test_receiver_plane_cull_changes_no_count() -> None:
    """Occluders wholly below a receiver's plane, with its light wholly above, are skipped;
    the counts must equal those of drawing every occluder in the frustum."""
    from tests.stages import box, plane, quad_light, scene

    floor = plane("floor", (6, 6), subdivisions=8)
    blocks = [box(f"b{i}", (0.6, 0.6, 0.3 + 0.3 * i), center=(i - 1.5, 0.5 * i - 0.7,
                                                              0.15 + 0.15 * i))
              for i in range(4)]
    light = quad_light("light", (1.5, 1.5), center=(0.3, 0.2, 3.5))
    scn = scene([floor, *blocks], [light])
    pts = np.concatenate([o.positions for o in scn.objects])
    nrm = np.concatenate([o.normals for o in scn.objects])
    rec = vx.Receivers(pts, nrm, pts + nrm * 1e-4, np.full(len(pts), 1e-3))
    sides = np.where((pts[:, 2] < 3.5) & (nrm[:, 2] > -0.5), 0, -1)[:, None]
    corners, centres = vx.light_boxes([light])
    p, _, _ = vx.hq_pass(rec, sides, corners, centres, 10.0)
    ctx = softocc.create_context(16, 16)
    occ = [ctx.mesh(o.positions, o.triangles) for o in scn.objects]
    bounds = np.array([o.bounds for o in scn.objects])
    lights = [ctx.mesh(light.positions, light.triangles)]
    culled = vx.run_pass(ctx, p, occ, bounds, lights, rec=rec, light_corners=corners)
    full = vx.run_pass(ctx, p, occ, bounds, lights)
    np.testing.assert_array_equal(culled.occluded, full.occluded)
    np.testing.assert_array_equal(culled.unoccluded, full.unoccluded)
    assert culled.stats["occluder_draws"] < full.stats["occluder_draws"] * 0.7
    assert (culled.occluded < culled.unoccluded).any()  # some shadows were tested
