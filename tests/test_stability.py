"""The stability sweeps (softocc.validation): every method against an independent truth
where it breaks.  Bounds are the measured errors (docs/stability.md) with a margin; where
a method is not valid the tests assert what it documentedly does there.  Two bugs these
sweeps found are fixed and guarded here: the double clip of a light straddling the
receiver's plane, and the loss of lights in a scene far from the world origin."""

from __future__ import annotations

import os

import numpy as np
import pytest

from softocc.sampling import sample
from softocc.scene import Scene
from softocc.validation import runs, scenes, sweeps

try:
    import embreex  # noqa: F401

    HAVE_EMBREE = True
except ImportError:  # the [ray] extra is part of the test extras; CI must have it
    if os.environ.get("CI") == "true":
        raise
    HAVE_EMBREE = False
needs_embree = pytest.mark.skipif(not HAVE_EMBREE, reason="embreex (softocc[ray]) missing")

HQ8 = {"label": "hq R=8", "method": "hq", "resolution": 8}
HQ32 = {"label": "hq R=32", "method": "hq", "resolution": 32}
LQ = {"label": "lq R=256", "method": "lq", "resolution": 256}
LQ5 = {"label": "lq5 R=32", "method": "lq5", "resolution": 32}
W32 = {"label": "hq R=32 weighted", "method": "hq", "resolution": 32, "estimator": "weighted"}
AUTO = {"label": "hq auto", "method": "hq", "resolution": "auto", "tolerance": 1e-2}
RATIO = [HQ8, HQ32, LQ, LQ5]
ALL = runs.available_configs([*RATIO, W32, AUTO])
assert W32 in ALL and AUTO in ALL  # every configuration is one sample() accepts
HAVE_AUTO = AUTO in ALL


def run(sweep: object, config: dict) -> object:
    r = runs.run_sweep(sweep, config)
    assert r.nonfinite.sum() == 0 and np.isfinite(r.E).all(), config["label"]
    return r


# ---------------------------------------------------------------------------------------
# The truths themselves.


def test_parallel_truth_is_lambert_without_occluders_and_zero_when_covered():
    p = np.array([[0.1, -0.2, 0.0], [0.3, 0.0, 0.0]])
    n = np.tile([0.0, 0.0, 1.0], (2, 1))
    light = scenes.quad_light((1, 1), (0, 0, 2))
    exact = scenes.lambert(p, n, light)
    rect = (-0.5, 0.5, -0.5, 0.5, 2.0)
    assert np.allclose(scenes.parallel_truth(p, n, rect, []), exact, rtol=1e-12)
    assert np.array_equal(scenes.parallel_truth(p, n, rect, [(-9, 9, -9, 9, 1.0)]), [0.0, 0.0])
    # Two overlapping occluders: inclusion-exclusion equals the union's shadow.
    both = scenes.parallel_truth(p, n, rect, [(-2, 0.0, -2, 2, 1.0), (-1, 0.05, -2, 2, 1.0)])
    union = scenes.parallel_truth(p, n, rect, [(-2, 0.05, -2, 2, 1.0)])
    assert np.allclose(both, union, rtol=1e-12) and (union < exact).all()


@needs_embree
def test_parallel_truth_agrees_with_the_ray_traced_reference():
    scn, fn = sweeps._half_plane_scene(0.5, 0.25, 2)
    probe = scn.objects[0]
    exact, _ = fn(scn, np.asarray(probe.positions), np.asarray(probe.normals))
    ref, err = scenes.embree_truth(scn, np.asarray(probe.positions), np.asarray(probe.normals),
                               samples=4096)
    assert 0.2 < (exact / scenes.lambert(probe.positions, probe.normals, scn.lights[0])).min()
    assert (np.abs(ref - exact) < 5 * err + 2e-3 * exact).all(), (ref, exact, err)


@needs_embree
def test_lambert_clipped_equals_rays_for_a_light_cutting_through_the_floor():
    # The floor hides exactly the part of the light below the receivers' plane.
    case = sweeps.cut_sweep([0.2], 1).cases[0]
    ref, err = scenes.embree_truth(case.scenes[0], case.points,
                               np.asarray(case.scenes[0].objects[case.probe].normals), 4096)
    assert (np.abs(ref - case.truth[0]) < 5 * err + 2e-3 * case.truth[0]).all()


# ---------------------------------------------------------------------------------------
# No NaN or inf, anywhere.


@pytest.mark.slow
def test_no_nan_or_inf_in_any_sweep_or_method():
    configs = runs.available_configs([*runs.QUICK_CONFIGS, W32, AUTO])
    for sw in sweeps.sweeps(quick=True):
        if sw.key == "contact" and not HAVE_EMBREE:
            continue
        for c in configs:
            r = run(sw, c)
            assert np.isfinite(r.error).all() and np.isfinite(r.jitter).all(), (sw.key, c)
            assert (r.unoccluded >= r.counts).all() and (r.counts >= 0).all()


# ---------------------------------------------------------------------------------------
# Light leaving lq's cone (C = 30: half angle 75 degrees; the light's radius ~5 degrees).


@pytest.fixture(scope="module")
def cone():
    return sweeps.cone_sweep([30.0, 45.0, 70.0, 84.0], 1)


def test_cone_ratio_estimator_is_exact_inside_and_lq_gives_zero_outside(cone):
    for c in RATIO:
        r = run(cone, c)
        inside = np.array([case.x <= 70 for case in cone.cases])
        # No occluder: counts == unoccluded, so the ratio estimator is Lambert exactly.
        assert (r.error[inside] < 1e-9).all(), c["label"]
        if c["method"] == "lq":
            # Outside the 180 - C cone lq counts nothing: irradiance 0, and a warning.
            assert (r.unoccluded[~inside] == 0).all() and (r.E[~inside] == 0).all()
            for warned, i in zip(r.warned, inside, strict=True):
                assert i == (not any("outside lq's 150-degree view" in m for m in warned))
        else:
            assert r.error[~inside].max() < 1e-9 and r.missed.max() == 0, c["label"]


def test_cone_lq5_falls_back_to_hq_between_its_cameras(cone):
    r = run(cone, LQ5)
    at = {case.x: i for i, case in enumerate(cone.cases)}
    # At 45 degrees no 90-degree camera holds the whole light: every probe goes to hq,
    # whose fitted frustum the light fills (30 x 30 of 32 x 32 pixels); at 30 degrees
    # the front camera counts it in a few of its own pixels.
    assert r.fallbacks[at[45.0]] == len(cone.cases[0].points) and r.fallbacks[at[30.0]] == 0
    assert (r.unoccluded[at[45.0]] > 500).all() and (r.unoccluded[at[30.0]] < 50).all()
    assert r.error.max() < 1e-9


def test_cone_weighted_estimator_error_bounded_at_r32(cone):
    r = run(cone, W32)
    assert r.error.max() < 0.06 and r.missed.max() == 0  # measured 0.035
    assert r.error.min() > 1e-4  # pixel quantised: not the analytic value


def test_cone_light_straddling_the_horizon_ratio_estimator():
    r = run(sweeps.cone_sweep([88.0], 1), HQ32)
    assert r.error.max() < 1e-9  # 0.06 before the horizon quad (0.15 with 25 probes)


# ---------------------------------------------------------------------------------------
# Grazing, a light touching or cutting through the receiver.


def test_grazing_light_is_exact_until_culled_or_a_sub_pixel_sliver():
    sw = sweeps.grazing_sweep([1.0, 0.1, 0.03], 1)
    r8, r32 = run(sw, HQ8), run(sw, HQ32)
    assert r8.error[0] < 1e-9 and r32.error[:2].max() < 1e-9
    # At 0.1 below the light's plane the edge-on light is thinner than one of R = 8's
    # rows: no fragment, irradiance 0 (R = 32 still sees a sliver, and is exact).
    assert r8.missed[1] == 1.0 and (r8.E[1] == 0).all() and (r32.unoccluded[1] > 0).all()
    # Within C / 2 of the light's plane stage 3 culls the receivers: E = 0, truth > 0.
    for c in RATIO:
        r = run(sw, c)
        assert r.culls[2] == 1.0 and (r.E[2] == 0).all(), c["label"]
    assert (sw.cases[2].truth > 0).all()


def test_light_cutting_through_the_receiver():
    sw = sweeps.cut_sweep([0.6, 0.2, -0.1, -1.0], 1)
    assert (sw.cases[2].truth > 0).all() and (sw.cases[3].truth == 0).all()
    for c in RATIO:
        r = run(sw, c)
        # Straddling the receivers' plane, even with its centre under it, the light is
        # queried, its lower part hidden from both counts by the horizon quad and clipped
        # by Lambert's formula: exact (before: 7 % low at 0.2, skipped at -0.1); wholly
        # under the plane it gives nothing (E = 0, the truth).
        assert r.error.max() < 1e-9, c["label"]
        assert r.skips[:3].max() == 0 and (r.E[3] == 0).all()


def test_light_lowered_onto_the_receiver():
    sw = sweeps.touch_sweep([0.3, 0.01, 1e-5], 1)
    r = run(sw, HQ32)
    # The ratio estimator weighs the shadowed strip by area, not by cos^2 / r^2: at
    # h = 0.3 it overstates the shadow (measured 0.056 with 25 probes).
    assert 0.02 < r.error[0] < 0.1
    # At 0.01 the light's corners leave the widest view (clamped); the rest is right.
    assert r.clamped[1] == len(sw.cases[1].points) and r.error[1] < 0.06
    # Nearer than the near plane (1e-4 x the scene diagonal) the light is clipped away.
    assert r.missed[2] == 1.0 and (r.E[2] == 0).all()
    if HAVE_AUTO:
        # resolution="auto" knows it without drawing (no occluder in the frustum).
        ra = run(sw, AUTO)
        assert ra.error[2] < 1e-6


# ---------------------------------------------------------------------------------------
# Occluders coplanar with or touching the receiver.


def test_occluder_inside_the_near_plane_epsilon_casts_no_shadow():
    sw = sweeps.plate_gap_sweep([1e-6, 1e-4, 1e-3], 1)
    assert (np.array([c.truth for c in sw.cases]) == 0).all()  # full shadow, exactly
    for c in RATIO:
        r = run(sw, c)
        # Nearer than the offset eye plus the near plane (~2.7e-4 here): not drawn, so
        # the probes are fully lit although the truth is full shadow.
        for i in range(2):
            assert np.allclose(r.E[i], sw.cases[i].unshadowed, rtol=1e-12), (c, i)
        # Beyond it: exactly dark.
        assert (r.E[2] == 0).all() and (r.counts[2] == 0).all()


def test_coplanar_occluder_casts_no_shadow():
    # A plate in the receivers' own plane (a depth tie): below the offset eye, not drawn.
    base = sweeps.plate_gap_sweep([1e-3], 1).cases[0].scenes[0]
    probe, light = base.objects[0], base.lights[0]
    scn = Scene((probe, scenes.plate("plate", (1, 1), (0, 0, 0))), (light,))
    for c in RATIO:
        r = sample(scn, mode="global", **runs.kwargs(c))
        rows = r.object_vertices[0]
        assert (r.counts[rows] == r.unoccluded[rows]).all() and (r.unoccluded[rows] > 0).all()
        assert np.allclose(r.irradiance[rows, :, 0].sum(axis=1),
                           scenes.lambert(probe.positions, probe.normals, light), rtol=1e-12)


@needs_embree
def test_contact_shadow_at_the_foot_of_a_box():
    sw = sweeps.contact_sweep([0.03, 1e-3, 1e-4], 1, samples=1024)
    r = run(sw, HQ32)
    assert r.error.max() < 0.03 and r.missed.max() == 0  # measured 0.008
    assert run(sw, HQ8).error.max() < 0.06  # measured 0.033


# ---------------------------------------------------------------------------------------
# Sub-pixel lights, scene scale, far from the origin, thin occluders.


def test_sub_pixel_light_counts_are_zero_or_one_for_lq_and_full_for_hq():
    sw = sweeps.subpixel_sweep([0.03, 0.01, 0.003], 2)
    lq = run(sw, LQ)
    assert lq.unoccluded.max() <= 1 and (lq.counts <= lq.unoccluded).all()
    un = np.array([c.unshadowed for c in sw.cases])
    vis = np.where(un > 0, lq.E / un, 0.0)
    assert np.isin(np.round(vis, 12), [0.0, 1.0]).all()  # visibility quantised to 0 / 1
    assert lq.error.max() > 0.3  # that is no estimate of a ~1/2-visible light
    hq = run(sw, HQ8)
    # hq fits its frustum to the light: it fills all 8 x 8 pixels at any size.
    assert (hq.unoccluded == 64).all()
    assert hq.error.max() < 0.07  # measured 0.037: about 1/2 of a column of 8 pixels


def test_scene_scale_changes_nothing():
    sw = sweeps.scale_sweep([1e-3, 1.0, 1e4], 1)
    for c in [HQ8, W32]:
        r = run(sw, c)
        rel = r.E[:, 0] / np.array([case.truth[0] for case in sw.cases])
        assert np.allclose(rel, rel[1], rtol=1e-5, atol=0), c["label"]
        assert r.error.max() < 0.05  # measured 0.021 (hq R=8), 0.004 (weighted R=32)


def test_scene_far_from_the_origin_is_fine_up_to_100_times_its_size():
    sw = sweeps.offset_sweep([0.0, 10.0, 100.0], 2)
    r = run(sw, HQ8)
    assert (r.unoccluded == 64).all()
    assert np.allclose(r.E[1:], r.E[:1], rtol=1e-6)


def test_scene_1e4_from_the_origin_keeps_the_light():
    # Meshes relative to the scene's centre and a far plane at twice the light's depth:
    # 0 of 64 fragments at some probes before.
    r = run(sweeps.offset_sweep([1e4, 1e5], 2), HQ8)
    assert (r.unoccluded == 64).all()
    assert np.allclose(r.E, run(sweeps.offset_sweep([0.0], 2), HQ8).E[0], rtol=1e-6)


def test_thin_occluder_error_is_bounded_by_pixel_quantisation():
    sw = sweeps.thin_sweep([0.05, 0.003], 2)
    r8, r32 = run(sw, HQ8), run(sw, HQ32)
    assert r8.error.max() < 0.1 and r32.error.max() < 0.03  # measured 0.05, 0.01
    assert (r8.missed == 0).all() and (r32.missed == 0).all()
    # Hit or miss: at R = 8 the 0.05 strip's shadow (0.1 of the light) covers a whole
    # column of 8 pixels for some probes and none for others.
    assert r8.jitter[0] > 0.02


# ---------------------------------------------------------------------------------------
# Flicker: tiny light and camera moves.


@pytest.mark.parametrize("moving", ["light", "occluder"])
def test_tiny_moves_change_counts_in_whole_pixels(moving):
    sw = sweeps.flicker_sweep([1e-3, 0.03], 4, 2, moving=moving)
    case = sw.cases[0]
    r = run(sw, HQ32)
    # mean |dE - dE_true| / E_unshadowed; measured 0.002 (light), 0.004 (occluder)
    assert r.error[0] < 0.01
    same = np.diff(r.counts[0], axis=0) == 0
    assert (np.diff(case.truth, axis=0) != 0).all()  # the truth changes every frame
    assert same.mean() > 0.5  # but most probes keep their counts from frame to frame
    assert r.jitter[0] > 2  # and the rest pop by a whole column: rms dE >> the true one
    # A step of about a pixel (1/32 of the light) moves as much as the truth (0.96, 0.99).
    assert 0.7 < r.jitter[1] < 1.3
    r8 = run(sw, HQ8)
    assert r8.jitter[0] < 0.5  # R = 8 barely moves: |dE| ~ 0-4% of the true change


def test_camera_moves_do_not_change_vertex_lighting():
    worst = runs.camera_flicker(ALL, steps=2)
    assert worst == {c["label"]: 0.0 for c in ALL}


def test_available_configs_keeps_only_what_sample_accepts():
    bogus = {"label": "x", "method": "hq", "no_such_keyword": 1}
    assert runs.available_configs([HQ8, bogus]) == [HQ8]
