"""Batches on real GL: the framebuffer saved by a blit, the commands replayed job by job."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from ...pipeline.items import histogram

if TYPE_CHECKING:
    from ...pipeline.batch import Batch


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
        targets = [self._targets[q.target] for q in slots]
        counts = np.zeros((J, max(1, S)), dtype=np.int64)
        frame = self.width * self.height * 4
        with self._suspended():
            ids = (np.atleast_1d(GL.glGenQueries(J * S)).astype(np.int64).reshape(J, S)
                   if S else np.zeros((J, 0), np.int64))
            pbos = {k: self._mgl.buffer(reserve=J * frame) for k, q in enumerate(slots)
                    if q.record or q.weights is not None}
            self._scissor_off()
            self._blit(self._fbo, self._save_fbo)
            colors = [np.empty((J, self.height, self.width, 4), np.uint8)
                      for _ in batch.item_slots]
            try:
                for j in range(J):
                    if j:
                        self._scissor_off()
                        self._blit(self._save_fbo, self._fbo)
                    self._replay(batch.commands, j, ids[j], targets, pbos, frame, colors)
                self._scissor_off()
                self._blit(self._save_fbo, self._fbo)
                for j in range(J):
                    for k in range(S):
                        counts[j, k] = self._query_result(int(ids[j, k]))
                images = {k: np.frombuffer(buf.read(), dtype=np.float32)
                          .reshape(J, self.height, self.width) for k, buf in pbos.items()}
                # Multisampled, a resolved count is the mean over the pixel's samples.
                frags = {k: (images[k] if self.samples == 1 else np.rint(
                    images[k] * self.samples)).astype(np.uint32)
                    for k in images if slots[k].record}
                wsums = np.zeros(counts.shape, dtype=np.float64)
                for k in images:
                    if slots[k].weights is not None:
                        wsums[:, k] = images[k].astype(np.float64).sum(axis=(1, 2))
            finally:
                if ids.size:
                    GL.glDeleteQueries(ids.size, ids.astype(np.uint32).ravel())
                for buf in pbos.values():
                    buf.release()
        items = [histogram(c, h.weights) for c, h in zip(colors, batch.item_slots, strict=True)]
        return counts, frags, wsums, items

    def _replay(self, commands: list, j: int, ids: np.ndarray, targets: list, pbos: dict,
                frame: int, colors: list) -> None:
        """Issue job ``j`` of a batch's commands (its GL queries are ``ids`` per slot;
        items commands read the color buffer into ``colors[k][j]``)."""
        GL = self._GL
        for cmd in commands:
            kind = cmd[0]
            if kind == "items":
                colors[cmd[2]][j] = self.read_color()
            elif kind == "draw":
                _, mesh, mvp, rgba, vcol, packed, enabled = cmd
                if enabled is not None and not enabled[j]:
                    continue
                if mvp is not None and mvp.ndim == 3:
                    mvp = mvp[j]
                self._draw(mesh, mvp, rgba, vcol, packed)
            elif kind == "clear":
                _, packed, rgba, depth, stencil = cmd
                self._clear(packed, rgba, depth, stencil)
            elif kind == "begin":
                _, q, k = cmd
                GL.glBeginQuery(targets[k], int(ids[k]))
                if q.record or q.weights is not None:
                    w = q.weights
                    self._begin_recording(None if w is None else w[j] if w.ndim == 3 else w)
            elif kind == "end":
                _, q, k = cmd
                GL.glEndQuery(targets[k])
                if q.record or q.weights is not None:
                    self._read_counts_into(pbos[k], j * frame)
                    self._stop_recording()
            else:
                _, q, k = cmd
                if self._cond_mode == "gl":
                    GL.glEndConditionalRender()
                    self._cond_mode = None
                if q is not None:
                    self._cond_mode, self._cond_id = "gl", int(ids[k])
                    GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)
        if self._cond_mode == "gl":
            GL.glEndConditionalRender()
            self._cond_mode = None
