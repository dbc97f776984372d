"""Multisampled framebuffers on the software backend: per-sample coverage, tests, clears,
counts and the resolve, against hand-computed values.

Positions (x right, y up, from a pixel's lower left corner) are llvmpipe's at 4x:
(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875); the standard D3D / GL
ones at 2x and 8x.  Geometry is given in window pixels through ``to_clip`` (an 8 x 8
framebuffer, full viewport: window = (ndc + 1) * 4).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import softocc
from softocc.pipeline.soft import resolve_color

W = H = 8


def to_clip(xy: list) -> np.ndarray:
    """Window positions (pixels) of the 8 x 8 framebuffer -> clip coordinates (z 0.5)."""
    p = np.asarray(xy, dtype=np.float64)
    return np.column_stack([p[:, 0] / (W / 2) - 1, p[:, 1] / (H / 2) - 1,
                            np.full(len(p), 0.5)])


def rect(ctx: softocc.BaseContext, x0: float, y0: float, x1: float, y1: float):
    """A window-space rectangle as two triangles."""
    return ctx.mesh(to_clip([(x0, y0), (x1, y0), (x1, y1), (x0, y1)]), [[0, 1, 2], [0, 2, 3]])


def count(ctx: softocc.BaseContext, mesh, target: str = "samples_passed"):
    q = ctx.query(target, record=target == "samples_passed")
    with q:
        ctx.draw(mesh)
    return q


def test_sample_positions_are_the_standard_ones() -> None:
    assert softocc.sample_positions(1).tolist() == [[0.5, 0.5]]
    assert softocc.sample_positions(4).tolist() == [[0.375, 0.125], [0.875, 0.375],
                                                    [0.125, 0.625], [0.625, 0.875]]
    assert softocc.sample_positions(2).tolist() == [[0.75, 0.75], [0.25, 0.25]]
    p8 = softocc.sample_positions(8) * 16 - 8  # D3D's 8x offsets in sixteenths
    assert p8.tolist() == [[1, -3], [-1, 3], [5, 1], [-3, -5], [-5, 5], [-7, -1], [3, 7],
                           [7, -7]]
    with pytest.raises(ValueError, match="samples"):
        softocc.create_context(4, 4, samples=3)


@pytest.mark.parametrize("n", [1, 2, 4, 8])
def test_full_screen_counts_every_sample(n: int) -> None:
    ctx = softocc.create_context(W, H, samples=n)
    q = count(ctx, rect(ctx, -1, -1, W + 1, H + 1))
    assert q.result == n * W * H
    assert (q.fragments == n).all()


def test_half_covered_pixels_count_their_covered_samples() -> None:
    """x from 0 to 1.5: column 0 whole, column 1 the samples left of x = 1.5, i.e. those at
    x offset < 0.5: samples 0 (0.375) and 2 (0.125).  8 rows: 8 * 4 + 8 * 2 = 48."""
    ctx = softocc.create_context(W, H, samples=4)
    q = count(ctx, rect(ctx, 0, 0, 1.5, H))
    assert q.result == 48
    want = np.zeros((H, W), np.uint32)
    want[:, 0], want[:, 1] = 4, 2
    np.testing.assert_array_equal(q.fragments, want)
    # Which samples: the per-sample stencil of an 'incr' draw.
    ctx = softocc.create_context(W, H, samples=4)
    ctx.stencil_test = True
    ctx.stencil_op("keep", "keep", "incr")
    ctx.draw(rect(ctx, 0, 0, 1.5, H))
    _, stencil, _ = ctx.read_samples()
    assert stencil[:, :, 0].tolist() == [[1] * H] * 4
    assert stencil[:, 0, 1].tolist() == [1, 0, 1, 0]
    assert stencil[:, :, 2:].sum() == 0
    # The same rectangle single-sampled: column 1's centre (1.5) lies on its right edge.
    ctx1 = softocc.create_context(W, H)
    assert count(ctx1, rect(ctx1, 0, 0, 1.5, H)).result == 8


def test_samples_on_edges_follow_the_fill_rule() -> None:
    """x from 0.375 to 1.375 on rows 0..7: sample 0 of column 0 lies on the left edge (a
    left edge owns it: covered), sample 0 of column 1 on the right edge (not covered).
    Column 0: samples 0, 1, 3; column 1: sample 2 -> 4 per row, the rectangle's area."""
    ctx = softocc.create_context(W, H, samples=4)
    ctx.stencil_test = True
    ctx.stencil_op("keep", "keep", "incr")
    q = count(ctx, rect(ctx, 0.375, 0, 1.375, H))
    assert q.result == 4 * H
    _, stencil, _ = ctx.read_samples()
    assert stencil[:, 3, 0].tolist() == [1, 1, 0, 1]
    assert stencil[:, 3, 1].tolist() == [0, 0, 1, 0]


def test_a_triangle_between_pixel_centres_passes_samples() -> None:
    """A small triangle around sample 0 of pixel (2, 3) covers no pixel centre: nothing at
    1x; one sample at 4x, so any_samples_passed is True there."""
    tri = [(2.30, 3.05), (2.45, 3.05), (2.375, 3.20)]
    for n, want in ((1, 0), (4, 1)):
        ctx = softocc.create_context(W, H, samples=n)
        m = ctx.mesh(to_clip(tri), [[0, 1, 2]])
        assert count(ctx, m).result == want
        assert count(ctx, m, "any_samples_passed").result is bool(want)
        assert count(ctx, m, "any_samples_passed_conservative").result is bool(want)


def test_depth_and_stencil_are_tested_per_sample() -> None:
    """An occluder over the left half of column 1 (x < 1.5) hides samples 0 and 2 there:
    a full-screen quad behind it then passes 64 * 4 - (8 * 4 + 8 * 2) samples."""
    ctx = softocc.create_context(W, H, samples=4)
    ctx.depth_test = True
    ctx.draw(rect(ctx, 0, 0, 1.5, H))  # z 0.5 (window 0.75)
    far = ctx.mesh(np.array([[-1, -1, 0.9], [1, -1, 0.9], [1, 1, 0.9], [-1, 1, 0.9]]),
                   [[0, 1, 2], [0, 2, 3]])
    ctx.depth_mask = False
    q = count(ctx, far)
    assert q.result == 4 * W * H - 48
    assert q.fragments[0, :3].tolist() == [0, 2, 4]
    depth, _, _ = ctx.read_samples()
    assert depth[[0, 2], :, 1].max() == np.float32(0.75)
    assert (depth[[1, 3], :, 1] == 1).all()
    # The stencil test, per sample: mark the occluder's samples, count the others.
    ctx.stencil_test = True
    ctx.depth_test = False
    ctx.stencil_func("always", 1)
    ctx.stencil_op("keep", "keep", "replace")
    ctx.draw(rect(ctx, 0, 0, 1.5, H))
    ctx.stencil_func("!=", 1)
    ctx.stencil_op("keep", "keep", "keep")
    assert count(ctx, far).result == 4 * W * H - 48


def test_clears_and_masks_apply_to_every_sample() -> None:
    ctx = softocc.create_context(W, H, samples=4)
    ctx.scissor = (2, 1, 3, 4)
    ctx.stencil_write_mask = 0x0F
    ctx.color_mask = (True, False, True, False)
    ctx.clear(color=(1, 1, 1, 1), depth=0.25, stencil=0xFF)
    depth, stencil, color = ctx.read_samples()
    inside = np.zeros((H, W), bool)
    inside[1:5, 2:5] = True
    for s in range(4):
        assert (stencil[s][inside] == 0x0F).all() and (stencil[s][~inside] == 0).all()
        assert (depth[s][~inside] == 1).all()
        assert len(np.unique(depth[s][inside])) == 1
        assert (color[s][inside] == [255, 0, 255, 0]).all()
        assert (color[s][~inside] == 0).all()
    np.testing.assert_array_equal(ctx.read_depth(), depth[0])
    np.testing.assert_array_equal(ctx.read_stencil(), stencil[0])
    # A full-scissor clear resolves to the value itself.
    ctx.scissor = None
    ctx.color_mask = (True, True, True, True)
    ctx.clear(color=(0.2, 0.4, 0.6, 0.8))
    assert (ctx.read_color() == [51, 102, 153, 204]).all()


def test_resolve_is_llvmpipes_float_rule() -> None:
    """Half-way means: (0, 0, 1, 1) has the mean 0.5 exactly in integers; llvmpipe's float32
    sum of v * float32(1/255) gives (2/255 as float32) * 0.25 * 255 = 0.49999997 and rounds
    to 0, where round-half-up of the integer mean would give 1."""
    s = np.zeros((4, 1, 2, 4), np.uint8)
    s[2:, 0, 0] = 1
    s[:, 0, 1] = np.array([10, 20, 30, 41])[:, None]  # mean 25.25 -> 25
    out = resolve_color(s)
    f = np.float32(1 / 255)
    m = ((np.float32(0) + np.float32(0)) + f + f) * np.float32(0.25)
    assert int(np.rint(m * np.float32(255))) == out[0, 0, 0] == 0
    assert out[0, 1].tolist() == [25, 25, 25, 25]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.floats(0.0, 8.0, allow_nan=False), min_size=8, max_size=8),
       st.sampled_from([2, 4, 8]))
def test_shared_edges_cover_each_sample_once(c: list, n: int) -> None:
    """A convex quad split along either diagonal covers the same samples, each once (the
    per-sample stencil of an 'incr' draw): no sample of a shared edge hit twice or lost."""
    pts = np.array(c).reshape(4, 2)
    centre = pts.mean(axis=0)
    order = np.argsort(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))
    quad = pts[order]
    # convex only (the diagonals split a convex quad into two triangles either way)
    e = [quad[(i + 1) % 4] - quad[i] for i in range(4)]
    cross = [e[i][0] * e[(i + 1) % 4][1] - e[i][1] * e[(i + 1) % 4][0] for i in range(4)]
    if not all(x > 1e-3 for x in cross):
        return
    images = []
    for tris in ([[0, 1, 2], [0, 2, 3]], [[0, 1, 3], [1, 2, 3]]):
        ctx = softocc.create_context(W, H, samples=n)
        ctx.stencil_test = True
        ctx.stencil_op("keep", "keep", "incr")
        ctx.draw(ctx.mesh(to_clip(quad.tolist()), tris))
        images.append(ctx.read_samples()[1])
    assert images[0].max() <= 1
    np.testing.assert_array_equal(images[0], images[1])


def test_parallel_draw_equals_serial_per_sample() -> None:
    """A mesh of 4,096 triangles or more is drawn on every thread (stripes of rows); at
    4x its counts and every sample plane equal the same triangles drawn in serial parts."""
    rng = np.random.default_rng(11)
    n = 5000
    pos = np.column_stack([rng.uniform(-1.1, 1.1, (3 * n, 2)), rng.uniform(-0.9, 0.9, 3 * n)])
    tris = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
    out = []
    for parts in (1, 2):
        ctx = softocc.create_context(300, 260, samples=4)
        ctx.depth_test = True
        ctx.stencil_test = True
        ctx.stencil_op("keep", "incr", "incr")
        q = ctx.query()
        with q:
            for t in np.array_split(tris, parts):
                ctx.draw(ctx.mesh(pos, t))
        out.append((q.result, ctx.read_samples()))
    assert out[0][0] == out[1][0] > 4 * 300 * 260
    for a, b in zip(out[0][1], out[1][1], strict=True):
        np.testing.assert_array_equal(a, b)
