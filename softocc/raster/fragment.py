"""Fragment stage: GL's per-fragment operations on the spans of a triangle.

Order, as in GL: (scissor and viewport bound the span already) -> stencil test -> depth
test -> stencil update -> depth write (mask) -> color write (mask) -> occlusion counter.
A fragment is counted when it passes every test, whatever the write masks are.
This is the only fragment pipeline; every state combination goes through it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .fma import fma32


@nb.njit(cache=True, nogil=True, error_model="numpy")
def compare(func: int, a, b) -> bool:
    """GL comparison ``a FUNC b``.  The codes are GL's low bits (state.FUNCS): bit 0 passes
    on less, bit 1 on equal, bit 2 on greater; branch-free, so loops over it vectorise."""
    return ((func & 1) != 0) & (a < b) | ((func & 2) != 0) & (a == b) | ((func & 4) != 0) & (a > b)


@nb.njit(cache=True, nogil=True, error_model="numpy")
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


@nb.njit(cache=True, nogil=True, error_model="numpy")
def plane_at(a0, dadx, dady, x, y) -> np.float32:
    """A float32 plane at pixel index (x, y) as llvmpipe's fragment shader evaluates it
    (lp_bld_interp.c, attribs_update_simple): fma(dady, y, fma(dadx, x, a0))."""
    return fma32(np.float32(dady), np.float32(y),
                 fma32(np.float32(dadx), np.float32(x), np.float32(a0)))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def fragment_depth(a0: np.float32, dzdx: np.float32, dzdy: np.float32, x,
                   y) -> np.float32:
    """Window depth of the fragment at pixel (x, y): the triangle's float32 depth plane,
    clamped to the depth range [0, 1].  A NaN depth (a sliver whose float32 area is 0)
    clamps to 1.0, as llvmpipe's min(z, 1) then max(., 0) does."""
    z = plane_at(a0, dzdx, dzdy, x, y)
    # Branch-free (so that span loops vectorise), and the same bits as
    # min(max(z, 0), 1) with NaN -> 1: ``z < 1`` is false for NaN, and -0.0 stays -0.0.
    z = z if z < np.float32(1.0) else np.float32(1.0)
    return np.float32(0.0) if np.float32(0.0) > z else z


@nb.njit(cache=True, nogil=True, error_model="numpy")
def fragment_tests(z: np.float32, d: np.float32, s: int, stencil_on: bool, depth_on: bool,
                   dfunc: int, face: tuple) -> tuple:
    """GL's per-fragment tests and stencil update for one fragment: incoming depth ``z``,
    stored depth ``d`` and stencil ``s``; ``face`` is the facing side's stencil block
    (func, ref, value mask, write mask, sfail, dpfail, dppass).

    Returns (passed every test, new stored stencil).  Pure: the caller stores the
    results, so that with constant flags the depth-only case compiles to a vector loop.
    """
    sfunc, sref, smask, swmask, sfail, dpfail, dppass = face
    spass = True
    if stencil_on:
        spass = compare(sfunc, sref & smask, s & smask)
    dpass = True
    if depth_on:
        dpass = compare(dfunc, z, d)
    if stencil_on:
        op = sfail if not spass else (dpfail if not dpass else dppass)
        s = (s & ~swmask) | (stencil_op(op, s, sref) & swmask)
    return spass and dpass, s


# Set-up triangles per rasterization chunk: small enough to stay in L1/L2 cache.  A
# chunk's setup records are stored field by field, field f of triangle k at f * FIELD + k:
# the setup of a batch of triangles then stores each field as one vector.  FIELD is
# padded: with 2 KiB between fields, every field of a record fell in the same two L1 sets.
CHUNK = 256
FIELD = CHUNK + 8
# Fields of a triangle's float setup record: planes (a0, d/dx, d/dy) at pixel indices, of
# depth, of 1/w, and of color * (1/w) per channel (see setup.attr_plane), then the C' of
# its three edges (exact integers below 2**51; see setup.edge).
F_A0, F_DZDX, F_DZDY, F_QP, F_CP, F_C = 0, 1, 2, 3, 6, 18
NFSETUP = 24


@nb.njit(cache=True, nogil=True, error_model="numpy")
def interpolate_color(fsetup: np.ndarray, k: int, x: int, y: int, c: int) -> float:
    """Perspective-correct color channel ``c`` of triangle ``k`` of the float setup
    records ``fsetup`` (see FIELD) at pixel (x, y), as llvmpipe computes it:
    plane(c/w) * (1 / plane(1/w)), in float32."""
    q = F_QP * FIELD + k
    wq = np.float32(1.0) / plane_at(fsetup[q], fsetup[q + FIELD], fsetup[q + 2 * FIELD], x, y)
    b = (F_CP + 3 * c) * FIELD + k
    return float(np.float32(plane_at(fsetup[b], fsetup[b + FIELD], fsetup[b + 2 * FIELD], x, y)
                            * wq))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def to_unorm8(c: float) -> np.uint8:
    """GL's float -> 8-bit unsigned normalized conversion, as llvmpipe does it:
    round-half-even(float32(clamp(c, 0, 1) * 255))."""
    c = min(max(c, 0.0), 1.0)
    return np.uint8(np.rint(np.float32(np.float32(c) * np.float32(255.0))))
