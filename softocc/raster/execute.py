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

from .draw import clear_buffers, draw_mesh

# Command opcodes and their int64 fields.
OP_DRAW = 0  # mesh, state, mvp base, mvp stride (0 shared / 1 per job), has mvp, rgba,
#              colors (-1 none), enable base (-1 always)
OP_CLEAR = 1  # state, which, rgba, depth value index, stencil value
OP_BEGIN = 2  # query slot, record slot (-1 none)
OP_END = 3  # query slot
OP_COND_BEGIN = 4  # query slot
OP_COND_END = 5
CMD_WIDTH = 9


@nb.njit(cache=True, nogil=True, error_model="numpy")
def run_job(j: int, cmds: np.ndarray, meshes: np.ndarray, pos: np.ndarray, tris: np.ndarray,
            colspans: np.ndarray, cols: np.ndarray, mvps: np.ndarray, states: np.ndarray,
            rgbas: np.ndarray, zvals: np.ndarray, enables: np.ndarray, depth: np.ndarray,
            stencil: np.ndarray, color: np.ndarray, results: np.ndarray,
            frags: np.ndarray, scratch_rec: np.ndarray) -> None:
    """Run the command list for job ``j`` on the given framebuffer; query counts go to
    ``results[j, slot]`` and recorded fragments to ``frags[j, record slot]``."""
    active = -1
    rec = -1
    skip = False
    dummy_col = cols[:1]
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
            record = frags[j, rec] if rec >= 0 else scratch_rec
            passed = draw_mesh(pos[v0:v1], tris[t0:t1], m, cmds[c, 5] != 0, vcol, interp,
                               rgbas[cmds[c, 6]], states[cmds[c, 2]], depth, stencil, color,
                               record, rec >= 0)
            if active >= 0:
                results[j, active] += passed
        elif op == OP_CLEAR:
            if skip:
                continue
            clear_buffers(states[cmds[c, 1]], cmds[c, 2], rgbas[cmds[c, 3]],
                          zvals[cmds[c, 4]], cmds[c, 5], depth, stencil, color)
        elif op == OP_BEGIN:
            active = cmds[c, 1]
            rec = cmds[c, 2]
            results[j, active] = 0
            if rec >= 0:
                frags[j, rec] = 0
        elif op == OP_END:
            active = -1
            rec = -1
        elif op == OP_COND_BEGIN:
            skip = results[j, cmds[c, 1]] == 0
        else:
            skip = False


@nb.njit(cache=True, parallel=True, error_model="numpy")
def run_jobs(n_jobs: int, n_workers: int, cmds: np.ndarray, meshes: np.ndarray,
             pos: np.ndarray, tris: np.ndarray, colspans: np.ndarray, cols: np.ndarray,
             mvps: np.ndarray, states: np.ndarray, rgbas: np.ndarray, zvals: np.ndarray,
             enables: np.ndarray, depth0: np.ndarray, stencil0: np.ndarray,
             color0: np.ndarray, results: np.ndarray, frags: np.ndarray) -> None:
    """Run jobs 0..n_jobs-1, each from a copy of (depth0, stencil0, color0); worker w takes
    jobs w, w + n_workers, ...  The split changes nothing but speed."""
    h, w = depth0.shape
    for wk in nb.prange(n_workers):
        depth = np.empty((h, w), dtype=np.float32)
        stencil = np.empty((h, w), dtype=np.uint8)
        color = np.empty((h, w, 4), dtype=np.uint8)
        scratch_rec = np.zeros((1, 1), dtype=np.uint32)
        for j in range(wk, n_jobs, n_workers):
            depth[:] = depth0
            stencil[:] = stencil0
            color[:] = color0
            run_job(j, cmds, meshes, pos, tris, colspans, cols, mvps, states, rgbas, zvals,
                    enables, depth, stencil, color, results, frags, scratch_rec)
