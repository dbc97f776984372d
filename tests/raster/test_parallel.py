"""Draws of big meshes on several threads (raster.draw.draw_parallel): every pixel is drawn
by one thread, triangles in order, so buffers, counts and recorded fragments are those of
the serial draw at any number of stripe owners."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import softocc
from softocc.pipeline import soft
from softocc.pipeline.mesh import PARALLEL_TRIS
from softocc.raster.draw import owner_bits, thread_list
from softocc.raster.rasterize import STRIPE_SHIFT, owned_run, owns_row
from softocc.raster.setup import NWIN
from softocc.raster.transform import OUT_NAN
from tests.helpers import examples


def _soup(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random triangles, small and large, some crossing the near plane and the sides."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-1.2, 1.2, (n, 1, 3))
    size = rng.choice([0.02, 0.1, 0.8], (n, 1, 1))
    xyz = (centre + rng.normal(0, 1, (n, 3, 3)) * size).reshape(-1, 3)
    w = rng.uniform(0.7, 1.3, (3 * n, 1))
    pos = np.hstack([xyz * w, w]).astype(np.float32)
    cols = rng.random((3 * n, 4)).astype(np.float32)
    return pos, np.arange(3 * n, dtype=np.int32).reshape(n, 3), cols


def _draw(threads: int, monkeypatch: pytest.MonkeyPatch, setup: str) -> tuple:
    monkeypatch.setattr(soft, "_parallel_threads", lambda: threads)
    pos, tris, cols = _soup(7, PARALLEL_TRIS + 500)
    ctx = softocc.create_context(96, 200)
    ctx.depth_test = True
    if setup == "depth_only":
        ctx.color_mask = (False, False, False, False)
        ctx.depth_func = "<="
    else:
        ctx.stencil_test = True
        ctx.stencil_func("always", 0)
        ctx.stencil_op("keep", "incr_wrap", "incr", face="front")
        ctx.stencil_op("keep", "decr_wrap", "invert", face="back")
        ctx.cull_face = "front" if setup == "cull" else None
    mesh = ctx.mesh(pos, tris)
    q = ctx.query(record=setup == "record")
    with q:
        if setup == "depth_only":
            ctx.draw(mesh)
        else:
            ctx.draw(mesh, colors=cols)
    ctx.draw(mesh, colors=cols)  # no query active
    frags = q.fragments.tobytes() if setup == "record" else b""
    return (q.result, frags, ctx.read_depth().tobytes(), ctx.read_stencil().tobytes(),
            ctx.read_color().tobytes())


@pytest.mark.parametrize("setup", ["depth_only", "stencil_color", "cull", "record"])
def test_parallel_draws_equal_the_serial_draw(setup: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    serial = _draw(1, monkeypatch, setup)
    assert serial[0] > 0
    for threads in (2, 4, 8):
        assert _draw(threads, monkeypatch, setup) == serial, threads


@settings(max_examples=examples(1.5))
@given(y0=st.integers(0, 1000), span=st.integers(0, (1 << STRIPE_SHIFT) - 1),
       log_t=st.integers(0, 3), data=st.data())
def test_owned_run_is_the_owned_rows_of_a_short_range(y0: int, span: int, log_t: int,
                                                      data) -> None:
    """owned_run(y0, y1) of a range of at most one stripe's height is exactly its rows
    that owns_row owns, row by row, and owns_row is stripe y >> STRIPE_SHIFT modulo T."""
    threads = 1 << log_t
    t = data.draw(st.integers(0, threads - 1))
    own = (threads - 1, t)
    owned = [y for y in range(y0, y0 + span + 1) if owns_row(y, own)]
    r0, r1 = owned_run(y0, y0 + span, own)
    assert list(range(r0, r1 + 1)) == owned
    assert owns_row(y0, own) == ((y0 >> STRIPE_SHIFT) % threads == t)


@settings(max_examples=examples(1))
@given(ys=st.lists(st.integers(-3000, 300_000), min_size=3, max_size=3),
       log_t=st.integers(0, 4), codes=st.sampled_from([(0, 0, 0), (1, 0, 0), (1, 1, 1),
                                                       (0, OUT_NAN, 0)]))
def test_owner_bits_name_the_threads_whose_stripes_hold_a_row_of_the_triangle(
        ys: list[int], log_t: int, codes: tuple[int, int, int]) -> None:
    """owner_bits: bit t iff thread t owns one of the stripes of rows floor(y - 1) ..
    floor(y) of the lowest and highest vertex, which hold every row of pixel centres
    between the snapped vertices (a triangle between two centre rows keeps its stripe's
    bit: the raster then finds no row); none for a rejected triangle, all for a clipped
    one."""
    threads = 1 << log_t
    win = np.zeros((NWIN, 3), np.float32)
    win[1] = np.array(ys, np.float64) / 256 + 0.5  # window y that snaps to ys (exact)
    owners = np.full(1, -1, np.int32)
    owner_bits(np.array([[0, 1, 2]], np.int32), np.array(codes, np.int8), win, 0, 1, threads,
               owners)
    every = (1 << threads) - 1

    def bits(first: int, last: int) -> int:
        """The threads owning a stripe of rows first..last."""
        stripes = range(first >> STRIPE_SHIFT, (last >> STRIPE_SHIFT) + 1)
        return sum(1 << t for t in range(threads) if any(k % threads == t for k in stripes))

    if codes[0] & codes[1] & codes[2] or OUT_NAN in codes:
        assert owners[0] == 0
    elif any(codes):
        assert owners[0] == every
    else:
        y = [Fraction(v, 256) + Fraction(1, 2) for v in ys]
        assert owners[0] == bits(math.floor(min(y) - 1), math.floor(max(y)))
        # every thread owning a row of covered centres is named (none when they cross)
        first, last = -(-min(ys) // 256), max(ys) // 256  # ceil, floor
        if first <= last:
            assert bits(first, last) & ~int(owners[0]) == 0


@settings(max_examples=examples(0.5))
@given(bits=st.lists(st.integers(0, 15), max_size=300), k=st.integers(0, 3))
def test_thread_list_lists_the_triangles_of_a_thread_in_order(bits: list[int],
                                                              k: int) -> None:
    """thread_list: exactly the triangles whose owner bits hold bit k, in order, and
    nothing written past the slots it may use."""
    owners = np.array(bits, np.int32)
    out = np.full(len(bits) + 1, -1, np.int32)
    n = thread_list(owners, k, out)
    assert out[:n].tolist() == [t for t, b in enumerate(bits) if b >> k & 1]
    assert out[-1] == -1
