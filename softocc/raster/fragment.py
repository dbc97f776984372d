"""Fragment stage: GL's per-fragment operations on one span of one triangle.

Order, as in GL: (scissor and viewport bound the span already) -> stencil test -> depth
test -> stencil update -> depth write (mask) -> color write (mask) -> occlusion counter.
A fragment is counted when it passes every test, whatever the write masks are.
This is the only fragment pipeline; every state combination goes through it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..pipeline.state import (
    S_COLOR_MASK,
    S_DEPTH_FUNC,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_STENCIL_TEST,
    ST_DPFAIL,
    ST_DPPASS,
    ST_FUNC,
    ST_MASK,
    ST_REF,
    ST_SFAIL,
    ST_WMASK,
)


@nb.njit(cache=True, nogil=True, inline="always")
def compare(func: int, a, b) -> bool:
    """GL comparison ``a FUNC b`` (codes of state.FUNCS)."""
    if func == 1:
        return a < b
    if func == 2:
        return a == b
    if func == 3:
        return a <= b
    if func == 4:
        return a > b
    if func == 5:
        return a != b
    if func == 6:
        return a >= b
    return func == 7


@nb.njit(cache=True, nogil=True, inline="always")
def stencil_op(op: int, s: int, ref: int) -> int:
    """New 8-bit stencil value for GL stencil op ``op`` (codes of state.STENCIL_OPS)."""
    if op == 0:
        return s
    if op == 1:
        return 0
    if op == 2:
        return ref
    if op == 3:
        return min(s + 1, 255)
    if op == 4:
        return (s + 1) & 0xFF
    if op == 5:
        return max(s - 1, 0)
    if op == 6:
        return (s - 1) & 0xFF
    return (~s) & 0xFF


@nb.njit(cache=True, nogil=True, inline="always")
def write_stencil(stencil: np.ndarray, y: int, x: int, st: np.ndarray, base: int, op: int,
                  s: int) -> None:
    """Apply stencil op ``op`` to the stored value ``s`` under the face's write mask."""
    new = stencil_op(op, s, st[base + ST_REF])
    wm = st[base + ST_WMASK]
    stencil[y, x] = np.uint8((s & ~wm) | (new & wm))


@nb.njit(cache=True, nogil=True, inline="always")
def fragment_depth(zrow: np.float32, dzdx: np.float32, x: int) -> np.float32:
    """Window depth of the fragment at pixel column ``x``: the triangle's float32 depth
    plane at the pixel centre, clamped to the depth range [0, 1]."""
    z = zrow + dzdx * np.float32(x)
    return min(max(z, np.float32(0.0)), np.float32(1.0))


@nb.njit(cache=True, nogil=True, inline="always")
def fragment(y: int, x: int, z: np.float32, stencil_on: bool, depth_on: bool,
             depth_write: bool, dfunc: int, cmask: int, rec_on: bool, interp: bool,
             st: np.ndarray, face_base: int, depth: np.ndarray, stencil: np.ndarray,
             color: np.ndarray, rgba: np.ndarray, bary: np.ndarray, vcol: np.ndarray,
             record: np.ndarray) -> int:
    """One fragment through GL's per-fragment operations; returns 1 if it passed every test.

    Written with selects rather than early exits so that, instantiated with constant
    flags, the common depth-only case compiles to a vectorised loop.
    """
    spass = True
    s = 0
    if stencil_on:
        s = int(stencil[y, x])
        smask = st[face_base + ST_MASK]
        spass = compare(st[face_base + ST_FUNC], st[face_base + ST_REF] & smask, s & smask)
    d = depth[y, x]
    dpass = True
    if depth_on:
        dpass = compare(dfunc, z, d)
    passed = spass and dpass
    if stencil_on:
        if not spass:
            op = st[face_base + ST_SFAIL]
        elif not dpass:
            op = st[face_base + ST_DPFAIL]
        else:
            op = st[face_base + ST_DPPASS]
        write_stencil(stencil, y, x, st, face_base, op, s)
    if depth_write:
        depth[y, x] = z if passed else d
    if cmask != 0 and passed:
        if interp:
            fx = float(x)
            fy = float(y)
            q0 = bary[0, 0] * fx + bary[0, 1] * fy + bary[0, 2]
            q1 = bary[1, 0] * fx + bary[1, 1] * fy + bary[1, 2]
            q2 = bary[2, 0] * fx + bary[2, 1] * fy + bary[2, 2]
            qs = q0 + q1 + q2
            for k in range(4):
                if (cmask >> k) & 1:
                    c = (q0 * vcol[0, k] + q1 * vcol[1, k] + q2 * vcol[2, k]) / qs
                    color[y, x, k] = to_unorm8(c)
        else:
            for k in range(4):
                if (cmask >> k) & 1:
                    color[y, x, k] = rgba[k]
    if rec_on and passed:
        record[y, x] += 1
    return 1 if passed else 0


@nb.njit(cache=True, nogil=True)
def shade_span(y: int, lo: int, hi: int, zrow: np.float32, dzdx: np.float32,
               st: np.ndarray, face_base: int, depth: np.ndarray, stencil: np.ndarray,
               color: np.ndarray, rgba: np.ndarray, interp: bool, bary: np.ndarray,
               vcol: np.ndarray, record: np.ndarray, rec_on: bool) -> int:
    """Run the per-fragment operations on pixels ``lo..hi`` of row ``y``; returns the number
    of fragments that passed all tests.

    ``bary`` (3, 3) float64 holds, per vertex i, the barycentric plane (a, b, c) already
    divided by w_i (value at pixel (x, y) = a x + b y + c), used when ``interp`` is set to
    interpolate ``vcol`` (3, 4) float32 perspective-correctly; otherwise ``rgba`` (4,) uint8
    is the flat color.
    """
    stencil_on = st[S_STENCIL_TEST] != 0
    depth_on = st[S_DEPTH_TEST] != 0
    depth_write = depth_on and st[S_DEPTH_MASK] != 0
    dfunc = st[S_DEPTH_FUNC]
    cmask = st[S_COLOR_MASK]
    count = 0
    if depth_on and not stencil_on and cmask == 0 and not rec_on:
        # The occlusion-query case: the same fragment() body with its flags made constant.
        for x in range(lo, hi + 1):
            z = fragment_depth(zrow, dzdx, x)
            count += fragment(y, x, z, False, True, depth_write, dfunc, 0, False, False,
                              st, face_base, depth, stencil, color, rgba, bary, vcol, record)
        return count
    for x in range(lo, hi + 1):
        z = fragment_depth(zrow, dzdx, x)
        count += fragment(y, x, z, stencil_on, depth_on, depth_write, dfunc, cmask, rec_on,
                          interp, st, face_base, depth, stencil, color, rgba, bary, vcol,
                          record)
    return count


@nb.njit(cache=True, nogil=True, inline="always")
def to_unorm8(c: float) -> np.uint8:
    """GL's float -> 8-bit unsigned normalized conversion: round(clamp(c, 0, 1) * 255)."""
    c = min(max(c, 0.0), 1.0)
    return np.uint8(np.floor(c * 255.0 + 0.5))
