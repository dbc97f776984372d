"""``ModernGLContext``: setup, GL objects of meshes, drawing and clearing, readback."""

from __future__ import annotations

import contextlib
import ctypes
import os
import weakref
from typing import Any

import numpy as np

from ...pipeline.context import BaseContext, Query, to_unorm8
from ...pipeline.mesh import Mesh
from .programs import (
    DEVICE_ENV,
    FRAGMENT_SHADER,
    INSTALL_HINT,
    SHARED,
    VERTEX_SHADER,
    WEIGHT_TEXEL,
    Program,
    Shared,
    headless_context,
    load_gl,
)
from .queries import QueryObjects
from .replay import BatchReplay
from .state import StateCache


class ModernGLContext(StateCache, QueryObjects, BatchReplay, BaseContext):
    """softocc's GL context on a real GL driver through moderngl; see the module docstring.

    ``width``, ``height``: framebuffer size.  ``gl_context``: an existing moderngl context
    (default: the calling thread's headless EGL one, made at first use).  ``device``: EGL
    device index for it (default env ``SOFTOCC_GL_DEVICE``, else the EGL default).
    ``ctx.renderer`` is GL_RENDERER.  Buffers start as color (0, 0, 0, 0), depth 1.0,
    stencil 0.  ``samples`` > 1: multisampled renderbuffers of that many samples (a
    ValueError if the driver gives another count: llvmpipe has 4 only); reads resolve
    through a blit.
    """

    backend = "moderngl"

    def __init__(self, width: int, height: int, log_queries: bool = False,
                 gl_context: Any = None, device: int | str | None = None,
                 samples: int = 1) -> None:
        super().__init__(width, height, log_queries, samples)
        self._released = True
        headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        mgl, GL = load_gl(force_egl=gl_context is None or headless)
        self._GL = GL
        self._moderngl = mgl
        # The unwrapped entry point: PyOpenGL's wrapper costs ~4x the call itself.
        from OpenGL.raw.GL.VERSION.GL_3_3 import glGetQueryObjectui64v

        self._get_query = glGetQueryObjectui64v
        self._result = ctypes.c_uint64(0)
        self._result_ref = ctypes.byref(self._result)
        if gl_context is None:
            if device is None:
                device = os.environ.get(DEVICE_ENV) or None
            kwargs: dict[str, Any] = {"standalone": True, "backend": "egl", "require": 330}
            if device is not None:
                try:
                    kwargs["device_index"] = int(device)
                except (TypeError, ValueError):
                    raise ValueError(f"GL device must be an EGL device index, got {device!r}"
                                     ) from None
            try:
                self._mgl = headless_context(mgl, kwargs)
            except Exception as e:
                raise RuntimeError(
                    f"softocc's moderngl backend could not create a headless EGL context: {e}. "
                    f"It needs moderngl and PyOpenGL ({INSTALL_HINT}) and a working EGL/OpenGL "
                    "3.3 driver, e.g. Mesa llvmpipe (Debian/Ubuntu: apt install libegl1 "
                    "libgl1-mesa-dri)") from e
            self._own_context = False  # the thread's shared headless context (programs.py)
        else:
            if device is not None:
                raise ValueError("device= picks the EGL device of a new context; it cannot be "
                                 "combined with gl_context=")
            if not hasattr(gl_context, "mglo") or not hasattr(gl_context, "program"):
                raise ValueError(f"gl_context must be a moderngl.Context, got "
                                 f"{type(gl_context).__name__}")
            if gl_context.version_code < 330:
                raise RuntimeError(f"softocc's moderngl backend needs OpenGL 3.3, the given "
                                   f"context has {gl_context.version_code}")
            self._mgl = gl_context
            self._own_context = False
        try:
            self._setup(GL)
        except BaseException:
            if self._own_context:
                with contextlib.suppress(Exception):
                    self._mgl.release()
            raise

    def _setup(self, GL: Any) -> None:
        """Check the GL context, make the framebuffers and clear them (after __init__'s
        context creation)."""
        self._mgl.mglo.__enter__()
        shared = SHARED.get(self._mgl)
        if shared is None:
            shared = SHARED[self._mgl] = Shared()
        self._shared = shared
        info = self._mgl.info
        self.renderer: str = str(info.get("GL_RENDERER", "?"))
        self.gl_version: str = str(info.get("GL_VERSION", "?"))
        try:
            via_pyopengl = GL.glGetString(GL.GL_RENDERER)
        except Exception as e:
            via_pyopengl = None
            why = f"{type(e).__name__}: {e}"
        else:
            why = f"it reports {via_pyopengl!r}"
        if via_pyopengl is None or via_pyopengl.decode(errors="replace") != self.renderer:
            raise RuntimeError(
                "PyOpenGL does not talk to moderngl's context (" + why + "). Set "
                "PYOPENGL_PLATFORM=egl before anything imports OpenGL (or match PyOpenGL's "
                "platform to your context's)")
        exts = self._mgl.extensions
        v = self._mgl.version_code
        self._conservative = v >= 430 or "GL_ARB_ES3_compatibility" in exts
        self._targets = {
            "samples_passed": GL.GL_SAMPLES_PASSED,
            "any_samples_passed": GL.GL_ANY_SAMPLES_PASSED,
            "any_samples_passed_conservative": (GL.GL_ANY_SAMPLES_PASSED_CONSERVATIVE
                                                if self._conservative
                                                else GL.GL_ANY_SAMPLES_PASSED),
        }
        self._funcs = [GL.GL_NEVER, GL.GL_LESS, GL.GL_EQUAL, GL.GL_LEQUAL, GL.GL_GREATER,
                       GL.GL_NOTEQUAL, GL.GL_GEQUAL, GL.GL_ALWAYS]
        self._ops = [GL.GL_KEEP, GL.GL_ZERO, GL.GL_REPLACE, GL.GL_INCR, GL.GL_INCR_WRAP,
                     GL.GL_DECR, GL.GL_DECR_WRAP, GL.GL_INVERT]
        self._cull_modes = [0, GL.GL_BACK, GL.GL_FRONT, GL.GL_FRONT_AND_BACK]
        self._gl_constants()

        self._garbage: list[Any] = []  # GL objects of collected meshes/queries, freed later
        self._gl_meshes: dict[int, dict] = {}
        self._queries: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._recording: Query | None = None  # the query whose fragments attachment 1 sums
        self._weighting = False  # attachment 1 sums weights (the weighted program variant)
        self._wtex: Any = None  # the weight image texture, made at the first weighted query
        self._cond_mode: str | None = None  # None, "gl" (glBeginConditionalRender) or "cpu"
        self._cond_id = 0  # GL query object of the "gl" conditional render
        self._cond_pass: bool | None = None  # known outcome of the active condition
        self._log_query = 0  # the per-draw GL query of log mode
        self._parked_query = False  # GL query ended while another context used the GL
        self._parked_cond = False
        self._make_framebuffers()
        self._track_resources()
        self._released = False
        self._bind()
        self._exec_clear_all()

    # ---- setup -------------------------------------------------------------------------
    def _make_framebuffers(self) -> None:
        GL, mgl, W, H = self._GL, self._mgl, self.width, self.height
        n = self.samples if self.samples > 1 else 0
        self._color_rb = mgl.renderbuffer((W, H), 4, samples=n, dtype="f1")
        self._count_rb = mgl.renderbuffer((W, H), 1, samples=n, dtype="f4")
        self._fbo = mgl.framebuffer(color_attachments=[self._color_rb, self._count_rb])
        self._save_color_rb = mgl.renderbuffer((W, H), 4, samples=n, dtype="f1")
        self._save_fbo = mgl.framebuffer(color_attachments=[self._save_color_rb])
        # A multisampled framebuffer is read through a single-sample one, by blits: color
        # and counts resolved, depth and stencil sample 0 (GL_NEAREST).
        fbos = [(self._fbo, n), (self._save_fbo, n)]
        self._resolve_fbo = self._resolve_rbs = None
        if n:
            self._resolve_rbs = (mgl.renderbuffer((W, H), 4, dtype="f1"),
                                 mgl.renderbuffer((W, H), 1, dtype="f4"))
            self._resolve_fbo = mgl.framebuffer(color_attachments=list(self._resolve_rbs))
            fbos.append((self._resolve_fbo, 0))
        self._ds_rbs = [int(x) for x in np.atleast_1d(GL.glGenRenderbuffers(len(fbos)))]
        for (fbo, ns), rb in zip(fbos, self._ds_rbs, strict=True):
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
            if ns:
                GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, ns,
                                                    GL.GL_DEPTH32F_STENCIL8, W, H)
                got = int(GL.glGetRenderbufferParameteriv(GL.GL_RENDERBUFFER,
                                                          GL.GL_RENDERBUFFER_SAMPLES))
                if got != ns:
                    raise ValueError(f"{self.renderer} gives {got} samples where {ns} were "
                                     f"asked for (llvmpipe has 4 only)")
            else:
                GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH32F_STENCIL8, W, H)
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo.glo)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_STENCIL_ATTACHMENT,
                                         GL.GL_RENDERBUFFER, rb)
            status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
            if status != GL.GL_FRAMEBUFFER_COMPLETE:
                raise RuntimeError(f"GL framebuffer RGBA8 + DEPTH32F_STENCIL8 is incomplete "
                                   f"(status {int(status):#x}) on {self.renderer}")
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, 0)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo.glo)
        self._draw_buffers(False)
        self._log_query = int(np.atleast_1d(GL.glGenQueries(1))[0])

    def _program(self, mvp: bool, vcol: bool, weighted: bool) -> Program:
        key = (mvp, vcol, weighted)
        prog = self._shared.programs.get(key)
        if prog is None:
            vs = VERTEX_SHADER.format(uniform="uniform mat4 mvp;" if mvp else "",
                            pos="mvp * p" if mvp else "p",
                            cin="in vec4 c; out vec4 v_c;" if vcol else "",
                            cout="v_c = c;" if vcol else "")
            cin = "in vec4 v_c;" if vcol else "uniform vec4 color;"
            fs = FRAGMENT_SHADER.format(
                cin=cin + ("\nuniform sampler2D weights;" if weighted else ""),
                color="v_c" if vcol else "color", count=WEIGHT_TEXEL if weighted else "1.0")
            prog = self._shared.programs[key] = Program(
                self._mgl.program(vertex_shader=vs, fragment_shader=fs))
        return prog

    # ---- objects -----------------------------------------------------------------------
    def _adopt_mesh(self, mesh: Mesh) -> None:
        super()._adopt_mesh(mesh)
        self._enter()
        rec: dict[str, Any] = {"vaos": {}, "cbo": None}
        if mesh.n_triangles:
            rec["vbo"] = self._mgl.buffer(mesh.positions.tobytes())
            rec["ibo"] = self._mgl.buffer(mesh.triangles.astype(np.uint32).tobytes())
        self._gl_meshes[mesh.id] = rec
        weakref.finalize(mesh, self._forget_mesh, mesh.id)

    def _forget_mesh(self, key: int) -> None:
        rec = self._gl_meshes.pop(key, None)
        if rec is not None:
            self._garbage.extend(vao for vao, _ in rec["vaos"].values())
            self._garbage.extend(rec[k] for k in ("vbo", "ibo", "cbo") if rec.get(k))

    def _collect(self) -> None:
        garbage = self._garbage[:]
        self._garbage.clear()  # in place: the finalizer of _track_resources holds the list
        ids = []
        for obj in garbage:
            if isinstance(obj, tuple):
                ids.extend(obj[1])
            else:
                obj.release()
        if ids:
            self._GL.glDeleteQueries(len(ids), np.array(ids, dtype=np.uint32))

    def _vao(self, mesh: Mesh, has_mvp: bool, vcol: np.ndarray | None) -> tuple:
        """(vertex array, program record) for drawing ``mesh``; uploads ``vcol``."""
        rec = self._gl_meshes[mesh.id]
        key = (has_mvp, vcol is not None, self._weighting)
        entry = rec["vaos"].get(key)
        if entry is None:
            prog = self._program(*key)
            content = [(rec["vbo"], "4f", "p")]
            if vcol is not None:
                if rec["cbo"] is None:
                    rec["cbo"] = self._mgl.buffer(reserve=mesh.n_vertices * 16, dynamic=True)
                content.append((rec["cbo"], "4f", "c"))
            vao = self._mgl.vertex_array(prog.prog, content, index_buffer=rec["ibo"],
                                         index_element_size=4)
            entry = rec["vaos"][key] = (vao, prog)
        if vcol is not None:
            rec["cbo"].write(np.ascontiguousarray(vcol, dtype=np.float32).tobytes())
        return entry

    # ---- drawing -----------------------------------------------------------------------
    def _draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
              vcol: np.ndarray | None, packed: np.ndarray) -> None:
        """Issue one draw under the packed state (no conditional/query bookkeeping)."""
        self._apply(packed)
        self._draw_now(mesh, mvp, rgba, vcol)

    def _draw_now(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
                  vcol: np.ndarray | None) -> None:
        """Issue one draw under the GL state already set."""
        if not mesh.n_triangles:
            return
        vao, prog = self._vao(mesh, mvp is not None, vcol)
        if mvp is not None:
            m = mvp.tobytes(order="F")  # GLSL matrices are column-major
            if m != prog.last_mvp:
                prog.mvp.write(m)
                prog.last_mvp = m
        if vcol is None:
            k = rgba.tobytes()
            if k != prog.last_color:
                prog.color.value = tuple((to_unorm8(rgba).astype(np.float32)
                                          / np.float32(255)).tolist())
                prog.last_color = k
        vao.render(self._moderngl.TRIANGLES)

    def _clear(self, packed: np.ndarray, rgba: np.ndarray | None, depth: float | None,
               stencil: int | None) -> None:
        """glClear under the packed state (scissor, color mask, depth and stencil masks)."""
        self._apply(packed)
        for fn, args in self._clear_calls(rgba, depth, stencil, self._counting):
            fn(*args)

    def _exec_clear_all(self) -> None:
        GL = self._GL
        self._scissor_off()
        GL.glColorMaski(0, True, True, True, True)
        GL.glDepthMask(True)
        GL.glStencilMaskSeparate(GL.GL_FRONT_AND_BACK, 0xFF)
        GL.glClearColor(0.0, 0.0, 0.0, 0.0)
        GL.glClearDepth(1.0)
        GL.glClearStencil(0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT | GL.GL_STENCIL_BUFFER_BIT)
        self.invalidate_gl_state(rebind=False)

    def _discarded(self) -> bool:
        """Whether the active conditional render discards commands (reads its query)."""
        if self._cond_mode is None:
            return False
        if self._cond_pass is None:
            assert self._condition is not None
            self._cond_pass = self._query_count(self._condition) > 0
        return not self._cond_pass

    def _exec_draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
                   vcol: np.ndarray | None) -> None:
        self._enter()
        if self._cond_mode == "cpu" and self._discarded():
            return
        q = self._active
        packed = self._state.pack()
        if q is None:
            self._draw(mesh, mvp, rgba, vcol, packed)
            return
        if self.log_queries:
            GL = self._GL
            GL.glBeginQuery(GL.GL_SAMPLES_PASSED, self._log_query)
            self._draw(mesh, mvp, rgba, vcol, packed)
            GL.glEndQuery(GL.GL_SAMPLES_PASSED)
            passed = self._query_result(self._log_query)
            self._qstate(q).cpu_count += passed
            self._note_draw(mesh, passed)
            return
        self._draw(mesh, mvp, rgba, vcol, packed)
        if not self._discarded():
            self._note_draw(mesh, None)

    def _exec_clear(self, rgba: np.ndarray | None, depth: float | None,
                    stencil: int | None) -> None:
        self._enter()
        if self._cond_mode == "cpu" and self._discarded():
            return
        self._clear(self._state.pack(), rgba, depth, stencil)

    # ---- readback ----------------------------------------------------------------------
    def _read(self, fmt: int, gltype: int, dtype: type, shape: tuple) -> np.ndarray:
        self._enter()
        GL = self._GL
        out = np.empty(shape, dtype=dtype)
        resolved = self._resolve(fmt)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        GL.glReadPixels(0, 0, self.width, self.height, fmt, gltype, out)
        if resolved:
            GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo.glo)
        return out

    def _resolve(self, fmt: int, attachment: int = 0) -> bool:
        """On a multisampled framebuffer, blit what a read of ``fmt`` needs into the
        single-sample one and leave it bound for reading (color attachment
        ``attachment``: resolved by the driver's rule; depth and stencil: GL_NEAREST,
        sample 0); False (nothing done) on a single-sample one."""
        if self._resolve_fbo is None:
            return False
        GL = self._GL
        W, H = self.width, self.height
        if fmt == GL.GL_DEPTH_COMPONENT:
            bits = GL.GL_DEPTH_BUFFER_BIT
        elif fmt == GL.GL_STENCIL_INDEX:
            bits = GL.GL_STENCIL_BUFFER_BIT
        else:
            bits = GL.GL_COLOR_BUFFER_BIT
        # A blit is a rendering command: an active conditional render would discard it
        # (a query recorded inside one read nothing).  Suspended around it.
        cond = self._cond_mode == "gl"
        if cond:
            GL.glEndConditionalRender()
        with self._scissor_suspended():
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._fbo.glo)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._resolve_fbo.glo)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0 + attachment)
            GL.glDrawBuffer(GL.GL_COLOR_ATTACHMENT0 + attachment)
            GL.glBlitFramebuffer(0, 0, W, H, 0, 0, W, H, bits, GL.GL_NEAREST)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)  # the framebuffer's own read buffer
        if cond:
            GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._resolve_fbo.glo)
        return True

    @contextlib.contextmanager
    def _scissor_suspended(self) -> Any:
        """The scissor test off around a blit (glBlitFramebuffer honours it)."""
        GL = self._GL
        on = bool(GL.glIsEnabled(GL.GL_SCISSOR_TEST))
        if on:
            GL.glDisable(GL.GL_SCISSOR_TEST)
        try:
            yield
        finally:
            if on:
                GL.glEnable(GL.GL_SCISSOR_TEST)

    def read_color(self) -> np.ndarray:
        """Return the color buffer, (H, W, 4) uint8, row 0 = bottom (glReadPixels order);
        multisampled, resolved by a blit (the driver's rule)."""
        GL = self._GL
        return self._read(GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, np.uint8,
                          (self.height, self.width, 4))

    def read_depth(self) -> np.ndarray:
        """Return the depth buffer, (H, W) float32 window depth in [0, 1], row 0 = bottom;
        multisampled, sample 0 (a GL_NEAREST blit)."""
        GL = self._GL
        return self._read(GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, np.float32,
                          (self.height, self.width))

    def read_stencil(self) -> np.ndarray:
        """Return the stencil buffer, (H, W) uint8, row 0 = bottom; multisampled, sample 0."""
        GL = self._GL
        return self._read(GL.GL_STENCIL_INDEX, GL.GL_UNSIGNED_BYTE, np.uint8,
                          (self.height, self.width))

    # ---- lifetime ----------------------------------------------------------------------
    @property
    def conservative_target(self) -> str:
        """The GL target behind 'any_samples_passed_conservative' queries."""
        return ("GL_ANY_SAMPLES_PASSED_CONSERVATIVE" if self._conservative
                else "GL_ANY_SAMPLES_PASSED")

    def release(self) -> None:
        """Free this context's GL objects (a GL context it was given, or the thread's shared
        headless one, lives on); idempotent."""
        if self._released:
            return
        self._orphan.detach()
        with contextlib.suppress(Exception):
            self._enter()
            self._collect()
            GL = self._GL
            for rec in self._gl_meshes.values():
                vaos = [vao for vao, _ in rec["vaos"].values()]
                for obj in [*vaos, rec.get("vbo"), rec.get("ibo"), rec["cbo"]]:
                    if obj is not None:
                        obj.release()
            self._gl_meshes.clear()
            ids = [i for st in self._queries.values() for i in st.ids] + [self._log_query]
            GL.glDeleteQueries(len(ids), np.array(ids, dtype=np.uint32))
            for st in self._queries.values():
                for buf in st.rec:
                    buf.release()
            GL.glDeleteRenderbuffers(len(self._ds_rbs), np.array(self._ds_rbs,
                                                                 dtype=np.uint32))
            for obj in (self._fbo, self._save_fbo, self._color_rb, self._count_rb,
                        self._save_color_rb, self._wtex, self._resolve_fbo,
                        *(self._resolve_rbs or ())):
                if obj is not None:
                    obj.release()
            if self._shared.user is not None and self._shared.user() is self:
                self._shared.user = None
        self._released = True
        if self._own_context:
            with contextlib.suppress(Exception):
                self._mgl.release()

    def __enter__(self) -> ModernGLContext:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"ModernGLContext({self.width}x{self.height}, {self.renderer!r})"
