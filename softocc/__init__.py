"""softocc: a GL-exact software fragment pipeline for deterministic occlusion queries.

``create_context(width, height)`` gives a software GL context (depth, stencil, color
masks, occlusion queries, conditional render) whose results match a GL driver fragment for
fragment; ``backend="moderngl"`` runs the same API on real GL.
"""

from __future__ import annotations

import importlib
from typing import Any

# First: every kernel decorated after this caches in the per-user directory, not here.
from . import kernel_cache  # noqa: F401
from .errors import GLError
from .pipeline.context import QUERY_TARGETS, BaseContext, Query, QueryLog
from .pipeline.items import ItemHistogram, item_colors
from .pipeline.mesh import Mesh
from .pipeline.state import sample_positions

__version__ = "0.1.0"
__all__ = [
    "QUERY_TARGETS",
    "Animator",
    "BaseContext",
    "GLError",
    "ItemHistogram",
    "Mesh",
    "Query",
    "QueryLog",
    "create_context",
    "from_trimesh",
    "global_illumination",
    "item_colors",
    "load_scene",
    "sample",
    "sample_frames",
    "sample_positions",
]


# The algorithm and the scene loaders import trimesh and friends: load them on use.
_LAZY = {"sample": (".sampling", "sample"),
         "global_illumination": (".radiosity", "global_illumination"),
         "load_scene": (".scene", "load"), "from_trimesh": (".scene", "from_trimesh"),
         "sample_frames": (".animate", "sample_frames"), "Animator": (".animate", "Animator")}


def __getattr__(name: str) -> object:
    if name not in _LAZY:
        raise AttributeError(f"module 'softocc' has no attribute {name!r}")
    module, attr = _LAZY[name]
    fn = getattr(importlib.import_module(module, __name__), attr)
    globals()[name] = fn  # later lookups find it directly
    return fn

BACKENDS = ("soft", "moderngl")


def create_context(width: int, height: int, backend: str = "soft",
                   log_queries: bool = False, samples: int = 1,
                   **options: Any) -> BaseContext:
    """Return a GL context with a ``width`` x ``height`` framebuffer (pixels).

    ``samples``: samples per pixel, 1 (default), 2, 4 or 8 (the moderngl backend: what
    the driver gives; llvmpipe has 1 and 4 only).  With more than one, queries count
    passing samples and ``read_color`` resolves (see docs/rasterization.md).

    ``backend``: ``"soft"`` (the compiled software pipeline, the default) or ``"moderngl"``
    (real GL; needs ``pip install softocc[gl]``).  ``log_queries=True`` keeps
    ``ctx.query_log``.  Backend ``options`` go to the backend's context.
    """
    if backend == "soft":
        if options:
            raise ValueError(f"the soft backend takes no options, got {sorted(options)}")
        from .pipeline.soft import SoftContext

        return SoftContext(width, height, log_queries=log_queries, samples=samples)
    if backend == "moderngl":
        from .adapters.moderngl import ModernGLContext

        return ModernGLContext(width, height, log_queries=log_queries, samples=samples,
                               **options)
    raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
