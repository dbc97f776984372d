"""Lambert's analytic polygon irradiance against a brute-force integral, closed forms, and
the tone mapping / sRGB curves at exact points."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.lighting import polygon_irradiance, reinhard, to_srgb8
from softocc.scene.primitives import build


def brute_force(p, n, positions, triangles, radiance=1.0, two_sided=False, N=300,
                axis=None, angle=180.0) -> float:
    """E = L * sum over the light's triangles of the integral of cos_r cos_l / r^2 dA,
    cos_r clipped at the receiver's horizon, cos_l at the emitting side(s), times, for a
    spot (``angle`` < 180), [the direction from the light point to p lies within
    ``angle`` / 2 of ``axis``, or of -axis from a two-sided light's back]: the midpoint
    rule on N^2 congruent sub-triangles of each triangle."""
    p, n = np.asarray(p, float), np.asarray(n, float)
    total = 0.0
    i, j = np.meshgrid(np.arange(N), np.arange(N), indexing="ij")
    up = (i + j) < N
    down = (i + j) < N - 1
    uv = np.concatenate([np.stack([i[up] + 1 / 3, j[up] + 1 / 3], 1),
                         np.stack([i[down] + 2 / 3, j[down] + 2 / 3], 1)]) / N
    for t in np.asarray(triangles):
        a, b, c = np.asarray(positions, float)[t]
        q = a + uv[:, :1] * (b - a) + uv[:, 1:] * (c - a)
        cross = np.cross(b - a, c - a)
        area = np.linalg.norm(cross) / 2
        nl = cross / (2 * area)
        d = q - p
        r = np.linalg.norm(d, axis=1)
        cos_r = np.maximum(d @ n / r, 0.0)
        cos_l = -(d @ nl) / r
        cone = np.ones(len(q))
        if angle < 180.0:
            towards = -(d @ np.asarray(axis, float)) / r * np.where(cos_l > 0, 1.0, -1.0)
            cone = towards >= np.cos(np.radians(angle) / 2)
        cos_l = np.abs(cos_l) if two_sided else np.maximum(cos_l, 0.0)
        total += (cos_r * cos_l * cone / r ** 2).sum() * area / N ** 2
    return radiance * total


def _quad(size=(2.0, 2.0), center=(0.0, 0.0, 1.0), normal=(0.0, 0.0, -1.0)):
    g = build("quad", size=list(size), center=list(center), normal=list(normal))
    return g.positions, g.triangles


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


CASES = {
    # name: (light (positions, triangles), point, normal, radiance, two_sided)
    "parallel above": (_quad(), (0, 0, 0), (0, 0, 1), 1.0, False),
    "offset point": (_quad(), (1.3, -0.4, 0), (0, 0, 1), 2.5, False),
    "tilted receiver 30": (_quad(), (0, 0, 0), _unit((0.5, 0, np.sqrt(3) / 2)), 1.0, False),
    "tilted receiver 60": (_quad(), (0.2, 0.1, 0), _unit((np.sqrt(3), 1, 1)), 1.0, False),
    # The receiver's horizon cuts the light (clipping).
    "clipped 80": (_quad(), (0, 0, 0), _unit((np.sin(np.radians(80)), 0,
                                              np.cos(np.radians(80)))), 1.0, False),
    "clipped 100": (_quad(), (0, 0, 0), _unit((np.sin(np.radians(100)), 0,
                                               np.cos(np.radians(100)))), 3.0, False),
    "tilted light": (_quad((1.0, 0.5), (0.5, 0.3, 1.2), _unit((-0.3, 0.2, -1))), (0, 0, 0),
                     (0, 0, 1), 1.0, False),
    "vertical light, tilted receiver": (_quad((1, 1), (2, 0, 0.6), (-1, 0, 0)), (0, 0, 0),
                                        _unit((1, 0.3, 1)), 1.0, False),
    "disk fan": ((lambda g: (g.positions, g.triangles))(
        build("disk", radius=0.7, segments=12, center=[0.3, 0, 1.5], normal=[0, 0, -1])),
        (0, 0, 0), (0, 0, 1), 1.0, False),
    # A closed (omni) box light: the faces turned towards the point emit (bottom and +x).
    "omni box": ((lambda g: (g.positions, g.triangles))(build("box", center=[0, 0, 3])),
                 (1.5, 0.3, 0), _unit((0.2, 0, 1)), 1.0, False),
    "two-sided from behind": (_quad(), (0, 0, 2), (0, 0, -1), 1.0, True),
    "two-sided from the front": (_quad(), (0.4, 0, 0), (0, 0, 1), 1.0, True),
}


@pytest.mark.parametrize("name", list(CASES))
def test_polygon_irradiance_matches_a_brute_force_integral(name):
    (pos, tri), p, n, L, two = CASES[name]
    got = polygon_irradiance(np.array([p], float), np.array([n], float), pos, tri, L,
                             two_sided=two)
    want = brute_force(p, n, pos, tri, L, two)
    assert want > 0
    # Measured agreement ~1e-6 relative (the midpoint rule's error at N = 300).
    assert got[0] == pytest.approx(want, rel=1e-4)


SPOT = _quad((0.4, 0.4), (0.0, 0.0, 4.0))  # scenes/spot.toml's light: 60 degrees, axis -z
SPOT_CASES = {
    # name: (light, point, normal, axis, angle, two_sided); the 60-degree cone's rim
    # meets the floor 4 tan(30) = 2.31 from the axis, the rims of the light's points
    # from 2.11 to 2.51: the partial cones lie between.
    "inside every point's cone": (SPOT, (1.9, 0.2, 0), (0, 0, 1), (0, 0, -1), 60.0, False),
    "near the cone's edge": (SPOT, (2.3, 0.23, 0), (0, 0, 1), (0, 0, -1), 60.0, False),
    "edge, tilted receiver": (SPOT, (2.3, 0.23, 0), _unit((-0.8, 0.2, 0.3)), (0, 0, -1),
                              60.0, False),
    "the cone's last sliver": (SPOT, (2.45, 0.0, 0), (0, 0, 1), (0, 0, -1), 60.0, False),
    # A tilted light, its axis its normal: the cone's rim crosses the triangles obliquely.
    "tilted spot": (_quad((1.0, 0.6), (0.2, 0.1, 1.0), _unit((0.3, 0.2, -1))), (0.6, 0.1, 0),
                    (0, 0, 1), _unit((0.3, 0.2, -1)), 70.0, False),
    # A 3 x 3 light 1 above: the 50-degree cone of the point below lies wholly inside it.
    "whole cone inside": (_quad((3, 3), (0.3, 0, 1), _unit((0.2, 0.1, -1))), (0.1, 0.2, 0),
                          (0, 0, 1), (0, 0, -1), 50.0, False),
    "two-sided, from the back": (_quad((3, 3), (0.3, 0, 1), _unit((0.2, 0.1, -1))),
                                 (0.3, 0, 2), (0, 0, -1), (0, 0, -1), 50.0, True),
}


@pytest.mark.parametrize("name", list(SPOT_CASES))
def test_spot_irradiance_is_the_part_of_each_point_s_cone(name):
    """A spot's cone belongs to each point of the light: polygon_irradiance's closed form
    (the light clipped to the cone as seen from p, its rim integrated exactly) against the
    numerical integral of cos cos / r^2 [the light point's cone holds p]."""
    (pos, tri), p, n, axis, angle, two = SPOT_CASES[name]
    p, n = np.array([p], float), np.array([n], float)
    got = polygon_irradiance(p, n, pos, tri, 2.0, two, np.array(axis, float), angle)[0]
    want = brute_force(p[0], n[0], pos, tri, 2.0, two, 1500, axis, angle)
    full = polygon_irradiance(p, n, pos, tri, 2.0, two)[0]
    assert 0 < want <= full * (1 + 1e-6)
    # The midpoint rule's error where the rim cuts the light: ~1e-5 of the light's whole
    # irradiance at N = 1500 (measured).
    assert got == pytest.approx(want, rel=1e-5, abs=1e-4 * full), (got, want, full)
    if "edge" in name:
        assert want < 0.8 * full  # a real partial cone
    # Beyond every point's cone: nothing.
    assert polygon_irradiance(np.array([[2.6, 0, 0]]), np.array([[0, 0, 1.0]]), *SPOT, 1.0,
                              False, np.array([0, 0, -1.0]), 60.0)[0] == 0.0


def test_closed_form_square_and_symmetries():
    # A square of side 2a at height h centred over the point, parallel: 4 corner rectangles,
    # E = 4 L X / sqrt(1 + X^2) atan(X / sqrt(1 + X^2)), X = a / h.
    for a, h in ((1.0, 1.0), (0.5, 2.0), (3.0, 0.5)):
        pos, tri = _quad((2 * a, 2 * a), (0, 0, h))
        X = a / h
        exact = 4 * X / np.sqrt(1 + X * X) * np.arctan(X / np.sqrt(1 + X * X))
        got = polygon_irradiance(np.zeros((1, 3)), np.array([[0.0, 0, 1]]), pos, tri)[0]
        assert got == pytest.approx(exact, rel=1e-12)
    # A huge light fills the hemisphere: E -> pi L.
    pos, tri = _quad((1e4, 1e4), (0, 0, 1))
    assert polygon_irradiance(np.zeros((1, 3)), np.array([[0.0, 0, 1]]), pos, tri, 2.0)[0] \
        == pytest.approx(2 * np.pi, rel=1e-3)
    # Linear in the radiance; the winding of the triangles does not matter for its side.
    pos, tri = _quad()
    pts = np.array([[0.0, 0, 0], [0.5, 0.5, -1]])
    nrm = np.array([[0.0, 0, 1], [0, 0, 1]])
    e1 = polygon_irradiance(pts, nrm, pos, tri)
    np.testing.assert_allclose(polygon_irradiance(pts, nrm, pos, tri, 3.5), 3.5 * e1)


def test_omni_box_below_is_its_bottom_face():
    g = build("box", center=[0, 0, 3])  # z in [2.5, 3.5]: from below only the bottom shows
    bottom = _quad((1, 1), (0, 0, 2.5), (0, 0, -1))
    p, n = np.zeros((1, 3)), np.array([[0.0, 0, 1]])
    assert polygon_irradiance(p, n, g.positions, g.triangles)[0] == pytest.approx(
        polygon_irradiance(p, n, *bottom)[0], rel=1e-12)


def test_one_sided_back_and_below_horizon_give_zero():
    pos, tri = _quad()  # faces down at z = 1
    pts = np.array([[0.0, 0, 2], [0, 0, 0], [0, 0, 0], [5, 0, 1]])
    nrm = np.array([[0.0, 0, -1], [0, 0, -1], [1, 0, 0], [-1, 0, 0]])
    e = polygon_irradiance(pts, nrm, pos, tri)
    # From behind (one-sided) | facing away | exactly half the hemisphere cuts the light
    # in two | in the light's own plane (seen edge-on).
    assert e[0] == 0.0 and e[1] == 0.0 and e[3] == 0.0
    left = polygon_irradiance(pts[2:3], np.array([[-1.0, 0, 0]]), pos, tri)
    full = polygon_irradiance(pts[2:3], np.array([[0.0, 0, 1]]), pos, tri)
    assert e[2] == pytest.approx(left[0], rel=1e-12) and e[2] > 0
    # Two-sided: the back side gives what the front side gives to the mirror point.
    back = polygon_irradiance(pts[:1], nrm[:1], pos, tri, two_sided=True)
    assert back[0] == pytest.approx(full[0], rel=1e-12)


def test_reinhard_exact_values():
    np.testing.assert_array_equal(reinhard(np.array([0.0, 1.0, 3.0, -2.0])),
                                  [0.0, 0.5, 0.75, 0.0])
    assert reinhard(1.0, exposure=2.0) == pytest.approx(2 / 3, abs=1e-15)
    assert reinhard(0.25, exposure=4.0) == 0.5
    big = reinhard(np.array([1e6, 1e300]))
    assert (big <= 1).all() and (big > 0.999).all()


def test_srgb8_exact_values():
    lin = np.array([0.0, 1.0, 0.5, 0.18, 0.0031308, 0.001, 0.2140, 0.2159, -0.5, 2.0])
    # 0.5 -> 255 * 0.73535 = 187.52 -> 188; 0.18 -> 117.65 -> 118; the linear segment
    # 12.92 c up to 0.0031308 (-> 10.31) and 0.001 -> 3.29 -> 3; 0.2140 -> 127.49 -> 127,
    # 0.2159 -> 128.01 -> 128; clipped below 0 and above 1.
    np.testing.assert_array_equal(to_srgb8(lin), [0, 255, 188, 118, 10, 3, 127, 128, 0, 255])
    assert to_srgb8(np.array([0.5])).dtype == np.uint8
    assert to_srgb8(reinhard(np.array([1.0])))[0] == 188
    # Monotone.
    ramp = to_srgb8(np.linspace(0, 1, 4096))
    assert (np.diff(ramp.astype(int)) >= 0).all() and ramp[0] == 0 and ramp[-1] == 255
