"""One draw call and one clear: the compiled entry points of the software backend.

``draw_mesh`` runs the whole pipeline for a triangle mesh (transform -> outcodes -> clip
-> divide/viewport/snap -> setup -> spans -> fragments) in one compiled call;
``clear_buffers`` is glClear.  The batch executor (softocc.pipeline.execute) calls these
same functions, so a batched job and the same calls made one by one run the same code.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..pipeline.state import S_COLOR_MASK, S_FRONT, S_SC, S_SCISSOR_ON, S_VP, ST_WMASK
from .clip import MAX_POLY, NATTR, ORIGINAL, clip_polygon
from .setup import NWIN, raster_triangle, to_window
from .transform import OUT_NAN, outcodes, transform_vertices


@nb.njit(cache=True, nogil=True)
def draw_mesh(pos: np.ndarray, tris: np.ndarray, mvp: np.ndarray, has_mvp: bool,
              vcol: np.ndarray, interp: bool, rgba: np.ndarray, st: np.ndarray,
              depth: np.ndarray, stencil: np.ndarray, color: np.ndarray,
              record: np.ndarray, rec_on: bool) -> int:
    """Draw triangles ``tris`` (M, 3) int32 of vertices ``pos`` (N, 4) float32 under the
    packed state ``st``; returns the number of fragments that passed every test.

    ``mvp`` (4, 4) float32 maps positions to clip space when ``has_mvp``; ``vcol`` (N, 4)
    float32 are per-vertex colors when ``interp``, else ``rgba`` (4,) uint8 is the color.
    ``record`` (H, W) uint32 gains one per passing fragment when ``rec_on``.
    """
    fbh, fbw = depth.shape
    vw = st[S_VP + 2]
    vh = st[S_VP + 3]
    if vw <= 0 or vh <= 0 or tris.shape[0] == 0:
        return 0
    hw = np.float32(vw * 0.5)
    hh = np.float32(vh * 0.5)
    cx = np.float32(st[S_VP] + vw * 0.5)
    cy = np.float32(st[S_VP + 1] + vh * 0.5)

    n = pos.shape[0]
    clip = np.empty((n, 4), dtype=np.float32)
    transform_vertices(pos, mvp, has_mvp, clip)
    codes = np.empty(n, dtype=np.int32)
    outcodes(clip, codes)
    # Window coordinates of every vertex inside the clip volume (shared by its triangles).
    win = np.empty((n + MAX_POLY, NWIN), dtype=np.float64)
    for v in range(n):
        if codes[v] == 0:
            to_window(clip[v, 0], clip[v, 1], clip[v, 2], clip[v, 3], hw, hh, cx, cy, True,
                      win, v)

    poly = np.empty((MAX_POLY, NATTR), dtype=np.float32)
    tmp = np.empty((MAX_POLY, NATTR), dtype=np.float32)
    pcol = np.empty((n + MAX_POLY, 4), dtype=np.float32) if interp else vcol
    if interp:
        pcol[:n] = vcol
    bary = np.empty((3, 3), dtype=np.float64)
    tcol = np.empty((3, 4), dtype=np.float32)
    count = 0
    for t in range(tris.shape[0]):
        a = tris[t, 0]
        b = tris[t, 1]
        c = tris[t, 2]
        ca = codes[a]
        cb = codes[b]
        cc = codes[c]
        if (ca & cb & cc) or ((ca | cb | cc) & OUT_NAN):
            continue  # entirely outside one plane, or not a number
        if (ca | cb | cc) == 0:
            count += raster_triangle(win, a, b, c, pcol, interp, st, fbw, fbh, depth, stencil,
                                     color, rgba, record, rec_on, bary, tcol)
            continue
        # Crosses the clip volume: clip as a polygon in homogeneous space, then fan it.
        for i in range(3):
            v = (a, b, c)[i]
            for k in range(4):
                poly[i, k] = clip[v, k]
            for k in range(4):
                poly[i, 4 + k] = vcol[v, k] if interp else np.float32(0.0)
            poly[i, ORIGINAL] = 1.0
        m = clip_polygon(poly, 3, ca | cb | cc, tmp)
        for i in range(m):
            to_window(poly[i, 0], poly[i, 1], poly[i, 2], poly[i, 3], hw, hh, cx, cy,
                      poly[i, ORIGINAL] != 0, win, n + i)
            if interp:
                for k in range(4):
                    pcol[n + i, k] = poly[i, 4 + k]
        # The clipped polygon as a fan, each triangle (v[i-1], v[i], v[0]) as Mesa emits it.
        for i in range(2, m):
            count += raster_triangle(win, n + i - 1, n + i, n, pcol, interp, st, fbw, fbh,
                                     depth, stencil, color, rgba, record, rec_on, bary, tcol)
    return count


@nb.njit(cache=True, nogil=True)
def clear_buffers(st: np.ndarray, which: int, rgba: np.ndarray, zval: np.float32, sval: int,
                  depth: np.ndarray, stencil: np.ndarray, color: np.ndarray) -> None:
    """glClear: ``which`` bit 0 color, 1 depth, 2 stencil; honours the scissor box, the
    color mask, the depth mask (st's) and the front stencil write mask."""
    fbh, fbw = depth.shape
    x0, y0, x1, y1 = 0, 0, fbw, fbh
    if st[S_SCISSOR_ON] != 0:
        x0 = max(x0, st[S_SC])
        y0 = max(y0, st[S_SC + 1])
        x1 = min(x1, st[S_SC] + st[S_SC + 2])
        y1 = min(y1, st[S_SC + 1] + st[S_SC + 3])
    cmask = st[S_COLOR_MASK]
    wmask = st[S_FRONT + ST_WMASK]
    sv = sval & 0xFF
    for y in range(y0, y1):
        for x in range(x0, x1):
            if which & 1:
                for k in range(4):
                    if (cmask >> k) & 1:
                        color[y, x, k] = rgba[k]
            if which & 2:
                depth[y, x] = zval
            if which & 4:
                stencil[y, x] = np.uint8((int(stencil[y, x]) & ~wmask) | (sv & wmask))
