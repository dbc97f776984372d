"""Loading moderngl and PyOpenGL, and the shader programs shared per GL context."""

from __future__ import annotations

import os
import sys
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
    """Per moderngl context: compiled programs and the adapter whose GL state is bound."""

    def __init__(self) -> None:
        self.programs: dict[tuple[bool, bool, bool], Program] = {}
        self.user: weakref.ref | None = None


SHARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
