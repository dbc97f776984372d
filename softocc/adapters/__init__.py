"""Backends that run softocc's API on a real GL driver.

``softocc.adapters.moderngl.ModernGLContext`` (``create_context(..., backend="moderngl")``)
issues the GL calls through moderngl and PyOpenGL (``pip install softocc[gl]``).  Nothing in
this package is imported by ``import softocc``; GL stays an optional dependency.
"""
