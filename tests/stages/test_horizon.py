"""The receiver's horizon: the part of a light below a receiver's plane counts in neither
query, for every method, resolution and scale.  Convex receivers beside a light that
straddles their planes (nothing can shadow them) read visibility 1, and each unoccluded
count is the pixel area of the light's part above the plane, computed here analytically
(the light's triangles clipped to the half-space and to the frustum, projected with the
query's matrix)."""

from __future__ import annotations

import numpy as np
import pytest

from softocc import create_context
from softocc.geometry import box_corners, form_factor_weights, look_at, perspective
from softocc.sampling import sample
from softocc.stages import light as light_stage
from softocc.stages import vertex as vx
from tests.stages import plate_on_block, sphere_beside_light

SCENES = {"plate": (plate_on_block, ["plate"]), "sphere": (sphere_beside_light, None)}
RUNS = [("hq", 8), ("hq", 64), ("hq", 256), ("lq5", 8), ("lq5", 64), ("lq", 256), ("lq", 1024)]


def _straddling(r, light) -> np.ndarray:
    """(V,) bool: the light's box has corners on both sides of the vertex's plane."""
    corners = box_corners(light.bounds)
    h = r.normals @ corners.T - np.einsum("ij,ij->i", r.normals, r.positions)[:, None]
    return (h > 0).any(axis=1) & (h < 0).any(axis=1)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize(("method", "resolution"), RUNS)
def test_convex_receivers_read_visibility_one(name, method, resolution, scale):
    make, receivers = SCENES[name]
    scn = make(scale)
    r = sample(scn, method=method, resolution=resolution, receivers=receivers)
    lit = r.unoccluded[:, 0] > 0
    straddle = lit & _straddling(r, scn.lights[0])
    # Measured before the fix: hq R = 32 mean 0.89 (min 0.26) on the plate, 0.66 (min 0)
    # on the sphere; lq5 alike.
    assert straddle.sum() >= (4 if name == "plate" else 40), straddle.sum()
    np.testing.assert_allclose(r.visibility[lit, 0], 1.0, atol=5e-3)
    np.testing.assert_allclose(r.irradiance[lit], r.unshadowed[lit], rtol=5e-3)


def _clip(poly: np.ndarray, dist) -> np.ndarray:
    """Sutherland-Hodgman: the part of the convex polygon ``poly`` (n, k) where
    ``dist(vertex) >= 0``."""
    out = []
    for i in range(len(poly)):
        a, b = poly[i - 1], poly[i]
        da, db = dist(a), dist(b)
        if da >= 0:
            out.append(a)
        if (da >= 0) != (db >= 0):
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out).reshape(-1, poly.shape[1])


def _above_area(mvp: np.ndarray, light, point: np.ndarray, normal: np.ndarray,
                R: int) -> tuple[float, float]:
    """(area, perimeter) in pixels of the light's part with normal . (p - point) > 0,
    inside the frustum ``mvp`` (4, 4) of an R x R viewport."""
    area = perimeter = 0.0
    for tri in np.asarray(light.positions, np.float64)[np.asarray(light.triangles)]:
        poly = _clip(tri, lambda p: normal @ (p - point))
        if len(poly) < 3:
            continue
        c = np.hstack([poly, np.ones((len(poly), 1))]) @ mvp.T
        for k in range(2):  # |x| <= w, |y| <= w
            c = _clip(c, lambda q, k=k: q[3] - q[k])
            c = _clip(c, lambda q, k=k: q[3] + q[k])
        if len(c) < 3:
            continue
        xy = (c[:, :2] / c[:, 3:] + 1.0) * (R / 2)
        x, y = xy.T
        area += abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2
        perimeter += np.linalg.norm(xy - np.roll(xy, -1, axis=0), axis=1).sum()
    return area, perimeter


def _query_mvps(r, scn, method: str) -> tuple[np.ndarray, np.ndarray]:
    """The rows of the lit vertices and each one's query matrix (world -> clip), built as
    ``sample`` builds them (one light, C = 10 degrees)."""
    scale = float(np.linalg.norm(np.subtract(*scn.bounds[::-1])))
    light = scn.lights[0]
    rows = np.flatnonzero(r.sampled)
    P, N = r.positions[rows], r.normals[rows]
    rec = vx.Receivers(P, N, P + N * (1e-5 * scale), np.full(len(rows), 1e-4 * scale))
    sides = light_stage.lit_sides(light, P, N)[:, None]
    corners, centers = vx.light_boxes([light])
    hq, jv, _ = vx.hq_pass(rec, sides, corners, centers, np.tan(np.radians(85.0)))
    mvps = np.full((len(rows), 4, 4), np.nan)
    mvps[jv] = hq.mvps
    far = np.maximum(2 * np.linalg.norm(corners[0][None] - rec.eyes[:, None], axis=2).max(1),
                     2 * rec.near)
    if method == "lq":
        mvps = perspective(np.full(len(rows), np.tan(np.radians(85.0))), rec.near, far) \
            @ look_at(rec.eyes, N)
    elif method == "lq5":
        cam, cam_mvps = vx.lq5_assign(rec, sides, corners, centers, far)
        own = cam[:, 0] >= 0  # else the pair fell back to hq
        mvps[own] = cam_mvps[own, cam[own, 0]]
    keep = sides[:, 0] >= 0
    return rows[keep], mvps[keep]


@pytest.mark.parametrize("scale", [1e-3, 1e3])
@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize(("method", "resolution"), [("hq", 64), ("lq5", 64), ("lq", 1024)])
def test_unoccluded_count_is_the_pixel_area_above_the_plane(name, method, resolution, scale):
    make, receivers = SCENES[name]
    scn = make(scale)
    r = sample(scn, method=method, resolution=resolution, receivers=receivers)
    light = scn.lights[0]
    rows, mvps = _query_mvps(r, scn, method)
    straddle = _straddling(r, light)
    checked = 0
    for i, mvp in zip(rows, mvps, strict=True):
        area, perimeter = _above_area(mvp, light, r.positions[i], r.normals[i], resolution)
        # Pixel centres in a polygon: its area, give or take a pixel row along its edges.
        assert abs(r.unoccluded[i, 0] - area) <= perimeter / 2 + 2, (i, area, perimeter)
        checked += straddle[i] and area > 100
    assert checked >= (4 if name == "plate" else 40), checked


def test_horizon_quad_hides_exactly_the_pixels_below_the_plane():
    """Random frusta (wide and narrow, any direction) and receiver normals: a full-view
    surface behind the horizon quad passes exactly at the pixels whose direction from the
    eye lies above the receiver's plane -- where ``form_factor_weights`` are positive."""
    rng = np.random.default_rng(16)
    J, R = 400, 24
    eyes = rng.normal(size=(J, 3)) * 10
    forward = rng.normal(size=(J, 3))
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    normals = rng.normal(size=(J, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[:20] = forward[:20] * rng.choice([-1.0, 1.0], (20, 1))  # horizon at infinity
    half_tan = np.tan(np.radians(rng.uniform(5, 85, J)))
    mvps = perspective(half_tan, 1e-4, 10.0) @ look_at(eyes, forward)
    quads, on = vx.horizon_quads(mvps, normals, np.ones(J, dtype=bool))
    # The direction of each pixel centre (x, y) from the eye: x t s + y t u + f.
    c = (np.arange(R) + 0.5) / R * 2 - 1
    x, y = np.meshgrid(c, c)  # rows bottom-up
    s, u, f = mvps[:, 0, :3] * half_tan[:, None], mvps[:, 1, :3] * half_tan[:, None], \
        mvps[:, 3, :3]
    a, b, c0 = (half_tan * np.einsum("jk,jk->j", s, normals),
                half_tan * np.einsum("jk,jk->j", u, normals), np.einsum("jk,jk->j", f, normals))
    nd = x[None] * a[:, None, None] + y[None] * b[:, None, None] + c0[:, None, None]
    ctx = create_context(R, R)
    horizon = ctx.mesh(*vx.HORIZON)
    screen = ctx.mesh([[-1, -1, 0.5], [1, -1, 0.5], [1, 1, 0.5], [-1, 1, 0.5]],
                      [[0, 1, 2], [0, 2, 3]])
    batch = ctx.batch(J)
    batch.color_mask = (False, False, False, False)
    batch.depth_test = True
    batch.depth_func = "<"
    batch.clear(depth=1.0)
    batch.draw(horizon, mvp=quads.astype(np.float32), enabled=on)
    batch.depth_mask = False
    q = batch.query("samples_passed", record=True)
    with q:
        batch.draw(screen)
    passed = q.fragments > 0
    # Pixel centres more than 1/64 pixel from the line (the rasterizer snaps vertices to
    # 1/256 pixel).
    clear = np.abs(nd) > np.hypot(a, b)[:, None, None] * 2 / (64 * R)
    np.testing.assert_array_equal(passed[clear], (nd > 0)[clear])
    # Left out only where the whole view (to its corners) is above the plane.
    assert not ((nd < 0).any(axis=(1, 2)) & ~on).any()
    w = form_factor_weights(mvps, normals, R)
    np.testing.assert_array_equal(passed[clear], (w > 0)[clear])
    assert 0.2 < passed.mean() < 0.8 and (~on).sum() > 10
