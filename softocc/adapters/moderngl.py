"""The moderngl backend: softocc's API on a real GL driver.

``ModernGLContext`` keeps every GL rule of ``BaseContext`` (so it raises the same errors as
the software backend) and turns each accepted command into GL calls:

- a framebuffer of RGBA8 color, DEPTH32F_STENCIL8 depth/stencil (attached with raw GL via
  PyOpenGL) and an R32F attachment that counts, with additive blending, the fragments that
  pass inside a ``record=True`` query (exact up to 2**24 fragments per pixel) or, for a
  weighted query, sums the weight image's texel at each passing fragment (an R32F texture
  read with texelFetch at gl_FragCoord), read back and reduced in float64;
- one vertex and index buffer per mesh; a program ``gl_Position = mvp * p`` (or clip-space
  pass-through when mvp is None) with a flat color uniform or a perspective-correct
  per-vertex color attribute;
- the packed state vector (``softocc.pipeline.state``) decoded per draw, issuing only the
  GL calls whose values changed since the last draw or clear;
- one GL query object per softocc query (GL_SAMPLES_PASSED, GL_ANY_SAMPLES_PASSED,
  GL_ANY_SAMPLES_PASSED_CONSERVATIVE; the last falls back to GL_ANY_SAMPLES_PASSED, a valid
  conservative answer, on a GL older than 4.3 without ARB_ES3_compatibility), read back
  only when a result is asked for; conditional render is glBeginConditionalRender with
  GL_QUERY_WAIT.  GL has one occlusion binding point per GL context, so when a batch runs,
  or another softocc context on the same GL context draws, while a query is active, the
  query is ended and continues in a new GL query ("segment"); its result is the sum of its
  segments, and a conditional render on such a query is decided on the CPU;
- batches replayed job by job: the framebuffer is saved into a scratch framebuffer by a
  blit and restored before every job and at the end; one GL query per job and begin.

Flat colors and clear colors are quantized to 8 bits exactly as the software backend does
(``to_unorm8``) and given to GL as k/255, which every GL stores as k; so flat-shaded color
buffers are comparable bit for bit.

With ``log_queries=True`` every draw inside a query runs inside its own GL_SAMPLES_PASSED
query that is read at once (the log needs each draw's count), and conditional render is
decided on the CPU from those counts: slower, synchronous, same results.

Headless by default: a standalone EGL context (``moderngl.create_context(standalone=True,
backend="egl")``).  ``device=`` (or env ``SOFTOCC_GL_DEVICE``) is the index into the EGL
devices that ``eglQueryDevicesEXT`` lists (glcontext's ``device_index``; glcontext's own
env ``GLCONTEXT_DEVICE_INDEX`` overrides it); ``gl_context=`` uses an existing moderngl
context instead, e.g. one shared by many softocc contexts.  The adapter binds its own
framebuffer and keeps a cache of the GL state it set: after your own GL calls on a shared
context, call ``invalidate_gl_state()``.  ``release()`` (or ``with``) frees the GL objects.

Parity: tests/adapters/test_moderngl_parity.py runs random command streams on both
backends and compares every query result and buffer bit for bit; its ``test_*_rule``
tests each pin one llvmpipe rule the software kernels must follow for that.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import weakref
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from ..pipeline.context import BaseContext, Query, to_unorm8
from ..pipeline.items import histogram
from ..pipeline.mesh import Mesh
from ..pipeline.state import (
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

if TYPE_CHECKING:
    from ..pipeline.batch import Batch

INSTALL_HINT = "pip install softocc[gl]"
DEVICE_ENV = "SOFTOCC_GL_DEVICE"

_VS = """#version 330
{uniform}
in vec4 p;
{cin}
void main() {{
    gl_Position = {pos};
    {cout}
}}
"""
_FS = """#version 330
{cin}
layout(location = 0) out vec4 frag_color;
layout(location = 1) out float frag_count;
void main() {{
    frag_color = {color};
    frag_count = {count};
}}
"""
_WEIGHT = "texelFetch(weights, ivec2(gl_FragCoord.xy), 0).r"


def _load_gl(force_egl: bool) -> tuple[Any, Any]:
    """Import moderngl and PyOpenGL's GL, or raise ImportError naming what is missing.

    ``force_egl``: PyOpenGL is not imported yet and will talk to an EGL context, so make
    PYOPENGL_PLATFORM default to "egl" (PyOpenGL picks its platform once, on import)."""
    missing = []
    try:
        import moderngl
    except ImportError as e:
        moderngl = None
        missing.append(f"moderngl ({e})")
    if force_egl and "OpenGL" not in sys.modules:
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        from OpenGL import GL
    except ImportError as e:
        GL = None
        missing.append(f"PyOpenGL ({e})")
    except Exception as e:  # noqa: BLE001 - PyOpenGL raises odd errors without a libGL
        GL = None
        missing.append(f"a loadable PyOpenGL platform ({type(e).__name__}: {e})")
    if missing:
        raise ImportError(
            "softocc's moderngl backend needs moderngl and PyOpenGL (" + INSTALL_HINT
            + "); missing: " + "; ".join(missing))
    return moderngl, GL


class _Program:
    """A compiled program and the uniform values last written to it."""

    __slots__ = ("prog", "mvp", "color", "last_mvp", "last_color")

    def __init__(self, prog: Any) -> None:
        self.prog = prog
        self.mvp = prog.get("mvp", None)
        self.color = prog.get("color", None)
        self.last_mvp: bytes | None = None
        self.last_color: bytes | None = None


class _Shared:
    """Per moderngl context: compiled programs and the adapter whose GL state is bound."""

    def __init__(self) -> None:
        self.programs: dict[tuple[bool, bool, bool], _Program] = {}
        self.user: weakref.ref | None = None


_SHARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class _QState:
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


class ModernGLContext(BaseContext):
    """softocc's GL context on a real GL driver through moderngl; see the module docstring.

    ``width``, ``height``: framebuffer size.  ``gl_context``: an existing moderngl context
    (default: a new headless EGL one).  ``device``: EGL device index for the new context
    (default env ``SOFTOCC_GL_DEVICE``, else the EGL default).  ``ctx.renderer`` is
    GL_RENDERER.  Buffers start as color (0, 0, 0, 0), depth 1.0, stencil 0.
    """

    backend = "moderngl"

    def __init__(self, width: int, height: int, log_queries: bool = False,
                 gl_context: Any = None, device: int | str | None = None) -> None:
        super().__init__(width, height, log_queries)
        self._released = True
        headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        mgl, GL = _load_gl(force_egl=gl_context is None or headless)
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
                self._mgl = mgl.create_context(**kwargs)
            except Exception as e:  # noqa: BLE001 - moderngl/glcontext raise plain Exception
                raise RuntimeError(
                    f"softocc's moderngl backend could not create a headless EGL context: {e}. "
                    f"It needs moderngl and PyOpenGL ({INSTALL_HINT}) and a working EGL/OpenGL "
                    "3.3 driver, e.g. Mesa llvmpipe (Debian/Ubuntu: apt install libegl1 "
                    "libgl1-mesa-dri)") from e
            self._own_context = True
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

    def _setup(self, GL: Any) -> None:  # noqa: N803 - the GL module
        """Check the GL context, make the framebuffers and clear them (after __init__'s
        context creation)."""
        self._mgl.mglo.__enter__()
        shared = _SHARED.get(self._mgl)
        if shared is None:
            shared = _SHARED[self._mgl] = _Shared()
        self._shared = shared
        info = self._mgl.info
        self.renderer: str = str(info.get("GL_RENDERER", "?"))
        self.gl_version: str = str(info.get("GL_VERSION", "?"))
        try:
            via_pyopengl = GL.glGetString(GL.GL_RENDERER)
        except Exception as e:  # noqa: BLE001 - PyOpenGL's errors differ per platform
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
        self._released = False
        self._bind()
        self._exec_clear_all()

    # ---- setup -------------------------------------------------------------------------
    def _make_framebuffers(self) -> None:
        GL, mgl, W, H = self._GL, self._mgl, self.width, self.height
        self._color_rb = mgl.renderbuffer((W, H), 4, dtype="f1")
        self._count_rb = mgl.renderbuffer((W, H), 1, dtype="f4")
        self._fbo = mgl.framebuffer(color_attachments=[self._color_rb, self._count_rb])
        self._save_color_rb = mgl.renderbuffer((W, H), 4, dtype="f1")
        self._save_fbo = mgl.framebuffer(color_attachments=[self._save_color_rb])
        self._ds_rbs = [int(x) for x in np.atleast_1d(GL.glGenRenderbuffers(2))]
        for fbo, rb in ((self._fbo, self._ds_rbs[0]), (self._save_fbo, self._ds_rbs[1])):
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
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

    def _program(self, mvp: bool, vcol: bool, weighted: bool) -> _Program:
        key = (mvp, vcol, weighted)
        prog = self._shared.programs.get(key)
        if prog is None:
            vs = _VS.format(uniform="uniform mat4 mvp;" if mvp else "",
                            pos="mvp * p" if mvp else "p",
                            cin="in vec4 c; out vec4 v_c;" if vcol else "",
                            cout="v_c = c;" if vcol else "")
            cin = "in vec4 v_c;" if vcol else "uniform vec4 color;"
            fs = _FS.format(cin=cin + ("\nuniform sampler2D weights;" if weighted else ""),
                            color="v_c" if vcol else "color",
                            count=_WEIGHT if weighted else "1.0")
            prog = self._shared.programs[key] = _Program(
                self._mgl.program(vertex_shader=vs, fragment_shader=fs))
        return prog

    # ---- GL context and state cache ----------------------------------------------------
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
        for cap in (GL.GL_DITHER, GL.GL_MULTISAMPLE, GL.GL_POLYGON_OFFSET_FILL,
                    GL.GL_DEPTH_CLAMP, GL.GL_RASTERIZER_DISCARD, GL.GL_SAMPLE_ALPHA_TO_COVERAGE,
                    GL.GL_PRIMITIVE_RESTART, GL.GL_FRAMEBUFFER_SRGB):
            GL.glDisable(cap)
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
        garbage, self._garbage = self._garbage, []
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

    def _qstate(self, q: Query) -> _QState:
        st = self._queries.get(q)
        if st is None:
            st = self._queries[q] = _QState(self._targets[q.target])
            weakref.finalize(q, self._forget_query, st)
        return st

    def _forget_query(self, st: _QState) -> None:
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

    # ---- drawing -----------------------------------------------------------------------
    def _draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
              vcol: np.ndarray | None, packed: np.ndarray) -> None:
        """Issue one draw under the packed state (no conditional/query bookkeeping)."""
        self._apply(packed)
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
        GL = self._GL
        self._apply(packed)
        bits = 0
        if rgba is not None:
            k = to_unorm8(rgba).astype(np.float32) / np.float32(255)
            GL.glClearColor(*(float(c) for c in k))
            bits |= GL.GL_COLOR_BUFFER_BIT
        if depth is not None:
            GL.glClearDepth(float(depth))
            bits |= GL.GL_DEPTH_BUFFER_BIT
        if stencil is not None:
            GL.glClearStencil(int(stencil) & 0xFF)
            bits |= GL.GL_STENCIL_BUFFER_BIT
        if not bits:
            return
        counting = self._counting and rgba is not None
        if counting:
            self._draw_buffers(False)  # a color clear must not touch the fragment counts
        GL.glClear(bits)
        if counting:
            self._draw_buffers(True)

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

    # ---- queries -----------------------------------------------------------------------
    def _begin_recording(self, weights: np.ndarray | None = None) -> None:
        """Clear attachment 1 and let it sum passing fragments: 1 each, or with ``weights``
        (H, W) float32 the image's value at the fragment's pixel."""
        GL = self._GL
        if weights is not None:
            if self._wtex is None:
                self._wtex = self._mgl.texture((self.width, self.height), 1, dtype="f4")
            self._wtex.write(weights.tobytes())
            self._wtex.use(0)
        self._weighting = weights is not None
        self._draw_buffers(True)
        self._scissor_off()
        with self._unconditional():
            GL.glClearBufferfv(GL.GL_COLOR, 1, np.zeros(4, dtype=np.float32))

    def _stop_recording(self) -> None:
        self._draw_buffers(False)
        self._weighting = False

    def _end_recording(self, st: _QState) -> None:
        """Copy the fragment counts into a pixel-pack buffer of ``st`` (read when asked)."""
        buf = self._mgl.buffer(reserve=self.width * self.height * 4)
        self._read_counts_into(buf, 0)
        st.rec.append(buf)
        self._stop_recording()

    def _read_counts_into(self, buf: Any, offset: int) -> None:
        GL = self._GL
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT1)
        GL.glBindBuffer(GL.GL_PIXEL_PACK_BUFFER, buf.glo)
        GL.glReadPixels(0, 0, self.width, self.height, GL.GL_RED, GL.GL_FLOAT,
                        ctypes.c_void_p(offset))
        GL.glBindBuffer(GL.GL_PIXEL_PACK_BUFFER, 0)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)

    def _exec_query(self, q: Query, begin: bool) -> None:
        self._enter()
        GL = self._GL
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
                GL.glBeginQuery(st.target, st.ids[0])
            if q.record or q.weights is not None:
                self._recording = q
                self._begin_recording(q.weights)
        else:
            if not self.log_queries:
                GL.glEndQuery(st.target)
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
            q._fragments = st.frags.astype(np.uint32)
        if q.weights is not None:
            q._wsum = st.wsum
        return st.count

    def _query_available(self, q: Query) -> bool:
        st = self._qstate(q)
        if st.count is not None or not st.ids:
            return True
        self._enter()
        return all(self._query_ready(i) for i in st.ids)

    # ---- batches -----------------------------------------------------------------------
    def batch(self, jobs: int) -> Batch:
        """Start a batch of ``jobs`` independent jobs; see ``softocc.pipeline.batch.Batch``."""
        from ..pipeline.batch import Batch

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
                frags = {k: images[k].astype(np.uint32) for k in images if slots[k].record}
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

    # ---- readback ----------------------------------------------------------------------
    def _read(self, fmt: int, gltype: int, dtype: type, shape: tuple) -> np.ndarray:
        self._enter()
        GL = self._GL
        out = np.empty(shape, dtype=dtype)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        GL.glReadPixels(0, 0, self.width, self.height, fmt, gltype, out)
        return out

    def read_color(self) -> np.ndarray:
        """Return the color buffer, (H, W, 4) uint8, row 0 = bottom (glReadPixels order)."""
        GL = self._GL
        return self._read(GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, np.uint8,
                          (self.height, self.width, 4))

    def read_depth(self) -> np.ndarray:
        """Return the depth buffer, (H, W) float32 window depth in [0, 1], row 0 = bottom."""
        GL = self._GL
        return self._read(GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, np.float32,
                          (self.height, self.width))

    def read_stencil(self) -> np.ndarray:
        """Return the stencil buffer, (H, W) uint8, row 0 = bottom."""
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
        """Free this context's GL objects (and the GL context if it made it); idempotent."""
        if self._released:
            return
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
            GL.glDeleteRenderbuffers(2, np.array(self._ds_rbs, dtype=np.uint32))
            for obj in (self._fbo, self._save_fbo, self._color_rb, self._count_rb,
                        self._save_color_rb, self._wtex):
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
