"""The depth-only fast paths (span blocks, and one block per row for triangles at most
8 pixels wide) against the general per-fragment loop, which a stencil test that always
passes forces: the same counts, the same depth bits, with and without weights."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import softocc
from softocc.raster.setup import BLOCK_COLS, BLOCK_ROWS, setup_triangle, to_window
from softocc.raster.simd import LANES
from tests.helpers import examples

FUNCS = ["<", "<=", ">", ">=", "==", "!=", "always"]


def _small_triangles(rng: np.random.Generator, n: int, size: float) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """``n`` triangles of about ``size`` pixels (NDC units of a 2/width pixel) scattered
    over and past the viewport, at random depths; some share a depth (ties for "==")."""
    centre = rng.uniform(-1.1, 1.1, (n, 1, 2))
    corners = centre + rng.normal(0, size, (n, 3, 2))
    z = np.repeat(rng.choice(np.linspace(-0.9, 0.9, 7), n), 3)[:, None]
    pos = np.hstack([corners.reshape(-1, 2), z]).astype(np.float32)
    return pos, np.arange(3 * n, dtype=np.int32).reshape(n, 3)


def _run(width: int, height: int, pos: np.ndarray, tris: np.ndarray, func: str,
         write: bool, scissor: tuple | None, weights: np.ndarray | None,
         general: bool) -> tuple:
    ctx = softocc.create_context(width, height)
    ctx.depth_test = True
    ctx.depth_func = func
    ctx.depth_mask = write
    ctx.color_mask = (False, False, False, False)
    ctx.scissor = scissor
    ctx.stencil_test = general
    ctx.stencil_func("always", 0)
    mesh = ctx.mesh(pos, tris)
    q = ctx.query(weights=weights)
    with q:
        ctx.draw(mesh)
        ctx.draw(mesh)
    return q.result, q.weighted if weights is not None else None, ctx.read_depth().tobytes()


@settings(max_examples=examples(0.3))
@given(seed=st.integers(0, 10_000), func=st.sampled_from(FUNCS), write=st.booleans(),
       width=st.sampled_from([LANES, LANES + 3, 17, 64]), size=st.sampled_from([0.02, 0.1, 1.0]),
       scissor=st.booleans(), weighted=st.booleans())
def test_fast_paths_equal_the_general_loop(seed: int, func: str, write: bool, width: int,
                                           size: float, scissor: bool,
                                           weighted: bool) -> None:
    """Small, narrow and large triangles, framebuffers from LANES pixels wide (blocks
    pushed left to end inside the row), scissor boxes that cut large triangles down to
    narrow ones: the fast paths give the general loop's count, weight sum and depth."""
    rng = np.random.default_rng(seed)
    height = 24
    pos, tris = _small_triangles(rng, 40, size)
    box = (int(rng.integers(0, width // 2)), 3, int(rng.integers(1, LANES + 2)), 15) \
        if scissor else None
    weights = rng.random((height, width)).astype(np.float32) if weighted else None
    fast = _run(width, height, pos, tris, func, write, box, weights, False)
    general = _run(width, height, pos, tris, func, write, box, weights, True)
    assert fast == general


def block_start(pos: np.ndarray, width: int, height: int, box: tuple | None) -> int:
    """The block path's first column that the setup gives the triangle ``pos`` (3 NDC
    vertices) on a width x height framebuffer cut by the scissor ``box``: -1 for the
    spans."""
    f = np.float32
    recs = [to_window(f(x), f(y), f(z), f(1), f(width / 2), f(height / 2), f(width / 2),
                      f(height / 2), True) for x, y, z in pos]
    x0, y0, w, h = box if box is not None else (0, 0, width, height)
    ok, _, _, ints, _ = setup_triangle(recs[0], recs[1], recs[2], 0, True,
                                       (x0, y0, x0 + w - 1, y0 + h - 1), width)
    assert ok
    return ints[-1]  # the setup's ints end with the block's first column


def test_triangles_outside_the_block_limits_take_the_spans_and_agree() -> None:
    """A sliver 4 pixels wide and taller than BLOCK_ROWS rows; a triangle across a
    4096-pixel row (wider than BLOCK_COLS) that a scissor box narrows to 3 columns: the
    setup sends both to the spans, with the general loop's result; a small triangle
    takes the block path."""
    h = BLOCK_ROWS + 40
    sliver = np.array([[-1.0, -1.0, 0.0], [-1.0 + 8.0 / 64, -1.0, 0.0], [-1.0, 1.0, 0.5]],
                      np.float32)
    wide = np.array([[-1.0, -1.0, 0.2], [1.0, -1.0, 0.2], [-1.0, 1.0, 0.2]], np.float32)
    small = np.array([[-1.0, -1.0, 0.2], [-1.0 + 2.0 * BLOCK_COLS / 4096 / 4, -1.0, 0.2],
                      [-1.0, -0.5, 0.2]], np.float32)
    assert block_start(small, 4096, 16, None) == 0
    tris = np.array([[0, 1, 2]], np.int32)
    for (w, hh), pos, box in (((64, h), sliver, None), ((4096, 16), wide, (1000, 0, 3, 16))):
        assert block_start(pos, w, hh, box) == -1
        fast = _run(w, hh, pos, tris, "<", True, box, None, False)
        general = _run(w, hh, pos, tris, "<", True, box, None, True)
        assert fast == general
        assert fast[0] >= min(hh, BLOCK_ROWS)  # it drew, on every row


def test_a_scissor_box_cuts_a_block_triangle_on_both_sides() -> None:
    """A triangle 7 pixels wide takes the block path; scissor boxes cut it on the left,
    on the right and on both sides: its lanes outside the box count nothing, as in the
    general loop (the box's columns, counted in the unscissored depth)."""
    w, h = 64, 16
    px = 2.0 / w
    pos = np.array([[-1.0 + 10.5 * px, -0.9, 0.3], [-1.0 + 17.5 * px, -0.9, 0.3],
                    [-1.0 + 10.5 * px, 0.6, 0.3]], np.float32)
    tris = np.array([[0, 1, 2]], np.int32)
    full = _run(w, h, pos, tris, "<", True, None, None, False)
    covered = np.frombuffer(full[2], np.float32).reshape(h, w) < 1.0
    for box in ((12, 0, 3, h), (0, 0, 13, h), (14, 0, 50, h), (11, 2, 5, 9)):
        assert block_start(pos, w, h, box) >= 0
        fast = _run(w, h, pos, tris, "<", True, box, None, False)
        general = _run(w, h, pos, tris, "<", True, box, None, True)
        assert fast == general
        x0, y0, bw, bh = box
        # two draws in the query: the second fails "<" everywhere
        assert fast[0] == covered[y0:y0 + bh, x0:x0 + bw].sum() > 0
