"""Rasterization of set-up triangles: edge walks down the rows, spans and blocks of
pixels, the fragment tests, in chunks and bands (llvmpipe's lp_rast_tri.c side of its
setup / rasterization split).  The records, and the edges' ownership of the pixel
centres on them, come from ``setup``.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.extending import overload

from .abi import (
    S_BACK,
    S_COLOR_MASK,
    S_DEPTH_FUNC,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_FRONT,
    S_STENCIL_TEST,
    ST_DPFAIL,
    ST_DPPASS,
    ST_FUNC,
    ST_MASK,
    ST_REF,
    ST_SFAIL,
    ST_WMASK,
)
from .borrow import NO_ALLOC
from .fragment import (
    F_A0,
    F_C,
    F_DZDX,
    F_DZDY,
    FIELD,
    fragment_depth,
    fragment_tests,
    interpolate_color,
    to_unorm8,
)
from .setup import I_BLOCK, I_EDGES, I_FACE, I_X0, I_X1, I_XS, I_Y0, I_Y1, single
from .simd import LANES, depth_block, depth_rows, depth_span


@nb.njit(cache=True, nogil=True, error_model="numpy")
def floor_divmod(P: np.int64, Q: np.int64) -> tuple:
    """Exact (floor(P / Q), P mod Q) for Q > 0: a float64 quotient corrected with integer
    arithmetic (an int64 division costs several times more on x86)."""
    q = np.int64(np.floor(float(P) / float(Q)))
    r = P - q * Q
    while r < 0:
        q -= 1
        r += Q
    while r >= Q:
        q += 1
        r -= Q
    return q, r


@nb.njit(cache=True, nogil=True, error_model="numpy")
def edge_walk(A: np.int64, B: np.int64, C: np.int64, y0: np.int64) -> tuple:
    """Start walking edge A X + B Y + C >= 1 down the rows from row ``y0``.

    For A != 0 the pixels of row y on the inside side of the edge are x >= -q (A > 0) or
    x <= q (A < 0) with q = floor((e(y) - 1) / (256 |A|)), e(y) = B*256*y + C.  Returns
    (q, r, qs, rs, Q): q and its remainder r in [0, Q), and their exact step per row
    (Bresenham style: divisions once per triangle, none per row).
    """
    if A == 0:
        return np.int64(0), np.int64(0), np.int64(0), np.int64(0), np.int64(1)
    Q = abs(A) << 8
    q, r = floor_divmod(B * (y0 << 8) + C - 1, Q)
    qs, rs = floor_divmod(B << 8, Q)
    return q, r, qs, rs, Q


@nb.njit(cache=True, nogil=True, error_model="numpy")
def edge_step(q: np.int64, r: np.int64, qs: np.int64, rs: np.int64, Q: np.int64) -> tuple:
    """Advance an edge walk (see ``edge_walk``) by one row; returns the new (q, r)."""
    r += rs
    carry = r >= Q  # branch-free: the carry is as likely as not
    return q + qs + carry, r - Q * carry


# The fast path runs a span in blocks of LANES pixels (simd.depth_span; a weighted
# query's block by block, simd.depth_block, for their lane bits): one vector per block,
# lanes outside the span masked off, the last block of a row shifted left so that it ends
# inside the row (every load and store stays in the framebuffer, and no scalar epilogue
# runs for short spans).  A triangle at most LANES pixels wide is one block per row,
# tested against its edge functions lane by lane (simd.depth_rows).  It needs a
# framebuffer at least LANES wide.
# Tall triangles are rasterized in bands of rows: every triangle of a chunk on the rows of
# one band, then the next band, so the band's depth rows stay in the cache.  GL's order
# per pixel is kept (triangle k before k + 1 at every pixel); only the order between
# different pixels changes, which no result depends on except a float sum of weights,
# so weighted queries are never banded.
BAND_BYTES = 32768
# Variant codes of raster_triangles: the general loop; the depth-only fast path with the
# depth function read from the state; 0..7: the fast path for that depth function; the
# depth-only fast path of a weighted query (each block's lane bits, then the weights of
# the passing pixels summed in x order, as the general loop sums them: the same bits).
GENERAL = -1
DEPTH_ONLY = 8
WEIGHTED_DEPTH_ONLY = 24


@nb.njit(**NO_ALLOC)
def masked_sum(wrow: np.ndarray, bits: np.int64, x: int) -> float:
    """Sum of ``wrow[x + i]`` over the lanes i set in ``bits``, in x order: a weighted
    query's share of one block (the general loop's order, so the same bits)."""
    s = 0.0
    for i in range(LANES):
        if (bits >> i) & 1:
            s += float(wrow[x + i])
    return s


# A parallel draw (draw.draw_parallel) gives thread t (of T, a power of two) the stripes
# of 2**STRIPE_SHIFT rows whose index is t modulo T: each pixel is drawn by one thread,
# triangles in order.  128 rows: against 64, half as many small triangles straddle two
# stripes and are set up twice (mesh and scatter 1.5-3 % faster at two threads); a
# stripe is at least BLOCK_ROWS high (see owned_run).
STRIPE_SHIFT = 7


@nb.njit(cache=True, nogil=True, error_model="numpy")
def owns_row(y: int, own: tuple) -> bool:
    """Whether row ``y`` is in the stripes ``own`` = (T - 1, t) (see STRIPE_SHIFT)."""
    return ((y >> STRIPE_SHIFT) & own[0]) == own[1]


@nb.njit(**NO_ALLOC, inline="always")
def owned_run(y0: int, y1: int, own: tuple) -> tuple:
    """The rows of y0..y1 (at most 2**STRIPE_SHIFT of them, so in two stripes at most)
    that lie in the stripes ``own`` = (T - 1, t), as (first, last); empty when last <
    first.  One run: with two threads or more, two stripes in a row have two owners."""
    k = y0 >> STRIPE_SHIFT
    nxt = (k + 1) << STRIPE_SHIFT  # the next stripe's first row
    if (k & own[0]) == own[1]:
        return y0, (y1 if own[0] == 0 else min(y1, nxt - 1))
    if ((k + 1) & own[0]) == own[1]:
        return max(y0, nxt), y1
    return y0, y0 - 1


@nb.njit(**NO_ALLOC)
def raster_variant(st: np.ndarray, fbw: int, rec_on: bool, w_on: bool) -> int:
    """The variant of ``raster_triangles`` that runs a chunk under state ``st``: the depth
    function's code for the occlusion-query case (depth test only), else GENERAL."""
    if (st[S_DEPTH_TEST] != 0 and st[S_STENCIL_TEST] == 0 and st[S_COLOR_MASK] == 0
            and not rec_on and fbw >= LANES):
        return WEIGHTED_DEPTH_ONLY if w_on else st[S_DEPTH_FUNC]
    return GENERAL


@nb.njit(**NO_ALLOC)
def raster_chunk(isetup: np.ndarray, fsetup: np.ndarray, n: int, interp: bool,
                 st: np.ndarray, depth: np.ndarray, stencil: np.ndarray, color: np.ndarray,
                 rgba: np.ndarray, record: np.ndarray, rec_on: bool, weights: np.ndarray,
                 w_on: bool, spans: np.ndarray, own: tuple, smp=None) -> tuple:
    """Rasterize set-up triangles 0..n-1 with the variant of ``raster_triangles`` that
    fits the state (see ``raster_variant``) on the rows ``own`` names (see owns_row);
    returns (count, weight sum).  ``smp``: the sample position (x, y) in the pixel whose
    plane the buffers are (see draw.sample_position), None on a single-sample framebuffer."""
    v = raster_variant(st, depth.shape[1], rec_on, w_on)
    n = np.int64(n)  # never a literal: one compiled raster_triangles per variant
    if v == 0:
        return 0, 0.0  # depth-only with "never": no fragment passes, nothing is written
    # Each call passes its variant as a constant: numba compiles raster_triangles once
    # per variant (``literally``), with the depth function folded into the span loop for
    # the common functions of occlusion queries ("<", "<=", ">", ">=").
    if v == 1:
        return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                                record, rec_on, weights, w_on, spans, own, smp, 1)
    if v == 3:
        return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                                record, rec_on, weights, w_on, spans, own, smp, 3)
    if v == 4:
        return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                                record, rec_on, weights, w_on, spans, own, smp, 4)
    if v == 6:
        return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                                record, rec_on, weights, w_on, spans, own, smp, 6)
    if v == WEIGHTED_DEPTH_ONLY:
        return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                                record, rec_on, weights, w_on, spans, own, smp, WEIGHTED_DEPTH_ONLY)
    if v >= 0:
        return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                                record, rec_on, weights, w_on, spans, own, smp, DEPTH_ONLY)
    return raster_triangles(isetup, fsetup, n, interp, st, depth, stencil, color, rgba,
                            record, rec_on, weights, w_on, spans, own, smp, GENERAL)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def row_bounds(A: np.int64, B: np.int64, C: np.int64, y0: np.int64, y1: np.int64) -> tuple:
    """Narrow the rows [y0, y1] by a horizontal edge (A == 0): inside iff
    B * 256 * y + C >= 1; other edges leave them as they are."""
    if A != 0:
        return y0, y1
    q, _ = floor_divmod(C - 1, abs(B) << 8)
    if B > 0:
        return max(y0, -q), y1
    return y0, min(y1, q)


@nb.njit(**NO_ALLOC)
def raster_triangles(isetup: np.ndarray, fsetup: np.ndarray, n: int, interp: bool,
                     st: np.ndarray, depth: np.ndarray, stencil: np.ndarray,
                     color: np.ndarray, rgba: np.ndarray, record: np.ndarray,
                     rec_on: bool, weights: np.ndarray, w_on: bool, spans: np.ndarray,
                     own: tuple, smp, variant: int) -> tuple:
    """Rasterize set-up triangles 0..n-1 in order, row by row, span by span, and run every
    fragment through ``fragment_tests`` and the writes GL makes after it; returns (the
    number of fragments that passed every test, the float64 sum of ``weights[y, x]`` over
    them when ``w_on``, else 0).

    ``variant`` is a compile-time constant (see ``raster_chunk``): GENERAL runs every
    state; DEPTH_ONLY or a depth function's code runs the depth-only case (with that
    function folded in), LANES fragments at a time.  One body: the variants differ only
    by the constants folded in.

    ``smp`` (see raster_chunk) None compiles the single-sample body; a sample's (x, y)
    compiles the same body with llvmpipe's multisample planes: depth at the sample,
    fma(dz/dy, y + sy, fma(dz/dx, x + sx, a0)), colour at the centre, x + 0.5 (the
    planes' origin is the pixel corner then, see setup.plane_centre).
    """
    nb.literally(variant)
    dfunc = variant if 0 <= variant < DEPTH_ONLY else st[S_DEPTH_FUNC]
    stencil_on = st[S_STENCIL_TEST] != 0
    depth_on = st[S_DEPTH_TEST] != 0
    depth_write = depth_on and st[S_DEPTH_MASK] != 0
    cmask = st[S_COLOR_MASK]
    fbw = depth.shape[1]
    count = 0
    wsum = 0.0
    weighted_fast = variant == WEIGHTED_DEPTH_ONLY
    # Rows of the chunk (of its triangles with rows: see store_record), and whether its
    # triangles are tall enough to band.
    ylo = depth.shape[0]
    yhi = -1
    rows = 0
    for k in range(n):
        y0 = np.int64(isetup[I_Y0 * FIELD + k])
        y1 = np.int64(isetup[I_Y1 * FIELD + k])
        live = y0 <= y1
        ylo = min(ylo, y0) if live else ylo
        yhi = max(yhi, y1) if live else yhi
        rows += y1 - y0 + 1
    if ylo > yhi:
        return count, wsum
    bh = max(1, BAND_BYTES // (4 * fbw))
    # Banded only when the triangles are taller than a band on average, and when the
    # bands times the triangles (each pair a test) do not outnumber the rows: short
    # triangles spread over a wide framebuffer's rows ran 9x slower banded.
    if w_on or rows <= n * bh or ((yhi - ylo) // bh + 1) * n > rows:
        bh = yhi - ylo + 1
    # A triangle's spans on the rows of a band (first, last pixel), filled by the edge walk, then
    # rasterized (two short loops keep their state in registers; one would spill); the
    # caller's ``spans`` has a row per framebuffer row.
    for b0 in range(ylo, yhi + 1, bh):
        for k in range(n):
            ty0 = max(isetup[I_Y0 * FIELD + k], b0)
            ty1 = min(isetup[I_Y1 * FIELD + k], b0 + bh - 1)
            if ty0 > ty1:
                continue
            A0 = np.int64(isetup[I_EDGES * FIELD + k])
            B0 = np.int64(isetup[(I_EDGES + 1) * FIELD + k])
            A1 = np.int64(isetup[(I_EDGES + 2) * FIELD + k])
            B1 = np.int64(isetup[(I_EDGES + 3) * FIELD + k])
            A2 = np.int64(isetup[(I_EDGES + 4) * FIELD + k])
            B2 = np.int64(isetup[(I_EDGES + 5) * FIELD + k])
            x0 = np.int64(isetup[I_X0 * FIELD + k])
            x1 = np.int64(isetup[I_X1 * FIELD + k])
            zr0 = np.float32(fsetup[F_A0 * FIELD + k])
            dzdx = np.float32(fsetup[F_DZDX * FIELD + k])
            dzdy = np.float32(fsetup[F_DZDY * FIELD + k])
            fb = S_FRONT if isetup[I_FACE * FIELD + k] else S_BACK
            face = (st[fb + ST_FUNC], st[fb + ST_REF], st[fb + ST_MASK], st[fb + ST_WMASK],
                    st[fb + ST_SFAIL], st[fb + ST_DPFAIL], st[fb + ST_DPPASS])
            plane = sample_plane(zr0, dzdx, dzdy, smp)
            xs = np.int64(isetup[I_XS * FIELD + k])
            if variant >= 0 and xs >= 0:
                # A narrow triangle: one block of LANES pixels per row of its box, covered
                # where every edge function is >= 1 (the span's own test, without its
                # walk; a row outside a horizontal edge covers nothing).  Its edge values
                # at (xs, y0) came from the setup; the rows drawn are the band's that the
                # thread owns (one run), dy rows lower.
                r0, r1 = owned_run(ty0, ty1, own)
                dy = (r0 - isetup[I_Y0 * FIELD + k]) * 256
                e0 = isetup[I_BLOCK * FIELD + k] + B0 * dy
                e1 = isetup[(I_BLOCK + 1) * FIELD + k] + B1 * dy
                e2 = isetup[(I_BLOCK + 2) * FIELD + k] + B2 * dy
                lanes = (x0 - xs, x1 - xs)
                if not weighted_fast:  # compile-time constant
                    count += depth_rows(depth, xs, lanes, (r0, r1), plane, dfunc,
                                        depth_write, (e0, A0 * 256, B0 * 256, e1, A1 * 256,
                                                      B1 * 256, e2, A2 * 256, B2 * 256))
                    continue
                # A weighted query sums each row's passing weights in x order.
                for y in range(r0, r1 + 1):
                    c, bits = depth_block(depth, y * fbw + xs, xs, lanes, y, plane, dfunc,
                                          depth_write,
                                          (e0, A0 * 256, e1, A1 * 256, e2, A2 * 256))
                    count += c
                    wsum += masked_sum(weights[y], bits, xs)
                    e0 += B0 * 256
                    e1 += B1 * 256
                    e2 += B2 * 256
                continue
            # The span path's edges need C' (exact integers held in float64).
            C0 = np.int64(fsetup[F_C * FIELD + k])
            C1 = np.int64(fsetup[(F_C + 1) * FIELD + k])
            C2 = np.int64(fsetup[(F_C + 2) * FIELD + k])
            ty0, ty1 = row_bounds(A0, B0, C0, ty0, ty1)
            ty0, ty1 = row_bounds(A1, B1, C1, ty0, ty1)
            ty0, ty1 = row_bounds(A2, B2, C2, ty0, ty1)
            if ty0 > ty1:
                continue
            q0, r0, qs0, rs0, Q0 = edge_walk(A0, B0, C0, ty0)
            q1, r1, qs1, rs1, Q1 = edge_walk(A1, B1, C1, ty0)
            q2, r2, qs2, rs2, Q2 = edge_walk(A2, B2, C2, ty0)
            for y in range(ty0, ty1 + 1):
                # Each sloped edge bounds the row's span on one side (horizontal edges
                # bounded the rows above); then step the walks to the next row.
                lo = max(x0, -q0) if A0 > 0 else x0
                hi = min(x1, q0) if A0 < 0 else x1
                lo = max(lo, -q1) if A1 > 0 else lo
                hi = min(hi, q1) if A1 < 0 else hi
                lo = max(lo, -q2) if A2 > 0 else lo
                hi = min(hi, q2) if A2 < 0 else hi
                q0, r0 = edge_step(q0, r0, qs0, rs0, Q0)
                q1, r1 = edge_step(q1, r1, qs1, rs1, Q1)
                q2, r2 = edge_step(q2, r2, qs2, rs2, Q2)
                spans[y - ty0, 0] = lo
                spans[y - ty0, 1] = hi
            for i in range(ty1 - ty0 + 1):
                y = ty0 + i
                lo = spans[i, 0]
                hi = spans[i, 1]
                if lo > hi or not owns_row(y, own):
                    continue
                if variant >= 0 and not weighted_fast:  # pruned at compile time
                    count += depth_span(depth, y * fbw, lo, hi, y, plane, dfunc, depth_write)
                elif variant >= 0:
                    # A weighted query sums each block's passing weights in x order: the
                    # blocks of depth_span, one by one.
                    for b in range(lo, hi + 1, LANES):
                        xb = min(b, fbw - LANES)
                        c, bits = depth_block(depth, y * fbw + xb, xb, (b - xb, hi - xb), y,
                                              plane, dfunc, depth_write, None)
                        count += c
                        wsum += masked_sum(weights[y], bits, xb)
                else:
                    # Unsigned pixel indices: no negative-index wrap-around in the loop.
                    for x in range(np.uint64(lo), np.uint64(hi + 1)):
                        zx, zy = at_sample(np.int32(x), y, smp)
                        z = fragment_depth(zr0, dzdx, dzdy, zx, zy)
                        d = depth[y, x]
                        s = int(stencil[y, x])
                        passed, s_new = fragment_tests(z, d, s, stencil_on, depth_on, dfunc,
                                                       face)
                        if stencil_on:
                            stencil[y, x] = np.uint8(s_new)
                        if not passed:
                            continue
                        if depth_write:
                            depth[y, x] = z
                        if cmask != 0:
                            for c in range(4):
                                if (cmask >> c) & 1:
                                    if interp:
                                        cx, cy = at_centre(x, y, smp)
                                        v = to_unorm8(interpolate_color(fsetup, k, cx, cy, c))
                                    else:
                                        v = rgba[c]
                                    color[y, x, c] = v
                        if rec_on:
                            record[y, x] += 1
                        if w_on:
                            wsum += float(weights[y, x])
                        count += 1
    return count, wsum



def sample_plane(a0: np.float32, dzdx: np.float32, dzdy: np.float32, smp) -> tuple:
    """The depth plane as the simd kernels take it: (a0, dz/dx, dz/dy), and the sample's
    (x, y) offsets after them on a multisampled framebuffer (the kernels add them to the
    pixel indices, see simd._Row).  (Compiled code only: an overload by ``smp``'s type.)"""
    raise NotImplementedError("compiled code only")


@overload(sample_plane, inline="always")
def _sample_plane(a0, dzdx, dzdy, smp):
    if single(smp):
        return lambda a0, dzdx, dzdy, smp: (a0, dzdx, dzdy)
    return lambda a0, dzdx, dzdy, smp: (a0, dzdx, dzdy, smp[0], smp[1])


def at_sample(x, y, smp) -> tuple:
    """Where the depth plane is evaluated for pixel (x, y): the pixel index itself on a
    single-sample framebuffer (``smp`` None), its sample position x + sx, y + sy (float32,
    exact) on a multisampled one (llvmpipe's lp_bld_interp.c for the depth test).
    (Compiled code only.)"""
    raise NotImplementedError("compiled code only")


@overload(at_sample, inline="always")
def _at_sample(x, y, smp):
    if single(smp):
        return lambda x, y, smp: (x, y)
    return lambda x, y, smp: (np.float32(x) + smp[0], np.float32(y) + smp[1])


def at_centre(x, y, smp) -> tuple:
    """Where colours are interpolated for pixel (x, y): the pixel index on a
    single-sample framebuffer, x + 0.5, y + 0.5 on a multisampled one (its planes have
    their origin at the pixel corner).  (Compiled code only.)"""
    raise NotImplementedError("compiled code only")


@overload(at_centre, inline="always")
def _at_centre(x, y, smp):
    if single(smp):
        return lambda x, y, smp: (x, y)
    return lambda x, y, smp: (np.float32(x) + np.float32(0.5), np.float32(y) + np.float32(0.5))
