"""The clip volume's planes and the rule of the vertex transform.

setup.vertex_stage computes clip coordinates and outcodes in one vectorised loop, and
the clipper recomputes a vertex's clip coordinates (``transform``: the same bits); the
transform is written out as explicit float32 multiplies and adds in a fixed order
(no BLAS, no fused multiply-add), so the clip coordinates are the same bits on every
machine, and the same bits llvmpipe's vertex shader computes for ``mvp * vec4(p, 1)``:
clip_i = ((m_i0*x + m_i1*y) + m_i2*z) + m_i3*w.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .borrow import NO_ALLOC

# The six planes of GL's clip volume, in llvmpipe's order (bit p of an outcode = outside
# plane p).  Plane distances, inside iff >= 0:  w - x, x + w, w - y, y + w, z + w, w - z.
N_PLANES = 6
OUT_NAN = 1 << N_PLANES  # a NaN coordinate or w = 0: the vertex's triangles are dropped


@nb.njit(cache=True, nogil=True, error_model="numpy")
def plane_distance(p: int, x: np.float32, y: np.float32, z: np.float32,
                   w: np.float32) -> np.float32:
    """Distance-like value of a clip vertex to clip plane ``p``; inside iff >= 0."""
    if p == 0:
        return w - x
    if p == 1:
        return x + w
    if p == 2:
        return w - y
    if p == 3:
        return y + w
    if p == 4:
        return z + w
    return w - z


@nb.njit(**NO_ALLOC, inline="always")
def matrix(mvp: np.ndarray) -> tuple:
    """The 16 entries of the (4, 4) float32 ``mvp``, row by row, for ``transform``: loaded
    once, before a loop (a loop that stores cannot keep loads of the matrix out of its
    body, and would not vectorise)."""
    return (mvp[0, 0], mvp[0, 1], mvp[0, 2], mvp[0, 3], mvp[1, 0], mvp[1, 1], mvp[1, 2],
            mvp[1, 3], mvp[2, 0], mvp[2, 1], mvp[2, 2], mvp[2, 3], mvp[3, 0], mvp[3, 1],
            mvp[3, 2], mvp[3, 3])


@nb.njit(**NO_ALLOC, inline="always")
def transform(m: tuple, has_mvp: bool, px: np.float32, py: np.float32, pz: np.float32,
              pw: np.float32) -> tuple:
    """Clip coordinates (x, y, z, w), float32, of the position (px, py, pz, pw): the
    matrix ``m`` (see ``matrix``) times it when ``has_mvp``, else the position itself."""
    x = ((m[0] * px + m[1] * py) + m[2] * pz) + m[3] * pw
    y = ((m[4] * px + m[5] * py) + m[6] * pz) + m[7] * pw
    z = ((m[8] * px + m[9] * py) + m[10] * pz) + m[11] * pw
    w = ((m[12] * px + m[13] * py) + m[14] * pz) + m[15] * pw
    # selects, not a branch: the vertex stage's loop stays one vector loop
    return (x if has_mvp else px, y if has_mvp else py, z if has_mvp else pz,
            w if has_mvp else pw)
