"""Item histograms on real GL: the adapter reads its color attachment back and reduces it
in numpy; the soft backend reduces in the compiled pass.  Same bits on llvmpipe."""

import numpy as np

import softocc
from softocc import item_colors

from .gl_support import make_gl


def run(ctx, pos, ids, mvps, weights):
    mesh = ctx.mesh(pos, np.arange(len(pos)).reshape(-1, 3))
    ctx.depth_test = True
    b = ctx.batch(jobs=len(mvps))
    b.cull_face = "back"
    b.clear(color=(0, 0, 0, 0), depth=1.0)
    for f, (vp, sc) in enumerate((((0, 0, 16, 16), (0, 0, 16, 16)),
                                  ((0, 8, 16, 16), (0, 16, 16, 8)))):
        b.viewport, b.scissor = vp, sc
        b.draw(mesh, mvp=mvps[:, f], colors=item_colors(ids))
    b.viewport, b.scissor = (0, 0, 16, 24), None
    weighted, counted = b.items(weights=weights), b.items()
    return weighted.result, counted.result


def test_items_same_on_both_backends():
    rng = np.random.default_rng(11)
    n = 200
    pos = np.c_[rng.uniform(-2, 2, (3 * n, 2)), rng.uniform(-4, -0.5, 3 * n)]
    pos = pos.astype(np.float32)
    ids = np.repeat(rng.permutation(np.arange(1, 70000))[:n], 3)
    J = 12
    f = 1.0
    proj = np.array([[f, 0, 0, 0], [0, f, 0, 0], [0, 0, -1.02, -0.202], [0, 0, -1, 0]])
    mvps = np.empty((J, 2, 4, 4), np.float32)
    for j in range(J):
        for k in range(2):
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)) * 0.3 + np.eye(3))
            view = np.eye(4)
            view[:3, :3] = q
            view[:3, 3] = rng.normal(size=3) * 0.3
            mvps[j, k] = proj @ view
    weights = rng.uniform(0, 1, (24, 16)).astype(np.float32)
    soft = run(softocc.create_context(16, 24), pos, ids, mvps, weights)
    gl = make_gl(16, 24)
    try:
        other = run(gl, pos, ids, mvps, weights)
    finally:
        gl.release()
    for a, b in zip(soft, other, strict=True):
        assert np.array_equal(a.offsets, b.offsets)
        assert np.array_equal(a.ids, b.ids)
        assert np.array_equal(a.weights, b.weights)  # the same sums, bit for bit
    assert soft[1].weights.sum() > 100  # the jobs see many items
