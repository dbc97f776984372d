"""The clip volume's planes and the rule of the vertex transform.

setup.vertex_stage computes clip coordinates and outcodes in one vectorised loop; the
transform is written out as explicit float32 multiplies and adds in a fixed order
(no BLAS, no fused multiply-add), so the clip coordinates are the same bits on every
machine, and the same bits llvmpipe's vertex shader computes for ``mvp * vec4(p, 1)``:
clip_i = ((m_i0*x + m_i1*y) + m_i2*z) + m_i3*w.
"""

from __future__ import annotations

import numba as nb
import numpy as np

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

