"""Homogeneous clipping against GL's clip volume, before any divide.

A triangle with a vertex outside a plane of the volume (|x|, |y|, |z| <= w) is clipped as a
polygon, one plane at a time in a fixed order (Sutherland-Hodgman, as Mesa's draw module
does for llvmpipe): each new vertex is interpolated from the edge endpoint *nearer to the
plane*, ``v = a + t (b - a)`` with ``t = d_a / (d_a - d_b)``; the choice depends only on
the two distances, so two triangles that share an edge make the same bits for it and
clipping never opens a crack.  A non-finite distance drops the triangle, and a vertex on
the volume has w >= |z| > 0 unless it is the clip-space origin, which is dropped too:
nothing with w <= 0 reaches the divide.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .borrow import NO_ALLOC
from .transform import N_PLANES, plane_distance

# A polygon vertex: x, y, z, w, r, g, b, a, then 1.0 for an original vertex, 0.0 for a
# vertex made by clipping (the two get window coordinates by different formulas).
NATTR = 9
ORIGINAL = 8
# 3 vertices + at most one more per clip plane, plus the wrap-around slot.
MAX_POLY = 4 + N_PLANES


@nb.njit(**NO_ALLOC)
def copy_vertex(src: np.ndarray, i: int, dst: np.ndarray, j: int) -> None:
    """dst[j] = src[i], element by element (no temporary array views)."""
    for k in range(NATTR):
        dst[j, k] = src[i, k]


@nb.njit(**NO_ALLOC)
def _interp(src: np.ndarray, a: int, b: int, t: np.float32, dst: np.ndarray, m: int) -> None:
    for k in range(ORIGINAL):
        dst[m, k] = src[a, k] + t * (src[b, k] - src[a, k])
    dst[m, ORIGINAL] = 0.0


@nb.njit(**NO_ALLOC)
def clip_polygon(poly: np.ndarray, n: int, planes: int, tmp: np.ndarray) -> int:
    """Clip the ``n``-vertex polygon in ``poly`` (MAX_POLY, NATTR) float32 against the
    planes whose bits are set in ``planes``; returns the new vertex count (< 3: nothing).

    ``tmp`` is scratch of the same shape; the result is left in ``poly``.
    """
    src = poly
    dst = tmp
    for p in range(N_PLANES):
        if n < 3:
            break
        if not (planes >> p) & 1:
            continue
        copy_vertex(src, 0, src, n)  # walk the closing edge last, without rotating the list
        dprev = plane_distance(p, src[0, 0], src[0, 1], src[0, 2], src[0, 3])
        if not np.isfinite(dprev):
            return 0
        m = 0
        for i in range(1, n + 1):
            d = plane_distance(p, src[i, 0], src[i, 1], src[i, 2], src[i, 3])
            if not np.isfinite(d):
                return 0
            if dprev >= 0:
                copy_vertex(src, i - 1, dst, m)
                m += 1
                crossing = d < 0
            else:
                crossing = not (d < 0)
            if crossing:
                denom = d - dprev
                if d < 0:  # going out
                    if -d < dprev:
                        _interp(src, i, i - 1, d / denom, dst, m)
                    else:
                        _interp(src, i - 1, i, -dprev / denom, dst, m)
                elif -dprev < d:  # coming back in
                    _interp(src, i - 1, i, -dprev / denom, dst, m)
                else:
                    _interp(src, i, i - 1, d / denom, dst, m)
                m += 1
            dprev = d
        src, dst = dst, src
        n = m
    if n < 3:
        return 0
    for i in range(n):
        if not (src[i, 3] > 0):
            return 0
    if src is not poly:
        for i in range(n):
            copy_vertex(src, i, poly, i)
    return n
