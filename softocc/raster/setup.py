"""Triangle setup and rasterization: window coordinates, snapping, edge functions, spans.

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

from ..pipeline.state import (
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
from .fma import fma32
from .fragment import (
    F_A0,
    F_DZDX,
    F_DZDY,
    fragment_depth,
    fragment_tests,
    interpolate_color,
    to_unorm8,
)

# Window-vertex record: X, Y (subpixels: exact integers stored in float64), then the
# unsnapped float32 window x, y, z, and 1/w.
NWIN = 6
# A triangle's integer setup record: three edges (A, B, C'), the pixel bounding box,
# and 1 if front-facing.
I_EDGES, I_X0, I_X1, I_Y0, I_Y1, I_FACE = 0, 9, 10, 11, 12, 13
NISETUP = 14


@nb.njit(cache=True, nogil=True, error_model="numpy")
def snap(v: np.float32) -> np.int64:
    """Window coordinate (pixels, float32) -> 8-bit subpixel fixed point, centre-relative."""
    return np.int64(np.rint(np.float32(np.float32(v - np.float32(0.5)) * np.float32(256.0))))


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
    f64 = np.float64
    return f64(snap(xw)), f64(snap(yw)), f64(xw), f64(yw), f64(zw), f64(q)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def ceil_div(a: np.int64, b: np.int64) -> np.int64:
    """Exact ceil(a / b) for b > 0."""
    return -((-a) // b)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def edge(ax: np.int64, ay: np.int64, bx: np.int64, by: np.int64) -> tuple:
    """Edge a->b of a counter-clockwise triangle: (A, B, C') with a pixel centre
    (X, Y) inside iff A X + B Y + C' >= 1.  C' folds in the fill rule: a left edge (A > 0)
    or a bottom edge (A == 0, B > 0) owns the centres lying exactly on it."""
    A = ay - by
    B = bx - ax
    C = ax * by - ay * bx
    owned = A > 0 or (A == 0 and B > 0)
    return A, B, C + (1 if owned else 0)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def setup_triangle(v0: tuple, v1: tuple, v2: tuple, cull: int, ccw_front: bool,
                   rect: tuple) -> tuple:
    """Triangle setup from three window-vertex records (see ``to_window``).

    Returns (ok, swapped, front, ints, floats): ``ok`` False when the triangle makes no
    fragment (zero snapped area, culled, or no pixel centre in ``rect`` = (x0, y0, x1, y1),
    inclusive); ``swapped`` when v1 and v2 were exchanged to make it counter-clockwise;
    ``ints`` = (A, B, C') of the three edges opposite v0, v1, v2, then the pixel bounding
    box (x0, x1, y0, y1); ``floats`` = depth plane (a0, dz/dx, dz/dy) at pixel indices.
    """
    X0 = np.int64(v0[0])
    Y0 = np.int64(v0[1])
    X1 = np.int64(v1[0])
    Y1 = np.int64(v1[1])
    X2 = np.int64(v2[0])
    Y2 = np.int64(v2[1])
    z = np.int64(0)
    zi = (z, z, z, z, z, z, z, z, z, z, z, z, z)
    zf = (0.0, 0.0, 0.0)
    area = (X1 - X0) * (Y2 - Y0) - (X2 - X0) * (Y1 - Y0)
    front = (area > 0) == ccw_front
    if area == 0 or cull == 3 or (cull == 1 and not front) or (cull == 2 and front):
        return False, False, front, zi, zf
    # llvmpipe sets up its planes from (v1, v0, v2) for a counter-clockwise triangle
    # (y up; its own clockwise case), from (v0, v1, v2) otherwise.
    p0, p1, p2 = (v1, v0, v2) if area > 0 else (v0, v1, v2)
    swapped = area < 0
    if swapped:
        # Make the winding counter-clockwise so that inside means every edge > 0.
        v1, v2 = v2, v1
        X1, Y1, X2, Y2 = X2, Y2, X1, Y1

    # Bounding box of pixel centres (X = 256 i), clipped to the drawable rectangle.
    xmin = max(ceil_div(min(X0, X1, X2), 256), np.int64(rect[0]))
    ymin = max(ceil_div(min(Y0, Y1, Y2), 256), np.int64(rect[1]))
    xmax = min(max(X0, X1, X2) // 256, np.int64(rect[2]))
    ymax = min(max(Y0, Y1, Y2) // 256, np.int64(rect[3]))
    if xmin > xmax or ymin > ymax:
        return False, swapped, front, zi, zf
    A0, B0, C0 = edge(X1, Y1, X2, Y2)
    A1, B1, C1 = edge(X2, Y2, X0, Y0)
    A2, B2, C2 = edge(X0, Y0, X1, Y1)

    # Depth plane in float32 from the unsnapped window positions, origin at the centre of
    # pixel (0, 0) (llvmpipe's setup arithmetic).
    a0, dzdx, dzdy = attr_plane(p0, p1, p2, p0[4], p1[4], p2[4])
    ints = (A0, B0, C0, A1, B1, C1, A2, B2, C2, xmin, xmax, ymin, ymax)
    f64 = np.float64
    return True, swapped, front, ints, (f64(a0), f64(dzdx), f64(dzdy))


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
def attr_plane(p0: tuple, p1: tuple, p2: tuple, a0v, a1v, a2v) -> tuple:  # noqa: ANN001
    """llvmpipe's float32 plane setup (lp_state_setup.c, calc_coef4) of the attribute with
    values a0v, a1v, a2v at window vertices p0, p1, p2 (records of ``to_window``): returns
    (a0, da/dx, da/dy), a0 the value at the centre of pixel (0, 0)."""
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
    a0 = f32(a0v) - (dadx * (x0 - f32(0.5)) + dady * (y0 - f32(0.5)))
    return a0, dadx, dady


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
def edge_bound(A: np.int64, e: np.int64, q: np.int64, lo: np.int64, hi: np.int64) -> tuple:
    """Narrow the row's span [lo, hi] by one edge: its walk value ``q`` when A != 0, or for
    a horizontal edge (A == 0) its value ``e`` on this row (inside iff e >= 1)."""
    if A > 0:
        lo = max(lo, -q)
    elif A < 0:
        hi = min(hi, q)
    elif e < 1:
        hi = lo - 1
    return lo, hi


@nb.njit(cache=True, nogil=True, error_model="numpy")
def edge_step(q: np.int64, r: np.int64, qs: np.int64, rs: np.int64, Q: np.int64) -> tuple:
    """Advance an edge walk (see ``edge_walk``) by one row; returns the new (q, r)."""
    r += rs
    carry = r >= Q  # branch-free: the carry is as likely as not
    return q + qs + carry, r - Q * carry


@nb.njit(cache=True, nogil=True, error_model="numpy")
def raster_triangles(isetup: np.ndarray, fsetup: np.ndarray, n: int, interp: bool,
                     st: np.ndarray, depth: np.ndarray, stencil: np.ndarray,
                     color: np.ndarray, rgba: np.ndarray, record: np.ndarray,
                     rec_on: bool, weights: np.ndarray, w_on: bool) -> tuple:
    """Rasterize set-up triangles 0..n-1 in order, row by row, span by span, and run every
    fragment through ``fragment_tests`` and the writes GL makes after it; returns (the
    number of fragments that passed every test, the float64 sum of ``weights[y, x]`` over
    them when ``w_on``, else 0)."""
    stencil_on = st[S_STENCIL_TEST] != 0
    depth_on = st[S_DEPTH_TEST] != 0
    depth_write = depth_on and st[S_DEPTH_MASK] != 0
    dfunc = st[S_DEPTH_FUNC]
    cmask = st[S_COLOR_MASK]
    # The occlusion-query case: depth test only.  Same fragment_tests, constant flags.
    depth_only = depth_on and not stencil_on and cmask == 0 and not rec_on and not w_on
    count = 0
    wsum = 0.0
    for k in range(n):
        zr0 = np.float32(fsetup[k, F_A0])
        dzdx = np.float32(fsetup[k, F_DZDX])
        dzdy = np.float32(fsetup[k, F_DZDY])
        fb = S_FRONT if isetup[k, I_FACE] else S_BACK
        face = (st[fb + ST_FUNC], st[fb + ST_REF], st[fb + ST_MASK], st[fb + ST_WMASK],
                st[fb + ST_SFAIL], st[fb + ST_DPFAIL], st[fb + ST_DPPASS])
        y0 = isetup[k, I_Y0]
        A0 = isetup[k, I_EDGES]
        A1 = isetup[k, I_EDGES + 3]
        A2 = isetup[k, I_EDGES + 6]
        B0 = isetup[k, I_EDGES + 1]
        B1 = isetup[k, I_EDGES + 4]
        B2 = isetup[k, I_EDGES + 7]
        C0 = isetup[k, I_EDGES + 2]
        C1 = isetup[k, I_EDGES + 5]
        C2 = isetup[k, I_EDGES + 8]
        q0, r0, qs0, rs0, Q0 = edge_walk(A0, B0, C0, y0)
        q1, r1, qs1, rs1, Q1 = edge_walk(A1, B1, C1, y0)
        q2, r2, qs2, rs2, Q2 = edge_walk(A2, B2, C2, y0)
        for y in range(y0, isetup[k, I_Y1] + 1):
            if y > y0:
                q0, r0 = edge_step(q0, r0, qs0, rs0, Q0)
                q1, r1 = edge_step(q1, r1, qs1, rs1, Q1)
                q2, r2 = edge_step(q2, r2, qs2, rs2, Q2)
            lo = isetup[k, I_X0]
            hi = isetup[k, I_X1]
            py = y << 8
            lo, hi = edge_bound(A0, B0 * py + C0, q0, lo, hi)
            lo, hi = edge_bound(A1, B1 * py + C1, q1, lo, hi)
            lo, hi = edge_bound(A2, B2 * py + C2, q2, lo, hi)
            if lo > hi:
                continue
            # Unsigned pixel indices: no negative-index wrap-around in the loops.
            if depth_only:
                passed_row = np.int32(0)  # int32 lanes and an int32 index vectorise best
                for x in range(np.uint64(lo), np.uint64(hi + 1)):
                    z = fragment_depth(zr0, dzdx, dzdy, np.int32(x), y)
                    d = depth[y, x]
                    passed, _ = fragment_tests(z, d, 0, False, True, dfunc, face)
                    depth[y, x] = z if passed & depth_write else d
                    passed_row += np.int32(passed)
                count += passed_row
                continue
            for x in range(np.uint64(lo), np.uint64(hi + 1)):
                z = fragment_depth(zr0, dzdx, dzdy, np.int32(x), y)
                d = depth[y, x]
                s = int(stencil[y, x])
                passed, s_new = fragment_tests(z, d, s, stencil_on, depth_on, dfunc, face)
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
                                v = to_unorm8(interpolate_color(fsetup, k, x, y, c))
                            else:
                                v = rgba[c]
                            color[y, x, c] = v
                if rec_on:
                    record[y, x] += 1
                if w_on:
                    wsum += float(weights[y, x])
                count += 1
    return count, wsum
