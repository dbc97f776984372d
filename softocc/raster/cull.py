"""Culling inside a batch job: draws that cannot change any result are not drawn.

A batch exposes only its query results (counts, weighted sums, recorded fragments), the
item histograms of its color buffers, and nothing of a job's final framebuffer.  Every
fragment operation of GL is per pixel (a pixel's buffers after a command depend on that
pixel's buffers before it and on the fragments there), so a pixel matters to a job only
where a result reads it.  Per job, ``plan_job`` projects every draw's bounding box
(homogeneous-safe, conservative) and splits the draws in two:

- **depth fills** (``CLS_FILL``): outside any query, depth test on with '<' or '<=',
  depth writes on, color writes off, stencil test off: their only effect is the
  per-pixel ``depth = min(depth, z)``;
- **observers**: every other draw (the draws counted by queries above all; a draw with
  color or stencil effects, or any other depth rule, counts as one too, conservatively).

Then, without changing any result (each rule below is proved where it is applied):

1. a draw whose box lies wholly outside one clip plane makes no fragment: not drawn (the
   clusters beyond a frustum's far plane, behind the light);
2. the **footprint**: the union of the observers' screen boxes.  No observer makes a
   fragment outside it, so fills and clears are limited to it (an items command reads
   the whole color buffer: then no limit);
3. a fill whose nearest depth is farther than every observer fragment can be (the
   observers' farthest box depth) is not drawn: at each pixel its fragments would only
   replace depths that are already behind every observer fragment by depths still behind
   them, so every later depth comparison gives the same answer;
4. a run of consecutive fills is drawn front to back (nearest box depth first): their
   result is the per-pixel minimum of the stored depth and every fragment's depth, in any
   order (min is commutative and associative; depths are clamped to [0, 1], never NaN;
   the one value order could change is the sign of a zero depth, -0.0 against 0.0, which
   every depth comparison treats as equal);
5. **hierarchical depth**: a grid of ``TILE`` x ``TILE`` tiles keeps per tile an upper
   bound of the depths stored in its pixels (a tile is recomputed only when a test needs
   it after a write there).  A fill is not drawn when, at every pixel its box meets
   inside the footprint, either its nearest depth is farther than the stored depth (its
   every fragment fails the depth test) or the stored depth is nearer than every observer
   fragment can be (the stored depths already hide every later observer fragment, and a
   fill only makes them nearer); a tile's bound decides its pixels at once, a tile it
   does not decide is read pixel by pixel.

The depth bounds of a box are those of its corners, less a margin ``ZMARGIN``: a
fragment's depth comes from its triangle's float32 depth plane evaluated at a pixel
centre inside the snapped triangle, within rounding of the corners' range unless the
triangle is a sliver whose plane is steep across a sub-pixel snapping offset (llvmpipe
extrapolates such planes too).  The random-scene property tests hold the counts to the
plain path bit for bit.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .abi import (
    CMD_OP,
    DRAW_ENABLE,
    DRAW_HAS_MVP,
    DRAW_MESH,
    DRAW_MVP,
    DRAW_MVP_STRIDE,
    DRAW_STATE,
    FUNCS,
    MESH_V0,
    MESH_V1,
    OP_BEGIN,
    OP_DRAW,
    OP_END,
    OP_ITEMS,
    S_COLOR_MASK,
    S_DEPTH_FUNC,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_STENCIL_TEST,
    S_VP,
)
from .borrow import NO_ALLOC
from .draw import drawable_rect

CLS_OBSERVER, CLS_FILL = 0, 1
LESS, LEQUAL = FUNCS["<"], FUNCS["<="]

# A draw's plan (int64 columns per command): whether and how it is drawn in this job,
# and its screen box (inclusive pixels).
P_STATUS, P_X0, P_Y0, P_X1, P_Y1 = range(5)
PLAN_WIDTH = 5
# P_STATUS values: not drawn in this job (disabled); outside a clip plane; a box on the
# screen (its depth range known); a box crossing the eye's plane (every pixel, depth 0..1).
ST_OFF, ST_OUTSIDE, ST_BOXED, ST_UNBOUNDED = 0, 1, 2, 3

# The counters of ``CullStats`` (int64 per worker): draws made; not made, each reason.
C_DRAWN, C_OUTSIDE, C_OFF_FOOTPRINT, C_BEHIND, C_HIDDEN = range(5)
NCOUNTERS = 5
COUNTER_NAMES = ("drawn", "outside the frustum", "outside the queries' footprint",
                 "behind every query fragment", "hidden (hierarchical depth)")

TILE_SHIFT = 3
TILE = 1 << TILE_SHIFT
# Window-depth margin of a box's depth bounds (see the module's docstring): ~170 float32
# ulps at depth 1, far above a plane's rounding.
ZMARGIN = 1e-5
# Relative margin of the clip-plane and w tests: float32 rounding of a vertex's clip
# coordinates is below 4 ulps (2.4e-7) of the sum of its terms' magnitudes.
CLIP_MARGIN = 1e-5


@nb.njit(cache=True, error_model="numpy")
def command_classes(cmds: np.ndarray, states: np.ndarray) -> tuple:
    """Per command of a batch (C,): its class (``CLS_FILL`` for a depth fill as the
    module's docstring defines it, else ``CLS_OBSERVER``; only draws are read), and the
    end (exclusive) of the run of consecutive fills that starts there; and whether the
    list has an items command (which reads the whole color buffer)."""
    n = cmds.shape[0]
    cls = np.zeros(n, dtype=np.int8)
    run_end = np.arange(n, dtype=np.int64) + 1
    active = False
    items = False
    for c in range(n):
        op = cmds[c, CMD_OP]
        if op == OP_BEGIN:
            active = True
        elif op == OP_END:
            active = False
        elif op == OP_ITEMS:
            items = True
        elif op == OP_DRAW and not active:
            st = states[cmds[c, DRAW_STATE]]
            f = st[S_DEPTH_FUNC]
            if (st[S_DEPTH_TEST] != 0 and (f == LESS or f == LEQUAL) and st[S_DEPTH_MASK] != 0
                    and st[S_COLOR_MASK] == 0 and st[S_STENCIL_TEST] == 0):
                cls[c] = CLS_FILL
    for c in range(n - 2, -1, -1):
        if cls[c] == CLS_FILL and cls[c + 1] == CLS_FILL and cmds[c + 1, CMD_OP] == OP_DRAW:
            run_end[c] = run_end[c + 1]
    return cls, run_end, items


@nb.njit(cache=True, error_model="numpy")
def mesh_boxes(meshes: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(meshes, 9) float64: per mesh the box of its homogeneous positions, x, y, z, w
    lowest then highest, and 1 when every coordinate is finite (else the mesh has no box:
    its draws are planned as covering every pixel at every depth)."""
    out = np.zeros((meshes.shape[0], 9))
    for mi in range(meshes.shape[0]):
        v0, v1 = meshes[mi, MESH_V0], meshes[mi, MESH_V1]
        n = v1 - v0
        ok = n > 0
        for k in range(4):
            lo = np.inf
            hi = -np.inf
            row = pos[4 * v0 + k * n:4 * v0 + (k + 1) * n]
            for i in range(n):
                v = np.float64(row[i])
                lo = min(lo, v)
                hi = max(hi, v)
                if not np.isfinite(v):
                    ok = False
            out[mi, k] = lo
            out[mi, 4 + k] = hi
        out[mi, 8] = 1.0 if ok else 0.0
    return out


@nb.njit(**NO_ALLOC)
def project_box(box: np.ndarray, m: np.ndarray, has_mvp: bool, st: np.ndarray, fbw: int,
                fbh: int) -> tuple:
    """Where a draw of the mesh of ``box`` (a ``mesh_boxes`` row) under the float32
    matrix ``m`` (when ``has_mvp``; else its positions are clip coordinates) and state
    ``st`` can make fragments: (status, x0, y0, x1, y1 inclusive pixels, lowest and
    highest window depth).  ST_OUTSIDE when the box lies outside one clip plane (then so
    does every triangle, which the clipper drops whole); ST_UNBOUNDED when it has no box
    or a corner is not safely in front of the eye (w > 0): every pixel the draw may touch,
    depths -inf..inf (no depth rule applies); else ST_BOXED: the projected corners' box,
    widened by a pixel and by ZMARGIN in depth, clipped to the viewport, scissor box and
    framebuffer.

    Why the corners bound it: clip coordinates are linear in the position, so each vertex
    is a convex combination of the corners in clip space, and with w > 0 on the whole box
    the perspective divide maps that hull onto the hull of the projected corners; a
    vertex made by clipping lies on an edge, inside it too."""
    x0, y0, x1, y1 = drawable_rect(st, fbw, fbh)
    if box[8] == 0.0:
        return ST_UNBOUNDED, x0, y0, x1, y1, -np.inf, np.inf
    # Clip coordinates of the corners (the w range of a mesh of points is [1, 1]: 8).
    nc = 8 if box[3] == box[7] else 16
    a = (np.float64(m[0, 0]), np.float64(m[0, 1]), np.float64(m[0, 2]), np.float64(m[0, 3]),
         np.float64(m[1, 0]), np.float64(m[1, 1]), np.float64(m[1, 2]), np.float64(m[1, 3]),
         np.float64(m[2, 0]), np.float64(m[2, 1]), np.float64(m[2, 2]), np.float64(m[2, 3]),
         np.float64(m[3, 0]), np.float64(m[3, 1]), np.float64(m[3, 2]), np.float64(m[3, 3]))
    if not has_mvp:
        a = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    e0 = max(abs(box[0]), abs(box[4]))
    e1 = max(abs(box[1]), abs(box[5]))
    e2 = max(abs(box[2]), abs(box[6]))
    e3 = max(abs(box[3]), abs(box[7]))
    # the magnitude of each clip coordinate's terms, for the rounding margins
    mx = abs(a[0]) * e0 + abs(a[1]) * e1 + abs(a[2]) * e2 + abs(a[3]) * e3
    my = abs(a[4]) * e0 + abs(a[5]) * e1 + abs(a[6]) * e2 + abs(a[7]) * e3
    mz = abs(a[8]) * e0 + abs(a[9]) * e1 + abs(a[10]) * e2 + abs(a[11]) * e3
    mw = abs(a[12]) * e0 + abs(a[13]) * e1 + abs(a[14]) * e2 + abs(a[15]) * e3
    # o_*: every corner outside that plane (x > w, x < -w, y > w, ...)
    o0 = o1 = o2 = o3 = o4 = o5 = True
    front = True
    nx = ny = nz = np.inf
    px = py = pz = -np.inf
    for c in range(nc):
        p0 = box[4] if c & 1 else box[0]
        p1 = box[5] if c & 2 else box[1]
        p2 = box[6] if c & 4 else box[2]
        p3 = box[7] if c & 8 else box[3]
        x = a[0] * p0 + a[1] * p1 + a[2] * p2 + a[3] * p3
        y = a[4] * p0 + a[5] * p1 + a[6] * p2 + a[7] * p3
        z = a[8] * p0 + a[9] * p1 + a[10] * p2 + a[11] * p3
        w = a[12] * p0 + a[13] * p1 + a[14] * p2 + a[15] * p3
        o0 &= x - w > CLIP_MARGIN * (mx + mw)
        o1 &= x + w < -CLIP_MARGIN * (mx + mw)
        o2 &= y - w > CLIP_MARGIN * (my + mw)
        o3 &= y + w < -CLIP_MARGIN * (my + mw)
        o4 &= z - w > CLIP_MARGIN * (mz + mw)
        o5 &= z + w < -CLIP_MARGIN * (mz + mw)
        if not w > CLIP_MARGIN * mw:
            front = False
        else:
            nx, px = min(nx, x / w), max(px, x / w)
            ny, py = min(ny, y / w), max(py, y / w)
            nz, pz = min(nz, z / w), max(pz, z / w)
    if o0 or o1 or o2 or o3 or o4 or o5:
        return ST_OUTSIDE, x0, y0, x1, y1, 0.0, 1.0
    if not front:
        return ST_UNBOUNDED, x0, y0, x1, y1, -np.inf, np.inf
    # Window coordinates as the viewport transform makes them (float32 rounding is far
    # below the pixel of margin); a pixel is covered when its centre i + 0.5 is inside.
    hw, hh = st[S_VP + 2] * 0.5, st[S_VP + 3] * 0.5
    cx, cy = st[S_VP] + hw, st[S_VP + 1] + hh
    wx0 = min(max(nx, -1.0), 1.0) * hw + cx
    wx1 = min(max(px, -1.0), 1.0) * hw + cx
    wy0 = min(max(ny, -1.0), 1.0) * hh + cy
    wy1 = min(max(py, -1.0), 1.0) * hh + cy
    x0 = max(x0, np.int64(np.floor(wx0)) - 1)
    x1 = min(x1, np.int64(np.floor(wx1)) + 1)
    y0 = max(y0, np.int64(np.floor(wy0)) - 1)
    y1 = min(y1, np.int64(np.floor(wy1)) + 1)
    zlo = min(max(nz * 0.5 + 0.5, 0.0), 1.0) - ZMARGIN
    zhi = min(max(pz * 0.5 + 0.5, 0.0), 1.0) + ZMARGIN
    return ST_BOXED, x0, y0, x1, y1, zlo, zhi


@nb.njit(**NO_ALLOC)
def plan_job(j: int, cmds: np.ndarray, cls: np.ndarray, enables: np.ndarray,
             mvps: np.ndarray, states: np.ndarray, boxes: np.ndarray, fbw: int, fbh: int,
             items: bool, plan: np.ndarray, zr: np.ndarray) -> tuple:
    """Plan job ``j``'s draws into ``plan`` (C, PLAN_WIDTH) int64 and their depth ranges
    into ``zr`` (C, 2) (see project_box); returns the footprint (inclusive x0, y0, x1, y1;
    empty when x0 > x1: no observer makes a fragment) and the lowest and highest depth
    of the observers' fragments.  With an items command the footprint is every pixel."""
    rx0, ry0, rx1, ry1 = fbw, fbh, -1, -1
    olo, ohi = np.inf, -np.inf
    ident = mvps[0]
    for c in range(cmds.shape[0]):
        plan[c, P_STATUS] = ST_OFF
        if cmds[c, CMD_OP] != OP_DRAW:
            continue
        if cmds[c, DRAW_ENABLE] >= 0 and enables[cmds[c, DRAW_ENABLE] + j] == 0:
            continue
        has_mvp = cmds[c, DRAW_HAS_MVP] != 0
        m = mvps[cmds[c, DRAW_MVP] + cmds[c, DRAW_MVP_STRIDE] * j] if has_mvp else ident
        s, x0, y0, x1, y1, zlo, zhi = project_box(boxes[cmds[c, DRAW_MESH]], m, has_mvp,
                                                  states[cmds[c, DRAW_STATE]], fbw, fbh)
        plan[c, P_STATUS] = s
        plan[c, P_X0], plan[c, P_Y0], plan[c, P_X1], plan[c, P_Y1] = x0, y0, x1, y1
        zr[c, 0], zr[c, 1] = zlo, zhi
        if cls[c] == CLS_OBSERVER and s != ST_OUTSIDE and x0 <= x1 and y0 <= y1:
            rx0, ry0 = min(rx0, x0), min(ry0, y0)
            rx1, ry1 = max(rx1, x1), max(ry1, y1)
            olo, ohi = min(olo, zlo), max(ohi, zhi)
    if items:
        rx0, ry0, rx1, ry1 = 0, 0, fbw - 1, fbh - 1
    return rx0, ry0, rx1, ry1, olo, ohi


@nb.njit(**NO_ALLOC)
def tiles_dirty(dirty: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """Mark the tiles that meet the inclusive pixel box for recomputation."""
    if x0 > x1 or y0 > y1:
        return
    for ty in range(y0 >> TILE_SHIFT, (y1 >> TILE_SHIFT) + 1):
        for tx in range(x0 >> TILE_SHIFT, (x1 >> TILE_SHIFT) + 1):
            dirty[ty, tx] = 1


@nb.njit(**NO_ALLOC)
def tiles_cleared(tmax: np.ndarray, dirty: np.ndarray, box: tuple, zval: np.float32,
                  fbw: int, fbh: int) -> None:
    """After a depth clear of the half-open pixel ``box`` to ``zval``: the tiles it covers
    whole hold zval (within the footprint, which is all the bounds speak for), the others
    it meets are recomputed when next tested."""
    x0, y0, x1, y1 = box
    if x1 <= x0 or y1 <= y0:
        return
    for ty in range(y0 >> TILE_SHIFT, ((y1 - 1) >> TILE_SHIFT) + 1):
        for tx in range(x0 >> TILE_SHIFT, ((x1 - 1) >> TILE_SHIFT) + 1):
            whole = (tx << TILE_SHIFT >= x0 and ty << TILE_SHIFT >= y0
                     and min((tx + 1) << TILE_SHIFT, fbw) <= x1
                     and min((ty + 1) << TILE_SHIFT, fbh) <= y1)
            if whole and zval == zval:
                tmax[ty, tx] = zval
                dirty[ty, tx] = 0
            else:
                dirty[ty, tx] = 1


@nb.njit(**NO_ALLOC)
def hidden(depth: np.ndarray, tmax: np.ndarray, dirty: np.ndarray, x0: int, y0: int,
           x1: int, y1: int, zlo: float, olo: float) -> bool:
    """Whether a fill of nearest depth ``zlo`` over the inclusive pixel box (inside the
    footprint) changes nothing a result reads: at every pixel of the box the stored depth
    is nearer than zlo (each of the fill's fragments fails '<' and '<=') or nearer than
    ``olo``, every observer fragment's depth; that is, nearer than max(zlo, olo).

    A tile whose bound is nearer decides its pixels at once; a dirty tile met is
    recomputed first (its max); a tile whose bound is not nearer is read pixel by pixel
    inside the box (a tile at a silhouette is often half hidden: tiles alone had hidden
    a tenth of what pixels do).  A NaN depth fails every test of a fill and is never
    replaced: it counts as hidden."""
    fbh, fbw = depth.shape
    thr = max(zlo, olo)
    for ty in range(y0 >> TILE_SHIFT, (y1 >> TILE_SHIFT) + 1):
        for tx in range(x0 >> TILE_SHIFT, (x1 >> TILE_SHIFT) + 1):
            if dirty[ty, tx] != 0:
                mx = np.float32(-np.inf)
                for y in range(ty << TILE_SHIFT, min((ty + 1) << TILE_SHIFT, fbh)):
                    row = depth[y]
                    for x in range(tx << TILE_SHIFT, min((tx + 1) << TILE_SHIFT, fbw)):
                        if row[x] > mx:
                            mx = row[x]
                tmax[ty, tx] = mx
                dirty[ty, tx] = 0
            if np.float64(tmax[ty, tx]) < thr:
                continue
            for y in range(max(ty << TILE_SHIFT, y0), min((ty + 1) << TILE_SHIFT, y1 + 1)):
                row = depth[y]
                for x in range(max(tx << TILE_SHIFT, x0), min((tx + 1) << TILE_SHIFT, x1 + 1)):
                    if np.float64(row[x]) >= thr:
                        return False
    return True


@nb.njit(**NO_ALLOC)
def sort_run(order: np.ndarray, n: int, zr: np.ndarray) -> None:
    """Sort the ``n`` command indices of ``order`` by nearest depth ``zr[c, 0]``, ties in
    command order (insertion sort: a run holds tens of draws; stable, deterministic)."""
    for i in range(1, n):
        c = order[i]
        k = i - 1
        while k >= 0 and zr[order[k], 0] > zr[c, 0]:
            order[k + 1] = order[k]
            k -= 1
        order[k + 1] = c
