"""Weighted queries on real GL (an R32F attachment with additive blending of a texelFetch
of the weight texture) against the software backend: the same counts, the same sums
(exactly for integer weights; for float weights up to GL's float32 per-pixel blending)."""

from __future__ import annotations

import numpy as np
import pytest

import softocc
from softocc.sampling import sample
from tests.stages import box, plane, quad_light, scene

from .gl_support import make_gl

W, H = 20, 14


def _draws(ctx, rng: np.random.Generator) -> list:
    meshes = []
    for _ in range(3):
        pos = np.concatenate([rng.uniform(-1.3, 1.3, (9, 2)), rng.uniform(-0.2, 1.2, (9, 1)),
                              np.ones((9, 1))], axis=1).astype(np.float32)
        meshes.append(ctx.mesh(pos, rng.integers(0, 9, (6, 3)).astype(np.int32)))
    return meshes


@pytest.mark.parametrize("integer", [True, False])
@pytest.mark.parametrize("seed", range(12))
def test_weighted_queries_match_soft(seed: int, integer: bool) -> None:
    rng = np.random.default_rng(seed)
    weights = (rng.integers(0, 9, (H, W)) if integer else rng.random((H, W))).astype(np.float32)
    depth_func = rng.choice(["<", "<=", "always"])
    out = []
    for ctx in (softocc.create_context(W, H), make_gl(W, H)):
        meshes = _draws(ctx, np.random.default_rng(seed + 100))
        ctx.depth_test = True
        ctx.depth_func = str(depth_func)
        ctx.draw(meshes[0])
        q = ctx.query(weights=weights)
        with q:
            ctx.draw(meshes[1])
            ctx.depth_mask = False
            ctx.draw(meshes[2])
        out.append((q.result, q.weighted))
    (c0, w0), (c1, w1) = out
    assert c0 == c1
    if integer:
        assert w0 == w1
    else:
        assert w1 == pytest.approx(w0, rel=1e-6, abs=1e-9)


def test_weighted_batch_and_a_query_across_a_batch_match_soft() -> None:
    rng = np.random.default_rng(7)
    J = 4
    wj = rng.integers(0, 5, (J, H, W)).astype(np.float32)
    w = rng.integers(0, 5, (H, W)).astype(np.float32)
    mvps = np.stack([np.diag([s, s, 1, 1]) for s in (0.5, 0.8, 1.0, 1.4)]).astype(np.float32)
    out = []
    for ctx in (softocc.create_context(W, H), make_gl(W, H)):
        meshes = _draws(ctx, np.random.default_rng(5))
        ctx.depth_test = True
        outer = ctx.query(weights=w)
        outer.begin()
        ctx.draw(meshes[0])
        b = ctx.batch(J)
        qb = b.query(weights=wj)
        with qb:
            b.draw(meshes[1], mvp=mvps)
        b.run()
        ctx.draw(meshes[2])  # the outer query goes on after the batch (a new GL segment)
        outer.end()
        out.append((qb.result.tolist(), qb.weighted.tolist(), outer.result, outer.weighted))
    assert out[0] == out[1]


def test_sample_weighted_estimators_match_soft() -> None:
    floor = plane("floor", (4, 4), subdivisions=3)
    occ = box("occ", (1, 1, 0.4), center=(0.2, 0.1, 1.2))
    scn = scene([floor, occ], [quad_light("light", (1, 1), center=(0, 0, 3))])
    make_gl(4, 4)  # skips (or fails on CI) without GL
    for est in ("weighted", "weighted_ratio"):
        a = sample(scn, resolution=12, estimator=est)
        b = sample(scn, resolution=12, estimator=est, backend="moderngl")
        np.testing.assert_array_equal(a.counts, b.counts)
        np.testing.assert_array_equal(a.unoccluded, b.unoccluded)
        np.testing.assert_allclose(b.weighted, a.weighted, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(b.irradiance, a.irradiance, rtol=1e-6, atol=1e-12)
