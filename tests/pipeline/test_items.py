"""Item histograms: per-pixel ids in the color buffer reduced with weights, per job."""

import numpy as np
import pytest

import softocc
from softocc import item_colors
from softocc.pipeline.items import decode, histogram


def soup(rng, n=80):
    """n random triangles as a soup (3 vertices each), ids 1..n, some crossing the near
    plane and the viewport's edges."""
    pos = np.c_[rng.uniform(-1.4, 1.4, (3 * n, 2)), rng.uniform(-1.2, 1.0, 3 * n)]
    return pos.astype(np.float32), np.repeat(np.arange(1, n + 1), 3)


def jobs(J, rng):
    m = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    m[:, :3, :3] += rng.normal(size=(J, 3, 3)).astype(np.float32) * 0.2
    m[:, :2, 3] = rng.normal(size=(J, 2)) * 0.3
    return m


def test_item_colors_round_trip_and_validation():
    ids = np.array([0, 1, 255, 256, 65535, 65536, (1 << 24) - 1])
    ctx = softocc.create_context(len(ids), 1)
    # One clip-space triangle pair per pixel column would be fiddly: store the colors as
    # the clear color instead, through the same unorm8 rounding a draw uses.
    for x, c in enumerate(item_colors(ids)):
        ctx.scissor = (x, 0, 1, 1)
        ctx.clear(color=(*c, 1.0))
    assert np.array_equal(decode(ctx.read_color())[0], ids)
    with pytest.raises(ValueError, match="lie in"):
        item_colors([1 << 24])
    with pytest.raises(ValueError, match="integer"):
        item_colors([1.5])


def test_batch_items_equal_plain_items_per_job():
    rng = np.random.default_rng(5)
    H, W, J = 20, 28, 9
    pos, ids = soup(rng)
    ctx = softocc.create_context(W, H)
    mesh = ctx.mesh(pos, np.arange(len(pos)).reshape(-1, 3))
    weights = rng.uniform(-1, 2, (H, W)).astype(np.float32)
    per_job = rng.uniform(0, 1, (J, H, W)).astype(np.float32)
    mvps = jobs(J, rng)
    ctx.depth_test = True
    b = ctx.batch(jobs=J)
    b.clear(color=(0, 0, 0, 0), depth=1.0)
    b.scissor = (2, 1, 20, 15)
    b.draw(mesh, mvp=mvps, colors=item_colors(ids))
    first = b.items(weights=weights)
    b.scissor = None
    b.draw(mesh, mvp=mvps[::-1].copy(), colors=item_colors(ids), enabled=np.arange(J) % 3 > 0)
    second = b.items(weights=per_job)
    counted = b.items()
    h1, h2, h3 = first.result, second.result, counted.result
    assert h1.jobs == J and (np.diff(h1.offsets) > 0).all()
    for j in range(J):
        ctx.clear(color=(0, 0, 0, 0), depth=1.0)
        ctx.scissor = (2, 1, 20, 15)
        ctx.draw(mesh, mvp=mvps[j], colors=item_colors(ids))
        p1 = ctx.items(weights=weights)
        ctx.scissor = None
        if j % 3:
            ctx.draw(mesh, mvp=mvps[::-1][j], colors=item_colors(ids))
        p2, p3 = ctx.items(weights=per_job[j]), ctx.items()
        color = ctx.read_color()
        for h, p in ((h1, p1), (h2, p2), (h3, p3)):
            got_ids, got_w = h.job(j)
            assert np.array_equal(got_ids, p.ids) and np.array_equal(got_w, p.weights)
            assert (np.diff(got_ids) > 0).all()
        # the unweighted histogram counts pixels
        seen = decode(color)
        assert h3.job(j)[1].sum() == (seen > 0).sum()
        assert np.array_equal(np.unique(seen[seen > 0]), h3.job(j)[0])


def test_batch_items_read_the_framebuffer_the_jobs_start_from():
    rng = np.random.default_rng(2)
    pos, ids = soup(rng, 30)
    ctx = softocc.create_context(16, 12)
    mesh = ctx.mesh(pos, np.arange(len(pos)).reshape(-1, 3))
    ctx.clear(color=(0, 0, 0, 0))
    ctx.draw(mesh, colors=item_colors(ids))
    want = ctx.items()
    b = ctx.batch(jobs=3)
    b.draw(mesh, mvp=np.zeros((4, 4)))  # draws nothing: each job keeps the parent's colors
    h = b.items().result
    for j in range(3):
        assert np.array_equal(h.job(j)[0], want.ids)
        assert np.array_equal(h.job(j)[1], want.weights)


def test_histogram_matches_a_dense_reduction():
    rng = np.random.default_rng(9)
    color = rng.integers(0, 3, (4, 6, 5, 4)).astype(np.uint8)
    w = rng.random((4, 6, 5)).astype(np.float32)
    h = histogram(color, w)
    ids = decode(color)
    for j in range(4):
        dense = np.bincount(ids[j].ravel(), w[j].ravel().astype(np.float64))
        got_ids, got_w = h.job(j)
        assert np.array_equal(got_ids, np.unique(ids[j][ids[j] > 0]))
        np.testing.assert_allclose(dense[got_ids], got_w, rtol=1e-12)


def test_items_weights_are_validated():
    ctx = softocc.create_context(8, 4)
    with pytest.raises(ValueError, match="weights"):
        ctx.items(weights=np.ones((8, 4)))
    b = ctx.batch(jobs=2)
    with pytest.raises(ValueError, match="weights"):
        b.items(weights=np.ones((3, 4, 8)))
