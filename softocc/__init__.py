"""softocc: a GL-exact software fragment pipeline for deterministic occlusion queries.

``create_context(width, height)`` gives a software GL context (depth, stencil, color
masks, occlusion queries, conditional render) whose results match a GL driver fragment for
fragment; ``backend="moderngl"`` runs the same API on real GL.
"""

from __future__ import annotations

# First: every kernel decorated after this caches in the per-user directory, not here.
from . import kernel_cache  # noqa: F401
from .errors import GLError
from .pipeline.context import QUERY_TARGETS, BaseContext, Query, QueryLog
from .pipeline.items import ItemHistogram, item_colors
from .pipeline.mesh import Mesh

__version__ = "0.1.0"
__all__ = [
    "QUERY_TARGETS",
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
]


def __getattr__(name: str) -> object:
    # The algorithm and the scene loaders import trimesh and friends: load them on use.
    if name == "sample":
        from .sampling import sample as fn
    elif name == "global_illumination":
        from .radiosity import global_illumination as fn
    elif name == "load_scene":
        from .scene import load as fn
    elif name == "from_trimesh":
        from .scene import from_trimesh as fn
    else:
        raise AttributeError(f"module 'softocc' has no attribute {name!r}")
    globals()[name] = fn  # later lookups find it directly
    return fn

BACKENDS = ("soft", "moderngl")


def create_context(width: int, height: int, backend: str = "soft",
                   log_queries: bool = False, **options: object) -> BaseContext:
    """Return a GL context with a ``width`` x ``height`` framebuffer (pixels).

    ``backend``: ``"soft"`` (the compiled software pipeline, the default) or ``"moderngl"``
    (real GL; needs ``pip install softocc[gl]``).  ``log_queries=True`` keeps
    ``ctx.query_log``.  Backend ``options`` go to the backend's context.
    """
    if backend == "soft":
        if options:
            raise ValueError(f"the soft backend takes no options, got {sorted(options)}")
        from .pipeline.soft import SoftContext

        return SoftContext(width, height, log_queries=log_queries)
    if backend == "moderngl":
        from .adapters.moderngl import ModernGLContext

        return ModernGLContext(width, height, log_queries=log_queries, **options)
    raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
