"""Fragment stage: GL's per-fragment operations on the spans of a triangle.

Order, as in GL: (scissor and viewport bound the span already) -> stencil test -> depth
test -> stencil update -> depth write (mask) -> color write (mask) -> occlusion counter.
A fragment is counted when it passes every test, whatever the write masks are.
This is the only fragment pipeline; every state combination goes through it.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, error_model="numpy")
def compare(func: int, a, b) -> bool:  # noqa: ANN001 - numba scalars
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
def fragment_depth(zrow: np.float32, dzdx: np.float32, x) -> np.float32:  # noqa: ANN001
    """Window depth of the fragment at pixel column ``x``: the triangle's float32 depth
    plane at the pixel centre, clamped to the depth range [0, 1]."""
    z = zrow + dzdx * np.float32(x)
    return min(max(z, np.float32(0.0)), np.float32(1.0))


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


# Layout of a triangle's float setup record: the depth plane (see setup.setup_triangle),
# then per vertex i the barycentric plane over w (a_i, b_i, c_i) and the vertex colors.
F_A0, F_DZDX, F_DZDY, F_BARY, F_COL = 0, 1, 2, 3, 12
NFSETUP = 24


@nb.njit(cache=True, nogil=True, error_model="numpy")
def interpolate_color(fsetup: np.ndarray, k: int, x: int, y: int, c: int) -> float:
    """Perspective-correct color channel ``c`` of triangle ``k`` at pixel (x, y):
    barycentrics over w, renormalised at the pixel."""
    fx = float(x)
    fy = float(y)
    q0 = fsetup[k, F_BARY] * fx + fsetup[k, F_BARY + 1] * fy + fsetup[k, F_BARY + 2]
    q1 = fsetup[k, F_BARY + 3] * fx + fsetup[k, F_BARY + 4] * fy + fsetup[k, F_BARY + 5]
    q2 = fsetup[k, F_BARY + 6] * fx + fsetup[k, F_BARY + 7] * fy + fsetup[k, F_BARY + 8]
    v = q0 * fsetup[k, F_COL + c] + q1 * fsetup[k, F_COL + 4 + c] + q2 * fsetup[k, F_COL + 8 + c]
    return v / (q0 + q1 + q2)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def to_unorm8(c: float) -> np.uint8:
    """GL's float -> 8-bit unsigned normalized conversion, as llvmpipe does it:
    round-half-even(float32(clamp(c, 0, 1) * 255))."""
    c = min(max(c, 0.0), 1.0)
    return np.uint8(np.rint(np.float32(np.float32(c) * np.float32(255.0))))
