"""softocc's irradiance against the ray-traced reference (softocc.reference) on the
shipped scenes, measured as tools/bench.py measures it: mean |E - E_ref| over the lit
vertices / mean E_ref (all lights summed, the first color channel)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import softocc
from softocc.sampling import sample

try:
    import embreex  # noqa: F401

    from softocc.reference import reference
except ImportError:  # the [ray] extra is part of the test extras; CI must have it
    if os.environ.get("CI") == "true":
        raise
    pytest.skip("embreex (softocc[ray]) is not installed", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]


def truth(scene, samples: int = 1024, passes: int = 4,  # noqa: ANN001 - a Scene
          max_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(rows, E_ref): the sampled rows of ``sample(scene)`` (at most ``max_vertices`` of
    them, drawn with a fixed seed) and their reference irradiance (V,)."""
    base = sample(scene, resolution=4)
    rows = np.flatnonzero(base.sampled)
    if max_vertices is not None and len(rows) > max_vertices:
        rows = np.sort(np.random.default_rng(1).choice(rows, max_vertices, replace=False))
    ref = reference(scene, base.positions[rows], base.normals[rows], samples=samples,
                    passes=passes, seed=7)
    return rows, ref.irradiance[..., 0].sum(axis=1)


def error(result, rows: np.ndarray, e_ref: np.ndarray) -> float:  # noqa: ANN001
    """tools/bench.py's irradiance error of ``result`` at ``rows``."""
    e = result.irradiance[rows][..., 0].sum(axis=1)
    lit = e_ref > 0
    return float(np.abs(e - e_ref)[lit].mean() / e_ref[lit].mean())


def test_the_spot_scene_agrees_with_the_reference() -> None:
    """scenes/spot.toml: the cone is each light point's, in the weights and in the analytic
    irradiance (measured 6.0e-4 at R = 64, 4.5e-2 when the cone was the light centre's)."""
    scene = softocc.load_scene(ROOT / "scenes" / "spot.toml")
    rows, e_ref = truth(scene)
    got = {est: error(sample(scene, resolution=64, estimator=est), rows, e_ref)
           for est in ("ratio", "weighted_ratio")}
    assert got["weighted_ratio"] < 3e-3 and got["ratio"] < 3e-3, got


AUTO_SCENES = [*sorted((ROOT / "scenes").glob("*.toml")), ROOT / "scenes" / "model3ds.3ds",
               ROOT / "tools" / "scenes" / "wall_spheres.toml"]  # the last held out of the fit


@pytest.mark.slow
@pytest.mark.parametrize("path", AUTO_SCENES, ids=lambda p: p.name)
def test_auto_meets_its_tolerance_or_says_it_cannot(path: Path) -> None:
    """resolution="auto" on every shipped scene and one its model was not fitted on, at
    three tolerances: the measured mean error is at most the tolerance, or sample() warned
    that its model cannot reach it (the ratio estimator's footprint bias, which no R
    removes; weighted's light quantisation at R = 256) -- weighted_ratio always reaches
    these tolerances here."""
    scene = softocc.load_scene(path)
    rows, e_ref = truth(scene, samples=4096, passes=4, max_vertices=3000)
    for est in ("weighted_ratio", "weighted", "ratio"):
        for tol in (3e-3, 1e-3, 3e-4):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                r = sample(scene, resolution="auto", tolerance=tol, estimator=est)
            got = error(r, rows, e_ref)
            if caught:
                assert est != "weighted_ratio", (tol, caught[0].message)
                assert ("footprint bias" in str(caught[0].message)) == (est == "ratio")
                continue
            assert got <= tol, (est, tol, got)
