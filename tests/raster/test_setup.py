"""The batched triangle setup (one vectorised loop over staged triangles) against the
setup of one triangle at a time: the same record, field for field, bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softocc.raster.fragment import CHUNK, FIELD, NFSETUP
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
    setup_batch,
    setup_triangle,
    snap_f,
    stage_triangle,
)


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


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, SETUP_BATCH), k=st.integers(0, 200),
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
    isetup = np.full(NISETUP * FIELD, -7, dtype=np.int64)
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
        assert list(got[I_EDGES:I_EDGES + 9]) == list(want[:9])
        assert (got[I_X0], got[I_X1], got[I_Y0]) == (want[9], want[10], want[11])
        assert got[I_Y1] == (want[12] if ok else want[11] - 1)
        assert got[I_FACE] == int(front)
        assert list(got[I_BLOCK:I_BLOCK + 3]) == list(want[13:16]) and got[I_XS] == want[16]
        assert np.array(planes).view(np.int64).tolist() == floats[:3, k + i].view(
            np.int64).tolist()
        n_ok += ok
    untouched = np.ones(FIELD, dtype=bool)
    untouched[k:k + m] = False
    assert np.all(ints[:, untouched] == -7) and np.all(floats[:, untouched] == -7.0)
    assert np.all(floats[3:] == -7.0)  # no color planes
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
        blocks.add(bool(ints[16] >= 0))
    assert oks == fronts == blocks == {True, False}
