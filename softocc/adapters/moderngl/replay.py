"""Batches on real GL: the command list compiled once into GL calls, replayed job by job.

A batch's jobs differ only in their per-job matrices, enables and weights, so everything
else is worked out once per batch, not once per command per job (which had cost ~10x the
driver's own work on llvmpipe): the GL state transitions between consecutive commands
(and from the last command back to the first, for the next job), the clears' calls, each
draw's vertex array, program and matrices (uploaded only when they change), which GL
queries can count anything at all (a query none of whose draws a job enables counts 0 and
issues nothing), and whether a job needs the framebuffer restored before it.  A job
starts from the context's framebuffer, so after one job has changed a buffer the next
must see it restored: by a blit from a saved copy, unless every buffer any job writes is
wholly cleared before anything reads it (the per-vertex queries' depth clear), when only
the context's framebuffer is saved before the batch and restored after it.  Query results
are read once, after the last job (llvmpipe then rasterizes every job in one flush).
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from ...pipeline.context import to_unorm8
from ...pipeline.items import histogram
from ...pipeline.state import (
    S_COLOR_MASK,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_FRONT,
    S_SCISSOR_ON,
    S_STENCIL_TEST,
    ST_WMASK,
)

if TYPE_CHECKING:
    from ...pipeline.batch import Batch

# Steps of a compiled job (the first field of each step tuple).
CALLS, DRAW, SLOW_DRAW, BEGIN, END, ITEMS, CONDITION = range(7)


def restore_needs(commands: list) -> tuple[bool, bool]:
    """(whether any command may write the color, depth or stencil buffer; whether a job
    can see what an earlier job wrote): the second is False when every buffer that is
    written is first touched, in the command list, by a clear of the whole buffer (no
    scissor, full write mask, no conditional render), so each job overwrites it before
    reading it.  Conservative: a draw with depth or stencil testing on reads that buffer,
    a draw with any color channel on writes color, an items command reads it."""
    written = {"color": False, "depth": False, "stencil": False}
    first: dict[str, bool] = {}  # buffer -> its first access is a whole clear
    cond = False

    def touch(buf: str, write: bool, whole: bool = False) -> None:
        written[buf] |= write
        first.setdefault(buf, whole)

    for cmd in commands:
        kind = cmd[0]
        if kind == "condition":
            cond = cmd[1] is not None
        elif kind == "items":
            touch("color", False)
        elif kind == "clear":
            _, s, rgba, depth, stencil = cmd
            whole = not s[S_SCISSOR_ON] and not cond
            if rgba is not None and s[S_COLOR_MASK]:
                touch("color", True, whole and s[S_COLOR_MASK] == 0xF)
            if depth is not None and s[S_DEPTH_MASK]:
                touch("depth", True, whole)
            if stencil is not None and s[S_FRONT + ST_WMASK] & 0xFF:
                touch("stencil", True, whole and s[S_FRONT + ST_WMASK] & 0xFF == 0xFF)
        elif kind == "draw" and cmd[1].n_triangles:
            s = cmd[5]
            if s[S_COLOR_MASK]:
                touch("color", True)
            if s[S_DEPTH_TEST]:
                touch("depth", bool(s[S_DEPTH_MASK]))
            if s[S_STENCIL_TEST]:
                touch("stencil", True)
    writes = any(written.values())
    return writes, any(w and not first.get(b, False) for b, w in written.items())


def live_slots(batch: Any) -> np.ndarray:
    """(J, slots) bool: the GL queries a batch must issue.  A plain (not recording, not
    weighted) query that no conditional render reads counts 0 in every job that enables
    none of the draws between its begin and its end, with no GL query at all."""
    J, S = batch.jobs, len(batch.slots)
    live = np.ones((J, S), dtype=bool)
    conditions = {cmd[2] for cmd in batch.commands if cmd[0] == "condition" and cmd[1]}
    inside: dict[int, np.ndarray] = {}  # open slot -> jobs that draw in it so far
    for cmd in batch.commands:
        kind = cmd[0]
        if kind == "begin":
            q, k = cmd[1], cmd[2]
            if not (q.record or q.weights is not None or k in conditions):
                inside[k] = np.zeros(J, dtype=bool)
        elif kind == "end" and cmd[2] in inside:
            live[:, cmd[2]] = inside.pop(cmd[2])
        elif kind == "draw" and cmd[1].n_triangles:
            for on in inside.values():
                on |= True if cmd[6] is None else cmd[6]
    return live


class BatchReplay:
    """ModernGLContext's batches (a mixin)."""

    def batch(self, jobs: int) -> Batch:
        """Start a batch of ``jobs`` independent jobs; see ``softocc.pipeline.batch.Batch``."""
        from ...pipeline.batch import Batch

        return Batch(self, jobs)

    def _blit(self, src: Any, dst: Any) -> None:
        GL = self._GL
        W, H = self.width, self.height
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, src.glo)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, dst.glo)
        GL.glBlitFramebuffer(0, 0, W, H, 0, 0, W, H, GL.GL_COLOR_BUFFER_BIT
                             | GL.GL_DEPTH_BUFFER_BIT | GL.GL_STENCIL_BUFFER_BIT, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo.glo)

    @contextlib.contextmanager
    def _suspended(self) -> Iterator[None]:
        """Pause this context's active query, recording and conditional render around a
        batch (which needs the binding point); the query continues in a new segment."""
        GL = self._GL
        q = self._active
        st = self._qstate(q) if q is not None else None
        if st is not None and not self.log_queries:
            GL.glEndQuery(st.target)
        if self._recording is not None:
            self._end_recording(self._qstate(self._recording))
        cond = self._cond_mode, self._cond_id
        if self._cond_mode == "gl":
            GL.glEndConditionalRender()
        self._cond_mode = None
        try:
            yield
        finally:
            self._cond_mode, self._cond_id = cond
            if self._cond_mode == "gl":
                GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)
            if st is not None and not self.log_queries:
                st.ids.append(self._new_query_id())
                GL.glBeginQuery(st.target, st.ids[-1])
            if self._recording is not None:
                self._begin_recording(self._recording.weights)

    def _run_batch(self, batch: Any) -> tuple[np.ndarray, dict, np.ndarray, list]:
        """Replay a batch's commands once per job on a copy of the framebuffer; returns
        (counts (J, slots) int64, {slot: (J, H, W) uint32 fragments}, weighted sums (J,
        slots) float64, one ItemHistogram per items command), one slot per begin.  For the
        any-samples targets a count is 0 or 1.  An items command reads the RGBA8 color
        attachment back (glReadPixels), reduced in numpy as the compiled pass reduces it.
        The framebuffer is unchanged."""
        self._enter()
        GL = self._GL
        J = batch.jobs
        slots = list(batch.slots)
        S = len(slots)
        counts = np.zeros((J, max(1, S)), dtype=np.int64)
        frame = self.width * self.height * 4
        writes, per_job = restore_needs(batch.commands)
        with self._suspended():
            live = live_slots(batch)
            n = int(live.sum())
            ids = np.zeros((J, S), dtype=np.int64)
            if n:
                ids[live] = np.atleast_1d(GL.glGenQueries(n)).astype(np.int64)
            pbos = {k: self._mgl.buffer(reserve=J * frame) for k, q in enumerate(slots)
                    if q.record or q.weights is not None}
            if writes:
                self._scissor_off()
                self._blit(self._fbo, self._save_fbo)
            colors = [np.empty((J, self.height, self.width, 4), np.uint8)
                      for _ in batch.item_slots]
            try:
                id_rows = ids.tolist()
                first, end = self._compile(batch, self._issued, False, live)
                rest = first
                if J > 1:
                    rest, end = self._compile(batch, end, per_job, live)
                self._issued, self._last_packed = end, None
                for j in range(J):
                    self._run_job(first if j == 0 else rest, j, id_rows[j], pbos, frame,
                                  colors)
                if writes:
                    self._scissor_off()
                    self._blit(self._save_fbo, self._fbo)
                get, res = self._fgl.glGetQueryObjectui64v, ctypes.c_uint64(0)
                where, done = ctypes.addressof(res), int(GL.GL_QUERY_RESULT)
                for j, k in zip(*np.nonzero(live), strict=True):
                    get(id_rows[j][k], done, where)
                    counts[j, k] = res.value
                images = {k: np.frombuffer(buf.read(), dtype=np.float32)
                          .reshape(J, self.height, self.width) for k, buf in pbos.items()}
                frags = {k: images[k].astype(np.uint32) for k in images if slots[k].record}
                wsums = np.zeros(counts.shape, dtype=np.float64)
                for k in images:
                    if slots[k].weights is not None:
                        wsums[:, k] = images[k].astype(np.float64).sum(axis=(1, 2))
            finally:
                if n:
                    GL.glDeleteQueries(n, ids[live].astype(np.uint32))
                for buf in pbos.values():
                    buf.release()
                for prog in self._shared.programs.values():
                    prog.last_mvp = None  # drops the batch's matrices (uploaded again)
        items = [histogram(c, h.weights) for c, h in zip(colors, batch.item_slots, strict=True)]
        return counts, frags, wsums, items

    def _compile(self, batch: Any, start: list, restore: bool,
                 live: np.ndarray) -> tuple[list[tuple], list]:
        """One job's steps for the batch's commands, GL's state being ``start`` before
        them (and the framebuffer restored first when ``restore``); returns (steps, the
        state after them).  The state a draw's step sets is set in every job, enabled or
        not, so every job's sequence of calls, and the state after it, is the same."""
        J = batch.jobs
        cur = list(start)
        steps: list[tuple] = []
        F = self._fgl
        wait = int(self._GL.GL_QUERY_WAIT)
        triangles = int(self._moderngl.TRIANGLES)
        mats: dict[int, list[bytes]] = {}  # id of a (J, 4, 4) mvp -> per job column bytes
        weighting = counting = False

        def scissor_off() -> None:
            if cur[S_SCISSOR_ON] != 0:
                steps.append((CALLS, [(F.glDisable, (self._scissor,))]))
                cur[S_SCISSOR_ON] = 0

        def to(packed: np.ndarray) -> None:
            nonlocal cur
            calls, cur = self._transition(cur, packed)
            if calls:
                steps.append((CALLS, calls))

        if restore:
            scissor_off()
            steps.append((CALLS, [(self._blit, (self._save_fbo, self._fbo))]))
        for cmd in batch.commands:
            kind = cmd[0]
            if kind == "draw":
                _, mesh, mvp, rgba, vcol, packed, enabled = cmd
                to(packed)
                if not mesh.n_triangles:
                    continue
                on = None if enabled is None else enabled.tolist()
                per_job = mvp is not None and mvp.ndim == 3
                if vcol is not None:
                    steps.append((SLOW_DRAW, on, mesh, mvp, per_job, rgba, vcol))
                    continue
                self._weighting = weighting
                vao, prog = self._vao(mesh, mvp is not None, None)
                if per_job:
                    cols = mats.get(id(mvp))
                    if cols is None:
                        # GLSL matrices are column-major: one bytes object per job.
                        big = np.ascontiguousarray(mvp.transpose(0, 2, 1)).tobytes()
                        cols = mats[id(mvp)] = [big[64 * i:64 * i + 64] for i in range(J)]
                else:
                    cols = None if mvp is None else mvp.tobytes(order="F")
                value = tuple((to_unorm8(rgba).astype(np.float32) / np.float32(255)).tolist())
                steps.append((DRAW, on, vao.mglo.render, prog, per_job, cols, rgba.tobytes(),
                              value, triangles))
            elif kind == "clear":
                _, packed, rgba, depth, stencil = cmd
                to(packed)
                calls = self._clear_calls(rgba, depth, stencil, counting)
                if calls:
                    steps.append((CALLS, calls))
            elif kind == "begin":
                _, q, k = cmd
                recording = q.record or q.weights is not None
                if recording:
                    scissor_off()  # the recording's clear of attachment 1
                    weighting, counting = q.weights is not None, True
                steps.append((BEGIN, k, int(self._targets[q.target]), live[:, k].tolist(),
                              recording, q.weights))
            elif kind == "end":
                _, q, k = cmd
                recording = q.record or q.weights is not None
                if recording:
                    weighting = counting = False
                steps.append((END, k, int(self._targets[q.target]), live[:, k].tolist(),
                              recording))
            elif kind == "items":
                steps.append((ITEMS, cmd[2]))
            else:
                steps.append((CONDITION, cmd[2], wait))
        self._weighting = False
        return steps, cur

    def _run_job(self, steps: list[tuple], j: int, ids: list, pbos: dict, frame: int,
                 colors: list) -> None:
        """Issue job ``j``'s compiled steps (``ids``: its GL query per slot)."""
        F = self._fgl
        for step in steps:
            kind = step[0]
            if kind == CALLS:
                for fn, args in step[1]:
                    fn(*args)
            elif kind == DRAW:
                _, on, render, prog, per_job, cols, color, value, mode = step
                if on is not None and not on[j]:
                    continue
                if cols is not None:
                    m = cols[j] if per_job else cols
                    if m is not prog.last_mvp:
                        prog.mvp.write(m)
                        prog.last_mvp = m
                if color != prog.last_color:
                    prog.color.value = value
                    prog.last_color = color
                render(mode, -1, 0, -1)
            elif kind == BEGIN:
                _, k, target, live, recording, weights = step
                if not live[j]:
                    continue
                F.glBeginQuery(target, ids[k])
                if recording:
                    w = None if weights is None else weights[j] if weights.ndim == 3 else weights
                    self._begin_recording(w, scissor=False)
            elif kind == END:
                _, k, target, live, recording = step
                if not live[j]:
                    continue
                F.glEndQuery(target)
                if recording:
                    self._read_counts_into(pbos[k], j * frame)
                    self._stop_recording()
            elif kind == SLOW_DRAW:
                _, on, mesh, mvp, per_job, rgba, vcol = step
                if on is not None and not on[j]:
                    continue
                self._draw_now(mesh, mvp[j] if per_job else mvp, rgba, vcol)
            elif kind == ITEMS:
                colors[step[1]][j] = self.read_color()
            else:
                _, k, wait = step
                if self._cond_mode == "gl":
                    F.glEndConditionalRender()
                    self._cond_mode = None
                if k is not None:
                    self._cond_mode, self._cond_id = "gl", ids[k]
                    F.glBeginConditionalRender(ids[k], wait)
        if self._cond_mode == "gl":
            F.glEndConditionalRender()
            self._cond_mode = None
