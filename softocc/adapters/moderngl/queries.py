"""GL query objects for softocc queries: segments, recording into the count attachment,
conditional render."""

from __future__ import annotations

import ctypes
import weakref
from typing import Any

import numpy as np

from ...pipeline.context import Query


class QState:
    """The GL side of one softocc query."""

    __slots__ = ("target", "ids", "cpu_count", "rec", "count", "frags", "wsum")

    def __init__(self, target: int) -> None:
        self.target = target
        self.ids: list[int] = []  # GL query objects ("segments"); the result is their sum
        self.cpu_count = 0  # counts already read (log mode)
        self.rec: list[Any] = []  # pixel-pack buffers of recorded counts, summed
        self.count: int | None = None
        self.frags: np.ndarray | None = None
        self.wsum: float | None = None


class QueryObjects:
    """ModernGLContext's GL queries, recording and conditional render (a mixin)."""

    def _qstate(self, q: Query) -> QState:
        st = self._queries.get(q)
        if st is None:
            st = self._queries[q] = QState(self._targets[q.target])
            weakref.finalize(q, self._forget_query, st)
        return st

    def _forget_query(self, st: QState) -> None:
        if st.ids:
            self._garbage.append(("queries", list(st.ids)))
        self._garbage.extend(st.rec)

    def _new_query_id(self) -> int:
        return int(np.atleast_1d(self._GL.glGenQueries(1))[0])

    def _query_result(self, qid: int) -> int:
        self._get_query(qid, self._GL.GL_QUERY_RESULT, self._result_ref)
        return int(self._result.value)

    def _query_ready(self, qid: int) -> bool:
        self._get_query(qid, self._GL.GL_QUERY_RESULT_AVAILABLE, self._result_ref)
        return bool(self._result.value)

    def _begin_recording(self, weights: np.ndarray | None = None,
                         scissor: bool = True) -> None:
        """Clear attachment 1 and let it sum passing fragments: 1 each, or with ``weights``
        (H, W) float32 the image's value at the fragment's pixel.  ``scissor=False``: the
        caller has turned the scissor test off already (a compiled batch)."""
        GL = self._GL
        if weights is not None:
            if self._wtex is None:
                self._wtex = self._mgl.texture((self.width, self.height), 1, dtype="f4")
                self._resources["objs"].append(self._wtex)
            self._wtex.write(weights.tobytes())
            self._wtex.use(0)
        self._weighting = weights is not None
        self._draw_buffers(True)
        if scissor:
            self._scissor_off()
        with self._unconditional():
            GL.glClearBufferfv(GL.GL_COLOR, 1, np.zeros(4, dtype=np.float32))

    def _stop_recording(self) -> None:
        self._draw_buffers(False)
        self._weighting = False

    def _end_recording(self, st: QState) -> None:
        """Copy the fragment counts into a pixel-pack buffer of ``st`` (read when asked)."""
        buf = self._mgl.buffer(reserve=self.width * self.height * 4)
        self._read_counts_into(buf, 0)
        st.rec.append(buf)
        self._stop_recording()

    def _read_counts_into(self, buf: Any, offset: int) -> None:
        GL = self._GL
        # Multisampled: the counts resolved (each pixel's mean over its samples).
        resolved = self._resolve(GL.GL_RED, 1)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT1)
        GL.glBindBuffer(GL.GL_PIXEL_PACK_BUFFER, buf.glo)
        GL.glReadPixels(0, 0, self.width, self.height, GL.GL_RED, GL.GL_FLOAT,
                        ctypes.c_void_p(offset))
        GL.glBindBuffer(GL.GL_PIXEL_PACK_BUFFER, 0)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        if resolved:
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo.glo)

    def _exec_query(self, q: Query, begin: bool) -> None:
        self._enter()
        st = self._qstate(q)
        if begin:
            st.count = None
            st.frags = None
            st.wsum = None
            st.cpu_count = 0
            self._garbage.extend(st.rec)
            st.rec = []
            if self.log_queries:
                if st.ids:
                    self._garbage.append(("queries", st.ids))
                st.ids = []
            else:
                if not st.ids:
                    st.ids = [self._new_query_id()]
                elif len(st.ids) > 1:
                    self._garbage.append(("queries", st.ids[1:]))
                    st.ids = st.ids[:1]
                self._fgl.glBeginQuery(st.target, st.ids[0])
            if q.record or q.weights is not None:
                self._recording = q
                self._begin_recording(q.weights)
        else:
            if not self.log_queries:
                self._fgl.glEndQuery(st.target)
            if q.record or q.weights is not None:
                self._end_recording(st)
                self._recording = None

    def _exec_condition(self, q: Query | None) -> None:
        self._enter()
        GL = self._GL
        if q is None:
            if self._cond_mode == "gl":
                GL.glEndConditionalRender()
            self._cond_mode = None
            self._cond_pass = None
            return
        st = self._qstate(q)
        self._cond_pass = None
        if len(st.ids) == 1 and not self.log_queries:
            self._cond_mode = "gl"
            self._cond_id = st.ids[0]
            GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)
        else:
            # The result is a sum of several GL queries (or of log-mode reads): decide here.
            self._cond_mode = "cpu"

    def _query_count(self, q: Query) -> Any:
        st = self._qstate(q)
        if st.count is None:
            self._enter()
            st.count = st.cpu_count + sum(self._query_result(i) for i in st.ids)
        if (q.record or q.weights is not None) and st.frags is None:
            self._enter()
            total = np.zeros(self.width * self.height, dtype=np.float64)
            for buf in st.rec:
                total += np.frombuffer(buf.read(), dtype=np.float32)
            st.frags = total.reshape(self.height, self.width)
            st.wsum = float(total.sum())
        if q.record:
            # Multisampled, a pixel's resolved count is the mean over its samples.
            q._fragments = (st.frags if self.samples == 1
                            else np.rint(st.frags * self.samples)).astype(np.uint32)
        if q.weights is not None:
            q._wsum = st.wsum
        return st.count

    def _query_available(self, q: Query) -> bool:
        st = self._qstate(q)
        if st.count is not None or not st.ids:
            return True
        self._enter()
        return all(self._query_ready(i) for i in st.ids)
