"""The batch executor: many independent jobs of one recorded command list in one compiled
call, in parallel over the cores.

Each job starts from a private copy of the context's framebuffer and runs the command list
with its own per-job parameters (MVP matrices, enable flags).  Jobs share nothing, so the
results do not depend on the number of threads or on how jobs are split between them; and
each command runs the same ``draw_mesh`` / ``clear_buffers`` as an immediate call.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..geometry import form_factor_rect
from .abi import (
    BEGIN_FORM,
    BEGIN_RECORD,
    BEGIN_SLOT,
    BEGIN_WEIGHT_STRIDE,
    BEGIN_WEIGHTS,
    CLEAR_DEPTH_VALUE,
    CLEAR_RGBA,
    CLEAR_STATE,
    CLEAR_STENCIL_VALUE,
    CLEAR_WHICH,
    CMD_OP,
    COND_SLOT,
    DRAW_COLORS,
    DRAW_ENABLE,
    DRAW_HAS_MVP,
    DRAW_MESH,
    DRAW_MVP,
    DRAW_MVP_STRIDE,
    DRAW_RGBA,
    DRAW_STATE,
    ITEMS_SLOT,
    ITEMS_WEIGHT_STRIDE,
    ITEMS_WEIGHTS,
    MESH_T0,
    MESH_T1,
    MESH_V0,
    MESH_V1,
    OP_BEGIN,
    OP_CLEAR,
    OP_COND_BEGIN,
    OP_COND_END,
    OP_DRAW,
    OP_END,
    S_DEPTH_MASK,
    S_SC,
    S_SCISSOR_ON,
    WHICH_DEPTH,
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
from .borrow import NO_ALLOC, borrow
from .cull import (
    C_BEHIND,
    C_DRAWN,
    C_HIDDEN,
    C_OFF_FOOTPRINT,
    C_OUTSIDE,
    CLS_FILL,
    COUNTER_NAMES,  # noqa: F401 - re-exported: the backend names the counters
    NCOUNTERS,
    P_STATUS,
    P_X0,
    P_X1,
    P_Y0,
    P_Y1,
    PLAN_WIDTH,
    ST_OFF,
    ST_OUTSIDE,
    TILE_SHIFT,
    command_classes,
    hidden,
    mesh_boxes,
    plan_job,
    sort_run,
    tiles_cleared,
    tiles_dirty,
)
from .draw import clear_box, clear_rect, draw_mesh, workspace

# Multiplicative hashing (Knuth) of item ids into a job's open-addressing table.
ITEM_HASH = 2654435761


@nb.njit(**NO_ALLOC)
def reduce_items(color: np.ndarray, wimg: np.ndarray, w_on: bool, table: np.ndarray,
                 where: np.ndarray, ids: np.ndarray, sums: np.ndarray) -> int:
    """The item histogram of the RGBA8 ``color`` buffer (H, W, 4): each pixel's item id
    (R << 16 | G << 8 | B; 0 is no item) gains its ``wimg`` (H, W) float32 weight (1 when
    not ``w_on``), in float64, pixels in row-major order.  Writes the distinct ids in the
    order first seen to ``ids`` and their sums to ``sums`` (each of at least H x W
    entries); returns how many.  ``table`` (a power of two of at least 2 H W entries, all
    -1) maps hashed ids to entries and is left all -1 again (``where`` is scratch of H W
    entries)."""
    h, w = color.shape[0], color.shape[1]
    mask = np.uint64(table.shape[0] - 1)
    n = 0
    for y in range(h):
        for x in range(w):
            item = ((np.int64(color[y, x, 0]) << 16) | (np.int64(color[y, x, 1]) << 8)
                    | np.int64(color[y, x, 2]))
            if item == 0:
                continue
            wt = np.float64(wimg[y, x]) if w_on else 1.0
            s = (np.uint64(item) * np.uint64(ITEM_HASH)) & mask
            while True:
                e = table[s]
                if e < 0:
                    table[s] = n
                    where[n] = s
                    ids[n] = item
                    sums[n] = 0.0  # then + wt: the bits numpy's np.add.at gives
                    sums[n] += wt
                    n += 1
                    break
                if ids[e] == item:
                    sums[e] += wt
                    break
                s = (s + np.uint64(1)) & mask
    for i in range(n):
        table[where[i]] = -1
    return n


@nb.njit(**NO_ALLOC)
def draw_command(c: int, j: int, st: np.ndarray, cmds: np.ndarray, meshes: np.ndarray,
                 pos: np.ndarray, tris: np.ndarray, colspans: np.ndarray, cols: np.ndarray,
                 mvps: np.ndarray, rgbas: np.ndarray, depth: np.ndarray,
                 stencil: np.ndarray, color: np.ndarray, record: np.ndarray, rec_on: bool,
                 wimg: np.ndarray, w_on: bool, ws: tuple) -> tuple:
    """Draw command ``c`` of job ``j`` under the packed state ``st`` (the command's own,
    or a copy with a narrower scissor box); returns draw_mesh's (count, weighted sum)."""
    mi = cmds[c, DRAW_MESH]
    v0, v1 = meshes[mi, MESH_V0], meshes[mi, MESH_V1]
    t0, t1 = meshes[mi, MESH_T0], meshes[mi, MESH_T1]
    ci = cmds[c, DRAW_COLORS]
    interp = ci >= 0
    vcol = cols[colspans[ci, 0]:colspans[ci, 1]] if interp else cols[:1]
    m = mvps[cmds[c, DRAW_MVP] + cmds[c, DRAW_MVP_STRIDE] * j]
    # A mesh's components lie row by row (4, n) in its span of the flat ``pos``.
    mpos = pos[4 * v0:4 * v1].reshape((4, v1 - v0))
    return draw_mesh(mpos, tris[t0:t1], m, cmds[c, DRAW_HAS_MVP] != 0, vcol, interp,
                     rgbas[cmds[c, DRAW_RGBA]], st, depth, stencil, color, record, rec_on,
                     wimg, w_on, ws)


@nb.njit(**NO_ALLOC)
def narrowed(st: np.ndarray, out: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """``st`` copied to ``out`` with its scissor box narrowed to the inclusive pixel box
    (already inside st's own box): the scissor test only removes fragments, so inside the
    box the draw is the same, fragment for fragment."""
    for i in range(st.shape[0]):
        out[i] = st[i]
    out[S_SCISSOR_ON] = 1
    out[S_SC], out[S_SC + 1] = x0, y0
    out[S_SC + 2], out[S_SC + 3] = x1 - x0 + 1, y1 - y0 + 1
    return out


@nb.njit(**NO_ALLOC)
def run_job(j: int, cmds: np.ndarray, meshes: np.ndarray, pos: np.ndarray, tris: np.ndarray,
            colspans: np.ndarray, cols: np.ndarray, mvps: np.ndarray, states: np.ndarray,
            rgbas: np.ndarray, zvals: np.ndarray, enables: np.ndarray, depth: np.ndarray,
            stencil: np.ndarray, color: np.ndarray, counts: np.ndarray,
            record: np.ndarray, results: np.ndarray, frags: np.ndarray, wimgs: np.ndarray,
            wresults: np.ndarray, ws: tuple, table: np.ndarray, where: np.ndarray,
            item_ids: np.ndarray, item_sums: np.ndarray, item_n: np.ndarray, cull: bool,
            cl: tuple, sc: tuple, stats: np.ndarray, forms: np.ndarray, fimg: np.ndarray,
            us: np.ndarray) -> None:
    """Run the command list for job ``j`` on the given framebuffer; each query's count goes
    to ``results[j, slot]``, a weighted query's sum to ``wresults[j, slot]`` and a
    recording query's image to ``frags[j, record slot]`` when it ends; an items command
    writes the histogram of the color buffer (see reduce_items) to ``item_ids[j, k]``,
    ``item_sums[j, k]`` and its length to ``item_n[j, k]``.  ``counts``, ``record``,
    ``table`` and ``where`` are the worker's own scratch; ``wimgs`` (K, H, W) the weight
    images.

    With ``cull``, draws that cannot change a result are not made (softocc.raster.cull):
    ``cl`` = (command classes, ends of fill runs, mesh boxes, whether the list has an
    items command), ``sc`` = the worker's scratch (plan, depth ranges, run order, a state
    vector, tile bounds, dirty tiles); ``stats`` (NCOUNTERS,) int64 counts the draws
    made and not made, by reason.

    A query begun with form-factor weights (``BEGIN_FORM``) weighs its fragments by the
    closed form of ``forms`` (rows of geometry.form_factor_params), computed into the
    worker's ``fimg`` (H, W) float32 (``us`` (W,) float64 scratch) inside the footprint
    only (no fragment of a query's draw lies outside it), once per job for the queries
    that share the rows."""
    active = -1
    rec = -1
    wimg = -1
    form = -1
    form_done = -1
    wsum = 0.0
    skip = False
    h, w = record.shape  # the pixels (depth holds a plane of them per sample)
    cls, run_end, boxes, items = cl
    plan, zr, order, st2, tmax, tdirty = sc
    # Without culling the footprint is every pixel and nothing is planned.
    fx0, fy0, fx1, fy1, olo, ohi = 0, 0, w - 1, h - 1, -np.inf, np.inf
    if cull:
        fx0, fy0, fx1, fy1, olo, ohi = plan_job(j, cmds, cls, enables, mvps, states, boxes,
                                                w, h, items, plan, zr)
        for ty in range(tdirty.shape[0]):
            for tx in range(tdirty.shape[1]):
                tdirty[ty, tx] = 1
    limit = (fx0, fy0, fx1 + 1, fy1 + 1) if fx0 <= fx1 and fy0 <= fy1 else (0, 0, 0, 0)
    c = 0
    while c < cmds.shape[0]:
        op = cmds[c, CMD_OP]
        if op == OP_DRAW:
            if skip:
                c = run_end[c] if cull else c + 1
                continue
            if cull and cls[c] == CLS_FILL:
                # A run of depth fills: the ones that can matter, front to back, each
                # unless hierarchical depth shows it changes nothing (see cull.py).
                e = run_end[c]
                n = 0
                for k in range(c, e):
                    s = plan[k, P_STATUS]
                    if s == ST_OFF:
                        continue
                    if s == ST_OUTSIDE:
                        stats[C_OUTSIDE] += 1
                    elif (max(plan[k, P_X0], fx0) > min(plan[k, P_X1], fx1)
                          or max(plan[k, P_Y0], fy0) > min(plan[k, P_Y1], fy1)):
                        stats[C_OFF_FOOTPRINT] += 1
                    elif zr[k, 0] > ohi:
                        stats[C_BEHIND] += 1
                    else:
                        order[n] = k
                        n += 1
                sort_run(order, n, zr)
                for i in range(n):
                    k = order[i]
                    x0, y0 = max(plan[k, P_X0], fx0), max(plan[k, P_Y0], fy0)
                    x1, y1 = min(plan[k, P_X1], fx1), min(plan[k, P_Y1], fy1)
                    if hidden(depth, tmax, tdirty, x0, y0, x1, y1, zr[k, 0], olo):
                        stats[C_HIDDEN] += 1
                        continue
                    draw_command(k, j, narrowed(states[cmds[k, DRAW_STATE]], st2, x0, y0,
                                                x1, y1),
                                 cmds, meshes, pos, tris, colspans, cols, mvps, rgbas, depth,
                                 stencil, color, record, False, wimgs[0], False, ws)
                    stats[C_DRAWN] += 1
                    tiles_dirty(tdirty, x0, y0, x1, y1)
                c = e
                continue
            if cmds[c, DRAW_ENABLE] >= 0 and enables[cmds[c, DRAW_ENABLE] + j] == 0:
                c += 1
                continue
            if cull and plan[c, P_STATUS] == ST_OUTSIDE:
                stats[C_OUTSIDE] += 1  # no fragment: nothing to count or write
                c += 1
                continue
            st = states[cmds[c, DRAW_STATE]]
            passed, wpassed = draw_command(c, j, st, cmds, meshes, pos, tris, colspans,
                                           cols, mvps, rgbas, depth, stencil, color, record,
                                           rec >= 0, fimg if form >= 0 else wimgs[max(wimg, 0)],
                                           wimg >= 0 or form >= 0, ws)
            stats[C_DRAWN] += 1
            if cull and st[S_DEPTH_MASK] != 0:
                # its depth writes lie in its box: the bounds there are recomputed
                tiles_dirty(tdirty, plan[c, P_X0], plan[c, P_Y0], plan[c, P_X1],
                            plan[c, P_Y1])
            if active >= 0:
                counts[active] += passed
                wsum += wpassed
        elif op == OP_CLEAR:
            if not skip:
                st = states[cmds[c, CLEAR_STATE]]
                which = cmds[c, CLEAR_WHICH]
                # Outside the footprint no result reads a pixel: a job's clears stop there.
                zv = clear_rect(st, which, rgbas[cmds[c, CLEAR_RGBA]],
                                zvals[cmds[c, CLEAR_DEPTH_VALUE]],
                                cmds[c, CLEAR_STENCIL_VALUE], depth, stencil, color,
                                limit if cull else (0, 0, w, h))
                if cull and which & WHICH_DEPTH:
                    tiles_cleared(tmax, tdirty, clear_box(st, w, h), zv, w, h)
        elif op == OP_BEGIN:
            active = cmds[c, BEGIN_SLOT]
            rec = cmds[c, BEGIN_RECORD]
            wimg = (-1 if cmds[c, BEGIN_WEIGHTS] < 0
                    else cmds[c, BEGIN_WEIGHTS] + cmds[c, BEGIN_WEIGHT_STRIDE] * j)
            form = -1 if cmds[c, BEGIN_FORM] < 0 else cmds[c, BEGIN_FORM] + j
            if form >= 0 and form != form_done:
                f = forms[form]
                form_factor_rect((f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7]), w, fimg,
                                 us, limit[0], limit[1], limit[2], limit[3])
                form_done = form
            wsum = 0.0
            counts[active] = 0
            if rec >= 0:
                for y in range(h):
                    for x in range(w):
                        record[y, x] = 0
        elif op == OP_END:
            results[j, active] = counts[active]
            wresults[j, active] = wsum
            if rec >= 0:
                for y in range(h):
                    for x in range(w):
                        frags[j, rec, y, x] = record[y, x]
            active = -1
            rec = -1
            wimg = -1
            form = -1
        elif op == OP_COND_BEGIN:
            skip = counts[cmds[c, COND_SLOT]] == 0
        elif op == OP_COND_END:
            skip = False
        else:  # OP_ITEMS
            k = cmds[c, ITEMS_SLOT]
            wi = cmds[c, ITEMS_WEIGHTS]
            wk = max(wi + cmds[c, ITEMS_WEIGHT_STRIDE] * j, 0)
            item_n[j, k] = reduce_items(color, wimgs[wk], wi >= 0, table, where,
                                        item_ids[j, k], item_sums[j, k])
        c += 1


@nb.njit(cache=True, parallel=True, error_model="numpy")
def run_jobs(n_jobs: int, n_workers: int, cmds: np.ndarray, meshes: np.ndarray,
             pos: np.ndarray, tris: np.ndarray, colspans: np.ndarray, cols: np.ndarray,
             mvps: np.ndarray, states: np.ndarray, rgbas: np.ndarray, zvals: np.ndarray,
             enables: np.ndarray, depth0: np.ndarray, stencil0: np.ndarray,
             color0: np.ndarray, results: np.ndarray, frags: np.ndarray, wimgs: np.ndarray,
             wresults: np.ndarray, copy_depth: bool, copy_stencil: bool, copy_color: bool,
             item_ids: np.ndarray, item_sums: np.ndarray, item_n: np.ndarray, cull: bool,
             stats: np.ndarray, forms: np.ndarray, ns: int) -> None:
    """Run jobs 0..n_jobs-1, each from a copy of (depth0, stencil0, color0); worker w takes
    a contiguous block of jobs.  The split changes nothing but speed.  Mesh i's vertices
    are ``meshes[i]``'s span v0..v1 of ``pos``, its components row by row (4, v1 - v0)
    in pos[4 v0:4 v1] (see Mesh._soa).  ``wimgs`` (K, H, W) float32 are the weight
    images of weighted queries (read-only, shared: copying per-job images per worker
    would cost more than the reference counting it avoids).

    A job's color buffer is read only by items commands (there is no blending), so it is
    copied per job only when ``copy_color``; depth and stencil are copied only when the
    command list may read them before overwriting them (``copy_depth``, ``copy_stencil``,
    ``copy_color`` decided by the caller).  Items commands write (J, K, H W) ``item_ids``
    (int64) and ``item_sums`` (float64), their lengths (J, K) ``item_n``.

    With ``cull`` the jobs skip the draws that cannot change any result (see
    softocc.raster.cull: the same results, bit for bit); ``stats`` (n_workers,
    NCOUNTERS) int64 gets each worker's counts of draws made and not made.  ``forms``
    (N, 8) float64: the rows of form-factor constants that queries begun with
    ``BEGIN_FORM`` read (see run_job)."""
    # ``ns`` samples: the buffers hold ns planes of h rows (see draw.draw_mesh); the culls
    # read single-sample depth, so they are off there.
    h, w = depth0.shape[0] // ns, depth0.shape[1]
    cull = cull and ns == 1
    n_slots = results.shape[1]
    n_cmds = cmds.shape[0]
    cls, run_end, items = command_classes(cmds, states)
    boxes = mesh_boxes(meshes, pos) if cull else np.zeros((meshes.shape[0], 9))
    for wk in nb.prange(n_workers):
        # Worker-private copies of everything the jobs read: numba reference-counts arrays
        # on every call, and counting on arrays shared between threads would contend.
        l_cmds = cmds.copy()
        l_meshes = meshes.copy()
        l_pos = pos.copy()
        l_tris = tris.copy()
        l_colspans = colspans.copy()
        l_cols = cols.copy()
        l_mvps = mvps.copy()
        l_states = states.copy()
        l_rgbas = rgbas.copy()
        l_zvals = zvals.copy()
        l_enables = enables.copy()
        d0 = depth0.ravel().copy()
        s0 = stencil0.ravel().copy()
        c0 = color0.ravel().copy()
        depth = np.empty((ns * h, w), dtype=np.float32)
        stencil = np.empty((ns * h, w), dtype=np.uint8)
        color = np.empty((ns * h, w, 4), dtype=np.uint8)
        df = depth.ravel()
        sf = stencil.ravel()
        cf = color.ravel()
        counts = np.zeros(n_slots, dtype=np.int64)
        record = np.zeros((h, w), dtype=np.uint32)
        # An items command's hash table: a power of two of at least 2 H W entries.
        table = np.full(1 << int(np.ceil(np.log2(2 * h * w))), -1, dtype=np.int64)
        where = np.empty(h * w, dtype=np.uint64)
        n_max = 0
        for mi in range(meshes.shape[0]):
            n_max = max(n_max, meshes[mi, 1] - meshes[mi, 0])
        ws = workspace(n_max, h)
        l_cls, l_run_end, l_boxes = cls.copy(), run_end.copy(), boxes.copy()
        plan = np.zeros((n_cmds, PLAN_WIDTH), dtype=np.int64)
        zr = np.zeros((n_cmds, 2))
        order = np.zeros(n_cmds, dtype=np.int64)
        st2 = np.zeros(states.shape[1], dtype=np.int32)
        tmax = np.zeros((((h - 1) >> TILE_SHIFT) + 1, ((w - 1) >> TILE_SHIFT) + 1),
                        dtype=np.float32)
        tdirty = np.ones(tmax.shape, dtype=np.uint8)
        l_stats = np.zeros(NCOUNTERS, dtype=np.int64)
        l_forms = forms.copy()
        fimg = np.zeros((h, w), dtype=np.float32)
        us = np.zeros(max(w, 1))
        for i in range(c0.shape[0]):
            cf[i] = c0[i]
        for i in range(d0.shape[0]):
            df[i] = d0[i]
            sf[i] = s0[i]
        # Borrowed views of the worker's arrays (see borrow.py) for the calls per job; the
        # owners stay alive until after the loop (their sizes are read there).
        b = (borrow(l_cmds), borrow(l_meshes), borrow(l_pos), borrow(l_tris),
             borrow(l_colspans), borrow(l_cols), borrow(l_mvps), borrow(l_states),
             borrow(l_rgbas), borrow(l_zvals), borrow(l_enables))
        bd0, bs0 = borrow(d0), borrow(s0)
        bdepth, bstencil, bcolor = borrow(depth), borrow(stencil), borrow(color)
        bdf, bsf = borrow(df), borrow(sf)
        bcounts, brecord = borrow(counts), borrow(record)
        bres, bfrags = borrow(results), borrow(frags)
        bwimgs, bwres = borrow(wimgs), borrow(wresults)
        btable, bwhere = borrow(table), borrow(where)
        bitems = (borrow(item_ids), borrow(item_sums), borrow(item_n))
        bcf, bc0 = borrow(cf), borrow(c0)
        bcl = (borrow(l_cls), borrow(l_run_end), borrow(l_boxes), items)
        bsc = (borrow(plan), borrow(zr), borrow(order), borrow(st2), borrow(tmax),
               borrow(tdirty))
        bstats = borrow(l_stats)
        bforms, bfimg, bus = borrow(l_forms), borrow(fimg), borrow(us)
        bws = (borrow(ws[WS_CODES]), borrow(ws[WS_WIN]), borrow(ws[WS_POLY]),
               borrow(ws[WS_TMP]), borrow(ws[WS_ISETUP]), borrow(ws[WS_FSETUP]),
               borrow(ws[WS_SPANS]), borrow(ws[WS_COLORS]), borrow(ws[WS_STAGE]))
        for j in range(wk * n_jobs // n_workers, (wk + 1) * n_jobs // n_workers):
            if copy_depth:
                for i in range(bd0.shape[0]):
                    bdf[i] = bd0[i]
            if copy_stencil:
                for i in range(bs0.shape[0]):
                    bsf[i] = bs0[i]
            if copy_color:
                for i in range(bc0.shape[0]):
                    bcf[i] = bc0[i]
            run_job(j, b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10],
                    bdepth, bstencil, bcolor, bcounts, brecord, bres, bfrags, bwimgs, bwres,
                    bws, btable, bwhere, bitems[0], bitems[1], bitems[2], cull, bcl, bsc,
                    bstats, bforms, bfimg, bus)
        for k in range(NCOUNTERS):
            stats[wk, k] = l_stats[k]
        alive = (l_cmds.size + l_meshes.size + l_pos.size + l_tris.size + l_colspans.size
                 + l_cols.size + l_mvps.size + l_states.size + l_rgbas.size + l_zvals.size
                 + l_enables.size + d0.size + s0.size + c0.size + depth.size + stencil.size
                 + color.size + df.size + sf.size + cf.size + counts.size + record.size
                 + table.size + where.size
                 + ws[WS_CODES].size + ws[WS_WIN].size + ws[WS_POLY].size + ws[WS_TMP].size
                 + ws[WS_ISETUP].size + ws[WS_FSETUP].size + ws[WS_SPANS].size
                 + ws[WS_COLORS].size + ws[WS_STAGE].size + l_cls.size + l_run_end.size
                 + l_boxes.size + plan.size + zr.size + order.size + st2.size + tmax.size
                 + tdirty.size + l_forms.size + fimg.size + us.size)
        if alive < 0:
            counts[0] = alive  # never: only keeps the owners alive past the loop
