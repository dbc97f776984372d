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

from .borrow import NO_ALLOC, borrow
from .draw import clear_buffers, draw_mesh, workspace

# Command opcodes and their int64 fields.
OP_DRAW = 0  # mesh, state, mvp base, mvp stride (0 shared / 1 per job), has mvp, rgba,
#              colors (-1 none), enable base (-1 always)
OP_CLEAR = 1  # state, which, rgba, depth value index, stencil value
OP_BEGIN = 2  # query slot, record slot (-1 none), weight image base (-1 none), weight
#               stride (0 shared / 1 per job)
OP_END = 3  # query slot
OP_COND_BEGIN = 4  # query slot
OP_COND_END = 5
CMD_WIDTH = 9


@nb.njit(**NO_ALLOC)
def run_job(j: int, cmds: np.ndarray, meshes: np.ndarray, pos: np.ndarray, tris: np.ndarray,
            colspans: np.ndarray, cols: np.ndarray, mvps: np.ndarray, states: np.ndarray,
            rgbas: np.ndarray, zvals: np.ndarray, enables: np.ndarray, depth: np.ndarray,
            stencil: np.ndarray, color: np.ndarray, counts: np.ndarray,
            record: np.ndarray, results: np.ndarray, frags: np.ndarray, wimgs: np.ndarray,
            wresults: np.ndarray, ws: tuple) -> None:
    """Run the command list for job ``j`` on the given framebuffer; each query's count goes
    to ``results[j, slot]``, a weighted query's sum to ``wresults[j, slot]`` and a
    recording query's image to ``frags[j, record slot]`` when it ends.  ``counts`` and
    ``record`` are the worker's own scratch; ``wimgs`` (K, H, W) the weight images."""
    active = -1
    rec = -1
    wimg = -1
    wsum = 0.0
    skip = False
    dummy_col = cols[:1]
    h, w = depth.shape
    for c in range(cmds.shape[0]):
        op = cmds[c, 0]
        if op == OP_DRAW:
            if skip:
                continue
            if cmds[c, 8] >= 0 and enables[cmds[c, 8] + j] == 0:
                continue
            mi = cmds[c, 1]
            v0, v1, t0, t1 = meshes[mi, 0], meshes[mi, 1], meshes[mi, 2], meshes[mi, 3]
            ci = cmds[c, 7]
            interp = ci >= 0
            vcol = cols[colspans[ci, 0]:colspans[ci, 1]] if interp else dummy_col
            m = mvps[cmds[c, 3] + cmds[c, 4] * j]
            # A mesh's components lie row by row (4, n) in its span of the flat ``pos``.
            mpos = pos[4 * v0:4 * v1].reshape((4, v1 - v0))
            passed, wpassed = draw_mesh(mpos, tris[t0:t1], m, cmds[c, 5] != 0, vcol,
                                        interp, rgbas[cmds[c, 6]], states[cmds[c, 2]], depth,
                                        stencil, color, record, rec >= 0,
                                        wimgs[max(wimg, 0)], wimg >= 0, ws)
            if active >= 0:
                counts[active] += passed
                wsum += wpassed
        elif op == OP_CLEAR:
            if skip:
                continue
            clear_buffers(states[cmds[c, 1]], cmds[c, 2], rgbas[cmds[c, 3]],
                          zvals[cmds[c, 4]], cmds[c, 5], depth, stencil, color)
        elif op == OP_BEGIN:
            active = cmds[c, 1]
            rec = cmds[c, 2]
            wimg = -1 if cmds[c, 3] < 0 else cmds[c, 3] + cmds[c, 4] * j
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
        elif op == OP_COND_BEGIN:
            skip = counts[cmds[c, 1]] == 0
        else:
            skip = False


@nb.njit(cache=True, parallel=True, error_model="numpy")
def run_jobs(n_jobs: int, n_workers: int, cmds: np.ndarray, meshes: np.ndarray,
             pos: np.ndarray, tris: np.ndarray, colspans: np.ndarray, cols: np.ndarray,
             mvps: np.ndarray, states: np.ndarray, rgbas: np.ndarray, zvals: np.ndarray,
             enables: np.ndarray, depth0: np.ndarray, stencil0: np.ndarray,
             color0: np.ndarray, results: np.ndarray, frags: np.ndarray, wimgs: np.ndarray,
             wresults: np.ndarray, copy_depth: bool, copy_stencil: bool) -> None:
    """Run jobs 0..n_jobs-1, each from a copy of (depth0, stencil0, color0); worker w takes
    a contiguous block of jobs.  The split changes nothing but speed.  Mesh i's vertices
    are ``meshes[i]``'s span v0..v1 of ``pos``, its components row by row (4, v1 - v0)
    in pos[4 v0:4 v1] (see Mesh._soa).  ``wimgs`` (K, H, W) float32 are the weight
    images of weighted queries (read-only, shared: copying per-job images per worker
    would cost more than the reference counting it avoids).

    A job's color buffer is never read (there is no blending) and is discarded, so it is
    not copied; depth and stencil are copied only when the command list may read them
    before overwriting them (``copy_depth``, ``copy_stencil``, decided by the caller)."""
    h, w = depth0.shape
    n_slots = results.shape[1]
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
        depth = np.empty((h, w), dtype=np.float32)
        stencil = np.empty((h, w), dtype=np.uint8)
        color = np.empty((h, w, 4), dtype=np.uint8)
        df = depth.ravel()
        sf = stencil.ravel()
        cf = color.ravel()
        counts = np.zeros(n_slots, dtype=np.int64)
        record = np.zeros((h, w), dtype=np.uint32)
        n_max = 0
        for mi in range(meshes.shape[0]):
            n_max = max(n_max, meshes[mi, 1] - meshes[mi, 0])
        ws = workspace(n_max, h)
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
        bws = (borrow(ws[0]), borrow(ws[1]), borrow(ws[2]), borrow(ws[3]), borrow(ws[4]),
               borrow(ws[5]), borrow(ws[6]), borrow(ws[7]), borrow(ws[8]))
        for j in range(wk * n_jobs // n_workers, (wk + 1) * n_jobs // n_workers):
            if copy_depth:
                for i in range(bd0.shape[0]):
                    bdf[i] = bd0[i]
            if copy_stencil:
                for i in range(bs0.shape[0]):
                    bsf[i] = bs0[i]
            run_job(j, b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10],
                    bdepth, bstencil, bcolor, bcounts, brecord, bres, bfrags, bwimgs, bwres,
                    bws)
        alive = (l_cmds.size + l_meshes.size + l_pos.size + l_tris.size + l_colspans.size
                 + l_cols.size + l_mvps.size + l_states.size + l_rgbas.size + l_zvals.size
                 + l_enables.size + d0.size + s0.size + c0.size + depth.size + stencil.size
                 + color.size + df.size + sf.size + cf.size + counts.size + record.size
                 + ws[0].size + ws[1].size + ws[2].size + ws[3].size + ws[4].size
                 + ws[5].size + ws[6].size + ws[7].size + ws[8].size)
        if alive < 0:
            counts[0] = alive  # never: only keeps the owners alive past the loop
