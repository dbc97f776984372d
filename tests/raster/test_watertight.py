"""Watertightness: triangulations that tile a region hit each pixel of it exactly once.

Overdraw is counted in the stencil buffer (test always passes, depth-pass op 'incr'), so
read_stencil() is the number of fragments each pixel got: it must be 1 on the tiled area,
0 elsewhere.  Geometry is in clip coordinates; a tiling of the NDC square [-1, 1]^2 tiles
the viewport, whose edges fall between pixel centres.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import softocc
from tests import slowref

FBS = [(16, 16), (33, 20), (64, 48)]


def zipper(lo: list[int], hi: list[int], rng: np.random.Generator) -> list[list[int]]:
    """Triangles joining two rows of vertex indices (each row left to right, ``lo``
    below ``hi``), counter-clockwise, each step advancing a random row: a strip whose
    shared edges run at random slopes."""
    tris, i, j = [], 0, 0
    while i < len(lo) - 1 or j < len(hi) - 1:
        if j == len(hi) - 1 or (i < len(lo) - 1 and rng.random() < 0.5):
            tris.append([lo[i], lo[i + 1], hi[j]])
            i += 1
        else:
            tris.append([lo[i], hi[j + 1], hi[j]])
            j += 1
    return tris


def overdraw(pos: np.ndarray, tris: np.ndarray, fb: tuple, viewport: tuple) -> np.ndarray:
    """Stencil image after one draw counting every fragment, (H, W) int."""
    ctx = softocc.create_context(*fb)
    ctx.viewport = viewport
    ctx.stencil_test = True
    ctx.stencil_func("always", 0)
    ctx.stencil_op("keep", "keep", "incr")
    ctx.draw(ctx.mesh(pos, tris))
    return ctx.read_stencil().astype(int)


def viewport_mask(fb: tuple, viewport: tuple) -> np.ndarray:
    W, H = fb
    vx, vy, vw, vh = viewport
    m = np.zeros((H, W), int)
    m[max(vy, 0):max(min(vy + vh, H), 0), max(vx, 0):max(min(vx + vw, W), 0)] = 1
    return m


def pixel_centres_ndc(fb: tuple, viewport: tuple) -> tuple[np.ndarray, np.ndarray]:
    """NDC of every pixel centre of the framebuffer, (H, W) each."""
    W, H = fb
    vx, vy, vw, vh = viewport
    x, y = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    return 2 * (x - vx) / vw - 1, 2 * (y - vy) / vh - 1


def snapped_ok(pos: np.ndarray, tris: np.ndarray, viewport: tuple) -> bool:
    """Whether every (counter-clockwise built) triangle still has area >= 0 after snapping,
    so the snapped triangles still tile (a flipped sliver would overlap its neighbour)."""
    win = [slowref.window(tuple(p) + (True,), viewport)[:2] for p in pos]
    return all(slowref.edge(win[a], win[b], win[c]) >= 0 for a, b, c in tris)


def with_w(ndc_xy: np.ndarray, rng: np.random.Generator, perspective: bool) -> np.ndarray:
    """Clip coordinates (x*w, y*w, z*w, w) of NDC points, w = 1 or random per vertex."""
    n = len(ndc_xy)
    w = rng.uniform(0.3, 5.0, n) if perspective else np.ones(n)
    z = rng.uniform(-0.9, 0.9, n)
    return np.column_stack([ndc_xy * w[:, None], z * w, w]).astype(np.float32)


def shuffle_winding(tris: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Reverse a random half of the triangles (culling is off: winding must not matter)."""
    flip = rng.random(len(tris)) < 0.5
    out = tris.copy()
    out[flip] = out[flip][:, ::-1]
    return out


def grid_triangles(nx: int, ny: int, rng: np.random.Generator) -> np.ndarray:
    """Two counter-clockwise triangles per cell of an (nx+1) x (ny+1) vertex grid (row-major),
    split along a random diagonal."""
    tris = []
    for j in range(ny):
        for i in range(nx):
            a, b = j * (nx + 1) + i, j * (nx + 1) + i + 1
            c, d = b + nx + 1, a + nx + 1
            tris += [[a, b, c], [a, c, d]] if rng.random() < 0.5 else [[a, b, d], [b, c, d]]
    return np.array(tris)


def cuts(rng: np.random.Generator, n: int, min_gap: float) -> np.ndarray:
    """-1 = c_0 < c_1 < ... < c_n = 1 with random interior cuts."""
    inner = np.sort(rng.uniform(-1, 1, n - 1))
    c = np.concatenate([[-1.0], inner, [1.0]])
    assume(np.all(np.diff(c) > min_gap))
    return c


viewports = st.tuples(st.sampled_from(FBS), st.integers(-12, 12), st.integers(-12, 12),
                      st.integers(3, 70), st.integers(3, 70)).map(
    lambda t: (t[0], (t[1], t[2], t[3], t[4])))


def check_tiles_viewport(pos: np.ndarray, tris: np.ndarray, fb: tuple, viewport: tuple,
                         rng: np.random.Generator) -> None:
    assume(snapped_ok(pos, tris, viewport))
    got = overdraw(pos, shuffle_winding(tris, rng), fb, viewport)
    want = viewport_mask(fb, viewport)
    bad = np.argwhere(got != want)
    assert len(bad) == 0, (f"{len(bad)} pixels not hit exactly once, e.g. (x, y, count) "
                           f"{[(x, y, got[y, x]) for y, x in bad[:6]]}")


@given(fbvp=viewports, nx=st.integers(1, 9), ny=st.integers(1, 9),
       jitter=st.sampled_from([0.0, 0.1, 0.3]), perspective=st.booleans(),
       seed=st.integers(0, 2**32 - 1))
def test_perturbed_grid(fbvp: tuple, nx: int, ny: int, jitter: float, perspective: bool,
                        seed: int) -> None:
    """A grid with random cut lines and interior vertices moved by up to `jitter` of a cell;
    boundary vertices slide along the boundary only."""
    fb, vp = fbvp
    rng = np.random.default_rng(seed)
    xs, ys = cuts(rng, nx, 0.02), cuts(rng, ny, 0.02)
    X, Y = np.meshgrid(xs, ys)
    dx = rng.uniform(-jitter, jitter, X.shape) * (2 / nx)
    dy = rng.uniform(-jitter, jitter, Y.shape) * (2 / ny)
    X[:, 1:-1] += dx[:, 1:-1]  # left and right columns keep x = -1, 1
    Y[1:-1, :] += dy[1:-1, :]  # bottom and top rows keep y = -1, 1
    assume(np.all(np.abs(X) <= 1) and np.all(np.abs(Y) <= 1))
    pos = with_w(np.column_stack([X.ravel(), Y.ravel()]), rng, perspective)
    check_tiles_viewport(pos, grid_triangles(nx, ny, rng), fb, vp, rng)


@given(fbvp=viewports, per_side=st.lists(st.integers(0, 6), min_size=4, max_size=4),
       centre=st.tuples(st.floats(-0.95, 0.95), st.floats(-0.95, 0.95)),
       perspective=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_fan_around_interior_point(fbvp: tuple, per_side: list, centre: tuple,
                                   perspective: bool, seed: int) -> None:
    """A fan from an interior point to the corners and random points on each side."""
    fb, vp = fbvp
    rng = np.random.default_rng(seed)
    ring = []
    # Counter-clockwise: bottom left->right, right bottom->top, top right->left, left down.
    for side, k in enumerate(per_side):
        t = np.concatenate([[-1.0], np.sort(rng.uniform(-1, 1, k))])
        for s in (t if side < 2 else -t):
            ring.append([(s, -1), (1, s), (s, 1), (-1, s)][side])
    pts = np.array([centre] + ring, dtype=np.float64)
    n = len(ring)
    tris = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    pos = with_w(pts, rng, perspective)
    check_tiles_viewport(pos, tris, fb, vp, rng)


@given(fbvp=viewports, rows=st.integers(1, 4), per_row=st.integers(1, 25),
       perspective=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_sliver_strips(fbvp: tuple, rows: int, per_row: int, perspective: bool,
                       seed: int) -> None:
    """Horizontal strips between levels of vertices clustered a hair apart (gaps down to
    1e-5 of the viewport), zipped together in a random order: needle triangles."""
    fb, vp = fbvp
    rng = np.random.default_rng(seed)
    levels = cuts(rng, rows, 0.05)
    pts, ids = [], []
    for y in levels:
        base = rng.uniform(-1, 1, max(1, per_row // 5))
        xs = (rng.choice(base, per_row) + rng.normal(size=per_row) * 10 ** rng.uniform(-5, -2))
        xs = np.concatenate([[-1.0], np.sort(xs[np.abs(xs) < 1]), [1.0]])
        ids.append(list(range(len(pts), len(pts) + len(xs))))
        pts += [(x, y) for x in xs]
    tris = [t for lo, hi in zip(ids, ids[1:], strict=False) for t in zipper(lo, hi, rng)]
    pos = with_w(np.array(pts), rng, perspective)
    check_tiles_viewport(pos, np.array(tris), fb, vp, rng)


@given(size=st.sampled_from([8, 16, 32]), offset=st.tuples(st.integers(-4, 4),
                                                             st.integers(-4, 4)),
       cols=st.sets(st.integers(0, 31), max_size=6), rows=st.sets(st.integers(0, 31),
                                                                   max_size=6),
       moves=st.integers(0, 6), w_exp=st.integers(-2, 2), seed=st.integers(0, 2**32 - 1))
def test_grid_through_pixel_centres(size: int, offset: tuple, cols: set, rows: set,
                                    moves: int, w_exp: int, seed: int) -> None:
    """Grid lines exactly on pixel centres (window c + 0.5, exact in float32 for these
    power-of-two viewports and w), some interior vertices moved to other centres: edges
    run through rows of centres, and only the fill rule decides who gets them."""
    rng = np.random.default_rng(seed)
    vp = (offset[0], offset[1], size, size)

    def lines(cs: set) -> np.ndarray:
        inner = sorted(2 * (c + 0.5) / size - 1 for c in cs if c < size)
        return np.array([-1.0] + inner + [1.0])

    xs, ys = lines(cols), lines(rows)
    X, Y = np.meshgrid(xs, ys)
    ny, nx = X.shape[0] - 1, X.shape[1] - 1
    for _ in range(moves):
        if nx > 1 and ny > 1:
            j, i = rng.integers(1, ny), rng.integers(1, nx)
            X[j, i] += 2 * rng.integers(-1, 2) / size  # one pixel, still on a centre
            Y[j, i] += 2 * rng.integers(-1, 2) / size
    w = 2.0 ** w_exp
    pos = np.column_stack([X.ravel() * w, Y.ravel() * w, np.zeros(X.size), np.full(X.size, w)])
    check_tiles_viewport(pos.astype(np.float32), grid_triangles(nx, ny, rng), (24, 24), vp,
                         rng)


# Fine grids on small viewports often snap a cell inside out (no longer a tiling, so
# ``snapped_ok`` filters them): at random, that sometimes filtered enough examples for
# hypothesis to stop the test.
@settings(suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(fbvp=viewports, n=st.integers(1, 8), a=st.floats(-0.5, 0.5), b=st.floats(-0.5, 0.5),
       r=st.floats(-0.9, 0.9), seed=st.integers(0, 2**32 - 1))
def test_grid_crossing_the_near_plane(fbvp: tuple, n: int, a: float, b: float, r: float,
                                      seed: int) -> None:
    """A perturbed grid tiling the viewport, each vertex with its own w (perspective), and
    z = a x + b y + c w in clip space: the near plane z + w >= 0 then keeps exactly the
    screen half-plane a X + b Y + c + 1 >= 0 (X, Y in NDC), and cuts shared edges of
    neighbouring triangles.  The kept pieces must not overlap (count <= 1), and must cover
    every centre more than a pixel inside the half-plane and none more than a pixel out."""
    fb, vp = fbvp
    s = abs(a) + abs(b)
    assume(s > 0.05)
    c = -1 + r * s  # the line crosses the square; the far plane (1 - c - s >= 0.1) does not
    rng = np.random.default_rng(seed)
    X, Y = np.meshgrid(cuts(rng, n, 0.02), cuts(rng, n, 0.02))
    X[:, 1:-1] += rng.uniform(-0.2, 0.2, X[:, 1:-1].shape) * (2 / n)
    Y[1:-1, :] += rng.uniform(-0.2, 0.2, Y[1:-1, :].shape) * (2 / n)
    assume(np.all(np.abs(X) <= 1) and np.all(np.abs(Y) <= 1))
    w = rng.uniform(0.2, 5.0, X.size).astype(np.float32)
    x = (X.ravel() * w).astype(np.float32)
    y = (Y.ravel() * w).astype(np.float32)
    z = (a * x + b * y + c * w).astype(np.float32)
    pos = np.column_stack([x, y, z, w])
    tris = grid_triangles(n, n, rng)
    assume(snapped_ok(pos, tris, vp))
    got = overdraw(pos, shuffle_winding(tris, rng), fb, vp)
    inside = viewport_mask(fb, vp)
    px, py = pixel_centres_ndc(fb, vp)
    # Signed distance, in pixels, of each centre to the line (positive: kept side).
    dist = (a * px + b * py + c + 1) / np.hypot(2 * a / vp[2], 2 * b / vp[3])
    assert got.max() <= 1
    assert np.all(got[(dist > 1) & (inside == 1)] == 1)
    assert np.all(got[(dist < -1) | (inside == 0)] == 0)


def quad_grid(origin: np.ndarray, e1: np.ndarray, e2: np.ndarray, k: int) -> tuple:
    """dEQP's fill-rule geometry: k x k quads with corners origin + s e1 + t e2, s and t in
    {-k/2, ..., k/2} (window coordinates); each quad two triangles sharing a diagonal."""
    g = np.arange(k + 1) - k / 2
    S, T = np.meshgrid(g, g)
    xy = origin + S.ravel()[:, None] * e1 + T.ravel()[:, None] * e2
    tris = []
    for j in range(k):
        for i in range(k):
            a, b = j * (k + 1) + i, j * (k + 1) + i + 1
            tris += [[a, b, b + k + 1], [a, b + k + 1, a + k + 1]]
    return xy, np.array(tris)


# Grid directions: a random rotation and cell size (pixels), or an integer vector (p, q)
# with e2 = (-q, p), which keeps every vertex of a grid rooted at a pixel centre on a pixel
# centre, so grid lines and diagonals run through rows of centres.
directions = st.one_of(
    st.tuples(st.floats(0, 2 * np.pi), st.floats(2.0, 24.0)).map(
        lambda t: t[1] * np.array([np.cos(t[0]), np.sin(t[0])])),
    st.tuples(st.integers(-4, 4), st.integers(0, 4)).filter(lambda t: t != (0, 0)).map(
        lambda t: np.array(t, dtype=np.float64)),
)
square_viewports = st.tuples(st.sampled_from(FBS), st.integers(-12, 12), st.integers(-12, 12),
                             st.sampled_from([8, 16, 32, 64])).map(
    lambda t: (t[0], (t[1], t[2], t[3], t[3])))


def to_ndc(xy: np.ndarray, vp: tuple) -> np.ndarray:
    """Window coordinates -> NDC (exact for pixel centres on power-of-two viewports)."""
    return np.column_stack([2 * (xy[:, 0] - vp[0]) / vp[2] - 1, 2 * (xy[:, 1] - vp[1]) / vp[3] - 1])


@given(fbvp=square_viewports, e1=directions, shift=st.tuples(st.integers(-3, 3),
                                                              st.integers(-3, 3)),
       reverse=st.booleans(), projected=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_deqp_fill_rules_clipped_full(fbvp: tuple, e1: np.ndarray, shift: tuple,
                                      reverse: bool, projected: bool, seed: int) -> None:
    """A rotated grid of quads larger than the viewport on every side (clipped against the
    x and y planes; projected: random w per vertex): every viewport pixel exactly once, in
    either winding."""
    fb, vp = fbvp
    rng = np.random.default_rng(seed)
    e2 = np.array([-e1[1], e1[0]])
    origin = np.array([vp[0] + vp[2] // 2, vp[1] + vp[3] // 2]) + np.array(shift) + 0.5
    # The grid's inscribed circle must contain the viewport: radius S/sqrt(2) + |shift|.
    k = 2 * int(np.ceil((vp[2] / np.sqrt(2) + 5) / np.hypot(*e1))) + 2
    xy, tris = quad_grid(origin, e1, e2, k)
    pos = with_w(to_ndc(xy, vp), rng, projected)
    got = overdraw(pos, tris[:, ::-1] if reverse else tris, fb, vp)
    assert np.array_equal(got, viewport_mask(fb, vp))


@given(fbvp=square_viewports, e1=directions, k=st.integers(1, 8),
       at=st.tuples(st.integers(-40, 40), st.integers(-40, 40)), reverse=st.booleans(),
       projected=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_deqp_fill_rules_clipped_partly(fbvp: tuple, e1: np.ndarray, k: int, at: tuple,
                                        reverse: bool, projected: bool, seed: int) -> None:
    """The rotated grid partly outside the viewport: no pixel twice, every centre more than a
    pixel inside the (clipped) grid once, none more than a pixel outside it."""
    fb, vp = fbvp
    rng = np.random.default_rng(seed)
    e2 = np.array([-e1[1], e1[0]])
    origin = np.array([vp[0] + vp[2] // 2, vp[1] + vp[3] // 2]) + np.array(at) + 0.5
    xy, tris = quad_grid(origin, e1, e2, k)
    pos = with_w(to_ndc(xy, vp), rng, projected)
    got = overdraw(pos, tris[:, ::-1] if reverse else tris, fb, vp)
    # Grid coordinates (s, t) of each pixel centre; |e1| = |e2| and e1 is orthogonal to
    # e2, so the pixel distance to the grid's boundary is (k/2 - max(|s|, |t|)) |e1|.
    W, H = fb
    px, py = np.meshgrid(np.arange(W) + 0.5 - origin[0], np.arange(H) + 0.5 - origin[1])
    L2 = e1 @ e1
    s_, t_ = (px * e1[0] + py * e1[1]) / L2, (px * e2[0] + py * e2[1]) / L2
    inner = (k / 2 - np.maximum(np.abs(s_), np.abs(t_))) * np.sqrt(L2)
    inside = viewport_mask(fb, vp)
    assert got.max() <= 1
    assert np.all(got[(inner > 1) & (inside == 1)] == 1)
    assert np.all(got[(inner < -1) | (inside == 0)] == 0)


@given(fbvp=viewports, R=st.sampled_from([1e2, 1e4, 1e5]), per_row=st.integers(1, 30),
       angle=st.floats(0, 2 * np.pi), seed=st.integers(0, 2**32 - 1))
def test_huge_strip_clipped_into_the_viewport(fbvp: tuple, R: float, per_row: int,
                                              angle: float, seed: int) -> None:
    """A strip between the rows y = -R and y = R (NDC), rotated, whose long edges cross the
    viewport: each shared edge is clipped by both of its triangles, from far-away endpoints,
    and they must make the same vertices (no pixel twice).  The clipped boundary is only as
    exact as float32 at R, so coverage is required a few ulps of R inside the viewport."""
    fb, vp = fbvp
    rng = np.random.default_rng(seed)
    spread = 10 ** rng.uniform(0, np.log10(R))
    rows = [np.concatenate([[-R], np.sort(rng.uniform(-spread, spread, per_row)), [R]])
            for _ in range(2)]
    pts = [(x, -R) for x in rows[0]] + [(x, R) for x in rows[1]]
    lo, hi = list(range(len(rows[0]))), list(range(len(rows[0]), len(pts)))
    tris = zipper(lo, hi, rng)
    co, si = np.cos(angle), np.sin(angle)
    xy = np.array(pts) @ np.array([[co, si], [-si, co]])
    pos = np.column_stack([xy, np.zeros(len(pts)), np.ones(len(pts))])
    got = overdraw(pos.astype(np.float32), shuffle_winding(np.array(tris), rng), fb, vp)
    inside = viewport_mask(fb, vp)
    margin = 1 + 8 * R * 2.0**-23 * max(vp[2], vp[3]) / 2  # pixels
    W, H = fb
    x, y = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    deep = np.minimum.reduce([x - vp[0], vp[0] + vp[2] - x, y - vp[1], vp[1] + vp[3] - y])
    assert got.max() <= 1
    assert np.all(got[(deep > margin) & (inside == 1)] == 1)
    assert np.all(got[inside == 0] == 0)
