"""The packed state vector translated into GL calls, with the cache of the GL state set."""

from __future__ import annotations

import contextlib
import ctypes
import weakref
from collections.abc import Iterator

import numpy as np

from ...pipeline.context import to_unorm8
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
from .programs import fast_gl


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
        if self._shared.garbage:
            self._collect_orphans()

    def _track_resources(self) -> None:
        """Have this context's GL objects freed if it is collected without ``release()``:
        its GL context is shared (and lives on), so they would leak.  They go to the GL
        context's garbage, freed by the next softocc context that uses it."""
        resolve = [] if self._resolve_fbo is None else [self._resolve_fbo,
                                                        *self._resolve_rbs]
        self._resources = {"objs": [self._fbo, self._save_fbo, self._color_rb, self._count_rb,
                                    self._save_color_rb, *resolve],
                           "rbs": list(self._ds_rbs), "queries": [self._log_query],
                           "meshes": self._gl_meshes, "states": self._queries,
                           "garbage": self._garbage}
        self._orphan = weakref.finalize(self, _orphaned, self._shared, self._resources)

    def _collect_orphans(self) -> None:
        """Free the GL objects of collected contexts (``_track_resources``)."""
        GL = self._GL
        orphans, self._shared.garbage = self._shared.garbage, []
        for res in orphans:
            objs = list(res["objs"])
            ids = list(res["queries"])
            for rec in res["meshes"].values():
                objs += [vao for vao, _ in rec["vaos"].values()]
                objs += [rec[k] for k in ("vbo", "ibo", "cbo") if rec.get(k)]
            for st in list(res["states"].values()):
                ids += st.ids
                objs += st.rec
            for obj in res["garbage"]:
                if isinstance(obj, tuple):
                    ids.extend(obj[1])
                else:
                    objs.append(obj)
            for obj in objs:
                with contextlib.suppress(Exception):
                    obj.release()
            if ids:
                GL.glDeleteQueries(len(ids), np.array(ids, dtype=np.uint32))
            GL.glDeleteRenderbuffers(len(res["rbs"]), np.array(res["rbs"], dtype=np.uint32))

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
        self._fgl.glDrawBuffers(2, self._bufs_count if count else self._bufs_plain)
        self._counting = count

    def _apply(self, s: np.ndarray) -> None:
        """Set GL state to the packed vector ``s``, issuing only the calls that change it."""
        if s is self._last_packed:
            return
        calls, self._issued = self._transition(self._issued, s)
        for fn, args in calls:
            fn(*args)
        self._last_packed = s

    def _transition(self, old: list, s: np.ndarray | list) -> tuple[list[tuple], list]:
        """The GL calls ((function, args) pairs, in order) that take GL from the state
        ``old`` (a packed vector as a list; None where unknown) to the packed vector
        ``s``, and the state GL holds after them.  A batch computes these once for its
        whole command list instead of once per command per job (a scissor box of None,
        unknown, is always set)."""
        F = self._fgl
        new = list(s) if isinstance(s, list) else s.tolist()
        calls: list[tuple] = []
        if new[S_VP:S_VP + 4] != old[S_VP:S_VP + 4]:
            calls.append((F.glViewport, tuple(new[S_VP:S_VP + 4])))
        if new[S_SCISSOR_ON] != old[S_SCISSOR_ON]:
            calls.append((F.glEnable if new[S_SCISSOR_ON] else F.glDisable, (self._scissor,)))
        if new[S_SCISSOR_ON] and new[S_SC:S_SC + 4] != old[S_SC:S_SC + 4]:
            calls.append((F.glScissor, tuple(new[S_SC:S_SC + 4])))
        else:
            new[S_SC:S_SC + 4] = old[S_SC:S_SC + 4]  # the box GL holds is still the old one
        if new[S_COLOR_MASK] != old[S_COLOR_MASK]:
            m = new[S_COLOR_MASK]
            calls.append((F.glColorMaski, (0, *((m >> k) & 1 for k in range(4)))))
        if new[S_DEPTH_TEST] != old[S_DEPTH_TEST]:
            calls.append((F.glEnable if new[S_DEPTH_TEST] else F.glDisable, (self._depth_cap,)))
        if new[S_DEPTH_FUNC] != old[S_DEPTH_FUNC]:
            calls.append((F.glDepthFunc, (self._funcs[new[S_DEPTH_FUNC]],)))
        if new[S_DEPTH_MASK] != old[S_DEPTH_MASK]:
            calls.append((F.glDepthMask, (int(bool(new[S_DEPTH_MASK])),)))
        if new[S_STENCIL_TEST] != old[S_STENCIL_TEST]:
            calls.append((F.glEnable if new[S_STENCIL_TEST] else F.glDisable,
                          (self._stencil_cap,)))
        for face, b in self._faces:
            if new[b:b + 3] != old[b:b + 3]:
                calls.append((F.glStencilFuncSeparate, (face, self._funcs[new[b + ST_FUNC]],
                                                        new[b + ST_REF], new[b + ST_MASK])))
            if new[b + ST_WMASK] != old[b + ST_WMASK]:
                calls.append((F.glStencilMaskSeparate, (face, new[b + ST_WMASK])))
            if new[b + ST_SFAIL:b + ST_DPPASS + 1] != old[b + ST_SFAIL:b + ST_DPPASS + 1]:
                calls.append((F.glStencilOpSeparate, (face, self._ops[new[b + ST_SFAIL]],
                                                      self._ops[new[b + ST_DPFAIL]],
                                                      self._ops[new[b + ST_DPPASS]])))
        if new[S_CULL] != old[S_CULL]:
            if new[S_CULL] == 0:
                calls.append((F.glDisable, (self._cull_cap,)))
            else:
                if old[S_CULL] in (0, None):
                    calls.append((F.glEnable, (self._cull_cap,)))
                calls.append((F.glCullFace, (self._cull_modes[new[S_CULL]],)))
        if new[S_FRONT_FACE] != old[S_FRONT_FACE]:
            calls.append((F.glFrontFace, (self._cw if new[S_FRONT_FACE] else self._ccw,)))
        return calls, new

    def _clear_calls(self, rgba: np.ndarray | None, depth: float | None,
                     stencil: int | None, counting: bool) -> list[tuple]:
        """The GL calls of a glClear of the given buffers (under whatever state is set)
        while attachment 1 counts fragments or not (a color clear must not touch it)."""
        F, GL = self._fgl, self._GL
        calls: list[tuple] = []
        bits = 0
        if rgba is not None:
            k = to_unorm8(rgba).astype(np.float32) / np.float32(255)
            calls.append((F.glClearColor, tuple(ctypes.c_float(c) for c in k.tolist())))
            bits |= int(GL.GL_COLOR_BUFFER_BIT)
        if depth is not None:
            calls.append((F.glClearDepth, (ctypes.c_double(depth),)))
            bits |= int(GL.GL_DEPTH_BUFFER_BIT)
        if stencil is not None:
            calls.append((F.glClearStencil, (int(stencil) & 0xFF,)))
            bits |= int(GL.GL_STENCIL_BUFFER_BIT)
        if not bits:
            return []
        if counting and rgba is not None:
            return [*calls, (F.glDrawBuffers, (2, self._bufs_plain)), (F.glClear, (bits,)),
                    (F.glDrawBuffers, (2, self._bufs_count))]
        return [*calls, (F.glClear, (bits,))]

    def _scissor_off(self) -> None:
        """Disable the scissor test for an internal clear or blit (the cache follows)."""
        if self._issued[S_SCISSOR_ON] != 0:
            self._fgl.glDisable(self._scissor)
            self._issued[S_SCISSOR_ON] = 0
            self._last_packed = None

    def _gl_constants(self) -> None:
        """The GL enums the fast paths pass, as plain ints, and the draw-buffer lists."""
        GL = self._GL
        self._fgl = fast_gl()
        self._scissor, self._depth_cap = int(GL.GL_SCISSOR_TEST), int(GL.GL_DEPTH_TEST)
        self._stencil_cap, self._cull_cap = int(GL.GL_STENCIL_TEST), int(GL.GL_CULL_FACE)
        self._cw, self._ccw = int(GL.GL_CW), int(GL.GL_CCW)
        self._faces = ((int(GL.GL_FRONT), S_FRONT), (int(GL.GL_BACK), S_BACK))
        self._funcs = [int(f) for f in self._funcs]
        self._ops = [int(f) for f in self._ops]
        self._cull_modes = [int(f) for f in self._cull_modes]
        self._targets = {k: int(v) for k, v in self._targets.items()}
        self._bufs_plain = (ctypes.c_uint * 2)(int(GL.GL_COLOR_ATTACHMENT0), int(GL.GL_NONE))
        self._bufs_count = (ctypes.c_uint * 2)(int(GL.GL_COLOR_ATTACHMENT0),
                                               int(GL.GL_COLOR_ATTACHMENT1))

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


def _orphaned(shared: object, resources: dict) -> None:
    """A softocc context was collected without release(): queue its GL objects."""
    shared.garbage.append(resources)  # type: ignore[attr-defined]
