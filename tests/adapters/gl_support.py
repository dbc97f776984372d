"""GL availability for the moderngl adapter tests.

Tests skip only when GL is unavailable (no moderngl/PyOpenGL, or no EGL/OpenGL driver);
with env CI=true they fail loudly instead, so a CI runner without GL is noticed.  One
headless moderngl context is shared by every test (each softocc context makes its own
framebuffer on it), which keeps the hundreds of differential streams fast.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import pytest


def on_ci() -> bool:
    """True when the environment says this is CI (CI=true): GL must then be present."""
    return os.environ.get("CI") == "true"


@functools.cache
def gl_status() -> tuple[Any, str]:
    """Return (shared moderngl context or None, GL_RENDERER or the reason GL is missing)."""
    try:
        from softocc.adapters.moderngl import ModernGLContext

        probe = ModernGLContext(4, 4)
    except (ImportError, RuntimeError) as e:
        return None, f"{type(e).__name__}: {e}"
    # Keep the probe's GL context alive and hand it to every test context.
    probe._own_context = False
    shared = probe._mgl
    renderer = probe.renderer
    probe.release()
    return shared, renderer


def require_gl() -> Any:
    """Return the shared moderngl context; skip (or, on CI, fail) when GL is unavailable."""
    shared, msg = gl_status()
    if shared is None:
        if on_ci():
            pytest.fail(f"CI=true but the moderngl backend is unavailable: {msg}", pytrace=False)
        pytest.skip(f"moderngl backend unavailable: {msg}")
    return shared


def renderer() -> str:
    """GL_RENDERER of the shared context (after require_gl)."""
    return gl_status()[1]


def make_gl(width: int, height: int, **options: Any) -> Any:
    """A ModernGLContext on the shared GL context (skips/fails without GL)."""
    from softocc.adapters.moderngl import ModernGLContext

    return ModernGLContext(width, height, gl_context=require_gl(), **options)


@pytest.fixture
def gl_factory() -> Any:
    """Make ModernGLContexts on the shared GL context; released after the test."""
    made: list = []

    def make(width: int, height: int, **options: Any) -> Any:
        ctx = make_gl(width, height, **options)
        made.append(ctx)
        return ctx

    yield make
    for ctx in made:
        ctx.release()
