"""The compiled pipeline against tests/slowref.py, pixel for pixel, on random triangles.

Every case draws through the public API and compares the per-pixel fragment image of a
recording samples_passed query (and its count) with the slow reference's.  Many triangles
go into one draw (compared against the summed reference image), and some are drawn one by
one.  Seeds are fixed, so a failure reproduces.
"""

from __future__ import annotations

import numpy as np
import pytest

import softocc
from tests import slowref

FB = (48, 40)


def soft_draw(pos: np.ndarray, tris: np.ndarray, fb: tuple = FB, *, mvp=None,
              viewport: tuple | None = None, scissor: tuple | None = None,
              cull: str | None = None, front_face: str = "ccw", depth: bool = False):
    """Draw with softocc; returns (fragments (H, W) int64, query result[, depth buffer])."""
    ctx = softocc.create_context(*fb)
    if viewport is not None:
        ctx.viewport = viewport
    ctx.scissor = scissor
    ctx.cull_face = cull
    ctx.front_face = front_face
    if depth:
        ctx.depth_test = True
        ctx.depth_func = "always"
    mesh = ctx.mesh(pos, tris)
    q = ctx.query("samples_passed", record=True)
    with q:
        ctx.draw(mesh, mvp=mvp)
    out = (q.fragments.astype(np.int64), q.result)
    return out + (ctx.read_depth(),) if depth else out


def assert_same(got: np.ndarray, count: int, want: np.ndarray, what: str) -> None:
    assert count == int(got.sum()), f"{what}: query result {count} != recorded {got.sum()}"
    if not np.array_equal(got, want):
        bad = np.argwhere(got != want)
        detail = ", ".join(f"(x={x}, y={y}): got {got[y, x]} want {want[y, x]}"
                           for y, x in bad[:8])
        raise AssertionError(f"{what}: {len(bad)} pixels differ: {detail}")
    assert count == int(want.sum())


def check(pos: np.ndarray, tris: np.ndarray, fb: tuple = FB, what: str = "", **state) -> int:
    """Draw ``tris`` in one draw with both rasterizers and compare; returns the count."""
    got, count = soft_draw(pos, tris, fb, **state)
    want = slowref.rasterize_mesh(pos, tris, fb, **state)
    assert_same(got, count, want, what)
    return count


# ---- random clip-space triangles (n, 3, 4) float32 -------------------------------------
def homog(ndc: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Clip coordinates (x, y, z) = ndc * w, with that w."""
    return np.concatenate([ndc * w[..., None], w[..., None]], axis=-1).astype(np.float32)


def gen_small(rng: np.random.Generator, n: int, vp: tuple) -> np.ndarray:
    """Triangles of 0.2 to 10 pixels around random points (some off the viewport)."""
    size = np.exp(rng.uniform(np.log(0.2), np.log(10.0), (n, 1, 1)))
    centre = rng.uniform(-1.2, 1.2, (n, 1, 2))
    xy = centre + rng.normal(size=(n, 3, 2)) * size * 2 / np.array(vp[2:])
    z = rng.uniform(-0.95, 0.95, (n, 3, 1))
    return homog(np.concatenate([xy, z], -1), rng.uniform(0.5, 3.0, (n, 3)))


def gen_huge(rng: np.random.Generator, n: int, vp: tuple) -> np.ndarray:
    """Vertices up to 1e6 in NDC (clipped against x and y), sometimes far past z too."""
    xy = rng.choice([-1, 1], (n, 3, 2)) * 10 ** rng.uniform(-0.5, 6, (n, 3, 2))
    z = rng.uniform(-0.9, 0.9, (n, 3, 1)) * np.where(rng.random((n, 1, 1)) < 0.3, 1e3, 1)
    return homog(np.concatenate([xy, z], -1), 10 ** rng.uniform(-1, 1, (n, 3)))


def gen_sliver(rng: np.random.Generator, n: int, vp: tuple) -> np.ndarray:
    """Needles: the third vertex a tiny distance off the segment between the other two."""
    a = rng.uniform(-1.3, 1.3, (n, 2))
    b = a + rng.normal(size=(n, 2)) * rng.choice([0.05, 0.5, 2.0], (n, 1))
    t = rng.uniform(-0.5, 1.5, (n, 1))
    perp = np.stack([a[:, 1] - b[:, 1], b[:, 0] - a[:, 0]], 1)
    c = a + t * (b - a) + perp * 10 ** rng.uniform(-7, -2, (n, 1))
    xy = np.stack([a, b, c], 1)
    z = rng.uniform(-0.5, 0.5, (n, 3, 1))
    return homog(np.concatenate([xy, z], -1), rng.uniform(0.5, 2.0, (n, 3)))


def gen_lattice(rng: np.random.Generator, n: int, vp: tuple) -> np.ndarray:
    """Window coordinates on the 1/512-pixel lattice, exact through the transform (the
    viewport size is a power of two, w too): vertices on pixel centres (xw = i + 0.5), on
    pixel edges (xw = i) and on exact half-subpixel ties (odd multiples of 1/512 from a
    centre; centre +- 1/512 rounds half to even onto the centre), so edges run through
    centres and the snap's tie rule decides coverage."""
    vx, vy, vw, vh = vp
    lo = np.array([vx, vy]) * 512
    base = rng.integers(lo - 2 * 512, lo + np.array([vw, vh]) * 512 + 2 * 512, (n, 1, 2))
    off = rng.integers(-6 * 512, 6 * 512, (n, 3, 2)) * rng.choice([1, 8], (n, 1, 1)) // 8
    k = base + off
    kind = rng.integers(0, 5, (n, 3, 2))
    centre = k // 512 * 512 + 256
    k = np.where(kind == 0, centre, k)  # pixel centre
    k = np.where(kind == 1, k // 512 * 512, k)  # pixel edge
    k = np.where(kind == 2, centre + rng.choice([-1, 1], k.shape), k)  # tie onto a centre
    k = np.where(kind == 3, k | 1, k)  # a tie anywhere
    win = k / 512
    ndc = (win - (np.array([vx, vy]) + np.array([vw, vh]) / 2)) / (np.array([vw, vh]) / 2)
    z = rng.uniform(-0.5, 0.5, (n, 3, 1))
    w = 2.0 ** rng.integers(-2, 3, (n, 3))
    return homog(np.concatenate([ndc, z], -1), w)


def gen_near_far(rng: np.random.Generator, n: int, vp: tuple) -> np.ndarray:
    """Triangles crossing the near plane (z < -w) and the far plane (z > w)."""
    xy = rng.uniform(-1.5, 1.5, (n, 3, 2))
    z = rng.uniform(-3.0, 3.0, (n, 3, 1))
    return homog(np.concatenate([xy, z], -1), rng.uniform(0.2, 4.0, (n, 3)))


def gen_behind(rng: np.random.Generator, n: int, vp: tuple) -> np.ndarray:
    """Vertices with w < 0: one, two or all three behind the eye."""
    c = rng.uniform(-2.0, 2.0, (n, 3, 4))
    behind = rng.integers(0, 4, (n, 1))  # how many vertices get w < 0
    c[..., 3] = np.abs(c[..., 3]) * np.where(np.arange(3) < behind, -1, 1)
    return c.astype(np.float32)


GENERATORS = {
    "small": gen_small,
    "huge": gen_huge,
    "sliver": gen_sliver,
    "lattice": gen_lattice,
    "near_far": gen_near_far,
    "behind": gen_behind,
}

# (viewport, scissor): the whole framebuffer, offset inside, partly outside on each side,
# odd sizes (half-pixel viewport centre), a scissor box.
VIEWS = [
    ((0, 0, 48, 40), None),
    ((5, 3, 32, 16), None),
    ((-13, -7, 64, 32), None),
    ((20, 25, 64, 64), (4, 6, 37, 29)),
    ((3, -2, 37, 45), None),
    ((-1, 2, 50, 37), (0, 0, 17, 40)),
]
CULLS = [(None, "ccw"), ("back", "ccw"), ("front", "cw"), ("back", "cw")]
N_BATCH = 400


def cases() -> list:
    out = []
    for name in GENERATORS:
        for i, (vp, _sc) in enumerate(VIEWS):
            if name == "lattice" and any(s & (s - 1) for s in vp[2:]):
                continue  # the lattice is exact only for power-of-two viewport sizes
            out.append(pytest.param(name, i, id=f"{name}-view{i}"))
    return out


@pytest.mark.parametrize(("name", "view"), cases())
def test_batched_random_triangles(name: str, view: int) -> None:
    """N_BATCH random triangles in one draw; the summed reference image must match."""
    seed = 1000 * list(GENERATORS).index(name) + view
    rng = np.random.default_rng(seed)
    vp, sc = VIEWS[view]
    cull, ff = CULLS[seed % len(CULLS)]
    clip = GENERATORS[name](rng, N_BATCH, vp)
    pos = clip.reshape(-1, 4)
    tris = np.arange(len(pos)).reshape(-1, 3)
    total = check(pos, tris, what=f"{name} seed {seed}", viewport=vp, scissor=sc, cull=cull,
                  front_face=ff)
    if name not in ("behind", "sliver"):
        assert total > 0  # the case is not vacuous


@pytest.mark.parametrize("name", list(GENERATORS))
def test_single_random_triangles(name: str) -> None:
    """Triangles drawn one per draw, each compared on its own."""
    rng = np.random.default_rng(77 + list(GENERATORS).index(name))
    vp = (0, 0, 32, 32) if name == "lattice" else (2, 1, 43, 37)
    clip = GENERATORS[name](rng, 100, vp)
    for t, tri in enumerate(clip):
        check(tri, np.array([[0, 1, 2]]), viewport=vp, what=f"{name} triangle {t}: {tri.tolist()}")


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1 / np.tan(fov_y / 2)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


@pytest.mark.parametrize("seed", range(6))
def test_mvp_perspective_scene(seed: int) -> None:
    """A random perspective camera inside a cloud of triangles (so some cross the near
    plane and some lie behind the eye); the mvp transform is part of what is compared."""
    rng = np.random.default_rng(500 + seed)
    n = 150
    centre = rng.uniform(-3, 3, (n, 1, 3))
    pos = (centre + rng.normal(size=(n, 3, 3)) * rng.choice([0.05, 0.5, 3], (n, 1, 1)))
    view = np.eye(4)
    view[:3, :3] = random_rotation(rng)
    view[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    mvp = (perspective(rng.uniform(0.5, 2.0), FB[0] / FB[1], rng.choice([0.01, 0.3]),
                       rng.choice([5.0, 100.0])) @ view).astype(np.float32)
    vp, sc = VIEWS[seed % len(VIEWS)]
    cull, ff = CULLS[seed % len(CULLS)]
    pos = pos.reshape(-1, 3).astype(np.float32)
    tris = np.arange(len(pos)).reshape(-1, 3)
    assert check(pos, tris, mvp=mvp, viewport=vp, scissor=sc, cull=cull, front_face=ff,
                 what=f"mvp seed {seed}") > 0


def test_large_framebuffer_random_triangles() -> None:
    """A bigger, non-square framebuffer with an odd viewport: medium triangles."""
    rng = np.random.default_rng(4242)
    fb, vp = (150, 97), (-3, 5, 151, 91)
    clip = np.concatenate([gen_small(rng, 60, vp), gen_sliver(rng, 60, vp),
                           gen_near_far(rng, 20, vp)])
    pos = clip.reshape(-1, 4)
    assert check(pos, np.arange(len(pos)).reshape(-1, 3), fb, viewport=vp,
                 what="large framebuffer") > 0


def test_depth_against_reference_plane() -> None:
    """With depth_func 'always' each covered pixel holds its fragment's z: within float32
    error of the plane through the three window-space vertices."""
    rng = np.random.default_rng(9)
    vp = (0, 0, 48, 40)
    clip = np.concatenate([gen_small(rng, 30, vp), gen_near_far(rng, 30, vp)])
    checked = 0
    for t, tri in enumerate(clip):
        tris = np.array([[0, 1, 2]])
        got, count, zbuf = soft_draw(tri, tris, depth=True)
        want, zref = slowref.rasterize_mesh(tri, tris, FB, with_depth=True)
        assert_same(got, count, want, f"depth case {t}")
        cov = want > 0
        ok = np.isfinite(zref) & cov
        np.testing.assert_allclose(zbuf[ok], zref[ok], rtol=0, atol=1e-5)
        assert np.all(zbuf[~cov] == 1.0)
        checked += int(ok.sum())
    assert checked > 1000


# ---- hand-picked edge cases --------------------------------------------------------------
def test_vertices_behind_the_eye_only() -> None:
    """All w < 0 and outcodes sharing no plane: clipping must remove everything."""
    pos = np.array([[3, 0, 0, -1], [-3, 0, 0, -1], [0, 3, 0, -1]], np.float32)
    assert check(pos, np.array([[0, 1, 2]])) == 0


def test_triangle_through_the_eye_plane() -> None:
    """One vertex behind the eye, two in front: clipping keeps the part with w > 0."""
    pos = np.array([[-0.5, -0.5, 0, 1], [0.5, -0.5, 0, 1], [0, 0.9, 0, -0.5]], np.float32)
    assert check(pos, np.array([[0, 1, 2], [0, 2, 1]])) > 0


def test_sliver_collinear_before_snapping() -> None:
    """The unsnapped window vertices (0.5, 0.5 - 1/512), (0.5 + 1/256, 0.5 + 1/256 - 1/512),
    (10.5, 10.5 - 1/512) are exactly collinear, but the y ties round half to even to
    different sides: snapped (0, 0), (1, 0), (2560, 2560), area 2560 > 0.  The triangle
    covers the centres on its owned left edge from (0, 0) to (9, 9): ten fragments."""
    xw = np.array([0.5, 0.5 + 1 / 256, 10.5])
    yw = xw - 1 / 512
    pos = np.stack([(xw - 32) / 32, (yw - 32) / 32, np.zeros(3)], 1).astype(np.float32)
    tris = np.array([[0, 1, 2]])
    want = slowref.rasterize_mesh(pos, tris, (64, 64))
    assert np.argwhere(want).tolist() == [[i, i] for i in range(10)]
    got, count = soft_draw(pos, tris, (64, 64))
    assert_same(got, count, want, "collinear sliver")


# x = -0.93741858 (float32) on a 48-pixel viewport (scale 24, offset 24): x*24 + 24 rounded
# once lies just past the tie 1.5 + 1/512 and snaps to 257, one subpixel right of column 1's
# centre; rounded twice (x*24, then + 24) it is the tie itself, which snaps to 256.
X_TIE = np.float32(-0.9374185800552368)


def test_original_vertices_use_fused_viewport_transform() -> None:
    """A right edge through two original vertices at X_TIE sits at X = 257 (fused multiply-
    add), so the centres of column 1 (X = 256) are strictly inside: covered.  Unfused, the
    edge would run through them and, being a right edge, not own them."""
    f = np.float32
    assert slowref.snap(slowref.fma32(X_TIE, f(24), f(24))) == 257
    assert slowref.snap(X_TIE * f(24) + f(24)) == 256
    pos = np.array([[X_TIE, -0.5, 0, 1], [X_TIE, 0.5, 0, 1], [-0.99, 0, 0, 1]], np.float32)
    tris = np.array([[0, 1, 2]])
    want = slowref.rasterize_mesh(pos, tris, (48, 48))
    assert np.nonzero(want[:, 1])[0].tolist() == list(range(12, 36))
    got, count = soft_draw(pos, tris, (48, 48))
    assert_same(got, count, want, "fused original vertices")


def test_clipped_vertices_use_unfused_viewport_transform() -> None:
    """Clipping (-0.93725580, 3, 0, 1) - (-0.9375, 0, 0, 1) against the top plane makes the
    vertex (X_TIE, 1, 0, 1); the clipper's two-rounding viewport transform puts it at X = 256,
    so the left edge from it down to (-0.9375, 0) (X = 256 exactly) runs through the centres
    of column 1, rows 24..47, and owns them.  Fused, it would lean right and miss them."""
    pos = np.array([[-0.9372557997703552, 3, 0, 1], [-0.9375, 0, 0, 1], [0.5, 0, 0, 1]],
                   np.float32)
    tris = np.array([[0, 1, 2]])
    poly = slowref.clip([tuple(p) + (True,) for p in pos], 1 << 2)
    made = [v for v in poly if not v[4]]
    assert any(v[0] == X_TIE for v in made)
    want = slowref.rasterize_mesh(pos, tris, (48, 48))
    assert np.nonzero(want[:, 1])[0].tolist() == list(range(24, 48))
    got, count = soft_draw(pos, tris, (48, 48))
    assert_same(got, count, want, "unfused clipped vertices")


def test_vertex_exactly_on_a_clip_plane_is_kept() -> None:
    """(1, X_TIE, 0, 1) lies on the plane x = w (distance 0: inside).  Clipping against it
    (the vertex (1.5, 0.5) is outside) keeps it as an original vertex (fused: Y = 257) next
    to its zero-length clipped copy (unfused: Y = 256), so the edge from it to (0, -0.9375)
    (Y = 256) leans and row 1's centres stay outside.  Were the original dropped, that edge
    would run along row 1 as a bottom edge and own 24 centres."""
    pos = np.array([[1, X_TIE, 0, 1], [1.5, 0.5, 0, 1], [0, -0.9375, 0, 1]], np.float32)
    for tris in (np.array([[0, 1, 2]]), np.array([[0, 2, 1]])):
        want = slowref.rasterize_mesh(pos, tris, (48, 48))
        assert want.sum() == 264 and not want[1].any()
        got, count = soft_draw(pos, tris, (48, 48))
        assert_same(got, count, want, f"vertex on a plane {tris.tolist()}")


def test_clipped_polygon_with_the_clip_space_origin_is_dropped() -> None:
    """(0, 0, 0, 0) is inside every plane (all distances 0), so it survives clipping of a
    triangle that crosses x = w; a polygon vertex with w <= 0 drops the whole triangle."""
    pos = np.array([[0, 0, 0, 0], [2, -1, 0, 1], [1, 1, 0, 1]], np.float32)
    tris = np.array([[0, 1, 2]])
    assert not slowref.rasterize_mesh(pos, tris, (16, 16)).any()
    got, count = soft_draw(pos, tris, (16, 16))
    assert count == 0 and not got.any()
