"""Weighted queries (beyond GL's counter): each passing fragment adds the weight image's
value at its pixel.  Checked against the recorded fragment image (an independent path:
record=True counts fragments per pixel), exactly with integer weights; batches against
one-by-one calls; and the argument checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import softocc
from softocc import GLError
from tests.helpers import examples

W, H = 24, 16


def _scene(ctx, seed: int):
    rng = np.random.default_rng(seed)
    pos = np.concatenate([rng.uniform(-1.2, 1.2, (12, 2)), rng.uniform(0, 1, (12, 1)),
                          np.ones((12, 1))], axis=1).astype(np.float32)
    tris = rng.integers(0, 12, (8, 3)).astype(np.int32)
    return ctx.mesh(pos, tris)


@settings(max_examples=examples(0.2))
@given(seed=st.integers(0, 10_000), depth=st.booleans())
def test_weighted_sum_is_the_recorded_fragments_times_the_weights(seed: int,
                                                                  depth: bool) -> None:
    """Integer weights: every partial sum is exact, so the weighted result must equal
    sum(fragments * weights) exactly, with overlapping fragments counted once each."""
    ctx = softocc.create_context(W, H)
    ctx.depth_test = depth
    mesh = _scene(ctx, seed)
    weights = np.random.default_rng(seed + 1).integers(0, 50, (H, W)).astype(np.float32)
    rec = ctx.query(record=True)
    with rec:
        ctx.draw(mesh)
    ctx.clear()
    q = ctx.query(weights=weights)
    with q:
        ctx.draw(mesh)
    assert q.result == rec.result
    assert q.weighted == float((rec.fragments.astype(np.float64) * weights).sum())


def test_weighted_counts_only_fragments_that_pass() -> None:
    """A full-screen quad behind a nearer half-screen one: only the uncovered half adds."""
    ctx = softocc.create_context(8, 4)
    ctx.depth_test = True
    quad = [[-1, -1], [1, -1], [1, 1], [-1, 1]]
    near = ctx.mesh([[-1, -1, 0.0, 1], [0, -1, 0.0, 1], [0, 1, 0.0, 1], [-1, 1, 0.0, 1]],
                    [[0, 1, 2], [0, 2, 3]])
    far = ctx.mesh([[x, y, 0.5, 1] for x, y in quad], [[0, 1, 2], [0, 2, 3]])
    weights = np.arange(32, dtype=np.float32).reshape(4, 8)
    ctx.draw(near)
    q = ctx.query(weights=weights)
    with q:
        ctx.draw(far)
    assert q.result == 16
    assert q.weighted == float(weights[:, 4:].sum())


def test_batch_weights_per_job_equal_one_by_one_calls() -> None:
    rng = np.random.default_rng(3)
    J = 5
    weights = rng.random((J, H, W)).astype(np.float32)
    mvps = np.stack([np.diag([s, s, 1, 1]) for s in np.linspace(0.4, 1.3, J)]).astype(np.float32)
    ctx = softocc.create_context(W, H)
    mesh = _scene(ctx, 11)
    b = ctx.batch(J)
    b.depth_test = True
    q = b.query(weights=weights)
    with q:
        b.draw(mesh, mvp=mvps)
    shared = b.query(weights=weights[0])
    with shared:
        b.draw(mesh, mvp=mvps)
    for j in range(J):
        one = softocc.create_context(W, H)
        one.depth_test = True
        m = _scene(one, 11)
        a = one.query(weights=weights[j])
        with a:
            one.draw(m, mvp=mvps[j])
        c = one.query(weights=weights[0])
        with c:
            one.draw(m, mvp=mvps[j])
        assert (q.result[j], q.weighted[j]) == (a.result, a.weighted)
        assert (shared.result[j], shared.weighted[j]) == (c.result, c.weighted)
    assert q.weighted.dtype == np.float64 and q.weighted.shape == (J,)


def test_weighted_query_errors() -> None:
    ctx = softocc.create_context(W, H)
    ok = np.ones((H, W), np.float32)
    with pytest.raises(ValueError, match="samples_passed"):
        ctx.query("any_samples_passed", weights=ok)
    with pytest.raises(ValueError, match="either weighted or recording"):
        ctx.query(record=True, weights=ok)
    with pytest.raises(ValueError, match=r"weights must have shape \(16, 24\)"):
        ctx.query(weights=np.ones((W, H)))
    bad = ok.copy()
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite"):
        ctx.query(weights=bad)
    with pytest.raises(ValueError, match=r"weights must have shape \(4, 16, 24\)"):
        ctx.batch(4).query(weights=np.ones((3, H, W)))
    with pytest.raises(ValueError, match="only for queries made with weights"):
        _ = ctx.query().weighted
    q = ctx.query(weights=ok)
    with pytest.raises(GLError, match="never begun"):
        _ = q.weighted
    q.begin()
    with pytest.raises(GLError, match="still active"):
        _ = q.weighted
    q.end()
    assert q.weighted == 0.0


def test_weighted_sum_is_logged() -> None:
    ctx = softocc.create_context(W, H, log_queries=True)
    mesh = _scene(ctx, 5)
    q = ctx.query(weights=np.full((H, W), 0.5, np.float32))
    with q:
        ctx.draw(mesh)
    assert ctx.query_log[0]["weighted"] == q.weighted == 0.5 * q.result


@settings(max_examples=examples(0.125))
@given(seed=st.integers(0, 10_000), func=st.sampled_from(["<", "<=", ">", "!=", "always"]),
       write=st.booleans())
def test_fast_and_general_paths_give_the_same_weighted_bits(seed: int, func: str,
                                                            write: bool) -> None:
    """The depth-only fast path keeps a pass mask per span and sums the weights in x
    order, as the general loop does: a stencil test that always passes (which forces the
    general loop) must give the same count, the same float sum bit for bit, the same
    depth."""
    weights = np.random.default_rng(seed).random((H, W)).astype(np.float32)
    out = []
    for stencil in (False, True):
        ctx = softocc.create_context(W, H)
        ctx.depth_test = True
        ctx.depth_func = func
        ctx.depth_mask = write
        ctx.stencil_test = stencil
        ctx.stencil_func("always", 0)
        mesh = _scene(ctx, seed)
        q = ctx.query(weights=weights)
        with q:
            ctx.draw(mesh)
            ctx.draw(mesh)
        out.append((q.result, q.weighted, ctx.read_depth().tobytes()))
    assert out[0] == out[1]


def _frusta(J: int, R: int, seed: int) -> tuple:
    """(J, 4, 4) float64 frusta looking from random eyes towards a light quad near the
    world origin, (J, 3) unit normals, (J, 4) spot cones (some jobs without one)."""
    from softocc.geometry import look_at, perspective

    rng = np.random.default_rng(seed)
    eyes = rng.uniform([-2, -2, -4], [2, 2, -2], (J, 3))
    mvps = perspective(rng.uniform(0.4, 1.5, J), np.full(J, 0.05), np.full(J, 20.0)) @ \
        look_at(eyes, -eyes + rng.normal(0, 0.2, (J, 3)))
    n = rng.normal(size=(J, 3)) + [0, 0, 2]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cones = np.zeros((J, 4))
    cones[:, :3] = [0, 0, -1]
    cones[:, 3] = np.where(rng.random(J) < 0.6, np.cos(np.radians(rng.uniform(20, 80, J))),
                           -2.0)
    return mvps, n, cones


@pytest.mark.parametrize("cull", [True, False])
@pytest.mark.parametrize("with_cones", [True, False])
def test_form_factor_weights_in_kernel_equal_the_image(cull: bool, with_cones: bool) -> None:
    """A query weighted by FormFactorWeights (the weights computed inside the compiled
    pass) sums the same float64 bits as the same query given form_factor_weights' images,
    with culling on and off, occluders or not, for both queries sharing the weights."""
    from softocc.geometry import form_factor_weights
    from softocc.pipeline.batch import FormFactorWeights

    R, J = 32, 12
    mvps, normals, cones = _frusta(J, R, 4)
    cones = cones if with_cones else None
    sums = []
    for kind in ("image", "closed form"):
        ctx = softocc.create_context(R, R)
        light = ctx.mesh(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
                                  np.float32), [[0, 1, 2], [0, 2, 3]])
        occ = ctx.mesh(np.array([[-0.6, -0.9, -0.8], [0.5, -0.2, -1.0], [0.0, 0.7, -0.7]],
                                np.float32), [[0, 1, 2]])
        w = (form_factor_weights(mvps, normals, R, cones) if kind == "image"
             else FormFactorWeights(mvps, normals, cones))
        b = ctx.batch(J)
        b.cull = cull
        b.color_mask = (False, False, False, False)
        b.depth_test = True
        b.clear(depth=1.0)
        b.depth_mask = False
        m32 = mvps.astype(np.float32)
        q0 = b.query("samples_passed", weights=w)
        with q0:
            b.draw(light, mvp=m32)
        b.depth_mask = True
        b.draw(occ, mvp=m32)
        b.depth_mask = False
        q1 = b.query("samples_passed", weights=w)
        with q1:
            b.draw(light, mvp=m32)
        b.run()
        sums.append((q0.weighted, q1.weighted, q0.result, q1.result))
    for a, b in zip(*sums, strict=True):
        assert np.array_equal(a, b), (a, b)
    assert (sums[0][0] > 0).sum() >= J // 2  # most jobs see the light
    assert (sums[0][1] < sums[0][0]).any()  # and the occluder hides part of it somewhere


def test_form_factor_weights_checks() -> None:
    """FormFactorWeights: shapes and finiteness checked, a square framebuffer needed; its
    image is form_factor_weights'."""
    from softocc.geometry import form_factor_weights
    from softocc.pipeline.batch import FormFactorWeights

    mvps, normals, _ = _frusta(3, 8, 1)
    ff = FormFactorWeights(mvps, normals)
    np.testing.assert_array_equal(ff.image(8), form_factor_weights(mvps, normals, 8))
    b = softocc.create_context(8, 8).batch(3)
    with pytest.raises(ValueError, match="normals"):
        b.query(weights=FormFactorWeights(mvps, normals[:2]))
    bad = mvps.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="mvps"):
        b.query(weights=FormFactorWeights(bad, normals))
    with pytest.raises(ValueError, match="square"):
        softocc.create_context(8, 4).batch(3).query(weights=ff)
