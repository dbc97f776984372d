"""Triangle setup: window coordinates, snapping, edge functions, set-up records, planes.

The vertex stage and llvmpipe's setup (lp_setup_tri.c, lp_state_setup.c) up to the
records ``rasterize`` walks.

Rules (those of Mesa's llvmpipe on a GL framebuffer, checked against it in the tests):
- window x = (x_clip * (1/w)) * (w_vp/2) + (x_vp + w_vp/2), in float32; likewise y;
  window z = z_ndc * 0.5 + 0.5 (depth range [0, 1]);
- x, y snapped to 1/256 pixel: X = round_half_even((x_win - 0.5) * 256), so the centre of
  pixel column i sits exactly at X = 256 i;
- facing from the sign of the snapped signed area (counter-clockwise positive, y up);
  zero area produces nothing;
- a pixel centre is covered when every edge function is > 0, or == 0 on an edge that owns
  it: *left* edges and *bottom* edges own their centres (y up), so each centre on a shared
  edge belongs to exactly one of the two triangles.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import types
from numba.extending import overload

from .borrow import NO_ALLOC
from .fma import fma32
from .fragment import (
    F_A0,
    F_C,
    F_DZDX,
    F_DZDY,
    FIELD,
)
from .simd import LANES
from .transform import N_PLANES, OUT_NAN, matrix, transform
from .wrap import wadd, wmul, wsub

# A vertex's columns of the window records (``win``), float32: the window x, y, z and 1/w
# of to_window's record.  Its snapped X, Y are recomputed from x, y where they are read
# (window_vertex): storing them too wrote half as many bytes again per vertex, and the
# snap is two vector instructions.  Outcodes (``codes``) are int8 for the same reason.
NWIN = 4
# A triangle's integer setup record, int32: (A, B) of its three edges, the pixel bounding
# box, 1 if front-facing, then the block path's start (see setup_triangle): the three edge
# values at its first pixel and that pixel's column, or -1 (the triangle takes the spans).
# The edges' C' (up to 2**51) are in its float setup record, exact (fragment.F_C): int32
# fields halve the setup's vector work and stores against int64 ones.
I_EDGES, I_X0, I_X1, I_Y0, I_Y1, I_FACE, I_BLOCK, I_XS = 0, 6, 7, 8, 9, 10, 11, 14
NISETUP = 15


@nb.njit(cache=True, nogil=True, error_model="numpy")
def snap_f(v: np.float32) -> np.float32:
    """Window coordinate (pixels, float32) -> 8-bit subpixel fixed point, centre-relative:
    round_half_even((v - 0.5) * 256), an integer held exactly in a float32 (the rounding
    of a float32 is one; vertices inside the clip volume snap far inside the int64 range;
    the float form vectorises)."""
    return np.rint(np.float32(np.float32(v - np.float32(0.5)) * np.float32(256.0)))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def to_window(x: np.float32, y: np.float32, z: np.float32, w: np.float32,
              hw: np.float32, hh: np.float32, cx: np.float32, cy: np.float32,
              fused: bool) -> tuple:
    """Perspective divide and viewport transform of one clip vertex (w > 0); returns the
    window-vertex record (X, Y, x, y, z, 1/w).

    ``fused``: the vertex came from the vertex stage and gets (x/w) * scale + translate
    with one rounding (llvmpipe's vertex path); a vertex made by clipping rounds twice
    (llvmpipe's clipper).
    """
    q = np.float32(1.0) / w
    half = np.float32(0.5)
    if fused:
        xw = fma32(np.float32(x * q), hw, cx)
        yw = fma32(np.float32(y * q), hh, cy)
        zw = fma32(np.float32(z * q), half, half)
    else:
        xw = np.float32(np.float32(x * q) * hw) + cx
        yw = np.float32(np.float32(y * q) * hh) + cy
        zw = np.float32(np.float32(z * q) * half) + half
    return snap_f(xw), snap_f(yw), xw, yw, zw, q


def single(smp: object) -> bool:
    """Whether a kernel's ``smp`` argument type says single-sample (None, or omitted):
    the helpers below are overloads, so that each compiles to its one case."""
    return isinstance(smp, (types.NoneType, types.Omitted)) or smp is None


def snap_sample(x: np.float32, y: np.float32, smp) -> tuple:
    """The snapped (X, Y) of window position (x, y) for the coverage of one sample.

    ``smp`` None (a single-sample framebuffer): ``snap_f``, pixel centres at X = 256 i.
    Else ``smp`` = (sx, sy), the sample's position in the pixel (float32, from its lower
    left corner): llvmpipe snaps a multisampled triangle without the half-pixel offset,
    X = round_half_even(x * 256), and tests its edges at 256 i + 256 sx; here the vertex
    moves by the sample's offset instead, X - 256 sx (exact: sx is a multiple of 1/16),
    so the edges are tested at X = 256 i with the same code and fill rule.  (Compiled
    code only: an overload resolved by the type of ``smp``.)"""
    raise NotImplementedError("compiled code only")


@overload(snap_sample, inline="always")
def _snap_sample(x, y, smp):
    if single(smp):
        return lambda x, y, smp: (snap_f(x), snap_f(y))

    def snap(x, y, smp):
        s = np.float32(256.0)
        return (np.rint(np.float32(x * s)) - np.float32(smp[0] * s),
                np.rint(np.float32(y * s)) - np.float32(smp[1] * s))
    return snap


def plane_centre(smp) -> np.float32:
    """Where llvmpipe's setup puts a plane's origin (attr_plane's ``centre``): the centre
    of pixel (0, 0) on a single-sample framebuffer (``smp`` None), its corner on a
    multisampled one (lp_state_setup.c: pixel_center = 0 when multisample).  (Compiled
    code only.)"""
    raise NotImplementedError("compiled code only")


@overload(plane_centre, inline="always")
def _plane_centre(smp):
    if single(smp):
        return lambda smp: np.float32(0.5)
    return lambda smp: np.float32(0.0)


@nb.njit(**NO_ALLOC, inline="always")
def window_vertex(x: np.float32, y: np.float32, z: np.float32, q: np.float32,
                  smp=None) -> tuple:
    """The record of ``to_window`` (X, Y, x, y, z, 1/w) of a vertex whose window x, y,
    z and 1/w were stored: the snap is a function of x, y, so the bits are the same
    (``smp``: the sample whose coverage X, Y are for, see snap_sample)."""
    sx, sy = snap_sample(x, y, smp)
    return sx, sy, x, y, z, q


@nb.njit(**NO_ALLOC)
def vertex_stage(pos: np.ndarray, mvp: np.ndarray, has_mvp: bool, hw: np.float32,
                 hh: np.float32, cx: np.float32, cy: np.float32, codes: np.ndarray,
                 win: np.ndarray, v0: int, v1: int) -> None:
    """Transform, outcodes and window records of vertices v0..v1-1 of ``pos`` (4, N)
    float32, the components of the positions row by row (a mesh's ``_soa``), in one
    branch-free loop that vectorises: ``codes`` (N,) int8 the outcodes of their clip
    coordinates (transform.transform), ``win`` (NWIN, N + ...) the window records
    (columns: see NWIN) of the vertices inside the clip volume (to_window, fused); the
    columns of the others hold garbage and are never read.  The positions come component
    by component so that the loop reads unit strides: transposing (N, 4) rows into a
    buffer first cost 40 % of this stage (four scalar stores a vertex)."""
    # Outcode bit p (OUT_NAN = bit N_PLANES) as a float32.
    bit = (np.float32(1), np.float32(2), np.float32(4), np.float32(8), np.float32(16),
           np.float32(32), np.float32(OUT_NAN))
    m = matrix(mvp)
    # Views from vertex v0, unsigned indices: with v0 added to the index, or with a
    # signed index (its negative-index wrap-around), the loop stays scalar.
    px, py, pz, pw = pos[0, v0:], pos[1, v0:], pos[2, v0:], pos[3, v0:]
    bcodes = codes[v0:]
    bx, by, bz, bq = win[0, v0:], win[1, v0:], win[2, v0:], win[3, v0:]
    for v in range(np.uint64(max(v1 - v0, 0))):
        x, y, z, w = transform(m, has_mvp, px[v], py[v], pz[v], pw[v])
        # Outcodes, branch-free (transform.plane_distance's planes): bit p when outside
        # plane p; a NaN distance, or w <= 0 inside every plane (the origin), is OUT_NAN.
        d0 = w - x
        d1 = x + w
        d2 = w - y
        d3 = y + w
        d4 = z + w
        d5 = w - z
        # The bits are summed as float32 (exact small integers): numba's integer
        # arithmetic is 64-bit, which would halve the vector width.
        f0 = np.float32(0.0)
        code = (((bit[0] if d0 < 0 else f0) + (bit[1] if d1 < 0 else f0))
                + ((bit[2] if d2 < 0 else f0) + (bit[3] if d3 < 0 else f0))
                + ((bit[4] if d4 < 0 else f0) + (bit[5] if d5 < 0 else f0)))
        nan = (d0 != d0) | (d1 != d1) | (d2 != d2) | (d3 != d3) | (d4 != d4) | (d5 != d5)
        code = code + (bit[N_PLANES] if nan else f0)
        code = code if (code != 0) | (w > 0) else bit[N_PLANES]
        bcodes[v] = np.int8(code)
        _, _, xw, yw, zw, q = to_window(x, y, z, w, hw, hh, cx, cy, True)
        # One statement per field (indexing the tuple in a loop keeps the loop scalar).
        bx[v] = xw
        by[v] = yw
        bz[v] = zw
        bq[v] = q


@nb.njit(**NO_ALLOC, inline="always")
def i32(v) -> np.int64:
    """``v`` (an integer, or a float32 holding one, inside the int32 range) as an int64
    known to fit in 32 bits: a product of two becomes one 32 x 32 -> 64-bit multiply,
    which vectorises (AVX2 has no 64 x 64-bit one).  Subpixel coordinates and their
    differences stay far inside the int32 range: a vertex inside the clip volume lies in
    the viewport, |x| <= 4 * MAX_SIZE pixels."""
    return np.int64(np.int32(v))


@nb.njit(**NO_ALLOC, inline="always")
def mul32(a: np.int64, b: np.int64) -> np.int64:
    """a * b, exact in int64, for a and b inside the int32 range (see ``i32``)."""
    return i32(a) * i32(b)


@nb.njit(**NO_ALLOC, inline="always")
def edge(ax: np.float32, ay: np.float32, bx: np.float32, by: np.float32) -> tuple:
    """Edge a->b of a counter-clockwise triangle, from snapped coordinates (integers held
    in float32): (A, B, C', owned) with a pixel centre (X, Y) inside iff A X + B Y + C'
    >= 1; A, B int32, C' a float64 holding the exact integer (|C'| < 2**51).  C' folds
    in the fill rule, ``owned``: a left edge (A > 0) or a bottom edge (A == 0, B > 0)
    owns the centres lying exactly on it (decided in float32: a difference of two floats
    has the sign of the exact one, and is zero only when they are equal)."""
    A = wsub(np.int32(ay), np.int32(by))
    B = wsub(np.int32(bx), np.int32(ax))
    # Each product is below 2**50, and exact in float64, as is their difference.
    f64 = np.float64
    owned = (ay > by) | ((ay == by) & (bx > ax))
    C = f64(ax) * f64(by) - f64(ay) * f64(bx) + f64(owned)
    return A, B, C, np.int32(owned)


@nb.njit(**NO_ALLOC, inline="always")
def edge_at(A: np.int32, B: np.int32, owned: np.int32, ax: np.float32, ay: np.float32,
            x: np.int32, y: np.int32) -> np.int32:
    """The value A X + B Y + C' of the edge from vertex a (see ``edge``) at the centre of
    pixel (x, y), as A (X - ax) + B (Y - ay) + owned modulo 2**32: exact when the value
    lies in the int32 range (the block path's, see BLOCK_COLS), garbage otherwise."""
    dx = wsub(wmul(x, 256), np.int32(ax))
    dy = wsub(wmul(y, 256), np.int32(ay))
    return wadd(wadd(wmul(A, dx), wmul(B, dy)), owned)


@nb.njit(**NO_ALLOC, inline="always")
def culled(v0: tuple, v1: tuple, v2: tuple, cull: int, ccw_front: bool) -> bool:
    """Whether ``cull`` (0 none, 1 back, 2 front, 3 both) discards the triangle of window
    records v0, v1, v2 (see ``to_window``), its facing from the snapped signed area."""
    return discards(cull, (signed_area(v0, v1, v2) > 0) == ccw_front)


@nb.njit(**NO_ALLOC, inline="always")
def signed_area(v0: tuple, v1: tuple, v2: tuple) -> np.int64:
    """Twice the signed area of the triangle of window records v0, v1, v2, from their
    snapped coordinates, in subpixels squared (exact; > 0 counter-clockwise, y up)."""
    x0, y0 = i32(v0[0]), i32(v0[1])
    return mul32(i32(v1[0]) - x0, i32(v2[1]) - y0) - mul32(i32(v2[0]) - x0, i32(v1[1]) - y0)


@nb.njit(**NO_ALLOC, inline="always")
def discards(cull: int, front: bool) -> bool:
    """Whether ``cull`` (0 none, 1 back, 2 front, 3 both) discards a triangle facing
    ``front``."""
    return (cull == 3) | ((cull == 1) & (not front)) | ((cull == 2) & front)


# The block path takes a triangle whose snapped box is at most BLOCK_COLS pixels wide
# and BLOCK_ROWS rows tall, and whose box in the drawable rectangle fits one block of
# LANES pixels: on its block's pixels (at most LANES - 1 columns left of its box, where
# a block is pushed left to end inside the row), every edge value A X + B Y + C' then
# stays below 2**28 in magnitude (|A| <= the box's height, |B| <= its width, in
# subpixels, and each is 0 at the edge's own vertices), far inside int32.
BLOCK_COLS = 16
BLOCK_ROWS = 64


# Inlined into setup_batch's loop and setup_one.
@nb.njit(**NO_ALLOC, inline="always")
def setup_triangle(v0: tuple, v1: tuple, v2: tuple, cull: int, ccw_front: bool,
                   rect: tuple, fbw: int, smp=None) -> tuple:
    """Triangle setup from three window-vertex records (see ``to_window``; only their first
    five fields are read).

    Returns (ok, swapped, front, ints, floats): ``ok`` False when the triangle makes no
    fragment (zero snapped area, culled, or no pixel centre in ``rect`` = (x0, y0, x1, y1),
    inclusive); ``swapped`` when v1 and v2 were exchanged to make it counter-clockwise;
    ``ints`` (int32) = (A, B) of the three edges opposite v0, v1, v2 (see ``edge``), the
    pixel bounding box (x0, x1, y0, y1), then the block path's start on a framebuffer
    ``fbw`` pixels wide: the edge values at pixel (xs, y0) and xs, the first column of the
    LANES pixels that hold the box (pushed left to end inside the row), or -1 when the
    triangle is too big for the block path (see BLOCK_COLS);
    ``floats`` (float64) = depth plane (a0, dz/dx, dz/dy) at pixel indices, then the
    three edges' C' (exact integers).  ``smp``: the sample the records are for (see
    snap_sample; the vertices' X, Y are snapped for it), None on a single-sample
    framebuffer; the depth plane's origin is plane_centre(smp).
    """
    f32 = np.float32
    X0, Y0, X1, Y1, X2, Y2 = v0[0], v0[1], v1[0], v1[1], v2[0], v2[1]
    area = signed_area(v0, v1, v2)
    front = (area > 0) == ccw_front
    # Branch-free: everything is computed and ``ok`` says whether it counts (setup_batch's
    # loop vectorises; a zero area divides by zero into values never used).
    discard = discards(cull, front)
    # llvmpipe sets up its planes from (v1, v0, v2) for a counter-clockwise triangle
    # (y up; its own clockwise case), from (v0, v1, v2) otherwise.
    ccw = area > 0
    p0 = v1 if ccw else v0
    p1 = v0 if ccw else v1
    # Make the winding counter-clockwise so that inside means every edge > 0.
    swapped = area < 0
    X1, X2 = (X2, X1) if swapped else (X1, X2)
    Y1, Y2 = (Y2, Y1) if swapped else (Y1, Y2)

    # Bounding box of pixel centres (X = 256 i), clipped to the drawable rectangle, in
    # float32 (exact: the coordinates are integers below 2**26, / 256 is exact), which
    # vectorises twice as wide as int64 and with min/max instructions.
    s = f32(1.0 / 256.0)
    xmin = max(np.ceil(min(X0, X1, X2) * s), f32(rect[0]))
    ymin = max(np.ceil(min(Y0, Y1, Y2) * s), f32(rect[1]))
    xmax = min(np.floor(max(X0, X1, X2) * s), f32(rect[2]))
    ymax = min(np.floor(max(Y0, Y1, Y2) * s), f32(rect[3]))
    ok = (area != 0) & (not discard) & (xmin <= xmax) & (ymin <= ymax)
    A0, B0, C0, o0 = edge(X1, Y1, X2, Y2)
    A1, B1, C1, o1 = edge(X2, Y2, X0, Y0)
    A2, B2, C2, o2 = edge(X0, Y0, X1, Y1)

    # Depth plane in float32 from the unsnapped window positions, origin at the centre of
    # pixel (0, 0) (llvmpipe's setup arithmetic).
    a0, dzdx, dzdy = attr_plane(p0, p1, v2, p0[4], p1[4], v2[4], plane_centre(smp))
    xs = np.int32(max(min(xmin, f32(fbw - LANES)), f32(0.0)))
    by0 = np.int32(ymin)
    # Each edge from its first vertex (edge's a): v1, v2, v0.
    e0 = edge_at(A0, B0, o0, X1, Y1, xs, by0)
    e1 = edge_at(A1, B1, o1, X2, Y2, xs, by0)
    e2 = edge_at(A2, B2, o2, X0, Y0, xs, by0)
    small = ((max(X0, X1, X2) - min(X0, X1, X2) <= f32(256 * BLOCK_COLS))
             & (max(Y0, Y1, Y2) - min(Y0, Y1, Y2) <= f32(256 * BLOCK_ROWS)))
    block = (small & (xmax - xmin < f32(LANES)) & (ymax - ymin < f32(BLOCK_ROWS))
             & (fbw >= LANES))
    ints = (A0, B0, A1, B1, A2, B2, np.int32(xmin), np.int32(xmax), by0, np.int32(ymax),
            e0, e1, e2, xs if block else np.int32(-1))
    f64 = np.float64
    return ok, swapped, front, ints, (f64(a0), f64(dzdx), f64(dzdy), C0, C1, C2)


# Triangles inside the clip volume are set up SETUP_BATCH at a time: the assembly loop
# copies their window records to a stage, field by field, and one branch-free loop over
# the stage sets them all up, which LLVM vectorises (several triangles per instruction).
# 64 (against 32: scatter 3 % faster at two threads, mesh 1 %; 16 slower).
SETUP_BATCH = 64
# A staged triangle: (x, y, z) of each vertex (see ``to_window``).
NSTAGE = 9


@nb.njit(**NO_ALLOC, inline="always")
def stage_triangle(stage: np.ndarray, i: int, win: np.ndarray, a: np.uint64, b: np.uint64,
                   c: np.uint64) -> None:
    """Copy the window x, y, z of vertices a, b, c (columns of ``win``) to slot ``i`` of
    ``stage`` (NSTAGE * SETUP_BATCH float32: field f of slot i at f * SETUP_BATCH + i)."""
    # Unsigned indices: a signed slot made each store test for negative-index wrap-around.
    slot = np.uint64(i)
    for r in range(3):
        v = (a, b, c)[r]
        for f in range(3):
            stage[np.uint64((3 * r + f) * SETUP_BATCH) + slot] = win[f, v]


@nb.njit(**NO_ALLOC, inline="always")
def staged_record(stage: np.ndarray, r: int, i: np.uint64, smp=None) -> tuple:
    """The window record (X, Y, x, y, z) of vertex ``r`` of the triangle in slot ``i``
    (X, Y snapped for sample ``smp``, see snap_sample)."""
    o = 3 * r * SETUP_BATCH + i
    x, y = stage[o], stage[o + SETUP_BATCH]
    sx, sy = snap_sample(x, y, smp)
    return sx, sy, x, y, stage[o + 2 * SETUP_BATCH]


@nb.njit(**NO_ALLOC, inline="always")
def store_record(isetup: np.ndarray, fsetup: np.ndarray, k: np.uint64, setup: tuple) -> None:
    """Store ``setup_triangle``'s result ``setup`` as record ``k`` of ``isetup`` /
    ``fsetup`` (see fragment.FIELD), a triangle that makes no fragment with no rows (y1 = y0 - 1).
    One statement per field: a loop over the tuple would keep setup_batch's loop scalar."""
    ok, _, front, ints, floats = setup
    isetup[I_EDGES * FIELD + k] = ints[0]
    isetup[(I_EDGES + 1) * FIELD + k] = ints[1]
    isetup[(I_EDGES + 2) * FIELD + k] = ints[2]
    isetup[(I_EDGES + 3) * FIELD + k] = ints[3]
    isetup[(I_EDGES + 4) * FIELD + k] = ints[4]
    isetup[(I_EDGES + 5) * FIELD + k] = ints[5]
    isetup[I_X0 * FIELD + k] = ints[6]
    isetup[I_X1 * FIELD + k] = ints[7]
    isetup[I_Y0 * FIELD + k] = ints[8]
    isetup[I_Y1 * FIELD + k] = ints[9] if ok else wsub(ints[8], 1)
    isetup[I_FACE * FIELD + k] = np.int32(front)
    isetup[I_BLOCK * FIELD + k] = ints[10]
    isetup[(I_BLOCK + 1) * FIELD + k] = ints[11]
    isetup[(I_BLOCK + 2) * FIELD + k] = ints[12]
    isetup[I_XS * FIELD + k] = ints[13]
    fsetup[F_A0 * FIELD + k] = floats[0]
    fsetup[F_DZDX * FIELD + k] = floats[1]
    fsetup[F_DZDY * FIELD + k] = floats[2]
    fsetup[F_C * FIELD + k] = floats[3]
    fsetup[(F_C + 1) * FIELD + k] = floats[4]
    fsetup[(F_C + 2) * FIELD + k] = floats[5]


@nb.njit(**NO_ALLOC)
def setup_batch(stage: np.ndarray, m: int, isetup: np.ndarray, fsetup: np.ndarray, k: int,
                cull: int, ccw_front: bool, rect: tuple, fbw: int, smp=None) -> None:
    """``setup_triangle`` of the triangles in slots 0..m-1 of ``stage`` (see
    stage_triangle) into records k..k+m-1 of ``isetup`` / ``fsetup`` (see store_record),
    in one branch-free loop that vectorises; ``smp`` the sample (see snap_sample)."""
    # Views from record k: with k added to the loop's index, LLVM could no longer bound
    # the stores' addresses, and the loop stayed scalar.
    isetup = isetup[k:]
    fsetup = fsetup[k:]
    for i in range(np.uint64(m)):
        setup = setup_triangle(staged_record(stage, 0, i, smp),
                               staged_record(stage, 1, i, smp),
                               staged_record(stage, 2, i, smp), cull, ccw_front, rect, fbw,
                               smp)
        store_record(isetup, fsetup, i, setup)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def attr_plane(p0: tuple, p1: tuple, p2: tuple, a0v, a1v, a2v,
               centre: float = 0.5) -> tuple:
    """llvmpipe's float32 plane setup (lp_state_setup.c, calc_coef4) of the attribute with
    values a0v, a1v, a2v at window vertices p0, p1, p2 (records of ``to_window``): returns
    (a0, da/dx, da/dy), a0 the value at (centre, centre) in window pixels: the centre of
    pixel (0, 0), or its corner (0) on a multisampled framebuffer (see plane_centre)."""
    f32 = np.float32
    x0 = f32(p0[2])
    y0 = f32(p0[3])
    dx01 = x0 - f32(p1[2])
    dy01 = y0 - f32(p1[3])
    dx20 = f32(p2[2]) - x0
    dy20 = f32(p2[3]) - y0
    ooa = f32(1.0) / (dx01 * dy20 - dy01 * dx20)
    da01 = f32(a0v) - f32(a1v)
    da20 = f32(a2v) - f32(a0v)
    dadx = da01 * (dy20 * ooa) - da20 * (dy01 * ooa)
    dady = da20 * (dx01 * ooa) - da01 * (dx20 * ooa)
    c = f32(centre)
    a0 = f32(a0v) - (dadx * (x0 - c) + dady * (y0 - c))
    return a0, dadx, dady
