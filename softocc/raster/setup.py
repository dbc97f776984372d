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
    S_CULL,
    S_FRONT,
    S_FRONT_FACE,
    S_SC,
    S_SCISSOR_ON,
    S_VP,
)
from .fma import fma32
from .fragment import shade_span

# Window-vertex record: X, Y (subpixels: exact integers stored in float64), then the
# unsnapped float32 window x, y, z, and 1/w.
WX, WY, FX, FY, FZ, WQ = 0, 1, 2, 3, 4, 5
NWIN = 6


@nb.njit(cache=True, nogil=True, inline="always")
def snap(v: np.float32) -> np.int64:
    """Window coordinate (pixels, float32) -> 8-bit subpixel fixed point, centre-relative."""
    return np.int64(np.rint(np.float32(np.float32(v - np.float32(0.5)) * np.float32(256.0))))


@nb.njit(cache=True, nogil=True, inline="always")
def to_window(x: np.float32, y: np.float32, z: np.float32, w: np.float32,
              hw: np.float32, hh: np.float32, cx: np.float32, cy: np.float32,
              fused: bool, out: np.ndarray, i: int) -> None:
    """Perspective divide and viewport transform of one clip vertex (w > 0) into out[i].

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
    out[i, WX] = float(snap(xw))
    out[i, WY] = float(snap(yw))
    out[i, FX] = float(xw)
    out[i, FY] = float(yw)
    out[i, FZ] = float(zw)
    out[i, WQ] = float(q)


@nb.njit(cache=True, nogil=True, inline="always")
def ceil_div(a: np.int64, b: np.int64) -> np.int64:
    """Exact ceil(a / b) for b > 0."""
    return -((-a) // b)


@nb.njit(cache=True, nogil=True)
def raster_triangle(win: np.ndarray, i0: int, i1: int, i2: int, vcol: np.ndarray,
                    interp: bool, st: np.ndarray, fbw: int, fbh: int,
                    depth: np.ndarray, stencil: np.ndarray, color: np.ndarray,
                    rgba: np.ndarray, record: np.ndarray, rec_on: bool,
                    bary: np.ndarray, tcol: np.ndarray) -> int:
    """Set up and rasterize the triangle whose window vertices are rows i0, i1, i2 of ``win``
    (and, when ``interp``, whose colors are rows of ``vcol``); returns passed fragments.

    ``bary`` (3, 3) and ``tcol`` (3, 4) are scratch.
    """
    X0 = np.int64(win[i0, WX])
    Y0 = np.int64(win[i0, WY])
    X1 = np.int64(win[i1, WX])
    Y1 = np.int64(win[i1, WY])
    X2 = np.int64(win[i2, WX])
    Y2 = np.int64(win[i2, WY])
    area = (X1 - X0) * (Y2 - Y0) - (X2 - X0) * (Y1 - Y0)
    if area == 0:
        return 0
    front = (area > 0) == (st[S_FRONT_FACE] == 0)
    cull = st[S_CULL]
    if cull == 3 or (cull == 1 and not front) or (cull == 2 and front):
        return 0
    if area < 0:
        # Make the winding counter-clockwise so that inside means every edge > 0.
        i1, i2 = i2, i1
        X1, Y1, X2, Y2 = X2, Y2, X1, Y1
        area = -area
    face_base = S_FRONT if front else S_BACK

    # Bounding box of pixel centres, clipped to framebuffer, viewport and scissor.
    xmin = ceil_div(min(X0, X1, X2), 256)
    xmax = max(X0, X1, X2) // 256
    ymin = ceil_div(min(Y0, Y1, Y2), 256)
    ymax = max(Y0, Y1, Y2) // 256
    rx0 = max(0, st[S_VP])
    ry0 = max(0, st[S_VP + 1])
    rx1 = min(fbw, st[S_VP] + st[S_VP + 2]) - 1
    ry1 = min(fbh, st[S_VP + 1] + st[S_VP + 3]) - 1
    if st[S_SCISSOR_ON] != 0:
        rx0 = max(rx0, st[S_SC])
        ry0 = max(ry0, st[S_SC + 1])
        rx1 = min(rx1, st[S_SC] + st[S_SC + 2] - 1)
        ry1 = min(ry1, st[S_SC + 1] + st[S_SC + 3] - 1)
    xmin = max(xmin, np.int64(rx0))
    xmax = min(xmax, np.int64(rx1))
    ymin = max(ymin, np.int64(ry0))
    ymax = min(ymax, np.int64(ry1))
    if xmin > xmax or ymin > ymax:
        return 0

    # Edge i runs between the two vertices other than i: E_i = A x + B y + C, > 0 inside.
    ax = (X1, X2, X0)
    ay = (Y1, Y2, Y0)
    bx = (X2, X0, X1)
    by = (Y2, Y0, Y1)
    A0 = ay[0] - by[0]
    B0 = bx[0] - ax[0]
    C0 = ax[0] * by[0] - ay[0] * bx[0]
    A1 = ay[1] - by[1]
    B1 = bx[1] - ax[1]
    C1 = ax[1] * by[1] - ay[1] * bx[1]
    A2 = ay[2] - by[2]
    B2 = bx[2] - ax[2]
    C2 = ax[2] * by[2] - ay[2] * bx[2]
    # Fill rule: a left edge (A > 0) or a bottom edge (A == 0, B > 0) owns its centres.
    O0 = 1 if (A0 > 0 or (A0 == 0 and B0 > 0)) else 0
    O1 = 1 if (A1 > 0 or (A1 == 0 and B1 > 0)) else 0
    O2 = 1 if (A2 > 0 or (A2 == 0 and B2 > 0)) else 0

    # Depth plane, in float32 from the unsnapped window positions, origin at pixel (0, 0)'s
    # centre: z(x, y) = (a0 + dzdy*y) + dzdx*x at pixel indices.
    f32 = np.float32
    x0 = f32(win[i0, FX])
    y0 = f32(win[i0, FY])
    z0 = f32(win[i0, FZ])
    dx01 = x0 - f32(win[i1, FX])
    dy01 = y0 - f32(win[i1, FY])
    dx20 = f32(win[i2, FX]) - x0
    dy20 = f32(win[i2, FY]) - y0
    ooa = f32(1.0) / (dx01 * dy20 - dy01 * dx20)
    dz01 = z0 - f32(win[i1, FZ])
    dz20 = f32(win[i2, FZ]) - z0
    dzdx = dz01 * (dy20 * ooa) - dz20 * (dy01 * ooa)
    dzdy = dz20 * (dx01 * ooa) - dz01 * (dx20 * ooa)
    a0 = z0 - (dzdx * (x0 - f32(0.5)) + dzdy * (y0 - f32(0.5)))
    fa = float(area)

    if interp:
        # Barycentric planes over w for perspective-correct colors, per pixel index.
        qs = (win[i0, WQ], win[i1, WQ], win[i2, WQ])
        As = (A0, A1, A2)
        Bs = (B0, B1, B2)
        Cs = (C0, C1, C2)
        ids = (i0, i1, i2)
        for k in range(3):
            f = qs[k] / fa
            bary[k, 0] = 256.0 * float(As[k]) * f
            bary[k, 1] = 256.0 * float(Bs[k]) * f
            bary[k, 2] = float(Cs[k]) * f
            for c in range(4):
                tcol[k, c] = vcol[ids[k], c]

    count = 0
    for y in range(ymin, ymax + 1):
        py = y << 8
        lo = xmin
        hi = xmax
        # Each edge bounds the span on one side: solve A*256*x + (B*py + C + owned) >= 1.
        for k in range(3):
            if k == 0:
                A, e = A0, B0 * py + C0 + O0
            elif k == 1:
                A, e = A1, B1 * py + C1 + O1
            else:
                A, e = A2, B2 * py + C2 + O2
            if A > 0:
                lo = max(lo, ceil_div(1 - e, A << 8))
            elif A < 0:
                hi = min(hi, (e - 1) // ((-A) << 8))
            elif e < 1:
                hi = lo - 1
        if lo > hi:
            continue
        zrow = a0 + dzdy * f32(y)
        count += shade_span(y, lo, hi, zrow, dzdx, st, face_base, depth, stencil, color,
                            rgba, interp, bary, tcol, record, rec_on)
    return count
