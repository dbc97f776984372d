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
- the packed state vector (``softocc.pipeline.state``) decoded per draw (``state``),
  issuing only the GL calls whose values changed since the last draw or clear;
- one GL query object per softocc query (GL_SAMPLES_PASSED, GL_ANY_SAMPLES_PASSED,
  GL_ANY_SAMPLES_PASSED_CONSERVATIVE; the last falls back to GL_ANY_SAMPLES_PASSED, a valid
  conservative answer, on a GL older than 4.3 without ARB_ES3_compatibility), read back
  only when a result is asked for; conditional render is glBeginConditionalRender with
  GL_QUERY_WAIT.  GL has one occlusion binding point per GL context, so when a batch runs,
  or another softocc context on the same GL context draws, while a query is active, the
  query is ended and continues in a new GL query ("segment"); its result is the sum of its
  segments, and a conditional render on such a query is decided on the CPU;
- batches compiled once into one generated Python function that issues every job
  (``replay``): GL state changed only before a draw or clear that runs and needs it,
  matrices uploaded once per job, one GL query per job and begin that any draw can reach
  (the others count 0 without GL), all read after the last job; the framebuffer saved by
  a blit and restored after the batch, and before every job only when a job could see
  what the one before it wrote (when not every buffer written is wholly cleared first).

Flat colors and clear colors are quantized to 8 bits exactly as the software backend does
(``to_unorm8``) and given to GL as k/255, which every GL stores as k; so flat-shaded color
buffers are comparable bit for bit.

With ``log_queries=True`` every draw inside a query runs inside its own GL_SAMPLES_PASSED
query that is read at once (the log needs each draw's count), and conditional render is
decided on the CPU from those counts: slower, synchronous, same results.

Headless by default: a standalone EGL context (``moderngl.create_context(standalone=True,
backend="egl")``), one per thread and device, made at first use and shared by every
softocc context after it (each with its own framebuffer; a context collected without
``release()`` has its GL objects freed by the next one). ``device=`` (or env
``SOFTOCC_GL_DEVICE``) is the index into the EGL devices that ``eglQueryDevicesEXT`` lists
(glcontext's ``device_index``; glcontext's own env ``GLCONTEXT_DEVICE_INDEX`` overrides
it); ``gl_context=`` uses an existing moderngl context instead, e.g. one shared by many
softocc contexts. The adapter binds its own framebuffer and keeps a cache of the GL state
it set: after your own GL calls on a shared context, call ``invalidate_gl_state()``.
``release()`` (or ``with``) frees the GL objects (a GL context made for
``gl_context=None`` lives on for the next softocc context).

Parity: tests/adapters/test_moderngl_parity.py runs random command streams on both
backends and compares every query result and buffer bit for bit; its ``test_*_rule``
tests each pin one llvmpipe rule the software kernels must follow for that.

The package: ``context`` (``ModernGLContext``: setup, objects, drawing, readback),
``state`` (the packed state translated into GL calls, and the GL state cache),
``queries`` (GL query objects, recording, conditional render), ``replay`` (batches
replayed job by job), ``programs`` (loading GL, the shader programs).
"""

from __future__ import annotations

from .context import ModernGLContext
from .programs import DEVICE_ENV, INSTALL_HINT

__all__ = ["DEVICE_ENV", "INSTALL_HINT", "ModernGLContext"]
