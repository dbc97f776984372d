"""One draw call and one clear: the compiled entry points of the software backend.

``draw_mesh`` runs the whole pipeline for a triangle mesh (transform -> outcodes -> clip
-> divide/viewport/snap -> setup -> spans -> fragments) in one compiled call;
``clear_buffers`` is glClear.  The batch executor (softocc.pipeline.execute) calls these
same functions, so a batched job and the same calls made one by one run the same code.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .abi import (
    FB_COLOR,
    FB_DEPTH,
    FB_H,
    FB_HAS_MVP,
    FB_INTERP,
    FB_REC_ON,
    FB_RECORD,
    FB_RGBA,
    FB_SAMPLES,
    FB_STENCIL,
    FB_VCOL,
    FB_VCOL_N,
    FB_W,
    FB_W_ON,
    FB_WEIGHTS,
    FB_WS,
    FB_WS_N,
    S_COLOR_MASK,
    S_CULL,
    S_FRONT,
    S_FRONT_FACE,
    S_SAMPLES,
    S_SC,
    S_SCISSOR_ON,
    S_VP,
    SAMPLE_X16,
    SAMPLE_Y16,
    ST_WMASK,
    WHICH_COLOR,
    WHICH_DEPTH,
    WHICH_STENCIL,
    WS_CODES,
    WS_COLORS,
    WS_FSETUP,
    WS_ISETUP,
    WS_POLY,
    WS_SPANS,
    WS_STAGE,
    WS_TMP,
    WS_WIN,
)
from .borrow import NO_ALLOC, address_ptr, borrow
from .clip import MAX_POLY, NATTR, ORIGINAL, clip_polygon
from .fragment import CHUNK, F_CP, F_QP, FIELD, NFSETUP
from .rasterize import STRIPE_SHIFT, raster_chunk
from .setup import (
    NISETUP,
    NSTAGE,
    NWIN,
    SETUP_BATCH,
    attr_plane,
    culled,
    plane_centre,
    setup_batch,
    setup_triangle,
    stage_triangle,
    store_record,
    to_window,
    vertex_stage,
    window_vertex,
)
from .transform import OUT_NAN, matrix, transform

# Threads a parallel draw may use (draw_parallel), and the window-record columns after a
# workspace's vertices: MAX_POLY for each thread's vertices made by clipping.
PAR_SLOTS = 16
WIN_EXTRA = PAR_SLOTS * MAX_POLY


@nb.njit(cache=True, nogil=True, error_model="numpy")
def workspace(n_vertices: int, rows: int) -> tuple:
    """Scratch arrays for ``draw_mesh`` on meshes of up to ``n_vertices`` vertices and
    framebuffers up to ``rows`` high, in the slots ``abi.WS_*``: outcodes, window records
    (columns; WIN_EXTRA more), then ``primitive_scratch``'s first five arrays, vertex
    colors (rows; WIN_EXTRA more), and its last one.  Draws allocate nothing: their callers keep a
    workspace big enough."""
    ps = primitive_scratch(rows)
    return (np.empty(n_vertices, dtype=np.int8),
            np.empty((NWIN, n_vertices + WIN_EXTRA), dtype=np.float32),
            ps[0], ps[1], ps[2], ps[3], ps[4],
            np.empty((n_vertices + WIN_EXTRA, 4), dtype=np.float32),
            ps[5])


@nb.njit(cache=True, nogil=True, error_model="numpy")
def primitive_scratch(rows: int) -> tuple:
    """The scratch of ``draw_primitives`` for framebuffers up to ``rows`` high: the
    clipper's two polygons, the setup chunk (field by field, see fragment.FIELD), the
    spans of a triangle (a row per framebuffer row), the setup stage (see
    setup.stage_triangle).  A parallel draw gives each thread its own."""
    return (np.empty((MAX_POLY, NATTR), dtype=np.float32),
            np.empty((MAX_POLY, NATTR), dtype=np.float32),
            np.empty(NISETUP * FIELD, dtype=np.int32),
            np.empty(NFSETUP * FIELD, dtype=np.float64),
            np.empty((max(rows, 1), 2), dtype=np.int64),
            np.empty(NSTAGE * SETUP_BATCH, dtype=np.float32))


@nb.njit(**NO_ALLOC)
def drawable_rect(st: np.ndarray, fbw: int, fbh: int) -> tuple:
    """The pixels a draw may touch: framebuffer, viewport and scissor box intersected, as
    inclusive (x0, y0, x1, y1)."""
    x0 = max(0, st[S_VP])
    y0 = max(0, st[S_VP + 1])
    x1 = min(fbw, st[S_VP] + st[S_VP + 2]) - 1
    y1 = min(fbh, st[S_VP + 1] + st[S_VP + 3]) - 1
    if st[S_SCISSOR_ON] != 0:
        x0 = max(x0, st[S_SC])
        y0 = max(y0, st[S_SC + 1])
        x1 = min(x1, st[S_SC] + st[S_SC + 2] - 1)
        y1 = min(y1, st[S_SC + 1] + st[S_SC + 3] - 1)
    return x0, y0, x1, y1


@nb.njit(**NO_ALLOC)
def viewport_transform(st: np.ndarray) -> tuple:
    """(w/2, h/2, centre x, centre y) of the viewport, float32: window = ndc * half + centre."""
    vw = st[S_VP + 2]
    vh = st[S_VP + 3]
    return (np.float32(vw * 0.5), np.float32(vh * 0.5), np.float32(st[S_VP] + vw * 0.5),
            np.float32(st[S_VP + 1] + vh * 0.5))


@nb.njit(**NO_ALLOC)
def draws_nothing(st: np.ndarray, tris: np.ndarray, rect: tuple) -> bool:
    """Whether a draw cannot make a fragment: no triangle, an empty viewport or rectangle."""
    return (st[S_VP + 2] <= 0 or st[S_VP + 3] <= 0 or tris.shape[0] == 0
            or rect[0] > rect[2] or rect[1] > rect[3])


@nb.njit(**NO_ALLOC)
def vertex_colors(vcol: np.ndarray, interp: bool, n: int, pcol: np.ndarray) -> np.ndarray:
    """The colors of ``n`` vertices copied into ``pcol`` (a workspace's, with rows for the
    vertices made by clipping) when ``interp``; else ``vcol`` itself, never read."""
    if not interp:
        return vcol
    for v in range(n):
        for j in range(4):
            pcol[v, j] = vcol[v, j]
    return pcol


@nb.njit(**NO_ALLOC)
def draw_mesh(pos: np.ndarray, tris: np.ndarray, mvp: np.ndarray, has_mvp: bool,
              vcol: np.ndarray, interp: bool, rgba: np.ndarray, st: np.ndarray,
              depth: np.ndarray, stencil: np.ndarray, color: np.ndarray,
              record: np.ndarray, rec_on: bool, weights: np.ndarray, w_on: bool,
              ws: tuple) -> tuple:
    """Draw triangles ``tris`` (M, 3) int32 of vertices ``pos`` (4, N) float32 (the
    components row by row: a mesh's ``_soa``) under the packed state ``st``; returns (the
    number of fragments that passed every test, the float64 sum of their ``weights``
    (H, W) float32 pixel values when ``w_on``, else 0).

    ``mvp`` (4, 4) float32 maps positions to clip space when ``has_mvp``; ``vcol`` (N, 4)
    float32 are per-vertex colors when ``interp``, else ``rgba`` (4,) uint8 is the color.
    ``record`` (H, W) uint32 gains one per passing fragment when ``rec_on``.  ``ws`` is a
    scratch ``workspace`` big enough for the mesh and the framebuffer (reused across
    draws: a draw allocates nothing).

    With N = st[S_SAMPLES] > 1 samples per pixel, ``depth``, ``stencil`` and ``color``
    hold N planes of H rows, sample s in rows s H .. (s + 1) H - 1, and a fragment is a
    sample: each sample plane is drawn in turn (see sample_draw), the count and the weight
    sum are over every passing sample, and ``record`` gains one per passing sample.
    """
    # Every array below lives as long as the draw: borrowed views (see borrow.py) spare
    # the reference counting of the calls that follow.
    pos, tris, mvp, vcol, rgba = borrow(pos), borrow(tris), borrow(mvp), borrow(vcol), borrow(rgba)
    st, depth, stencil, color = borrow(st), borrow(depth), borrow(stencil), borrow(color)
    record, weights = borrow(record), borrow(weights)
    ws = (borrow(ws[WS_CODES]), borrow(ws[WS_WIN]), borrow(ws[WS_POLY]), borrow(ws[WS_TMP]),
          borrow(ws[WS_ISETUP]), borrow(ws[WS_FSETUP]), borrow(ws[WS_SPANS]),
          borrow(ws[WS_COLORS]), borrow(ws[WS_STAGE]))
    ns = st[S_SAMPLES]
    fbh, fbw = depth.shape[0] // ns, depth.shape[1]
    rect = drawable_rect(st, fbw, fbh)
    if draws_nothing(st, tris, rect):
        return 0, 0.0
    view = viewport_transform(st)

    # Vertex stage: clip coordinates, outcodes, window records of the vertices inside.
    n = pos.shape[1]
    codes, win = ws[WS_CODES], ws[WS_WIN]
    vertex_stage(pos, mvp, has_mvp, view[0], view[1], view[2], view[3], codes, win, 0, n)
    pcol = vertex_colors(vcol, interp, n, ws[WS_COLORS])
    if ns == 1:
        return draw_primitives(tris, pos, mvp, has_mvp, codes, win, pcol, vcol, interp, rgba,
                               st, depth, stencil, color, record, rec_on, weights, w_on,
                               view, rect, n, ws[WS_POLY], ws[WS_TMP], ws[WS_ISETUP],
                               ws[WS_FSETUP], ws[WS_SPANS], ws[WS_STAGE], (0, 0), tris[0],
                               None)
    count = 0
    wsum = 0.0
    for s in range(ns):
        r0, r1 = s * fbh, (s + 1) * fbh
        c, w = draw_primitives(tris, pos, mvp, has_mvp, codes, win, pcol, vcol, interp, rgba,
                               st, depth[r0:r1], stencil[r0:r1], color[r0:r1], record,
                               rec_on, weights, w_on, view, rect, n, ws[WS_POLY], ws[WS_TMP],
                               ws[WS_ISETUP], ws[WS_FSETUP], ws[WS_SPANS], ws[WS_STAGE],
                               (0, 0), tris[0], sample_position(ns, s))
        count += c
        wsum += w
    return count, wsum


@nb.njit(**NO_ALLOC)
def sample_position(ns: int, s: int) -> tuple:
    """(x, y) float32 of sample ``s`` of an ``ns``-sample framebuffer in its pixel, from
    the lower left corner (abi.SAMPLE_X16).  A multisampled draw is drawn sample by
    sample: the vertex stage once, then clipping, setup and rasterization per sample
    plane, the vertices snapped for that sample (setup.snap_sample), the depth evaluated
    at the sample, the colour at the pixel centre (shading once per pixel, as GL without
    sample shading: every sample of a pixel gets the same colour)."""
    i = ns - 1 + s
    return (np.float32(SAMPLE_X16[i] / 16.0), np.float32(SAMPLE_Y16[i] / 16.0))


@nb.njit(**NO_ALLOC)
def draw_primitives(tris: np.ndarray, pos: np.ndarray, mvp: np.ndarray, has_mvp: bool,
                    codes: np.ndarray, win: np.ndarray, pcol: np.ndarray, vcol: np.ndarray,
                    interp: bool, rgba: np.ndarray, st: np.ndarray, depth: np.ndarray,
                    stencil: np.ndarray, color: np.ndarray, record: np.ndarray, rec_on: bool,
                    weights: np.ndarray, w_on: bool, view: tuple, rect: tuple, base: int,
                    poly: np.ndarray, tmp: np.ndarray, isetup: np.ndarray,
                    fsetup: np.ndarray, spans: np.ndarray, stage: np.ndarray, own: tuple,
                    order: np.ndarray, smp) -> tuple:
    """Primitive assembly, clipping, setup and rasterization of ``tris`` after the vertex
    stage (``codes``, ``win``; ``pcol`` the vertex colors; ``pos``, ``mvp``, ``has_mvp``
    as in draw_mesh, for the clipper): draw_mesh's result on the rows ``own`` names (see
    owns_row), of every triangle when ``own`` is (0, 0), else of those ``order`` lists
    (int32 indices, in order: see thread_list).
    Set-up triangles are rasterized in chunks, in order, as GL draws them.  Vertices made
    by clipping go to columns ``base``.. of ``win`` (rows of ``pcol``); ``poly``, ``tmp``,
    ``isetup``, ``fsetup``, ``spans``, ``stage`` are scratch (see workspace).  ``smp``:
    the sample the buffers are the plane of (see sample_position), None when single."""
    n = order.shape[0] if own[0] != 0 else tris.shape[0]
    chunk = min(n + MAX_POLY, CHUNK)
    count = 0
    wsum = 0.0
    i = 0
    while i < n:
        nset, i = setup_primitives(tris, i, n, pos, mvp, has_mvp, codes, win, pcol, vcol,
                                   interp, st, view, rect, base, poly, tmp, isetup, fsetup,
                                   stage, chunk, own, order, depth.shape[1], smp)
        if nset:
            c, s = raster_chunk(isetup, fsetup, nset, interp, st, depth, stencil, color,
                                rgba, record, rec_on, weights, w_on, spans, own, smp)
            count += c
            wsum += s
    return count, wsum


@nb.njit(**NO_ALLOC)
def setup_primitives(tris: np.ndarray, i0: int, i1: int, pos: np.ndarray,
                     mvp: np.ndarray, has_mvp: bool, codes: np.ndarray, win: np.ndarray,
                     pcol: np.ndarray, vcol: np.ndarray, interp: bool, st: np.ndarray,
                     view: tuple, rect: tuple, base: int, poly: np.ndarray, tmp: np.ndarray,
                     isetup: np.ndarray, fsetup: np.ndarray, stage: np.ndarray, cap: int,
                     own: tuple, order: np.ndarray, fbw: int, smp) -> tuple:
    """Primitive assembly, clipping and setup of items i0.. into records 0.. of
    ``isetup`` / ``fsetup`` (see fragment.FIELD), in order, until item i1 or until fewer
    than the MAX_POLY records a step may need are left of ``cap``; returns (records set
    up, the next item).  Item i is triangle i of ``tris``, or triangle ``order[i]`` under
    stripes ``own`` = (T - 1, t) other than (0, 0); ``fbw`` the framebuffer's width.
    Arguments as in draw_primitives."""
    hw, hh, cx, cy = view
    cull = st[S_CULL]
    ccw_front = st[S_FRONT_FACE] == 0
    nset = 0
    # Triangles inside the clip volume wait in ``stage`` (m of them) for setup_batch, which
    # runs when the stage is full, before a clipped triangle and at the end, so that the
    # records keep GL's order.  Color planes are set up one triangle at a time.
    m = 0
    end = np.uint64(i1)
    item = np.uint64(i0)
    # A scissor box narrower than the viewport (a batch job limited to its queries'
    # footprint): triangles inside the clip volume but wholly beside the box are dropped
    # before setup (see next_drawn); the bounds as window coordinates.
    vx0, vy0 = cx - hw, cy - hh
    narrow = (rect[0] > vx0 or rect[1] > vy0 or rect[2] + 1 < cx + hw or rect[3] + 1 < cy + hh)
    box = (np.float32(rect[0]), np.float32(rect[1]), np.float32(rect[2] + 1),
           np.float32(rect[3] + 1))
    while True:
        item, a, b, c, out = next_drawn(tris, codes, item, end, own, order, win, narrow, box)
        if item >= end:
            break
        item += np.uint64(1)  # the next item to look at (the body may continue)
        if out == 0:
            if cull != 0 and culled(window_record(win, a, smp), window_record(win, b, smp),
                                    window_record(win, c, smp), cull, ccw_front):
                continue  # setup_batch would make an empty record of it
            if interp:
                nset = setup_one(isetup, fsetup, nset, win, pcol, interp, a, b, c, cull,
                                 ccw_front, rect, fbw, smp)
            else:
                stage_triangle(stage, m, win, a, b, c)
                m += 1
                if m == SETUP_BATCH:
                    nset, m = flush_stage(stage, m, isetup, fsetup, nset, cull, ccw_front,
                                          rect, fbw, smp), 0
        else:
            nset, m = flush_stage(stage, m, isetup, fsetup, nset, cull, ccw_front, rect,
                                  fbw, smp), 0
            # Crosses the clip volume: clip as a polygon in homogeneous space, then fan it.
            for i in range(3):
                v = (a, b, c)[i]
                # The matrix is loaded here, per vertex: held any longer its 16 values
                # cost the batched query about 3 % (before the setup loop) or 4 % (before
                # this one), as measured.
                p = transform(matrix(mvp), has_mvp, pos[0, v], pos[1, v], pos[2, v],
                              pos[3, v])
                for j in range(4):
                    poly[i, j] = p[j]
                    poly[i, 4 + j] = vcol[v, j] if interp else np.float32(0.0)
                poly[i, ORIGINAL] = 1.0
            n = clip_polygon(poly, 3, out, tmp)
            for i in range(n):
                r = to_window(poly[i, 0], poly[i, 1], poly[i, 2], poly[i, 3], hw, hh, cx, cy,
                              poly[i, ORIGINAL] != 0)
                for j in range(NWIN):
                    win[j, base + i] = r[2 + j]
                if interp:
                    for j in range(4):
                        pcol[base + i, j] = poly[i, 4 + j]
            for i in range(n - 2):
                # The fan of the clipped polygon: (v[i-1], v[i], v[0]), as Mesa emits it.
                a = np.uint64(base + i + 1)
                b = np.uint64(base + i + 2)
                c = np.uint64(base)
                nset = setup_one(isetup, fsetup, nset, win, pcol, interp, a, b, c, cull,
                                 ccw_front, rect, fbw, smp)
        if nset + m > cap - MAX_POLY:
            return (flush_stage(stage, m, isetup, fsetup, nset, cull, ccw_front, rect, fbw,
                                smp), np.int64(item))
    return flush_stage(stage, m, isetup, fsetup, nset, cull, ccw_front, rect, fbw, smp), i1


@nb.njit(**NO_ALLOC, inline="always")
def next_drawn(tris: np.ndarray, codes: np.ndarray, i: np.uint64, end: np.uint64, own: tuple,
               order: np.ndarray, win: np.ndarray, narrow: bool, box: tuple) -> tuple:
    """The first item from ``i`` on (before ``end``; see setup_primitives) whose triangle
    the clip volume does not reject whole, with its vertices and the OR of their
    outcodes (see assemble); ``end`` when there is none.  Its own tight loop: a small
    query's draws reject almost every triangle, and inside the setup loop the rejection
    had its counters spilled to the stack.

    When ``narrow``, a triangle inside the clip volume whose window vertices (``win``) all
    lie beyond one side of ``box`` (x0, y0, x1, y1: the drawable pixels' edges, pixel
    indices x0..x1-1) is rejected too: a pixel it covers has its centre within 1/512 of a
    pixel of the triangle's snapped hull, and every centre of the box is half a pixel
    inside its edges, so it makes no fragment there (setup would find its box empty)."""
    while i < end:
        t = np.uint64(order[i]) if own[0] != 0 else i
        a, b, c, out, rejected = assemble(tris, codes, t)
        if narrow and not rejected and out == 0:
            xa, xb, xc = win[0, a], win[0, b], win[0, c]
            ya, yb, yc = win[1, a], win[1, b], win[1, c]
            rejected = (max(xa, xb, xc) < box[0] or min(xa, xb, xc) > box[2]
                        or max(ya, yb, yc) < box[1] or min(ya, yb, yc) > box[3])
        if not rejected:
            return i, a, b, c, np.int64(out)
        i += np.uint64(1)
    return end, np.uint64(0), np.uint64(0), np.uint64(0), np.int64(0)


@nb.njit(**NO_ALLOC, inline="always")
def flush_stage(stage: np.ndarray, m: int, isetup: np.ndarray, fsetup: np.ndarray, k: int,
                cull: int, ccw_front: bool, rect: tuple, fbw: int, smp) -> int:
    """``setup_batch`` of the ``m`` staged triangles into records k..k+m-1; returns the
    next free record.  Nothing when ``m`` is 0: a small query's draw rejects or clips
    almost every triangle, and the vector loop's entry would cost more than its work."""
    if m != 0:
        setup_batch(stage, m, isetup, fsetup, k, cull, ccw_front, rect, fbw, smp)
    return k + m


@nb.njit(**NO_ALLOC)
def setup_one(isetup: np.ndarray, fsetup: np.ndarray, k: int, win: np.ndarray,
              pcol: np.ndarray, interp: bool, a: np.uint64, b: np.uint64, c: np.uint64,
              cull: int, ccw_front: bool, rect: tuple, fbw: int, smp) -> int:
    """Set up the triangle of window vertices a, b, c (columns of ``win``) as record
    ``k`` of ``isetup`` / ``fsetup``, with its color planes when ``interp``, if it makes
    fragments; returns the next free record."""
    setup = setup_triangle(window_record(win, a, smp), window_record(win, b, smp),
                           window_record(win, c, smp), cull, ccw_front, rect, fbw, smp)
    if not setup[0]:
        return k
    store_record(isetup, fsetup, np.uint64(k), setup)
    if interp:
        # The plane vertex order of setup_triangle: (b, a, c) when counter-clockwise.
        if not setup[1]:
            a, b = b, a
        set_color_planes(fsetup, k, win, pcol, a, b, c, smp)
    return k + 1


@nb.njit(**NO_ALLOC, inline="always")
def assemble(tris: np.ndarray, codes: np.ndarray, t: np.uint64) -> tuple:
    """Primitive assembly of triangle ``t``: its vertices (unsigned indices: the indices
    were validated, and the loop that rejects most triangles of a small query needs no
    negative-index wrap-around), the OR of their outcodes, and whether it is rejected
    whole (entirely outside one plane, or not a number)."""
    a = np.uint64(tris[t, 0])
    b = np.uint64(tris[t, 1])
    c = np.uint64(tris[t, 2])
    ca = codes[a]
    cb = codes[b]
    cc = codes[c]
    out = ca | cb | cc
    return a, b, c, out, ((ca & cb & cc) | (out & OUT_NAN)) != 0


@nb.njit(**NO_ALLOC, inline="always")
def window_record(win: np.ndarray, v: np.uint64, smp=None) -> tuple:
    """The record of ``to_window`` of vertex ``v`` (a column of the window records
    ``win``), snapped for sample ``smp`` (see setup.snap_sample)."""
    return window_vertex(win[0, v], win[1, v], win[2, v], win[3, v], smp)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def draw_bound(pos: np.ndarray, tris: np.ndarray, mvp: np.ndarray, st: np.ndarray,
               fb: np.ndarray) -> tuple:
    """``draw_mesh`` on the arrays whose addresses ``fb`` holds (see ``FB_DEPTH``): five
    arrays for the native entry point to unbox instead of sixteen, and one compiled
    caller of ``draw_mesh`` for every draw of a context.  ``fb``'s vertex colors
    (FB_VCOL_N, 4) float32, RGBA8 color, record and weights (H, W when on, else 1, 1) are
    draw_mesh's arguments.  The caller keeps every array ``fb`` names alive for the call
    (and its workspace big enough for ``pos``)."""
    depth, stencil, color, vcol, rgba, record, weights = bound_arrays(fb)
    ws = bound_workspace(fb)
    return draw_mesh(pos, tris, mvp, fb[FB_HAS_MVP] != 0, vcol, fb[FB_INTERP] != 0, rgba,
                     st, depth, stencil, color, record, fb[FB_REC_ON] != 0, weights,
                     fb[FB_W_ON] != 0, ws)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def bound_arrays(fb: np.ndarray) -> tuple:
    """Views of the arrays whose addresses ``fb`` holds: depth, stencil, color, vertex
    colors, RGBA8 color, record and weights (H, W when on, else 1, 1)."""
    h, w = fb[FB_H], fb[FB_W]
    hs = h * fb[FB_SAMPLES]  # the sample planes' rows (see draw_mesh)
    rec_on = fb[FB_REC_ON] != 0
    w_on = fb[FB_W_ON] != 0
    f32 = np.float32
    return (nb.carray(address_ptr(fb[FB_DEPTH]), (hs, w), f32),
            nb.carray(address_ptr(fb[FB_STENCIL]), (hs, w), np.uint8),
            nb.carray(address_ptr(fb[FB_COLOR]), (hs, w, 4), np.uint8),
            nb.carray(address_ptr(fb[FB_VCOL]), (fb[FB_VCOL_N], 4), f32),
            nb.carray(address_ptr(fb[FB_RGBA]), (4,), np.uint8),
            nb.carray(address_ptr(fb[FB_RECORD]), (h, w) if rec_on else (1, 1), np.uint32),
            nb.carray(address_ptr(fb[FB_WEIGHTS]), (h, w) if w_on else (1, 1), f32))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def bound_workspace(fb: np.ndarray) -> tuple:
    """Views of the workspace (see ``workspace``) whose addresses ``fb`` holds."""
    n = fb[FB_WS_N]
    f32, i8, i32, i64, f64 = np.float32, np.int8, np.int32, np.int64, np.float64
    return (nb.carray(address_ptr(fb[FB_WS + WS_CODES]), (n,), i8),
            nb.carray(address_ptr(fb[FB_WS + WS_WIN]), (NWIN, n + WIN_EXTRA), f32),
            nb.carray(address_ptr(fb[FB_WS + WS_POLY]), (MAX_POLY, NATTR), f32),
            nb.carray(address_ptr(fb[FB_WS + WS_TMP]), (MAX_POLY, NATTR), f32),
            nb.carray(address_ptr(fb[FB_WS + WS_ISETUP]), (NISETUP * FIELD,), i32),
            nb.carray(address_ptr(fb[FB_WS + WS_FSETUP]), (NFSETUP * FIELD,), f64),
            nb.carray(address_ptr(fb[FB_WS + WS_SPANS]), (max(fb[FB_H], 1), 2), i64),
            nb.carray(address_ptr(fb[FB_WS + WS_COLORS]), (n + WIN_EXTRA, 4), f32),
            nb.carray(address_ptr(fb[FB_WS + WS_STAGE]), (NSTAGE * SETUP_BATCH,), f32))


@nb.njit(cache=True, parallel=True, error_model="numpy")
def draw_parallel(pos: np.ndarray, tris: np.ndarray, mvp: np.ndarray, st: np.ndarray,
                  fb: np.ndarray, n_threads: int) -> int:
    """``draw_bound``'s draw on ``n_threads`` threads (a power of two, at most PAR_SLOTS):
    the vertex stage split by vertices, then each thread draws every triangle on its own
    stripes of rows (see STRIPE_SHIFT) in order, so every pixel sees GL's order and the
    result is the same at any thread count.  Returns the number of fragments that passed
    (a weighted query's sum would depend on the split: the caller never draws one here).
    The caller keeps ``fb``'s workspace big enough for ``pos``.

    Which threads draw a triangle is found first, in parallel (owner_bits, one int32 per
    triangle); then each thread lists its own (thread_list) and sets them up itself:
    handing set-up triangles from thread to thread (llvmpipe's bins) measured 2x slower
    here, the cache lines moving between the cores costing more than the setup saved."""
    depth, stencil, color, vcol, rgba, record, weights = bound_arrays(fb)
    has_mvp = fb[FB_HAS_MVP] != 0
    interp = fb[FB_INTERP] != 0
    rec_on = fb[FB_REC_ON] != 0
    ns = st[S_SAMPLES]
    fbh, fbw = depth.shape[0] // ns, depth.shape[1]
    rect = drawable_rect(st, fbw, fbh)
    if draws_nothing(st, tris, rect):
        return 0
    view = viewport_transform(st)
    n = pos.shape[1]
    nt = np.int64(n_threads)
    # each thread's vertices made by clipping go to its own MAX_POLY columns of win
    bws = bound_workspace(fb)
    codes, win = bws[WS_CODES], bws[WS_WIN]
    for t in nb.prange(nt):
        vertex_stage(pos, mvp, has_mvp, view[0], view[1], view[2], view[3], codes, win,
                     t * n // nt, (t + 1) * n // nt)
    pcol = vertex_colors(vcol, interp, n, bws[WS_COLORS])
    m = tris.shape[0]
    owners = np.empty(m, dtype=np.int32)
    for t in nb.prange(nt):
        owner_bits(tris, codes, win, t * m // nt, (t + 1) * m // nt, nt, owners)
    counts = np.zeros(nt, dtype=np.int64)
    lists = np.empty((nt, m), dtype=np.int32)
    for t in nb.prange(nt):
        ps = primitive_scratch(fbh)
        mine = lists[t, :thread_list(owners, t, lists[t])]
        own = (nt - 1, np.int64(t))
        if ns == 1:
            counts[t] = draw_primitives(tris, pos, mvp, has_mvp, codes, win, pcol, vcol,
                                        interp, rgba, st, depth, stencil, color, record,
                                        rec_on, weights, False, view, rect, n + t * MAX_POLY,
                                        ps[0], ps[1], ps[2], ps[3], ps[4], ps[5], own, mine,
                                        None)[0]
        else:
            # Each sample plane in turn, on the thread's own rows (owner_bits' margin of a
            # row covers a sample's offset: every covered sample lies within a pixel of
            # the triangle's window y).
            for s in range(ns):
                r0, r1 = s * fbh, (s + 1) * fbh
                counts[t] += draw_primitives(tris, pos, mvp, has_mvp, codes, win, pcol, vcol,
                                             interp, rgba, st, depth[r0:r1], stencil[r0:r1],
                                             color[r0:r1], record, rec_on, weights, False,
                                             view, rect, n + t * MAX_POLY, ps[0], ps[1],
                                             ps[2], ps[3], ps[4], ps[5], own, mine,
                                             sample_position(ns, s))[0]
    return counts.sum()


@nb.njit(**NO_ALLOC)
def owner_bits(tris: np.ndarray, codes: np.ndarray, win: np.ndarray, t0: int, t1: int,
               nt: int, owners: np.ndarray) -> None:
    """``owners[t]`` for triangles t0..t1-1: bit k set when the triangle may cover a row
    of thread k's stripes (of ``nt``, see STRIPE_SHIFT), from rows floor(y - 1) ..
    floor(y) of its lowest and highest window y: every row whose pixel centre it may
    cover (a snapped y differs by 1/512 pixel at most), and a few more; 0 for a
    triangle outside the clip volume, every bit for one the clipper cuts."""
    every = (1 << nt) - 1
    # / 2**STRIPE_SHIFT is exact; a rounding of y - 1 is far below the half-row margin.
    s = np.float32(1 / (1 << STRIPE_SHIFT))
    one = np.float32(1.0)
    for t in range(np.uint64(t0), np.uint64(t1)):
        a, b, c, out, rejected = assemble(tris, codes, t)
        ya, yb, yc = win[1, a], win[1, b], win[1, c]
        # Branch-free: the stripes k0..k1 (at most nt of them) as a run of bits rotated
        # to thread k0 mod nt (a branch per triangle mispredicted often).
        k0 = np.int64(np.floor((min(ya, yb, yc) - one) * s))
        k1 = np.int64(np.floor(max(ya, yb, yc) * s))
        run = (np.int64(1) << min(max(k1 - k0 + 1, 0), nt)) - 1
        r = k0 & (nt - 1)
        bits = ((run << r) | (run >> (nt - r))) & every
        owners[t] = 0 if rejected else (every if out != 0 else bits)


@nb.njit(**NO_ALLOC)
def thread_list(owners: np.ndarray, k: int, out: np.ndarray) -> int:
    """List in ``out`` the triangles whose ``owners`` bits (see owner_bits) hold bit
    ``k``, as int32 indices in order; returns how many.  Branch-free: every index is
    written, and the length grows where the triangle is thread k's: skipping the other
    threads' triangles in the draw mispredicted half the time on triangles in random
    places (the lists made a scatter of small triangles 5 % faster, a mesh 3 % slower)."""
    n = np.int64(0)
    for t in range(np.uint64(owners.shape[0])):
        out[n] = np.int32(t)
        n += (owners[t] >> k) & 1
    return n


@nb.njit(cache=True, nogil=True, error_model="numpy")
def clear_depth_bound(fb: np.ndarray, zval: np.float32) -> None:
    """``clear_buffers`` of depth alone with no scissor box on the depth buffer whose
    address ``fb`` holds: every pixel to ``zval``, as given (one array to unbox)."""
    depth = nb.carray(address_ptr(fb[FB_DEPTH]), (fb[FB_H] * fb[FB_W] * fb[FB_SAMPLES],),
                      np.float32)
    for i in range(depth.shape[0]):
        depth[i] = zval


@nb.njit(**NO_ALLOC)
def set_color_planes(fsetup: np.ndarray, k: int, win: np.ndarray, pcol: np.ndarray,
                     a: np.uint64, b: np.uint64, c: np.uint64, smp) -> None:
    """Store triangle ``k``'s planes of 1/w and of color * (1/w) per channel (llvmpipe's
    perspective-correct interpolation; records field by field, see fragment.FIELD), from
    window vertices a, b, c in plane order."""
    f32 = np.float32
    wa, wb, wc = window_record(win, a), window_record(win, b), window_record(win, c)
    qa, qb, qc = f32(wa[5]), f32(wb[5]), f32(wc[5])
    centre = plane_centre(smp)
    p = attr_plane(wa, wb, wc, qa, qb, qc, centre)
    for j in range(3):
        fsetup[(F_QP + j) * FIELD + k] = p[j]
    for ch in range(4):
        p = attr_plane(wa, wb, wc, f32(pcol[a, ch]) * qa, f32(pcol[b, ch]) * qb,
                       f32(pcol[c, ch]) * qc, centre)
        for j in range(3):
            fsetup[(F_CP + 3 * ch + j) * FIELD + k] = p[j]


@nb.njit(cache=True, nogil=True, error_model="numpy")
def clear_buffers(st: np.ndarray, which: int, rgba: np.ndarray, zval: np.float32, sval: int,
                  depth: np.ndarray, stencil: np.ndarray, color: np.ndarray) -> None:
    """glClear: ``which`` an OR of WHICH_COLOR, WHICH_DEPTH, WHICH_STENCIL; honours the
    scissor box, the color mask, the depth mask (st's) and the front stencil write mask,
    on every sample plane (see draw_mesh: the same value in every sample of a pixel)."""
    ns = st[S_SAMPLES]
    fbh, fbw = depth.shape[0] // ns, depth.shape[1]
    clear_rect(st, which, rgba, zval, sval, depth, stencil, color, (0, 0, fbw, fbh))


@nb.njit(**NO_ALLOC)
def clear_box(st: np.ndarray, fbw: int, fbh: int) -> tuple:
    """The pixels glClear writes under ``st``: the scissor box (when on) and the
    framebuffer intersected, as half-open (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = 0, 0, fbw, fbh
    if st[S_SCISSOR_ON] != 0:
        x0 = max(x0, st[S_SC])
        y0 = max(y0, st[S_SC + 1])
        x1 = min(x1, st[S_SC] + st[S_SC + 2])
        y1 = min(y1, st[S_SC + 1] + st[S_SC + 3])
    return x0, y0, x1, y1


@nb.njit(**NO_ALLOC)
def clear_rect(st: np.ndarray, which: int, rgba: np.ndarray, zval: np.float32, sval: int,
               depth: np.ndarray, stencil: np.ndarray, color: np.ndarray,
               limit: tuple) -> np.float32:
    """``clear_buffers`` written only inside ``limit`` (half-open x0, y0, x1, y1): the
    same value in every pixel it writes (the limit is no GL scissor box: Mesa's choice of
    a quad clear, and so the depth value, is made on ``st``'s own box).  The batch
    executor limits a job's clears to the pixels its queries can see.  Returns the depth
    value stored (when depth is cleared).  Multisampled, every sample plane."""
    ns = st[S_SAMPLES]
    fbh, fbw = depth.shape[0] // ns, depth.shape[1]
    x0, y0, x1, y1 = clear_box(st, fbw, fbh)
    cmask = st[S_COLOR_MASK]
    wmask = st[S_FRONT + ST_WMASK]
    sv = sval & 0xFF
    # Mesa clears depth with a quad (st_cb_clear.c, clear_with_quad: the value goes through
    # NDC, z = 2d - 1 in float32, and the viewport transform) when the scissor box does not
    # cover the framebuffer, or when stencil is cleared too under a write mask that is
    # neither 0 nor 0xFF.
    partial = st[S_SCISSOR_ON] != 0 and (x0 > 0 or y0 > 0 or x1 < fbw or y1 < fbh)
    wm8 = wmask & 0xFF
    if (which & WHICH_DEPTH) and (partial or ((which & WHICH_STENCIL) and wm8 != 0
                                              and wm8 != 0xFF)):
        zn = np.float32(np.float32(np.float32(2.0) * zval) - np.float32(1.0))
        zval = np.float32(zn * np.float32(0.5) + np.float32(0.5))
    x0, y0 = max(x0, limit[0]), max(y0, limit[1])
    x1, y1 = min(x1, limit[2]), min(y1, limit[3])
    if x1 <= x0:
        which = 0
    for s in range(ns):  # every sample plane (rows s fbh .. (s + 1) fbh - 1)
        r = s * fbh
        clear_plane(which, rgba, zval, sv, wmask, cmask, (x0, y0, x1, y1),
                    depth[r:r + fbh], stencil[r:r + fbh], color[r:r + fbh])
    return zval


@nb.njit(**NO_ALLOC)
def clear_plane(which: int, rgba: np.ndarray, zval: np.float32, sv: int, wmask: int,
                cmask: int, box: tuple, depth: np.ndarray, stencil: np.ndarray,
                color: np.ndarray) -> None:
    """clear_buffers' writes on one (sample) plane: pixels x0..x1-1, y0..y1-1 of ``box``."""
    x0, y0, x1, y1 = box
    # One loop per buffer, so that each is a plain vectorised fill (unsigned indices into
    # the rows: no negative-index wrap-around to test per element).
    if which & WHICH_DEPTH:
        for y in range(y0, y1):
            row = depth[y]
            for x in range(np.uint64(x0), np.uint64(x1)):
                row[x] = zval
    if which & WHICH_STENCIL:
        keep = np.uint8(~wmask & 0xFF)
        put = np.uint8(sv & wmask)
        for y in range(y0, y1):
            srow = stencil[y]
            for x in range(np.uint64(x0), np.uint64(x1)):
                srow[x] = (srow[x] & keep) | put
    if which & WHICH_COLOR:
        for y in range(y0, y1):
            for x in range(x0, x1):
                for k in range(4):
                    if (cmask >> k) & 1:
                        color[y, x, k] = rgba[k]


