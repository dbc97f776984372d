"""sample()'s estimators (ratio, weighted, weighted_ratio) against analytic cases, and
resolution="auto": the per-job resolutions it picks, the pairs it decides without
drawing, and equality with fixed-resolution runs where it draws."""

from __future__ import annotations

import importlib.util
import os
import warnings

import numpy as np
import pytest

from softocc.auto import AUTO_LEVELS, AUTO_MODEL, AUTO_PILOT, auto_resolution
from softocc.sampling import sample
from tests.stages import box, plane, quad_light, row, scene


def half_covered(R_light: float = 1.0):  # noqa: ANN201
    """A receiver vertex at the origin under a 2 x 2 light at height 2; a slab at height 1
    covers x > 0, and its edge plane x = 0 holds the vertex: exactly half of the light is
    hidden, so the shadowed irradiance is half the unshadowed one (by symmetry)."""
    floor = plane("floor", (0.2, 0.2), subdivisions=2)
    slab = box("slab", (3, 6, 0.05), center=(1.5, 0, 1.0))
    return scene([floor, slab], [quad_light("light", (2, 2), center=(0, 0, 2),
                                            intensity=R_light)])


@pytest.mark.parametrize("estimator", ["ratio", "weighted_ratio"])
def test_a_half_covered_light_gives_half_the_irradiance(estimator: str) -> None:
    scn = half_covered()
    r = sample(scn, resolution=16, estimator=estimator)
    i = row(r, (0, 0, 0))
    assert r.counts[i, 0] * 2 == r.unoccluded[i, 0] > 0
    np.testing.assert_allclose(r.irradiance[i, 0], 0.5 * r.unshadowed[i, 0], rtol=1e-6)


def test_the_weighted_estimator_converges_to_the_analytic_values() -> None:
    """Pure weighted queries: L x the summed solid angle x cosine of the visible light
    pixels; against Lambert's formula (unshadowed) and half of it (half covered)."""
    scn = half_covered(R_light=3.0)
    errors = []
    for R in (8, 32, 128):
        r = sample(scn, resolution=R, estimator="weighted")
        i = row(r, (0, 0, 0))
        exact = r.unshadowed[i, 0, 0]
        assert r.weighted_unoccluded[i, 0] * 3.0 == pytest.approx(r.irradiance[i, 0, 0] * 2,
                                                                   rel=0.02)
        errors.append(abs(r.irradiance[i, 0, 0] - exact / 2) / (exact / 2))
    assert errors[2] < errors[1] < errors[0] and errors[2] < 2e-3, errors


def test_weighted_ratio_of_an_unoccluded_vertex_is_the_analytic_irradiance() -> None:
    floor = plane("floor", (3, 3), subdivisions=3)
    scn = scene([floor], [quad_light("light", (1, 1), center=(0.4, 0, 2),
                                     normal=(-0.3, 0, -1))])
    r = sample(scn, resolution=8, estimator="weighted_ratio")
    lit = r.unshadowed[:, 0, 0] > 0
    assert lit.sum() == 16
    np.testing.assert_allclose(r.irradiance[lit], r.unshadowed[lit], rtol=1e-12)
    np.testing.assert_array_equal(r.weighted[lit], r.weighted_unoccluded[lit])
    assert (r.weighted[lit] > 0).all() and r.estimator == "weighted_ratio"


def spot_edge(occluded: bool = False):  # noqa: ANN201
    """scenes/spot.toml's light (0.4 x 0.4, 60-degree cone) 2 above a floor row along x
    through the light's axis, vertices 0.1 apart from 0 to 1.6 off the axis, across the
    partial cones (the light's points' rims meet the floor from 0.95 to 1.35).  ``occluded``: a
    slab at height 1 covering y > 0, whose edge plane y = 0 holds every vertex: half of
    what reaches them is hidden (the scene is symmetric about that plane)."""
    floor = plane("floor", (1.6, 0.2), center=(0.8, 0, 0), subdivisions=(16, 2))
    slab = [box("slab", (3, 3, 0.05), center=(0.8, 1.5, 1.0))] if occluded else []
    return scene([floor, *slab], [quad_light("spot", (0.4, 0.4), center=(0, 0, 2), kind="spot",
                                             angle=60.0, intensity=40.0)])


def cone_integral(p: np.ndarray, light, N: int = 1200) -> float:  # noqa: ANN001
    """Independent truth for an upward-facing point p below a downward quad spot: L * the
    midpoint rule on N x N cells of cos_r cos_l / r^2 [the light point's cone holds p]."""
    lo, hi = light.positions.min(axis=0), light.positions.max(axis=0)
    c = (np.arange(N) + 0.5) / N
    x, y = lo[0] + c[:, None] * (hi[0] - lo[0]), lo[1] + c[None] * (hi[1] - lo[1])
    dx, dy, dz = x - p[0], y - p[1], hi[2] - p[2]
    r2 = dx * dx + dy * dy + dz * dz
    inside = dz / np.sqrt(r2) >= np.cos(np.radians(light.angle) / 2)
    cell = (hi[0] - lo[0]) * (hi[1] - lo[1]) / N ** 2
    return float(light.intensity * (dz * dz / r2 ** 2 * inside).sum() * cell)


def test_a_spot_lights_each_vertex_by_the_part_of_each_point_s_cone() -> None:
    """Near the cone's edge the irradiance is the light's part whose points' cones hold the
    vertex (not all or nothing by the light's centre): unshadowed, ratio and
    weighted_ratio equal the analytic partial cone, weighted converges to it."""
    scn = spot_edge()
    light = scn.lights[0]
    r = sample(scn, resolution=64, estimator="weighted_ratio")
    w = sample(scn, resolution=128, estimator="weighted")
    rows = np.flatnonzero(r.positions[:, 1] == 0)
    truth = np.array([cone_integral(r.positions[i], light) for i in rows])
    partial = (truth > 0) & (truth < 0.9 * cone_integral(np.zeros(3), light))
    assert partial.sum() >= 3 and (truth == 0).sum() >= 2
    np.testing.assert_allclose(r.unshadowed[rows, 0, 0], truth, rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(r.irradiance[rows, 0, 0], truth, rtol=2e-4, atol=1e-6)
    # The light's pixels cut by the cone's rim: O(1/R) of the light's irradiance.
    np.testing.assert_allclose(w.irradiance[rows, 0, 0], truth, rtol=0.02,
                               atol=0.02 * truth.max())
    # Vertices beyond every point's cone run no query.
    far = r.unshadowed[:, 0, 0] == 0
    assert far.any() and (r.pair_resolution[far] == 0).all()


@pytest.mark.parametrize("estimator", ["ratio", "weighted_ratio"])
def test_a_half_covered_partial_cone_gives_half(estimator: str) -> None:
    scn = spot_edge(occluded=True)
    r = sample(scn, resolution=32, estimator=estimator, receivers=["floor"])
    lit = (r.unshadowed[:, 0, 0] > 0) & (r.positions[:, 1] == 0)
    assert (r.pair_resolution[lit] == 32).all() and lit.sum() >= 5
    np.testing.assert_allclose(r.irradiance[lit], 0.5 * r.unshadowed[lit], rtol=1e-6)


def test_auto_resolution_model() -> None:
    pen = np.asarray(AUTO_MODEL["weighted_ratio"]["penumbra"])
    e = np.full(50, 2.0)
    for tol in (3e-2, 1e-2, 3e-3):
        # Equal penumbra jobs: the smallest level whose modelled error meets the tolerance.
        R, err = auto_resolution(e, np.ones(50, bool), tol * e.sum(), "weighted_ratio")
        want = AUTO_LEVELS[int(np.argmax(pen <= tol))]
        assert set(R) == {want} and err <= tol * e.sum()
    rng = np.random.default_rng(0)
    e = rng.lognormal(0, 1.5, 300)
    penumbra = rng.random(300) < 0.3
    R, err = auto_resolution(e, penumbra, 1e-3 * e.sum(), "weighted_ratio")
    assert set(R) <= set(AUTO_LEVELS) and err <= 1e-3 * e.sum()
    # Within a class, brighter jobs get no fewer pixels; penumbra jobs more than clean ones.
    for cls in (penumbra, ~penumbra):
        order = np.argsort(e[cls])
        assert (np.diff(R[cls][order]) >= 0).all()
    assert R[penumbra].mean() > R[~penumbra].mean() and R[penumbra].max() > AUTO_PILOT
    tighter, _ = auto_resolution(e, penumbra, 3e-4 * e.sum(), "weighted_ratio")
    assert (tighter >= R).all()
    # A budget the pilot meets draws nothing again; one no level meets gives each job its
    # least modelled error, and says so.
    R, err = auto_resolution(e, penumbra, 1.0 * e.sum(), "weighted_ratio")
    assert (R == AUTO_PILOT).all()
    # ratio's penumbra error stops falling (its footprint bias): out of reach, the
    # cheapest choice within 1 % of the least modelled error, no penumbra job beyond the
    # first level of its floor.
    ratio = {k: np.asarray(v) for k, v in AUTO_MODEL["ratio"].items()}
    least = (e * np.where(penumbra, ratio["penumbra"].min(), ratio["clean"].min())).sum()
    R, err = auto_resolution(e, penumbra, 1e-7 * e.sum(), "ratio")
    assert least <= err <= 1.01 * least * (1 + 1e-9)
    assert R[penumbra].max() == AUTO_LEVELS[int(np.argmin(ratio["penumbra"]))]
    assert list(auto_resolution(np.zeros(3), np.ones(3, bool), 0.0, "ratio")[0]) == \
        [AUTO_PILOT] * 3
    # The model's tables: one value per level, no level credited with less error than a
    # higher one.
    for est in AUTO_MODEL.values():
        for table in est.values():
            assert len(table) == len(AUTO_LEVELS) and (np.diff(table) <= 0).all()


def test_auto_draws_like_fixed_runs_and_decides_free_pairs_without_drawing() -> None:
    floor = plane("floor", (6, 6), subdivisions=6)
    occ = box("occ", (1, 1, 0.3), center=(0.5, 0.3, 1.2))
    lights = [quad_light("near", (1, 1), center=(0, 0, 2.5), intensity=4.0),
              quad_light("far", (1, 1), center=(-1, 1, 8))]
    scn = scene([floor, occ], lights)
    a = sample(scn, resolution="auto", tolerance=2e-3, estimator="weighted_ratio")
    s = a.stats["5-7 per vertex"]
    assert a.resolution == "auto" and a.known.any() and (~a.known & (a.pair_resolution > 0)).any()
    # Every job an occluder reaches is drawn at the pilot level, some of them again.
    assert sum(s["jobs per resolution"].values()) == s["auto"]["pilot jobs"]
    assert s["jobs"] == s["auto"]["pilot jobs"] + s["auto"]["redrawn"] > 0
    assert s["auto"]["modelled error"] <= s["auto"]["budget"]
    assert s["queries known without drawing"] >= 2 * int(a.known.sum())
    np.testing.assert_array_equal(a.visibility[a.known], 1.0)
    np.testing.assert_array_equal(a.counts[a.known], 0)
    np.testing.assert_array_equal(a.irradiance[a.known], a.unshadowed[a.known])
    # The near, bright light gets more pixels than the far one.
    drawn = a.pair_resolution > 0
    assert a.pair_resolution[drawn[:, 0], 0].mean() > a.pair_resolution[drawn[:, 1], 1].mean()
    for R in np.unique(a.pair_resolution[drawn]):
        f = sample(scn, resolution=int(R), estimator="weighted_ratio")
        at = drawn & (a.pair_resolution == R)
        np.testing.assert_array_equal(a.counts[at], f.counts[at])
        np.testing.assert_array_equal(a.unoccluded[at], f.unoccluded[at])
        np.testing.assert_array_equal(a.weighted[at], f.weighted[at])
        np.testing.assert_allclose(a.irradiance[at], f.irradiance[at], rtol=1e-12)


def test_estimator_and_auto_argument_errors() -> None:
    scn = half_covered()
    for kwargs, msg in [({"estimator": "mean"}, "unknown estimator"),
                        ({"tolerance": 0}, "tolerance"), ({"tolerance": 1.5}, "tolerance"),
                        ({"resolution": "fast"}, "resolution"),
                        ({"resolution": "auto", "reuse": (scn, None)}, "fixed resolution")]:
        with pytest.raises(ValueError, match=msg):
            sample(scn, **kwargs)
    two = scene(list(scn.objects), [quad_light("a", center=(0, 0, 2)),
                                    quad_light("b", center=(1, 0, 2), intensity=2.0)])
    with pytest.raises(ValueError, match="one radiance"):
        sample(two, method="lq", estimator="weighted")
    lq = sample(two, method="lq", estimator="weighted_ratio", resolution=256)
    assert lq.irradiance.shape[1] == 1 and (lq.irradiance > 0).any()
    with pytest.warns(UserWarning, match="footprint bias"):
        sample(scn, resolution="auto", tolerance=1e-4, estimator="ratio")
    with warnings.catch_warnings(record=True) as caught:  # lq's ratio is weighted: no bias
        warnings.simplefilter("always")
        sample(scn, method="lq", resolution="auto", tolerance=1e-4, estimator="ratio")
    assert not any("footprint bias" in str(w.message) for w in caught)


def test_reuse_keeps_the_weighted_sums() -> None:
    scn = half_covered()
    # A new box beside the light's frusta: every old pair is kept, the new box's own
    # vertices are sampled afresh.
    moved = scene([*scn.objects, box("aside", (0.2, 0.2, 0.2), center=(0.6, 0, 0.1))],
                  scn.lights)
    old = sample(scn, resolution=16, estimator="weighted_ratio")
    fast = sample(moved, resolution=16, estimator="weighted_ratio", reuse=(scn, old))
    full = sample(moved, resolution=16, estimator="weighted_ratio")
    assert 0 < fast.stats["5-7 per vertex"]["reused"] < full.stats["5-7 per vertex"]["jobs"]
    np.testing.assert_array_equal(fast.weighted, full.weighted)
    np.testing.assert_array_equal(fast.irradiance, full.irradiance)


@pytest.mark.skipif(importlib.util.find_spec("embreex") is None and os.environ.get("CI") != "true",
                    reason="embreex (softocc[ray]) missing (CI installs it: there this fails)")
def test_lq_irradiance_error_within_twice_hq_beside_a_straddling_light() -> None:
    """Against Embree shadow rays, on a floor beside a light that straddles its plane:
    lq's one-query result weighted by solid angle x cosine (R = 1024: the light ~22
    pixels across, as hq's R = 32 fits its box) stays within 2x of hq's error.  Measured:
    hq 0.015, lq 0.020 (0.90 when lq weighed its lights by pixels)."""
    from softocc.reference import reference
    from tests.stages import blocked_beside_straddling

    scn = blocked_beside_straddling()
    hq = sample(scn, resolution=32, receivers=["floor"])
    lq = sample(scn, method="lq", resolution=1024, receivers=["floor"])
    lit = hq.sampled & (hq.unshadowed[..., 0].sum(axis=1) > 0)
    ref = reference(scn, hq.positions[lit], hq.normals[lit], samples=1024, passes=4)
    truth = ref.irradiance.sum(axis=1).mean(axis=1)

    def error(r) -> float:  # noqa: ANN001
        e = r.irradiance[lit].sum(axis=1).mean(axis=1)
        return float(np.abs(e - truth).mean() / truth.mean())

    e_hq, e_lq = error(hq), error(lq)
    assert e_hq < 0.02 and e_lq < 0.03, (e_hq, e_lq)
    assert e_lq <= 2 * e_hq, (e_hq, e_lq)
