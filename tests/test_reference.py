"""The ray-traced reference (softocc.reference, Embree) against exact cases."""

import os

import numpy as np
import pytest

from softocc.lighting import polygon_irradiance

from .stages import box, plane, quad_light, scene

try:
    import embreex  # noqa: F401

    from softocc.reference import reference
except ImportError:  # the [ray] extra is part of the test extras; CI must have it
    if os.environ.get("CI") == "true":
        raise
    pytest.skip("embreex (softocc[ray]) is not installed", allow_module_level=True)

P = np.array([[0.0, 0.0, 0.0]])
N = np.array([[0.0, 0.0, 1.0]])


def light_scene(occluders=()):
    floor = plane("floor", (4, 4))
    light = quad_light("light", size=(1.0, 1.0), center=(0.0, 0.0, 2.0))
    return scene([floor, *occluders], [light])


def test_unoccluded_light_visibility_one_and_irradiance_lambert():
    scn = light_scene()
    ref = reference(scn, P, N, samples=1024, passes=4)
    assert ref.visibility[0, 0] == 1.0  # every sample in front and unblocked
    light = scn.lights[0]
    exact = polygon_irradiance(P, N, light.positions, light.triangles, light.intensity)[0]
    err = abs(ref.irradiance[0, 0, 0] - exact)
    # Stratified samples: the error is within a few of the reference's own standard errors.
    assert err < max(4 * ref.irradiance_stderr[0, 0, 0], 1e-3 * exact), (err, exact)
    assert ref.irradiance_stderr[0, 0, 0] < 2e-3 * exact


def test_half_covered_light():
    # An occluder covering x < 0 halfway up hides exactly the half x < 0 of the light from
    # the point below its centre: area-uniform visibility 1/2, irradiance 1/2 by symmetry.
    sheet = plane("sheet", (2.0, 4.0), center=(-1.0, 0.0, 1.0))
    scn = light_scene([sheet])
    ref = reference(scn, P, N, samples=4096, passes=4)
    assert abs(ref.visibility[0, 0] - 0.5) < 0.01
    light = scn.lights[0]
    exact = polygon_irradiance(P, N, light.positions, light.triangles, light.intensity)[0]
    assert abs(ref.irradiance[0, 0, 0] - exact / 2) < 0.01 * exact


def test_noise_falls_with_samples_and_passes_are_independent():
    sheet = plane("sheet", (2.0, 4.0), center=(-1.3, 0.0, 1.0))
    scn = light_scene([sheet])
    pts = np.array([[0.1, 0.2, 0.0], [-0.3, 0.4, 0.0]])
    nrm = np.repeat(N, 2, axis=0)
    few = reference(scn, pts, nrm, samples=64, passes=6, seed=1)
    many = reference(scn, pts, nrm, samples=4096, passes=6, seed=1)
    assert (many.irradiance_stderr[..., 0] < few.irradiance_stderr[..., 0]).all()
    again = reference(scn, pts, nrm, samples=64, passes=6, seed=1)
    assert np.array_equal(again.irradiance, few.irradiance)  # seeded: reproducible
    assert (few.visibility >= 0).all() and (few.visibility <= 1).all()


def test_light_behind_the_receiver_contributes_nothing():
    scn = light_scene()
    ref = reference(scn, P, -N, samples=256, passes=2)
    assert ref.visibility[0, 0] == 0.0 and ref.irradiance[0, 0, 0] == 0.0


def test_threads_and_chunks_do_not_change_the_reference():
    scn = light_scene([box("b", (0.5, 0.5, 0.5), center=(0.2, 0, 1))])
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-1, 1, (37, 2)), np.zeros(37)])
    nrm = np.tile([0.0, 0.0, 1.0], (37, 1))
    one = reference(scn, pts, nrm, samples=256, passes=2, seed=3, threads=1, chunk=37)
    two = reference(scn, pts, nrm, samples=256, passes=2, seed=3, threads=2, chunk=5)
    np.testing.assert_array_equal(one.visibility, two.visibility)
    np.testing.assert_array_equal(one.irradiance, two.irradiance)
    assert one.visibility.min() < 0.5 < one.visibility.max()  # shadowed and lit vertices


def test_spot_light_emits_only_into_its_cone():
    """A 60-degree spot 2 above the floor: a vertex straight below gets Lambert's full
    irradiance, one 45 degrees off its axis none (every light sample's cone misses it)."""
    light = quad_light("spot", size=(0.2, 0.2), center=(0.0, 0.0, 2.0), kind="spot",
                       angle=60.0)
    scn = scene([plane("floor", (8, 8))], [light])
    pts = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    nrm = np.tile([0.0, 0.0, 1.0], (2, 1))
    ref = reference(scn, pts, nrm, samples=1024, passes=2)
    exact = polygon_irradiance(pts[:1], nrm[:1], light.positions, light.triangles,
                               light.intensity)[0]
    assert ref.irradiance[0, 0, 0] == pytest.approx(exact, rel=1e-3)
    assert ref.irradiance[1, 0, 0] == 0.0 and ref.visibility[1, 0] == 0.0


def test_a_spot_s_cone_belongs_to_each_light_point():
    """1.2 off the axis of that spot the cone of the light's centre (rim at 2 tan 30 =
    1.15) misses the vertex, those of the points nearer it (rims up to 1.25) hold it: the
    reference sees part of the light, as much as the analytic partial cone."""
    light = quad_light("spot", size=(0.2, 0.2), center=(0.0, 0.0, 2.0), kind="spot",
                       angle=60.0)
    scn = scene([plane("floor", (8, 8))], [light])
    pts, nrm = np.array([[1.2, 0.0, 0.0]]), N
    ref = reference(scn, pts, nrm, samples=4096, passes=4)
    exact = polygon_irradiance(pts, nrm, light.positions, light.triangles, light.intensity,
                               False, light.normal, light.angle)[0]
    full = polygon_irradiance(pts, nrm, light.positions, light.triangles, light.intensity)[0]
    assert 0.1 * full < exact < 0.9 * full
    assert abs(ref.irradiance[0, 0, 0] - exact) < max(4 * ref.irradiance_stderr[0, 0, 0],
                                                      2e-3 * exact)
    assert 0 < ref.visibility[0, 0] == 1.0  # what the cone lets through is unoccluded


def test_a_vertex_at_the_foot_of_a_wall_is_not_occluded_by_the_wall():
    # A floor vertex on the line where a wall meets the floor, the light wholly on the
    # wall's room side: no ray toward the light crosses the wall, so the visibility is 1
    # and the irradiance Lambert's.  The wall's plane holds the vertex (moved off the
    # floor along its normal only), which Embree would report as a hit at t = 0.
    wall = plane("wall", (4.0, 4.0), center=(-0.6, 0.0, 2.0), normal=(1.0, 0.0, 0.0))
    scn = light_scene([wall])
    p = np.array([[-0.6, 0.0, 0.0]])
    ref = reference(scn, p, N, samples=1024, passes=2)
    assert ref.visibility[0, 0] == 1.0
    light = scn.lights[0]
    exact = polygon_irradiance(p, N, light.positions, light.triangles, light.intensity)[0]
    assert abs(ref.irradiance[0, 0, 0] - exact) < 1e-2 * exact
