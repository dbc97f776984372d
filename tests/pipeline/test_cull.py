"""The batch executor's culling (softocc.raster.cull) changes no result: every batch here
runs twice, with ``Batch.cull`` on and off, and gives the same counts, weighted sums and
recorded fragments bit for bit; the hand-built cases check each rule fires where it
should (``Batch.draw_stats``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softocc
from tests.helpers import QUAD_TRIS, quad_positions
from tests.pipeline.test_batch import CUBE_POS, CUBE_TRIS, model, perspective

R = 24


def run_both(build, size: int = R, jobs: int = 1) -> tuple:
    """Record the batch ``build(ctx, batch)`` (returns its queries) on a fresh context,
    run it with culling on and off; returns ((counts, weighted, fragments) per run, the
    culling run's draw_stats)."""
    out = []
    stats = None
    for cull in (True, False):
        ctx = softocc.create_context(size, size)
        b = ctx.batch(jobs)
        b.cull = cull
        qs = build(ctx, b)
        b.run()
        out.append(([q.result for q in qs], [q.weighted for q in qs if q.weights is not None],
                    [q.fragments for q in qs if q.record]))
        if cull:
            stats = b.draw_stats
    return out, stats


def assert_same(out: list) -> None:
    (c1, w1, f1), (c0, w0, f0) = out
    for a, b in zip(c1, c0, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(w1, w0, strict=True):
        assert np.array_equal(a, b), (a, b)  # float64 sums: the same bits
    for a, b in zip(f1, f0, strict=True):
        np.testing.assert_array_equal(a, b)


def box_mesh(ctx, lo, hi, name=None):
    """An axis-aligned box mesh (12 triangles) from corner ``lo`` to ``hi``."""
    lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
    return ctx.mesh(lo + (CUBE_POS + 1) / 2 * (hi - lo), CUBE_TRIS, name=name)


P = perspective(60.0, 1.0, 0.5, 20.0).astype(np.float32)


def light_query_script(ctx, b, occluders, weights=None, record=False):
    """The sampling pattern: clear, the light counted, occluders into depth, the light
    counted again; the light a quad at z = -10 filling the middle of the view."""
    light = ctx.mesh(np.array([[-2, -2, -10], [2, -2, -10], [2, 2, -10], [-2, 2, -10]],
                              np.float32), QUAD_TRIS, name="light")
    b.color_mask = (False, False, False, False)
    b.depth_test = True
    b.depth_func = "<"
    b.depth_mask = True
    b.clear(depth=1.0)
    b.depth_mask = False
    q0 = b.query("samples_passed", weights=weights)
    with q0:
        b.draw(light, mvp=P)
    b.depth_mask = True
    for mesh in occluders:
        b.draw(mesh, mvp=P)
    b.depth_mask = False
    q1 = b.query("samples_passed", weights=weights)
    with q1:
        b.draw(light, mvp=P)
    if not record:
        return [q0, q1]
    q2 = b.query("samples_passed", record=True)
    with q2:
        b.draw(light, mvp=P)
    return [q0, q1, q2]


def test_each_rule_fires_and_counts_are_unchanged():
    """Hand-built: a near box hiding the light's middle, a box right behind it (hidden),
    one beyond the far plane (outside the frustum), one beside the light's footprint, one
    behind the light: each counted under its reason, and the counts are the plain ones."""
    def build(ctx, b):
        occ = [box_mesh(ctx, [-3, -3, -4], [3, 3, -3.5], "near wall"),
               box_mesh(ctx, [-1, -1, -6], [1, 1, -5], "hidden behind it"),
               box_mesh(ctx, [-1, -1, -30], [1, 1, -25], "beyond the far plane"),
               box_mesh(ctx, [3.0, -1, -8], [4.0, 1, -7], "beside the light"),
               box_mesh(ctx, [-1, -1, -15], [1, 1, -14], "behind the light")]
        return light_query_script(ctx, b, occ)

    out, stats = run_both(build)
    assert_same(out)
    counts = out[0][0]
    assert counts[0][0] > 0 and counts[1][0] == 0  # the near wall hides the whole light
    assert stats == {"drawn": 3, "outside the frustum": 1, "outside the queries' footprint": 1,
                     "behind every query fragment": 1, "hidden (hierarchical depth)": 1}


def test_partial_occluder_counts_and_weights_unchanged():
    """A box hiding part of the light, another part-hidden behind it, a weight image and a
    recording query: counts, weighted sums and fragments the same with culling."""
    w = np.random.default_rng(3).random((R, R)).astype(np.float32)

    def build(ctx, b):
        occ = [box_mesh(ctx, [-3, -3, -6], [-0.5, 3, -5.5]),
               box_mesh(ctx, [-1.5, -1, -8], [1, 1, -7]),
               box_mesh(ctx, [0.5, 0.5, -9], [3, 3, -8.5])]
        return light_query_script(ctx, b, occ, weights=w, record=True)

    out, stats = run_both(build)
    assert_same(out)
    c = out[0][0]
    assert 0 < c[1][0] < c[0][0]
    assert stats["drawn"] >= 3  # the light twice and at least the nearest box


def test_front_to_back_order_gives_the_same_depth():
    """The claim that lets fills be reordered: '<' and '<=' depth fills in any order leave
    the same depth buffer (the per-pixel minimum), as read back from a context."""
    rng = np.random.default_rng(5)
    depths = []
    tris = [rng.uniform(-1.5, 1.5, (3, 3)).astype(np.float32) for _ in range(12)]
    funcs = ["<" if k % 3 else "<=" for k in range(12)]
    for perm in (np.arange(12), rng.permutation(12), rng.permutation(12)):
        ctx = softocc.create_context(R, R)
        ctx.clear(depth=1.0)
        ctx.depth_test = True
        ctx.color_mask = (False, False, False, False)
        for k in perm:
            ctx.depth_func = funcs[k]
            ctx.draw(ctx.mesh(tris[k], [[0, 1, 2]]))
        depths.append(ctx.read_depth())
    assert (depths[0] < 1.0).sum() > 50  # the triangles cover a good part of the view
    for d in depths[1:]:
        np.testing.assert_array_equal(d, depths[0])


def test_items_keep_the_whole_color_buffer():
    """An items command reads the whole color buffer: a job's clears are not limited to
    the queries' footprint, and the histogram is the plain one."""
    def hist(cull):
        ctx = softocc.create_context(R, R)
        b = ctx.batch(2)
        b.cull = cull
        b.clear(color=(0, 0, 1 / 255, 0), depth=1.0)
        b.depth_test = True
        q = b.query("samples_passed")
        with q:
            b.draw(ctx.mesh(quad_positions(0.0, -0.2, -0.2, 0.2, 0.2), QUAD_TRIS),
                   color=(0, 0, 2 / 255, 0))
        h = b.items()
        b.run()
        r = h.result
        return q.result.tolist(), [tuple(a.tolist() for a in r.job(j)) for j in range(2)]

    assert hist(True) == hist(False)
    counts, items = hist(True)
    assert items[0][0] == [1, 2] and items[0][1][0] > items[0][1][1] > 0


def _scene(data, jobs: int):
    """A random batch: per job random boxes (some across the near plane, some beyond the
    far plane, some disabled), '<' or '<=' fills, an observer with stencil writes or
    color writes sometimes, a scissor box sometimes, queries around light quads."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n_occ = int(rng.integers(1, 9))
    boxes = []
    for _ in range(n_occ):
        c = rng.uniform([-4, -4, -24], [4, 4, 0.5])
        h = rng.uniform(0.1, 3.0, 3)
        boxes.append((c - h, c + h))
    mvps = np.array([P @ model(rng.uniform(-1, 1, 3) * [1, 1, 0.5], 1.0, rng.uniform(-0.4, 0.4))
                     for _ in range(jobs)], np.float32)
    enabled = [rng.random(jobs) < 0.8 for _ in range(n_occ)]
    funcs = [str(rng.choice(["<", "<="])) for _ in range(n_occ)]
    observer = int(rng.integers(0, 3))  # 0 none, 1 stencil writes, 2 color writes
    scissor = (None if rng.random() < 0.6 else
               tuple(int(v) for v in (*rng.integers(0, R // 2, 2), *rng.integers(4, R, 2))))
    light_z = float(rng.uniform(-18, -6))
    lsize = float(rng.uniform(0.5, 6))
    weights = rng.random((R, R)).astype(np.float32) if rng.random() < 0.5 else None

    def build(ctx, b):
        light = ctx.mesh(np.array([[-lsize, -lsize, light_z], [lsize, -lsize, light_z],
                                   [lsize, lsize, light_z], [-lsize, lsize, light_z]],
                                  np.float32), QUAD_TRIS)
        occ = [box_mesh(ctx, lo, hi) for lo, hi in boxes]
        b.color_mask = (False, False, False, False)
        b.depth_test = True
        b.depth_func = "<"
        b.clear(depth=1.0, stencil=0)
        b.scissor = scissor
        qs = []
        q0 = b.query("samples_passed", weights=weights)
        with q0:
            b.depth_mask = False
            b.draw(light, mvp=mvps)
        qs.append(q0)
        b.depth_mask = True
        for k, mesh in enumerate(occ):
            b.depth_func = funcs[k]
            b.draw(mesh, mvp=mvps, enabled=enabled[k])
            if observer == 1 and k == 0:
                b.stencil_test = True
                b.stencil_func("always", 1)
                b.stencil_op("keep", "keep", "replace")
                b.draw(mesh, mvp=mvps)
                b.stencil_test = False
            if observer == 2 and k == 0:
                b.color_mask = (True, True, True, True)
                b.draw(mesh, mvp=mvps)
                b.color_mask = (False, False, False, False)
        b.depth_func = "<"
        b.depth_mask = False
        q1 = b.query("samples_passed", weights=weights, record=weights is None)
        with q1:
            b.draw(light, mvp=mvps)
        qs.append(q1)
        if observer == 1:
            b.stencil_test = True
            b.stencil_func("==", 1)
            q2 = b.query("samples_passed")
            with q2:
                b.draw(light, mvp=mvps)
            qs.append(q2)
            b.stencil_test = False
        return qs

    return build


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_random_scenes_bit_identical(data):
    """Hypothesis: random scenes of boxes, per-job matrices and enables, observers with
    stencil and color writes, scissor boxes: culling on and off give the same bits."""
    jobs = data.draw(st.integers(1, 6))
    out, stats = run_both(_scene(data, jobs), jobs=jobs)
    assert_same(out)
    assert sum(stats.values()) > 0


@pytest.mark.parametrize("threads", [1, 2])
def test_culling_counts_are_deterministic_across_threads(threads):
    """Culling decides per job: the results and the draw counters do not depend on the
    thread count."""
    import numba

    class D:  # a fixed "data" for _scene
        def draw(self, _):
            return 12345

    old = numba.get_num_threads()
    try:
        numba.set_num_threads(threads)
        out, stats = run_both(_scene(D(), 16), jobs=16)
    finally:
        numba.set_num_threads(old)
    assert_same(out)
    numba.set_num_threads(1)
    try:
        ref, ref_stats = run_both(_scene(D(), 16), jobs=16)
    finally:
        numba.set_num_threads(old)
    assert stats == ref_stats
    for a, b in zip(out[0][0], ref[0][0], strict=True):
        np.testing.assert_array_equal(a, b)


def test_random_scenes_exercise_every_rule():
    """Over 60 fixed random scenes every rule skips draws somewhere (so the bit-identity
    above is not vacuous), and every scene gives the plain results."""
    class Seed:
        def __init__(self, v):
            self.v = v

        def draw(self, _):
            return self.v

    fired = dict.fromkeys(("outside the frustum", "outside the queries' footprint",
                           "behind every query fragment", "hidden (hierarchical depth)"), 0)
    for seed in range(60):
        out, stats = run_both(_scene(Seed(seed), 4), jobs=4)
        assert_same(out)
        for k in fired:
            fired[k] += stats[k] > 0
    assert all(v > 0 for v in fired.values()), fired
