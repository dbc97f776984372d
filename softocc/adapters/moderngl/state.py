"""The packed state vector translated into GL calls, with the cache of the GL state set."""

from __future__ import annotations

import contextlib
import weakref
from collections.abc import Iterator

import numpy as np

from ...pipeline.state import (
    NSTATE,
    S_BACK,
    S_COLOR_MASK,
    S_CULL,
    S_DEPTH_FUNC,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_FRONT,
    S_FRONT_FACE,
    S_SC,
    S_SCISSOR_ON,
    S_STENCIL_TEST,
    S_VP,
    ST_DPFAIL,
    ST_DPPASS,
    ST_FUNC,
    ST_MASK,
    ST_REF,
    ST_SFAIL,
    ST_WMASK,
)


class StateCache:
    """ModernGLContext's GL context binding and GL state cache (a mixin)."""

    def _enter(self) -> None:
        """Make this context's GL context current, its framebuffer bound, its cache valid."""
        if self._released:
            raise RuntimeError("this ModernGLContext has been released")
        self._mgl.mglo.__enter__()
        user = self._shared.user
        if user is None or user() is not self:
            other = None if user is None else user()
            if other is not None:
                other._park()
            self._bind()
            self._unpark()
        if self._garbage:
            self._collect()

    def _park(self) -> None:
        """Another context takes the shared GL context: end this one's GL query (it goes
        on in a new segment) and conditional render, which GL keeps per GL context."""
        GL = self._GL
        if self._active is not None and not self.log_queries and not self._parked_query:
            GL.glEndQuery(self._qstate(self._active).target)
            self._parked_query = True
        if self._cond_mode == "gl" and not self._parked_cond:
            GL.glEndConditionalRender()
            self._parked_cond = True

    def _unpark(self) -> None:
        GL = self._GL
        if self._parked_query:
            self._parked_query = False
            if self._active is not None:
                st = self._qstate(self._active)
                st.ids.append(self._new_query_id())
                GL.glBeginQuery(st.target, st.ids[-1])
        if self._parked_cond:
            self._parked_cond = False
            if self._cond_mode == "gl":
                GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)

    def _bind(self) -> None:
        GL = self._GL
        self._shared.user = weakref.ref(self)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo.glo)
        GL.glBindBuffer(GL.GL_PIXEL_PACK_BUFFER, 0)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glDisable(GL.GL_BLEND)
        GL.glEnablei(GL.GL_BLEND, 1)
        GL.glBlendFunc(GL.GL_ONE, GL.GL_ONE)
        GL.glBlendEquation(GL.GL_FUNC_ADD)
        GL.glColorMaski(1, True, True, True, True)
        for cap in (GL.GL_DITHER, GL.GL_POLYGON_OFFSET_FILL,
                    GL.GL_DEPTH_CLAMP, GL.GL_RASTERIZER_DISCARD, GL.GL_SAMPLE_ALPHA_TO_COVERAGE,
                    GL.GL_PRIMITIVE_RESTART, GL.GL_FRAMEBUFFER_SRGB, GL.GL_SAMPLE_MASK,
                    GL.GL_SAMPLE_SHADING):
            GL.glDisable(cap)
        # GL_MULTISAMPLE on for a multisampled framebuffer (per-sample coverage), off for
        # a single-sample one (where it changes nothing).
        (GL.glEnable if self.samples > 1 else GL.glDisable)(GL.GL_MULTISAMPLE)
        GL.glPolygonMode(GL.GL_FRONT_AND_BACK, GL.GL_FILL)
        GL.glDepthRange(0.0, 1.0)
        self._draw_buffers(self._recording is not None)
        if self._weighting:
            self._wtex.use(0)  # texture bindings belong to the GL context, not to us
        self.invalidate_gl_state(rebind=False)

    def invalidate_gl_state(self, rebind: bool = True) -> None:
        """Forget the cached GL state, so the next command sets everything again; call it
        after making your own GL calls on a shared ``gl_context``.  ``rebind`` also makes
        the next command re-bind this context's framebuffer."""
        self._issued: list[int | None] = [None] * NSTATE
        self._last_packed: np.ndarray | None = None
        if rebind:
            self._shared.user = None

    def _draw_buffers(self, count: bool) -> None:
        GL = self._GL
        bufs = [GL.GL_COLOR_ATTACHMENT0, GL.GL_COLOR_ATTACHMENT1 if count else GL.GL_NONE]
        GL.glDrawBuffers(2, bufs)
        self._counting = count

    def _apply(self, s: np.ndarray) -> None:
        """Set GL state to the packed vector ``s``, issuing only the calls that change it."""
        if s is self._last_packed:
            return
        GL = self._GL
        new = s.tolist()
        old = self._issued
        if new[S_VP:S_VP + 4] != old[S_VP:S_VP + 4]:
            GL.glViewport(*new[S_VP:S_VP + 4])
        if new[S_SCISSOR_ON] != old[S_SCISSOR_ON]:
            (GL.glEnable if new[S_SCISSOR_ON] else GL.glDisable)(GL.GL_SCISSOR_TEST)
        if new[S_SCISSOR_ON] and new[S_SC:S_SC + 4] != old[S_SC:S_SC + 4]:
            GL.glScissor(*new[S_SC:S_SC + 4])
        else:
            new[S_SC:S_SC + 4] = old[S_SC:S_SC + 4]  # the box GL holds is still the old one
        if new[S_COLOR_MASK] != old[S_COLOR_MASK]:
            m = new[S_COLOR_MASK]
            GL.glColorMaski(0, *(bool((m >> k) & 1) for k in range(4)))
        if new[S_DEPTH_TEST] != old[S_DEPTH_TEST]:
            (GL.glEnable if new[S_DEPTH_TEST] else GL.glDisable)(GL.GL_DEPTH_TEST)
        if new[S_DEPTH_FUNC] != old[S_DEPTH_FUNC]:
            GL.glDepthFunc(self._funcs[new[S_DEPTH_FUNC]])
        if new[S_DEPTH_MASK] != old[S_DEPTH_MASK]:
            GL.glDepthMask(bool(new[S_DEPTH_MASK]))
        if new[S_STENCIL_TEST] != old[S_STENCIL_TEST]:
            (GL.glEnable if new[S_STENCIL_TEST] else GL.glDisable)(GL.GL_STENCIL_TEST)
        for face, b in ((GL.GL_FRONT, S_FRONT), (GL.GL_BACK, S_BACK)):
            if new[b:b + 3] != old[b:b + 3]:
                GL.glStencilFuncSeparate(face, self._funcs[new[b + ST_FUNC]], new[b + ST_REF],
                                         new[b + ST_MASK])
            if new[b + ST_WMASK] != old[b + ST_WMASK]:
                GL.glStencilMaskSeparate(face, new[b + ST_WMASK])
            if new[b + ST_SFAIL:b + ST_DPPASS + 1] != old[b + ST_SFAIL:b + ST_DPPASS + 1]:
                GL.glStencilOpSeparate(face, self._ops[new[b + ST_SFAIL]],
                                       self._ops[new[b + ST_DPFAIL]],
                                       self._ops[new[b + ST_DPPASS]])
        if new[S_CULL] != old[S_CULL]:
            if new[S_CULL] == 0:
                GL.glDisable(GL.GL_CULL_FACE)
            else:
                if old[S_CULL] in (0, None):
                    GL.glEnable(GL.GL_CULL_FACE)
                GL.glCullFace(self._cull_modes[new[S_CULL]])
        if new[S_FRONT_FACE] != old[S_FRONT_FACE]:
            GL.glFrontFace(GL.GL_CW if new[S_FRONT_FACE] else GL.GL_CCW)
        self._issued = new
        self._last_packed = s

    def _scissor_off(self) -> None:
        """Disable the scissor test for an internal clear or blit (the cache follows)."""
        if self._issued[S_SCISSOR_ON] != 0:
            self._GL.glDisable(self._GL.GL_SCISSOR_TEST)
            self._issued[S_SCISSOR_ON] = 0
            self._last_packed = None

    @contextlib.contextmanager
    def _unconditional(self) -> Iterator[None]:
        """Suspend a GL conditional render around an internal clear, blit or readback."""
        GL = self._GL
        on = self._cond_mode == "gl"
        if on:
            GL.glEndConditionalRender()
        try:
            yield
        finally:
            if on:
                GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)
