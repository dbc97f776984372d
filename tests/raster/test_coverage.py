"""Exact, hand-computed coverage: counts and pixel sets worked out on paper.

Geometry is in clip coordinates (w = 1, so NDC); on an N-pixel viewport side starting at
v, NDC x maps to window v + (x + 1) * N / 2, and pixel i's centre is at window i + 0.5.
Fill rule (GL window coordinates, y up): a centre exactly on an edge belongs to the
triangle whose left or bottom edge it is, not to the one whose right or top edge it is.
"""

from __future__ import annotations

import numpy as np
import pytest

import softocc

QUAD = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
QUAD_TRIS = np.array([[0, 1, 2], [0, 2, 3]])
HALF = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0]], np.float32)  # lower-left half


def draw(pos: object, tris: object, fb: tuple = (64, 64), viewport: tuple | None = None,
         scissor: tuple | None = None, cull: str | None = None) -> tuple[np.ndarray, int]:
    """(per-pixel fragment counts (H, W), samples_passed) of one draw."""
    ctx = softocc.create_context(*fb)
    if viewport is not None:
        ctx.viewport = viewport
    ctx.scissor = scissor
    ctx.cull_face = cull
    mesh = ctx.mesh(np.asarray(pos, np.float32), np.asarray(tris))
    q = ctx.query("samples_passed", record=True)
    with q:
        ctx.draw(mesh)
    frags = q.fragments
    assert q.result == int(frags.sum())
    return frags, q.result


def window_to_ndc(xy: list, size: int) -> list:
    """Window coordinates of a viewport (0, 0, size, size) -> NDC (exact for these values)."""
    return [[2 * x / size - 1, 2 * y / size - 1, 0] for x, y in xy]


def pixels(frags: np.ndarray) -> set[tuple[int, int]]:
    """The set of (x, y) pixels that got a fragment."""
    return {(int(x), int(y)) for y, x in np.argwhere(frags)}


@pytest.mark.parametrize("fb", [(64, 64), (37, 23), (1, 1), (200, 3), (9, 2500)])
@pytest.mark.parametrize("tris", [QUAD_TRIS, QUAD_TRIS[:, ::-1]], ids=["ccw", "cw"])
def test_full_viewport_quad_covers_every_pixel_once(fb: tuple, tris: np.ndarray) -> None:
    frags, count = draw(QUAD, tris, fb)
    assert count == fb[0] * fb[1]
    assert np.all(frags == 1)


def test_half_triangle_2016() -> None:
    """(-1,-1), (1,-1), (-1,1) on 64x64 is window (0,0), (64,0), (0,64): centre (i+.5, j+.5)
    is inside iff i + j + 1 < 64; the 64 centres with i + j = 63 lie on the hypotenuse, a
    right edge, and are not owned: sum_{i=0}^{62} (63 - i) = 63 * 64 / 2 = 2016."""
    frags, count = draw(HALF, [[0, 1, 2]])
    assert count == 2016
    i, j = np.meshgrid(np.arange(64), np.arange(64))
    assert np.array_equal(frags, (i + j <= 62).astype(np.uint32))


def test_upper_half_owns_the_diagonal() -> None:
    """The other half, (1,-1), (1,1), (-1,1): its hypotenuse is a left edge and owns the 64
    centres on it, so it gets 4096 - 2016 = 2080 and the two halves tile exactly."""
    upper = np.array([[1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    frags, count = draw(upper, [[0, 1, 2]])
    assert count == 2080
    lower, _ = draw(HALF, [[0, 1, 2]])
    assert np.all(frags + lower == 1)


@pytest.mark.parametrize(("viewport", "scissor", "expected"), [
    # viewport inside the framebuffer: its 30 x 16 pixels
    ((10, 20, 30, 16), None, 30 * 16),
    # partly off the left and top: columns 0..23 (32 - 8), rows 50..63 (64 - 50)
    ((-8, 50, 32, 32), None, 24 * 14),
    # larger than the framebuffer on every side: all 64 x 64
    ((-100, -37, 300, 200), None, 64 * 64),
    # scissor (12, 30, 100, 3) inside viewport x 10..39, y 20..35: x 12..39, y 30..32
    ((10, 20, 30, 16), (12, 30, 100, 3), 28 * 3),
    # scissor and viewport disjoint (x 5..14 vs 10..39, y 5..14 vs 20..35): nothing
    ((10, 20, 30, 16), (5, 5, 10, 10), 0),
    # zero-width viewport: nothing
    ((10, 20, 0, 16), None, 0),
])
def test_quad_in_viewport_and_scissor(viewport: tuple, scissor: tuple | None,
                                      expected: int) -> None:
    frags, count = draw(QUAD, QUAD_TRIS, viewport=viewport, scissor=scissor)
    assert count == expected
    if expected:
        vx, vy, vw, vh = viewport
        x0, y0, x1, y1 = max(vx, 0), max(vy, 0), min(vx + vw, 64), min(vy + vh, 64)
        if scissor is not None:
            sx, sy, sw, sh = scissor
            x0, y0, x1, y1 = max(x0, sx), max(y0, sy), min(x1, sx + sw), min(y1, sy + sh)
        assert np.all(frags[y0:y1, x0:x1] == 1)


def test_half_triangle_in_offset_viewport_and_scissor() -> None:
    """HALF in viewport (8, 4, 16, 16) is window (8,4), (24,4), (8,20): relative pixel
    (a, b) = (x - 8, y - 4) is covered iff a + b <= 14 (the diagonal a + b = 15 is not
    owned): 15 + 14 + ... + 1 = 120.  Scissor (8, 4, 4, 16) keeps columns a = 0..3:
    15 + 14 + 13 + 12 = 54."""
    want = {(8 + a, 4 + b) for a in range(16) for b in range(16) if a + b <= 14}
    frags, count = draw(HALF, [[0, 1, 2]], viewport=(8, 4, 16, 16))
    assert count == 120 and pixels(frags) == want
    frags, count = draw(HALF, [[0, 1, 2]], viewport=(8, 4, 16, 16), scissor=(8, 4, 4, 16))
    assert count == 54 and pixels(frags) == {p for p in want if p[0] < 12}


@pytest.mark.parametrize("far", [3.0, 1e6])
def test_clipped_triangle_covering_the_viewport(far: float) -> None:
    """(-1,-1), (far,-1), (-1,far): clipped against x = w and y = w, the rest is the whole
    viewport (the hypotenuse x + y = far - 1 >= 2 passes outside the corner (1, 1))."""
    pos = [[-1, -1, 0], [far, -1, 0], [-1, far, 0]]
    frags, count = draw(pos, [[0, 1, 2]])
    assert count == 64 * 64 and np.all(frags == 1)


@pytest.mark.parametrize(("corners", "expected"), [
    # centre (10.5, 20.5) strictly inside: x, y offsets 0.25 from the legs, sum 0.5 < 1
    ([(10.25, 20.25), (11.25, 20.25), (10.25, 21.25)], {(10, 20)}),
    # the whole triangle between centres: nothing
    ([(10.625, 20.625), (10.875, 20.625), (10.625, 20.875)], set()),
    # right angle exactly on the centre: on the left and the bottom edge, owned
    ([(10.5, 20.5), (11.25, 20.5), (10.5, 21.25)], {(10, 20)}),
    # right angle on the centre, pointing the other way: right and top edges, not owned
    ([(10.5, 20.5), (9.75, 20.5), (10.5, 19.75)], set()),
    # centre on the hypotenuse only: a left edge (going down-left), owned
    ([(11.0, 20.0), (11.0, 21.0), (10.0, 21.0)], {(10, 20)}),
    # centre (10.5, 20.5) on the edge (11, 20) -> (10, 21) of this counter-clockwise
    # triangle: going up, a right edge, not owned; the centre (9.5, 19.5) is strictly inside
    ([(11.0, 20.0), (10.0, 21.0), (9.0, 19.0)], {(9, 19)}),
])
def test_one_pixel_triangles(corners: list, expected: set) -> None:
    pos = window_to_ndc(corners, 64)
    for tris in ([[0, 1, 2]], [[0, 2, 1]]):  # the fill rule does not depend on winding
        frags, count = draw(pos, tris)
        assert pixels(frags) == expected and count == len(expected)


# On an 8x8 framebuffer: the square with corners at the centres of pixels (1, 1) and
# (5, 5), split along its diagonal from (5.5, 1.5) to (1.5, 5.5).
LOWER = [(1.5, 1.5), (5.5, 1.5), (1.5, 5.5)]
UPPER = [(5.5, 5.5), (1.5, 5.5), (5.5, 1.5)]
# LOWER: its bottom edge (row 1) and left edge (column 1) own their centres, its diagonal
# (x + y = 6, i.e. centres (5,1) (4,2) (3,3) (2,4) (1,5)) is a right edge and does not.
LOWER_PIXELS = {(1, 1), (2, 1), (3, 1), (4, 1),
                (1, 2), (2, 2), (3, 2),
                (1, 3), (2, 3),
                (1, 4)}
# UPPER: its top edge (row 5) and right edge (column 5) own nothing; its diagonal is a
# left edge and owns the centres strictly between the corners, (4,2) (3,3) (2,4).
UPPER_PIXELS = {(4, 2),
                (3, 3), (4, 3),
                (2, 4), (3, 4), (4, 4)}


@pytest.mark.parametrize("reverse", [False, True])
def test_edges_through_pixel_centres(reverse: bool) -> None:
    order = [[0, 2, 1]] if reverse else [[0, 1, 2]]
    lower, n_lower = draw(window_to_ndc(LOWER, 8), order, fb=(8, 8))
    upper, n_upper = draw(window_to_ndc(UPPER, 8), order, fb=(8, 8))
    assert pixels(lower) == LOWER_PIXELS and n_lower == 10
    assert pixels(upper) == UPPER_PIXELS and n_upper == 6
    # Together: the 4x4 block of pixels 1..4, each exactly once.
    block = np.zeros((8, 8), np.uint32)
    block[1:5, 1:5] = 1
    assert np.array_equal(lower + upper, block)


def test_culling_by_winding() -> None:
    """HALF is counter-clockwise on screen: front-facing with the default 'ccw'."""
    ccw, cw = [[0, 1, 2]], [[0, 2, 1]]
    assert draw(HALF, ccw, cull="back")[1] == 2016
    assert draw(HALF, cw, cull="back")[1] == 0
    assert draw(HALF, ccw, cull="front")[1] == 0
    assert draw(HALF, cw, cull="front")[1] == 2016
    assert draw(HALF, ccw, cull="front_and_back")[1] == 0
