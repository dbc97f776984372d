"""The software backend: each command runs at once in the compiled pipeline."""

from __future__ import annotations

import numpy as np

from ..raster.draw import clear_buffers, draw_mesh, workspace
from .context import BaseContext, Query, to_unorm8
from .mesh import Mesh
from .state import S_DEPTH_MASK, S_DEPTH_TEST, S_FRONT, S_SCISSOR_ON, S_STENCIL_TEST, ST_WMASK

_NO_MVP = np.eye(4, dtype=np.float32)
_NO_COLORS = np.zeros((1, 4), dtype=np.float32)
_NO_RECORD = np.zeros((1, 1), dtype=np.uint32)
_NO_RGBA = np.zeros(4, dtype=np.uint8)
_NO_WEIGHTS = np.zeros((1, 1), dtype=np.float32)


class _Kernel:
    """A compiled kernel called through its native entry point once it is compiled.

    Numba's dispatcher resolves the argument types on every call (about 1.5 us for the
    16 arguments of ``draw_mesh``), which is most of what a small query costs.  The
    commands below pass arrays made or validated by this package, whose dtype, number of
    dimensions and C layout never vary (readonly-ness and alignment do not change how the
    native code reads them), so the first call goes through the dispatcher, which
    compiles or loads the kernel, and later calls go straight to its entry point.
    """

    __slots__ = ("disp", "entry")

    def __init__(self, disp) -> None:  # noqa: ANN001 - a numba dispatcher
        self.disp = disp
        self.entry = None

    def __call__(self, *args):  # noqa: ANN002, ANN204
        entry = self.entry
        if entry is not None:
            return entry(*args)
        out = self.disp(*args)
        sig = tuple(self.disp.typeof_pyval(a) for a in args)
        cres = self.disp.overloads.get(sig)
        if cres is not None:
            self.entry = cres.entry_point
        return out


# Clear depths (float32-exact Python floats, or None) -> np.float32.
_F32: dict = {}
_draw_mesh = _Kernel(draw_mesh)
_clear_buffers = _Kernel(clear_buffers)


class SoftContext(BaseContext):
    """A GL context emulated in software: float32 depth (DEPTH32F), 8-bit stencil, RGBA8.

    Buffers start as color (0, 0, 0, 0), depth 1.0, stencil 0.
    """

    backend = "soft"

    def __init__(self, width: int, height: int, log_queries: bool = False) -> None:
        super().__init__(width, height, log_queries)
        self._depth = np.ones((self.height, self.width), dtype=np.float32)
        self._stencil = np.zeros((self.height, self.width), dtype=np.uint8)
        self._color = np.zeros((self.height, self.width, 4), dtype=np.uint8)
        self._ws = workspace(64)  # grown to the largest mesh drawn

    def batch(self, jobs: int):  # noqa: ANN201 - Batch is imported lazily
        """Start a batch of ``jobs`` independent jobs; see ``softocc.pipeline.batch.Batch``."""
        from .batch import Batch

        return Batch(self, jobs)

    def _discarded(self) -> bool:
        q = self._condition
        return q is not None and q._count == 0

    def _exec_draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
                   vcol: np.ndarray | None) -> None:
        cond = self._condition
        if cond is not None and cond._count == 0:
            return
        q = self._active
        pos = mesh.positions
        ws = self._ws
        if ws[0].shape[0] < pos.shape[0]:
            ws = self._ws = workspace(pos.shape[0])
        if q is None:
            _draw_mesh(pos, mesh.triangles, _NO_MVP if mvp is None else mvp, mvp is not None,
                       _NO_COLORS if vcol is None else vcol, vcol is not None,
                       to_unorm8(rgba), self._state.pack(), self._depth, self._stencil,
                       self._color, _NO_RECORD, False, _NO_WEIGHTS, False, ws)
            return
        rec = q.record
        weighted = q.weights is not None
        passed, wsum = _draw_mesh(
            pos, mesh.triangles, _NO_MVP if mvp is None else mvp, mvp is not None,
            _NO_COLORS if vcol is None else vcol, vcol is not None, to_unorm8(rgba),
            self._state.pack(), self._depth, self._stencil, self._color,
            q._fragments if rec else _NO_RECORD, rec,
            q.weights if weighted else _NO_WEIGHTS, weighted, ws,
        )
        q._count += passed
        q._wsum += wsum
        if self.log_queries:
            self._note_draw(mesh, int(passed))
        else:
            q.draws += 1

    def _exec_clear(self, rgba: np.ndarray | None, depth: float | None,
                    stencil: int | None) -> None:
        cond = self._condition
        if cond is not None and cond._count == 0:
            return
        state = self._state
        which = (rgba is not None) | ((depth is not None and state.depth_mask) << 1)
        which |= (stencil is not None) << 2
        if which:
            z = _F32.get(depth)
            if z is None:
                z = np.float32(depth or 0.0)
                if depth and len(_F32) < 4096:  # not zeros: -0.0 == 0.0 as keys
                    _F32[depth] = z
            _clear_buffers(state.pack(), which, _NO_RGBA if rgba is None else to_unorm8(rgba),
                           z, stencil or 0, self._depth, self._stencil, self._color)

    def _exec_query(self, q: Query, begin: bool) -> None:
        if begin:
            q._count = 0
            q._wsum = 0.0
            if q.record:
                q._fragments = np.zeros((self.height, self.width), dtype=np.uint32)

    def _exec_condition(self, q: Query | None) -> None:
        pass

    def _run_batch(self, batch) -> tuple[np.ndarray, dict, np.ndarray]:  # noqa: ANN001 - Batch
        """Encode a batch's commands as arrays and run all its jobs in one compiled call;
        returns (counts (J, slots) int64, {slot: (J, H, W) uint32 fragments}, weighted sums
        (J, slots) float64)."""
        import numba

        from ..raster import execute as ex

        J = batch.jobs
        meshes: dict[int, int] = {}
        mesh_rows, pos, tris = [], [], []
        colspans, cols = [], []
        mvps = [_NO_MVP[None]]
        states: dict[int, int] = {}
        state_rows = []
        rgbas = [_NO_RGBA]
        zvals = [np.float32(0.0)]
        enables = []
        nv = nt = nc = ne = 0
        nm = 1
        rec_slots: dict[int, int] = {}
        wimgs, nw = [], 0
        cmds = []

        def state_index(packed: np.ndarray) -> int:
            key = id(packed)
            if key not in states:
                states[key] = len(state_rows)
                state_rows.append(packed)
            return states[key]

        for cmd in batch.commands:
            kind = cmd[0]
            row = [0] * ex.CMD_WIDTH
            if kind == "draw":
                _, mesh, mvp, rgba, vcol, packed, enabled = cmd
                if mesh.id not in meshes:
                    meshes[mesh.id] = len(mesh_rows)
                    mesh_rows.append((nv, nv + mesh.n_vertices, nt, nt + mesh.n_triangles))
                    pos.append(mesh.positions)
                    tris.append(mesh.triangles)
                    nv += mesh.n_vertices
                    nt += mesh.n_triangles
                row[0] = ex.OP_DRAW
                row[1] = meshes[mesh.id]
                row[2] = state_index(packed)
                if mvp is not None:
                    m = mvp if mvp.ndim == 3 else mvp[None]
                    row[3], row[4], row[5] = nm, int(mvp.ndim == 3), 1
                    mvps.append(m)
                    nm += m.shape[0]
                row[6] = len(rgbas)
                rgbas.append(to_unorm8(rgba))
                row[7] = -1
                if vcol is not None:
                    row[7] = len(colspans)
                    colspans.append((nc, nc + vcol.shape[0]))
                    cols.append(vcol)
                    nc += vcol.shape[0]
                row[8] = -1
                if enabled is not None:
                    row[8] = ne
                    enables.append(enabled.astype(np.uint8))
                    ne += J
            elif kind == "clear":
                _, packed, rgba, depth, stencil = cmd
                which = (rgba is not None) | ((depth is not None and packed[S_DEPTH_MASK]) << 1)
                which |= (stencil is not None) << 2
                row[0], row[1], row[2] = ex.OP_CLEAR, state_index(packed), which
                row[3] = len(rgbas)
                rgbas.append(_NO_RGBA if rgba is None else to_unorm8(rgba))
                row[4] = len(zvals)
                zvals.append(np.float32(depth or 0.0))
                row[5] = stencil or 0
            elif kind in ("begin", "end"):
                _, q, slot = cmd
                row[0] = ex.OP_BEGIN if kind == "begin" else ex.OP_END
                row[1] = slot
                row[2] = row[3] = -1
                if kind == "begin" and q.record:
                    row[2] = rec_slots.setdefault(slot, len(rec_slots))
                if kind == "begin" and q.weights is not None:
                    w = q.weights if q.weights.ndim == 3 else q.weights[None]
                    row[3], row[4] = nw, int(q.weights.ndim == 3)
                    wimgs.append(w)
                    nw += w.shape[0]
            else:
                _, q, slot = cmd
                row[0] = ex.OP_COND_END if q is None else ex.OP_COND_BEGIN
                row[1] = -1 if q is None else slot
            cmds.append(row)

        def cat(parts: list, shape: tuple, dtype: type) -> np.ndarray:
            return np.ascontiguousarray(np.concatenate(parts)) if parts else np.zeros(shape, dtype)

        results = np.zeros((J, max(1, len(batch.slots))), dtype=np.int64)
        wresults = np.zeros(results.shape, dtype=np.float64)
        frags = np.zeros((J, len(rec_slots), self.height, self.width) if rec_slots
                         else (1, 1, 1, 1), dtype=np.uint32)
        copy_depth, copy_stencil = self._buffers_read(batch.commands)
        workers = max(1, min(J, numba.get_num_threads()))
        ex.run_jobs(
            J, workers, np.array(cmds, dtype=np.int64).reshape(-1, ex.CMD_WIDTH),
            np.array(mesh_rows, dtype=np.int64).reshape(-1, 4),
            cat(pos, (0, 4), np.float32), cat(tris, (0, 3), np.int32),
            np.array(colspans, dtype=np.int64).reshape(-1, 2), cat(cols, (1, 4), np.float32),
            np.ascontiguousarray(np.concatenate(mvps)), np.array(state_rows, np.int32).reshape(
                -1, len(self._state.pack())),
            np.array(rgbas, dtype=np.uint8), np.array(zvals, dtype=np.float32),
            cat(enables, (1,), np.uint8), self._depth, self._stencil, self._color,
            results, frags, cat(wimgs, (1, 1, 1), np.float32), wresults, copy_depth,
            copy_stencil,
        )
        return results, {slot: frags[:, k] for slot, k in rec_slots.items()}, wresults

    @staticmethod
    def _buffers_read(commands: list) -> tuple[bool, bool]:
        """Whether a batch's jobs may read the depth / stencil they start with: depth is
        not read when a full depth clear (no scissor) comes before any draw; stencil is
        read only by draws with the stencil test on, unless a full clear came first."""
        depth_set = stencil_set = False
        read_depth = read_stencil = False
        for cmd in commands:
            if cmd[0] == "clear":
                _, packed, _, depth, stencil = cmd
                full = packed[S_SCISSOR_ON] == 0
                depth_set |= full and depth is not None and packed[S_DEPTH_MASK] != 0
                stencil_set |= full and stencil is not None and packed[S_FRONT + ST_WMASK] == 0xFF
            elif cmd[0] == "draw":
                packed = cmd[5]
                read_depth |= not depth_set and packed[S_DEPTH_TEST] != 0
                read_stencil |= not stencil_set and packed[S_STENCIL_TEST] != 0
        return read_depth, read_stencil

    def read_color(self) -> np.ndarray:
        """Return the color buffer, (H, W, 4) uint8, row 0 = bottom (glReadPixels order)."""
        return self._color.copy()

    def read_depth(self) -> np.ndarray:
        """Return the depth buffer, (H, W) float32 window depth in [0, 1], row 0 = bottom."""
        return self._depth.copy()

    def read_stencil(self) -> np.ndarray:
        """Return the stencil buffer, (H, W) uint8, row 0 = bottom."""
        return self._stencil.copy()
