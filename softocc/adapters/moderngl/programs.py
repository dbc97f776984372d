"""Loading moderngl and PyOpenGL, and the shader programs shared per GL context."""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import weakref
from typing import Any

INSTALL_HINT = "pip install softocc[gl]"
DEVICE_ENV = "SOFTOCC_GL_DEVICE"

VERTEX_SHADER = """#version 330
{uniform}
in vec4 p;
{cin}
void main() {{
    gl_Position = {pos};
    {cout}
}}
"""
FRAGMENT_SHADER = """#version 330
{cin}
layout(location = 0) out vec4 frag_color;
layout(location = 1) out float frag_count;
void main() {{
    frag_color = {color};
    frag_count = {count};
}}
"""
WEIGHT_TEXEL = "texelFetch(weights, ivec2(gl_FragCoord.xy), 0).r"


def load_gl(force_egl: bool) -> tuple[Any, Any]:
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
    except Exception as e:
        GL = None
        missing.append(f"a loadable PyOpenGL platform ({type(e).__name__}: {e})")
    if missing:
        raise ImportError(
            "softocc's moderngl backend needs moderngl and PyOpenGL (" + INSTALL_HINT
            + "); missing: " + "; ".join(missing))
    return moderngl, GL


class Program:
    """A compiled program and the uniform values last written to it."""

    __slots__ = ("prog", "mvp", "color", "last_mvp", "last_color")

    def __init__(self, prog: Any) -> None:
        self.prog = prog
        self.mvp = prog.get("mvp", None)
        self.color = prog.get("color", None)
        self.last_mvp: bytes | None = None
        self.last_color: bytes | None = None


class Shared:
    """Per moderngl context: compiled programs, the adapter whose GL state is bound, and
    the GL objects of adapters collected without ``release()`` (freed by the next one)."""

    def __init__(self) -> None:
        self.programs: dict[tuple[bool, bool, bool], Program] = {}
        self.user: weakref.ref | None = None
        self.garbage: list[dict] = []


_HEADLESS = threading.local()


def headless_context(mgl: Any, kwargs: dict) -> Any:
    """The calling thread's headless moderngl context for ``kwargs`` (create_context's
    arguments; one per thread and EGL device, made at the first call and kept).

    Why shared: a GL context and llvmpipe's rasterizer behind it cost ~25 MB and ~10 ms
    to make, and shaders are compiled (and JIT-compiled by llvmpipe) per context, so a
    ``sample()`` that made its own each call spent a quarter of its time there, and
    leaked the context (a context collected without ``release()`` was never freed).
    softocc contexts on one GL context each have their own framebuffer and state cache
    (as with ``gl_context=``).  Per thread: a GL context is current in one thread; per
    process: a forked child must not use its parent's."""
    cache = getattr(_HEADLESS, "contexts", None)
    if cache is None or getattr(_HEADLESS, "pid", None) != os.getpid():
        cache = _HEADLESS.contexts = {}
        _HEADLESS.pid = os.getpid()
    key = kwargs.get("device_index")
    ctx = cache.get(key)
    if ctx is None:
        ctx = cache[key] = mgl.create_context(**kwargs)
    return ctx


SHARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


# The GL entry points the per-command paths call, as plain ctypes functions: PyOpenGL's
# wrappers cost about 10 us a call (argument conversion and a glGetError after each), its
# raw functions about 2 us, a ctypes function with argtypes 0.8 us and one without them
# 0.4 us, as much as a moderngl method (measured on llvmpipe).  So they have none: every
# caller passes Python ints (enums, names, masks, coordinates: C ints in registers),
# ctypes floats (c_float, c_double) or ctypes pointers, and a wrong type raises.
FAST_NAMES = (
    "glEnable", "glDisable", "glViewport", "glScissor", "glColorMaski", "glDepthFunc",
    "glDepthMask", "glStencilFuncSeparate", "glStencilMaskSeparate", "glStencilOpSeparate",
    "glCullFace", "glFrontFace", "glClear", "glClearColor", "glClearDepth", "glClearStencil",
    "glBeginQuery", "glEndQuery", "glDrawBuffers", "glGetQueryObjectui64v",
    "glBeginConditionalRender", "glEndConditionalRender",
)
BLOCKING = frozenset({"glGetQueryObjectui64v"})


class FastGL:
    """The ``FAST_NAMES`` entry points of PyOpenGL's GL library (the one that talks to
    moderngl's context, checked at setup), each an attribute; a name the library does not
    export falls back to PyOpenGL's raw function."""

    def __init__(self) -> None:
        from OpenGL import platform

        lib = platform.PLATFORM.GL
        for name in FAST_NAMES:
            # Short calls hold the GIL (PYFUNCTYPE: about 20 % cheaper than releasing and
            # taking it back); a query read may wait on the rasterizer, so it lets go.
            kind = ctypes.CFUNCTYPE if name in BLOCKING else ctypes.PYFUNCTYPE
            try:
                fn = kind(None)((name, lib))
                fn.argtypes = None  # no per-call conversion (see FAST_NAMES)
            except (AttributeError, OSError):
                fn = _raw_function(name)
            setattr(self, name, fn)


def _raw_function(name: str) -> Any:
    """PyOpenGL's raw entry point ``name`` (no error check after it)."""
    import importlib

    for mod in ("GL_1_0", "GL_1_1", "GL_1_3", "GL_1_5", "GL_2_0", "GL_3_0", "GL_3_3"):
        m = importlib.import_module(f"OpenGL.raw.GL.VERSION.{mod}")
        if hasattr(m, name):
            return getattr(m, name)
    raise RuntimeError(f"GL entry point {name} not found")


_FAST: list[FastGL] = []


def fast_gl() -> FastGL:
    """The process's ``FastGL`` (made once: PyOpenGL's library dispatches to the current
    context, as PyOpenGL's own functions do)."""
    if not _FAST:
        _FAST.append(FastGL())
    return _FAST[0]
