"""The software backend: each command runs at once in the compiled pipeline."""

from __future__ import annotations

from math import isfinite

import numba
import numpy as np

from ..raster import abi
from ..raster import draw as _rd
from ..raster.abi import (
    FB_H,
    FB_HAS_MVP,
    FB_INTERP,
    FB_REC_ON,
    FB_RECORD,
    FB_RGBA,
    FB_SAMPLES,
    FB_VCOL,
    FB_VCOL_N,
    FB_W,
    FB_W_ON,
    FB_WEIGHTS,
    FB_WS_N,
    NFB,
    S_COLOR_MASK,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_FRONT,
    S_SCISSOR_ON,
    S_STENCIL_TEST,
    ST_WMASK,
    WHICH_COLOR,
    WHICH_DEPTH,
    WHICH_STENCIL,
)
from ..raster.draw import (
    clear_buffers,
    clear_depth_bound,
    draw_bound,
    draw_parallel,
    workspace,
)
from .batch import FormFactorWeights
from .context import _CLEAR_DEPTH, BaseContext, Query, to_unorm8
from .items import from_lists
from .mesh import _LAST_FINITE, HIGH_BYTES, TOP_BYTES, Mesh, as_rgba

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
    compiles or loads the kernel, and then rebinds the module global ``name`` (through
    which the commands call it) to the kernel's entry point: later calls go straight
    there, with no Python frame in between.
    """

    __slots__ = ("disp", "name")

    def __init__(self, disp, name: str) -> None:
        self.disp = disp
        self.name = name

    def __call__(self, *args):
        out = self.disp(*args)
        sig = tuple(self.disp.typeof_pyval(a) for a in args)
        cres = self.disp.overloads.get(sig)
        if cres is not None:
            globals()[self.name] = cres.entry_point
        return out


# Clear depths (float32-exact Python floats, or None) -> np.float32.
_F32: dict = {}
# Called as module globals: the _Kernel until the first call, then the entry point.
_draw_bound = _Kernel(draw_bound, "_draw_bound")
_clear_depth = _Kernel(clear_depth_bound, "_clear_depth")
_clear = _Kernel(clear_buffers, "_clear")
_draw_parallel = _Kernel(draw_parallel, "_draw_parallel")


def _parallel_threads() -> int:
    """Threads for a parallel draw: numba's thread count rounded down to a power of two,
    at most raster.draw.PAR_SLOTS."""
    n = min(numba.get_num_threads(), _rd.PAR_SLOTS)
    return 1 << (n.bit_length() - 1)

# draw()'s default color, and what it becomes: RGBA float32 and RGBA8.
_WHITE = (1, 1, 1, 1)
_WHITE_RGBA = as_rgba(_WHITE)
_WHITE_U8 = to_unorm8(_WHITE_RGBA)
_MAT_F32 = np.dtype(np.float32)
_SHAPE44 = (4, 4)


class SoftContext(BaseContext):
    """A GL context emulated in software: float32 depth (DEPTH32F), 8-bit stencil, RGBA8.

    Buffers start as color (0, 0, 0, 0), depth 1.0, stencil 0.  ``samples`` (1, 2, 4 or
    8) per pixel: a multisampled framebuffer keeps depth, stencil and color per sample
    (``samples`` planes of H rows), and queries count passing samples (see
    docs/rasterization.md).
    """

    backend = "soft"
    _query_end_hook = False  # _exec_query works at begin only
    _counts_ready = True  # a query's count is q._count as soon as it ends

    def __init__(self, width: int, height: int, log_queries: bool = False,
                 samples: int = 1) -> None:
        super().__init__(width, height, log_queries, samples)
        rows = self.height * self.samples  # sample s in rows s H .. (s + 1) H - 1
        self._depth = np.ones((rows, self.width), dtype=np.float32)
        self._stencil = np.zeros((rows, self.width), dtype=np.uint8)
        self._color = np.zeros((rows, self.width, 4), dtype=np.uint8)
        self._ws = workspace(64, self.height)  # grown to the largest mesh drawn
        self._ws_n = 64
        self._bind()

    def _bind(self) -> None:
        """The address vector of draw_bound (raster.draw.FB_DEPTH) for the common draw (an
        mvp, the flat color, no record, no weights): this context's buffers, workspace,
        the placeholders.  The arrays are kept in ``_fb_keep``: alive, and never replaced
        without binding again."""
        keep = (self._depth, self._stencil, self._color, *self._ws, _NO_COLORS, _WHITE_U8,
                _NO_RECORD, _NO_WEIGHTS)
        fb = np.zeros(NFB, dtype=np.int64)
        fb[:FB_H] = [a.ctypes.data for a in keep[:FB_H]]
        fb[FB_H], fb[FB_W], fb[FB_WS_N] = self.height, self.width, self._ws_n
        fb[FB_SAMPLES] = self.samples
        fb[FB_HAS_MVP] = 1
        fb[FB_VCOL], fb[FB_VCOL_N] = _NO_COLORS.ctypes.data, 1
        fb[FB_RGBA] = _WHITE_U8.ctypes.data
        fb[FB_RECORD] = _NO_RECORD.ctypes.data
        fb[FB_WEIGHTS] = _NO_WEIGHTS.ctypes.data
        self._fb = fb
        self._fb_keep = keep

    def batch(self, jobs: int):
        """Start a batch of ``jobs`` independent jobs; see ``softocc.pipeline.batch.Batch``."""
        from .batch import Batch

        return Batch(self, jobs)

    def _discarded(self) -> bool:
        q = self._condition
        return q is not None and q._count == 0

    def draw(self, mesh: Mesh, mvp: object = None, color: object = _WHITE,
             colors: object = None) -> None:
        """Draw ``mesh``'s triangles: clip = mvp @ [x, y, z, 1] (positions are clip
        coordinates when ``mvp`` is None); flat ``color`` RGBA or per-vertex ``colors``
        (N, 3|4), interpolated perspective-correctly.  Counts into the active query."""
        # The per-query hot path, checked inline: a mesh of this context, the default
        # color, no vertex colors and a float32 (4, 4) C-contiguous matrix whose bits are
        # those of the last matrix found finite (or that is finite).  Anything else takes
        # BaseContext.draw, which validates (and raises) as every backend does.
        if (color is _WHITE and colors is None and type(mesh) is Mesh and mesh._owner is self
                and type(mvp) is np.ndarray and mvp.dtype is _MAT_F32
                and mvp.shape == _SHAPE44 and mvp.flags.c_contiguous):
            bits = mvp.tobytes()
            if (bits == _LAST_FINITE[0]
                    or len(bits[HIGH_BYTES].translate(None, TOP_BYTES)) == 16
                    or isfinite(sum(mvp.ravel().tolist()))):
                _LAST_FINITE[0] = bits
                # self._raster(mesh, mvp, _WHITE_U8, None), inline for the common cases.
                if self._condition is None and self._ws_n >= mesh._nv and not mesh._big:
                    q = self._active
                    packed = self._state._packed
                    if packed is None:
                        packed = self._state.pack()
                    if q is None:
                        _draw_bound(mesh._soa, mesh.triangles, mvp, packed, self._fb)
                        return
                    if not (q.record or self.log_queries) and q.weights is None:
                        q._count += _draw_bound(mesh._soa, mesh.triangles, mvp, packed,
                                                self._fb)[0]
                        q.draws += 1
                        return
                self._raster(mesh, mvp, _WHITE_U8, None)
                return
        BaseContext.draw(self, mesh, mvp, color, colors)

    def _exec_draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
                   vcol: np.ndarray | None) -> None:
        self._raster(mesh, mvp, to_unorm8(rgba), vcol)

    def _raster(self, mesh: Mesh, mvp: np.ndarray | None, rgba8: np.ndarray,
                vcol: np.ndarray | None) -> None:
        cond = self._condition
        if cond is not None and cond._count == 0:
            return
        q = self._active
        pos = mesh._soa
        if self._ws_n < mesh._nv:
            self._ws = workspace(mesh._nv, self.height)
            self._ws_n = mesh._nv
            self._bind()
        st = self._state
        packed = st._packed
        if packed is None:
            packed = st.pack()
        # draw_bound's arguments beyond the common draw's, in a copy of the bound vector
        # (the arrays named stay alive in this frame for the call).
        fb = self._fb.copy()
        fb[FB_HAS_MVP] = mvp is not None
        rgba8 = np.ascontiguousarray(rgba8, dtype=np.uint8)
        fb[FB_RGBA] = rgba8.ctypes.data
        if vcol is not None:
            vcol = np.ascontiguousarray(vcol, dtype=np.float32)
            fb[FB_INTERP], fb[FB_VCOL], fb[FB_VCOL_N] = 1, vcol.ctypes.data, len(vcol)
        mvp = _NO_MVP if mvp is None else mvp
        weighted = q is not None and q.weights is not None
        threads = _parallel_threads() if mesh._big and not weighted else 1
        if q is None:
            if threads > 1:
                _draw_parallel(pos, mesh.triangles, mvp, packed, fb, threads)
            else:
                _draw_bound(pos, mesh.triangles, mvp, packed, fb)
            return
        rec = q.record
        record = weights = None
        if rec:
            record = q._fragments
            fb[FB_REC_ON], fb[FB_RECORD] = 1, record.ctypes.data
        if weighted:
            weights = np.ascontiguousarray(q.weights, dtype=np.float32)
            fb[FB_W_ON], fb[FB_WEIGHTS] = 1, weights.ctypes.data
        if threads > 1:
            passed = _draw_parallel(pos, mesh.triangles, mvp, packed, fb, threads)
            wsum = 0.0
        else:
            passed, wsum = _draw_bound(pos, mesh.triangles, mvp, packed, fb)
        del record, weights, rgba8, vcol  # alive until here
        q._count += passed
        if weighted:
            # A sample's weight is its pixel's divided by the samples (exact: a power of 2).
            q._wsum += wsum if self.samples == 1 else wsum / self.samples
        if self.log_queries:
            self._note_draw(mesh, int(passed))
        else:
            q.draws += 1

    def clear(self, color: object = None, depth: float | None = None,
              stencil: int | None = None) -> None:
        """glClear of the buffers given (all three, to (0,0,0,0), 1.0 and 0, when none is
        given), honouring the scissor box, color mask, depth mask and stencil write mask."""
        # The per-query hot path: a depth-only clear to a float already validated (and
        # converted) once; anything else takes BaseContext.clear, which validates.
        if color is None and stencil is None and type(depth) is float:
            z = _F32.get(_CLEAR_DEPTH.get(depth))
            if z is not None:
                cond = self._condition
                state = self._state
                if (cond is not None and cond._count == 0) or not state.depth_mask:
                    return
                if state.scissor is None:
                    # What clear_buffers does here: every pixel, the value as given (Mesa's
                    # quad path, with its rounding, is taken only for scissored clears or
                    # stencil clears under a partial write mask).
                    _clear_depth(self._fb, z)
                    return
        BaseContext.clear(self, color, depth, stencil)

    def _exec_clear(self, rgba: np.ndarray | None, depth: float | None,
                    stencil: int | None) -> None:
        cond = self._condition
        if cond is not None and cond._count == 0:
            return
        state = self._state
        which = ((WHICH_COLOR if rgba is not None else 0)
                 | (WHICH_DEPTH if depth is not None and state.depth_mask else 0)
                 | (WHICH_STENCIL if stencil is not None else 0))
        if which:
            z = _F32.get(depth)
            if z is None:
                z = np.float32(depth or 0.0)
                if depth and len(_F32) < 4096:  # not zeros: -0.0 == 0.0 as keys
                    _F32[depth] = z
            packed = state._packed
            if packed is None:
                packed = state.pack()
            _clear(packed, which, _NO_RGBA if rgba is None else to_unorm8(rgba), z,
                   stencil or 0, self._depth, self._stencil, self._color)

    def _begin_query(self, q: Query) -> None:
        # BaseContext._begin_query and _exec_query in one call when nothing is wrong;
        # BaseContext's raises the GL errors otherwise.
        if (q._owner is not self or self._active is not None or q.status == "active"
                or self._condition is q):
            BaseContext._begin_query(self, q)
            return
        q.status = "active"
        q.draws = 0
        q._log_draws = []
        self._active = q
        q._count = 0
        q._wsum = 0.0
        if q.record:
            q._fragments = np.zeros((self.height, self.width), dtype=np.uint32)

    def _end_query(self, q: Query) -> None:
        # BaseContext._end_query when q is the active query and nothing is logged (this
        # backend has no end hook); BaseContext's raises the GL errors otherwise.
        if self._active is q and not self.log_queries:
            self._active = None
            q.status = "ended"
            return
        BaseContext._end_query(self, q)

    def _exec_query(self, q: Query, begin: bool) -> None:
        if begin:
            q._count = 0
            q._wsum = 0.0
            if q.record:
                q._fragments = np.zeros((self.height, self.width), dtype=np.uint32)

    def _exec_condition(self, q: Query | None) -> None:
        pass

    def _run_batch(self, batch) -> tuple[np.ndarray, dict, np.ndarray]:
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
        wimgs, nw, wbase = [], 0, {}
        cmds = []

        def state_index(packed: np.ndarray) -> int:
            key = id(packed)
            if key not in states:
                states[key] = len(state_rows)
                state_rows.append(packed)
            return states[key]

        def add_weights(weights: np.ndarray) -> tuple[int, int]:
            # Commands sharing one weight array (both of a job's light queries) share one
            # copy of it; returns its base and stride.
            nonlocal nw
            if id(weights) not in wbase:
                w = weights if weights.ndim == 3 else weights[None]
                wbase[id(weights)] = nw
                wimgs.append(w)
                nw += w.shape[0]
            return wbase[id(weights)], int(weights.ndim == 3)

        forms, nf, fbase = [], 0, {}

        def add_form(ff: FormFactorWeights) -> int:
            # Queries sharing one FormFactorWeights share its rows (and the executor
            # computes each job's weights once for them).
            nonlocal nf
            if id(ff) not in fbase:
                fbase[id(ff)] = nf
                forms.append(ff.table())
                nf += J
            return fbase[id(ff)]

        for cmd in batch.commands:
            kind = cmd[0]
            row = [0] * abi.CMD_WIDTH
            if kind == "draw":
                _, mesh, mvp, rgba, vcol, packed, enabled = cmd
                if mesh.id not in meshes:
                    meshes[mesh.id] = len(mesh_rows)
                    mesh_rows.append((nv, nv + mesh.n_vertices, nt, nt + mesh.n_triangles))
                    pos.append(mesh._soa.ravel())
                    tris.append(mesh.triangles)
                    nv += mesh.n_vertices
                    nt += mesh.n_triangles
                row[abi.CMD_OP] = abi.OP_DRAW
                row[abi.DRAW_MESH] = meshes[mesh.id]
                row[abi.DRAW_STATE] = state_index(packed)
                if mvp is not None:
                    m = mvp if mvp.ndim == 3 else mvp[None]
                    row[abi.DRAW_MVP], row[abi.DRAW_MVP_STRIDE] = nm, int(mvp.ndim == 3)
                    row[abi.DRAW_HAS_MVP] = 1
                    mvps.append(m)
                    nm += m.shape[0]
                row[abi.DRAW_RGBA] = len(rgbas)
                rgbas.append(to_unorm8(rgba))
                row[abi.DRAW_COLORS] = -1
                if vcol is not None:
                    row[abi.DRAW_COLORS] = len(colspans)
                    colspans.append((nc, nc + vcol.shape[0]))
                    cols.append(vcol)
                    nc += vcol.shape[0]
                row[abi.DRAW_ENABLE] = -1
                if enabled is not None:
                    row[abi.DRAW_ENABLE] = ne
                    enables.append(enabled.astype(np.uint8))
                    ne += J
            elif kind == "clear":
                _, packed, rgba, depth, stencil = cmd
                row[abi.CMD_OP] = abi.OP_CLEAR
                row[abi.CLEAR_STATE] = state_index(packed)
                row[abi.CLEAR_WHICH] = (
                    (WHICH_COLOR if rgba is not None else 0)
                    | (WHICH_DEPTH if depth is not None and packed[S_DEPTH_MASK] else 0)
                    | (WHICH_STENCIL if stencil is not None else 0))
                row[abi.CLEAR_RGBA] = len(rgbas)
                rgbas.append(_NO_RGBA if rgba is None else to_unorm8(rgba))
                row[abi.CLEAR_DEPTH_VALUE] = len(zvals)
                zvals.append(np.float32(depth or 0.0))
                row[abi.CLEAR_STENCIL_VALUE] = stencil or 0
            elif kind in ("begin", "end"):
                _, q, slot = cmd
                if kind == "begin":
                    row[abi.CMD_OP], row[abi.BEGIN_SLOT] = abi.OP_BEGIN, slot
                    row[abi.BEGIN_RECORD] = row[abi.BEGIN_WEIGHTS] = row[abi.BEGIN_FORM] = -1
                    if q.record:
                        row[abi.BEGIN_RECORD] = rec_slots.setdefault(slot, len(rec_slots))
                    if isinstance(q.weights, FormFactorWeights):
                        row[abi.BEGIN_FORM] = add_form(q.weights)
                    elif q.weights is not None:
                        row[abi.BEGIN_WEIGHTS], row[abi.BEGIN_WEIGHT_STRIDE] = add_weights(
                            q.weights)
                else:
                    row[abi.CMD_OP], row[abi.END_SLOT] = abi.OP_END, slot
            elif kind == "items":
                _, h, k = cmd
                row[abi.CMD_OP], row[abi.ITEMS_SLOT] = abi.OP_ITEMS, k
                row[abi.ITEMS_WEIGHTS], row[abi.ITEMS_WEIGHT_STRIDE] = -1, 0
                if h.weights is not None:
                    row[abi.ITEMS_WEIGHTS], row[abi.ITEMS_WEIGHT_STRIDE] = add_weights(h.weights)
            else:
                _, q, slot = cmd
                if q is None:
                    row[abi.CMD_OP] = abi.OP_COND_END
                else:
                    row[abi.CMD_OP], row[abi.COND_SLOT] = abi.OP_COND_BEGIN, slot
            cmds.append(row)

        def cat(parts: list, shape: tuple, dtype: type) -> np.ndarray:
            return np.ascontiguousarray(np.concatenate(parts)) if parts else np.zeros(shape, dtype)

        results = np.zeros((J, max(1, len(batch.slots))), dtype=np.int64)
        wresults = np.zeros(results.shape, dtype=np.float64)
        frags = np.zeros((J, len(rec_slots), self.height, self.width) if rec_slots
                         else (1, 1, 1, 1), dtype=np.uint32)
        copy_depth, copy_stencil, copy_color = self._buffers_read(batch.commands)
        K = len(batch.item_slots)
        cap = self.height * self.width
        item_ids = np.zeros((J, K, cap) if K else (1, 1, 1), dtype=np.int32)
        item_sums = np.zeros(item_ids.shape)
        item_n = np.zeros((J, max(K, 1)), dtype=np.int64)
        workers = max(1, min(J, numba.get_num_threads()))
        cull_stats = np.zeros((workers, ex.NCOUNTERS), dtype=np.int64)
        ex.run_jobs(
            J, workers, np.array(cmds, dtype=np.int64).reshape(-1, abi.CMD_WIDTH),
            np.array(mesh_rows, dtype=np.int64).reshape(-1, abi.MESH_WIDTH),
            cat(pos, (0,), np.float32), cat(tris, (0, 3), np.int32),
            np.array(colspans, dtype=np.int64).reshape(-1, 2), cat(cols, (1, 4), np.float32),
            np.ascontiguousarray(np.concatenate(mvps)), np.array(state_rows, np.int32).reshape(
                -1, len(self._state.pack())),
            np.array(rgbas, dtype=np.uint8), np.array(zvals, dtype=np.float32),
            cat(enables, (1,), np.uint8), self._depth, self._stencil, self._color,
            results, frags, (wimgs[0] if len(wimgs) == 1 and wimgs[0].flags.writeable
                             else cat(wimgs, (1, 1, 1), np.float32)), wresults, copy_depth,
            copy_stencil, copy_color, item_ids, item_sums, item_n, bool(batch.cull),
            cull_stats, cat(forms, (1, 8), np.float64), self.samples,
        )
        batch.draw_stats = dict(zip(ex.COUNTER_NAMES, cull_stats.sum(axis=0).tolist(),
                                    strict=True))
        items = [from_lists(item_ids[:, k], item_sums[:, k], item_n[:, k]) for k in range(K)]
        if self.samples > 1:
            wresults /= self.samples  # a sample's weight: its pixel's / N (exact)
        return results, {slot: frags[:, k] for slot, k in rec_slots.items()}, wresults, items

    @staticmethod
    def _buffers_read(commands: list) -> tuple[bool, bool, bool]:
        """Whether a batch's jobs may read the depth / stencil / color they start with:
        depth is not read when a full depth clear (no scissor) comes before any draw;
        stencil is read only by draws with the stencil test on, unless a full clear came
        first; color only by an items command, unless a full clear of every channel came
        first."""
        depth_set = stencil_set = color_set = False
        read_depth = read_stencil = read_color = False
        for cmd in commands:
            if cmd[0] == "items":
                read_color |= not color_set
            elif cmd[0] == "clear":
                _, packed, rgba, depth, stencil = cmd
                full = packed[S_SCISSOR_ON] == 0
                depth_set |= full and depth is not None and packed[S_DEPTH_MASK] != 0
                stencil_set |= full and stencil is not None and packed[S_FRONT + ST_WMASK] == 0xFF
                color_set |= full and rgba is not None and packed[S_COLOR_MASK] == 15
            elif cmd[0] == "draw":
                packed = cmd[5]
                read_depth |= not depth_set and packed[S_DEPTH_TEST] != 0
                read_stencil |= not stencil_set and packed[S_STENCIL_TEST] != 0
        return read_depth, read_stencil, read_color

    def read_color(self) -> np.ndarray:
        """Return the color buffer, (H, W, 4) uint8, row 0 = bottom (glReadPixels order);
        multisampled, resolved as llvmpipe's glBlitFramebuffer resolves it
        (``resolve_color``)."""
        if self.samples == 1:
            return self._color.copy()
        return resolve_color(self._color.reshape(self.samples, self.height, self.width, 4))

    def read_depth(self) -> np.ndarray:
        """Return the depth buffer, (H, W) float32 window depth in [0, 1], row 0 = bottom;
        multisampled, sample 0's (what a depth blit to a single-sample buffer gives)."""
        return self._depth[:self.height].copy()

    def read_stencil(self) -> np.ndarray:
        """Return the stencil buffer, (H, W) uint8, row 0 = bottom; multisampled, sample
        0's (what a stencil blit gives)."""
        return self._stencil[:self.height].copy()

    def read_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return every sample of the buffers, unresolved: (depth (N, H, W) float32,
        stencil (N, H, W) uint8, color (N, H, W, 4) uint8), sample s at index s (its
        position: ``softocc.sample_positions(N)[s]``)."""
        n, h, w = self.samples, self.height, self.width
        return (self._depth.reshape(n, h, w).copy(), self._stencil.reshape(n, h, w).copy(),
                self._color.reshape(n, h, w, 4).copy())


def resolve_color(samples: np.ndarray) -> np.ndarray:
    """Resolve (N, H, W, 4) uint8 samples to (H, W, 4) uint8 as Mesa's llvmpipe resolves a
    multisampled RGBA8 buffer in glBlitFramebuffer (measured bit for bit): each sample to
    float32 as v * float32(1/255), summed in sample order in float32, times 1/N, then
    stored as round-half-even(float32(m * 255)).  Not round-half-up of the mean: a mean
    ending in .5 rounds either way, as the float32 sum falls."""
    f32 = np.float32
    f = samples.astype(f32) * f32(1.0 / 255.0)
    acc = f[0]
    for s in range(1, samples.shape[0]):
        acc = acc + f[s]
    m = acc * f32(1.0 / samples.shape[0])
    return np.rint(np.clip(m, f32(0), f32(1)) * f32(255.0)).astype(np.uint8)
