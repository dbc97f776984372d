"""The vertex stage's outcodes and window records against a per-vertex reference, and
the batched triangle setup (one vectorised loop over staged triangles) against the setup
of one triangle at a time: the same record, field for field, bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softocc.raster.fragment import CHUNK, F_C, FIELD, NFSETUP
from softocc.raster.setup import (
    I_BLOCK,
    I_EDGES,
    I_FACE,
    I_X0,
    I_X1,
    I_XS,
    I_Y0,
    I_Y1,
    NISETUP,
    NSTAGE,
    NWIN,
    SETUP_BATCH,
    edge,
    edge_at,
    setup_batch,
    setup_triangle,
    snap_f,
    stage_triangle,
    to_window,
    vertex_stage,
    window_vertex,
)
from softocc.raster.transform import N_PLANES, OUT_NAN
from tests import slowref
from tests.helpers import examples


def expected_outcode(v: np.ndarray) -> int:
    """The vertex stage's outcode of clip vertex ``v`` (4,) float32, one plane at a time:
    bit p outside plane p (slowref.distance), OUT_NAN when a distance is NaN, and OUT_NAN
    alone for a vertex inside every plane with w <= 0 (the origin)."""
    with np.errstate(invalid="ignore", over="ignore"):
        d = [slowref.distance(p, tuple(v)) for p in range(N_PLANES)]
    code = sum(1 << p for p in range(N_PLANES) if d[p] < 0)
    code |= OUT_NAN if any(np.isnan(x) for x in d) else 0
    return OUT_NAN if code == 0 and not v[3] > 0 else code


@settings(max_examples=examples(0.15))
@given(seed=st.integers(0, 2**32 - 1), v0=st.integers(0, 300),
       n=st.integers(1, 600))
def test_vertex_stage_stores_each_vertex_outcode_and_window_record(seed: int, v0: int,
                                                                 n: int) -> None:
    """Vertices v0..v0+n-1 (across vector lanes and the remainder) of clip
    coordinates that mix the inside, every plane, w <= 0, infinities and NaN: each
    int8 outcode is the per-vertex reference's (every plane at once, 63, and NaN with
    the four planes it leaves, 124, included), each inside vertex's stored x, y, z, 1/w
    give to_window's record bit for bit (window_vertex), and vertices outside the range
    are untouched."""
    rng = np.random.default_rng(seed)
    m = v0 + n + 5
    pos = rng.uniform(-2, 2, (m, 4)).astype(np.float32)
    pos[:, 3] = rng.uniform(0.1, 2, m).astype(np.float32)
    pick = rng.random((m, 4))
    special = np.array([np.nan, np.inf, -np.inf, 0.0, -1.0], np.float32)
    pos[pick < 0.05] = rng.choice(special, (pick < 0.05).sum())
    pos[pick[:, 0] > 0.97] = [0.0, 0.0, 0.0, -1.0]  # outside every plane: code 63
    pos[pick[:, 0] < 0.03] = [np.nan, 0.0, 0.0, -1.0]  # NaN and planes 2-5: code 124
    codes = np.full(m, 99, np.int8)
    win = np.full((4, m), -7.0, np.float32)
    f = np.float32
    hw, hh, cx, cy = f(20.5), f(11.0), f(21.0), f(13.5)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        vertex_stage(np.ascontiguousarray(pos.T), np.eye(4, dtype=np.float32), False, hw, hh,
                     cx, cy, codes, win, v0, v0 + n)
        for v in range(m):
            if not v0 <= v < v0 + n:
                assert codes[v] == 99 and np.all(win[:, v] == -7.0)
                continue
            assert codes[v] == expected_outcode(pos[v]), (v, pos[v])
            if codes[v] == 0:
                want = to_window(*(f(c) for c in pos[v]), hw, hh, cx, cy, True)
                got = window_vertex(*win[:, v])
                assert np.array(got, np.float32).view(np.int32).tolist() == np.array(
                    want, np.float32).view(np.int32).tolist()
    assert codes.dtype == np.int8
    inside = np.zeros(m, bool)
    inside[v0:v0 + n] = True
    for code, picked in ((63, pick[:, 0] > 0.97), (124, pick[:, 0] < 0.03)):
        assert np.all(codes[picked & inside] == code)  # by hand, beside the reference


def window_records(rng: np.random.Generator, m: int, span: float) -> np.ndarray:
    """(m, 3, 5) float32 window records (X, Y, x, y, z) of random triangles over a
    ``span``-pixel square around the rectangle used below; some have two equal vertices
    (zero area), some are tiny."""
    xy = rng.uniform(-span / 4, span, (m, 3, 2)).astype(np.float32)
    tiny = rng.random(m) < 0.2
    xy[tiny, 1:] = xy[tiny, :1] + rng.uniform(-1, 1, (tiny.sum(), 2, 2)).astype(np.float32)
    dup = rng.random(m) < 0.1
    xy[dup, 2] = xy[dup, 0]
    z = rng.uniform(0, 1, (m, 3, 1)).astype(np.float32)
    snapped = np.vectorize(lambda v: snap_f(np.float32(v)), otypes=[np.float32])(xy)
    return np.concatenate([snapped, xy, z], axis=2)


@settings(max_examples=examples(0.2))
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, SETUP_BATCH),
       k=st.integers(0, CHUNK - SETUP_BATCH),
       cull=st.integers(0, 3), ccw_front=st.booleans(),
       span=st.sampled_from([16.0, 300.0, 60000.0]), fbw=st.sampled_from([5, 8, 41, 4096]))
def test_setup_batch_stores_the_records_of_setup_triangle(seed: int, m: int, k: int,
                                                          cull: int, ccw_front: bool,
                                                          span: float, fbw: int) -> None:
    """Every field of records k..k+m-1 as setup_triangle gives it (a triangle that makes
    no fragment: its rows emptied, y1 = y0 - 1), across the vector lanes and the scalar
    remainder of the loop, every cull mode and both windings; other records untouched."""
    rng = np.random.default_rng(seed)
    recs = window_records(rng, m, span)
    rect = (3, 2, 40, 29)
    # The vertices' columns of the window records (x, y, z; 1/w unused), staged as the
    # assembly stages them.
    win = np.zeros((NWIN, 3 * m), dtype=np.float32)
    win[:3] = recs[:, :, 2:].reshape(3 * m, 3).T
    stage = np.zeros(NSTAGE * SETUP_BATCH, dtype=np.float32)
    for i in range(m):
        stage_triangle(stage, i, win, np.uint64(3 * i), np.uint64(3 * i + 1),
                       np.uint64(3 * i + 2))
    isetup = np.full(NISETUP * FIELD, -7, dtype=np.int32)
    fsetup = np.full(NFSETUP * FIELD, -7.0)
    setup_batch(stage, m, isetup, fsetup, k, cull, ccw_front, rect, fbw)
    ints = isetup.reshape(NISETUP, FIELD)
    floats = fsetup.reshape(NFSETUP, FIELD)
    n_ok = 0
    for i in range(m):
        v = [tuple(recs[i, r]) for r in range(3)]
        ok, _, front, want, planes = setup_triangle(v[0], v[1], v[2], cull, ccw_front, rect,
                                                    fbw)
        got = ints[:, k + i]
        assert list(got[I_EDGES:I_EDGES + 6]) == list(want[:6])
        assert (got[I_X0], got[I_X1], got[I_Y0]) == (want[6], want[7], want[8])
        assert got[I_Y1] == (want[9] if ok else want[8] - 1)
        assert got[I_FACE] == int(front)
        assert list(got[I_BLOCK:I_BLOCK + 3]) == list(want[10:13]) and got[I_XS] == want[13]
        assert np.array(planes[:3]).view(np.int64).tolist() == floats[:3, k + i].view(
            np.int64).tolist()
        assert list(floats[F_C:F_C + 3, k + i]) == list(planes[3:])  # the edges' C'
        n_ok += ok
    untouched = np.ones(FIELD, dtype=bool)
    untouched[k:k + m] = False
    assert np.all(ints[:, untouched] == -7) and np.all(floats[:, untouched] == -7.0)
    assert np.all(floats[3:F_C] == -7.0)  # no color planes
    assert k + m <= CHUNK


def test_the_cases_above_are_not_vacuous() -> None:
    """The generator makes triangles with fragments and without, facing either way, on
    the block path and off it."""
    rng = np.random.default_rng(5)
    recs = window_records(rng, 200, 300.0)
    oks, fronts, blocks = set(), set(), set()
    for i in range(200):
        v = [tuple(recs[i, r]) for r in range(3)]
        ok, _, front, ints, _ = setup_triangle(v[0], v[1], v[2], 0, True, (3, 2, 40, 29), 41)
        oks.add(bool(ok))
        fronts.add(bool(front))
        blocks.add(bool(ints[-1] >= 0))
    assert oks == fronts == blocks == {True, False}


@settings(max_examples=examples(1.5))
@given(pts=st.lists(st.integers(-(2**24), 2**24), min_size=4, max_size=4),
       px=st.integers(-(2**16), 2**16), py=st.integers(-(2**16), 2**16))
def test_edge_coefficients_are_exact_and_its_int32_values_wrap_exactly(
        pts: list[int], px: int, py: int) -> None:
    """edge's A, B and C' (a float64) against Python integers, for snapped coordinates up
    to 2**24 (products near 2**49); edge_at's int32 value at pixel (px, py) is the exact
    A X + B Y + C' modulo 2**32, hence the exact value whenever that fits in int32."""
    ax, ay, bx, by = pts
    f = np.float32
    A, B, C, owned = edge(f(ax), f(ay), f(bx), f(by))
    own = int(ay > by or (ay == by and bx > ax))
    assert (int(A), int(B), int(owned)) == (ay - by, bx - ax, own)
    assert isinstance(C, float) and int(C) == ax * by - ay * bx + own
    exact = (ay - by) * 256 * px + (bx - ax) * 256 * py + ax * by - ay * bx + own
    got = int(edge_at(A, B, owned, f(ax), f(ay), np.int32(px), np.int32(py)))
    assert got == (exact + 2**31) % 2**32 - 2**31
    if -(2**31) <= exact < 2**31:
        assert got == exact
