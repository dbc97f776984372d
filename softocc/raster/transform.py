"""Vertex stage: object positions to clip space, and clip-volume outcodes.

The transform is written out as explicit float32 multiplies and adds in a fixed order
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
def transform_vertices(pos: np.ndarray, mvp: np.ndarray, has_mvp: bool, out: np.ndarray) -> None:
    """Write clip coordinates of ``pos`` (N, 4) float32 into ``out`` (N, 4) float32."""
    n = pos.shape[0]
    for v in range(n):
        x = pos[v, 0]
        y = pos[v, 1]
        z = pos[v, 2]
        w = pos[v, 3]
        if not has_mvp:
            out[v, 0] = x
            out[v, 1] = y
            out[v, 2] = z
            out[v, 3] = w
            continue
        for i in range(4):
            out[v, i] = ((mvp[i, 0] * x + mvp[i, 1] * y) + mvp[i, 2] * z) + mvp[i, 3] * w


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


@nb.njit(cache=True, nogil=True, error_model="numpy")
def outcodes(clip: np.ndarray, out: np.ndarray) -> None:
    """Write each clip vertex's outcode (bit p set: outside plane p; OUT_NAN: a NaN)."""
    for v in range(clip.shape[0]):
        code = 0
        for p in range(N_PLANES):
            d = plane_distance(p, clip[v, 0], clip[v, 1], clip[v, 2], clip[v, 3])
            if d < 0:
                code |= 1 << p
            elif not (d >= 0):
                code |= OUT_NAN
        if code == 0 and not (clip[v, 3] > 0):
            code = OUT_NAN  # the clip-space origin: inside every plane, but w = 0
        out[v] = code
