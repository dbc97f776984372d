"""Geometry builders and small GL references shared by the pipeline tests.

All geometry is given in clip coordinates (draw with ``mvp=None``), so on a framebuffer
whose viewport is the whole of it, NDC x = -1 is the left edge of pixel column 0 and
x = +1 the right edge of the last column (likewise y, bottom-up).
"""

from __future__ import annotations

import operator
from pathlib import Path
from types import ModuleType

import numpy as np

import softocc

# Two counter-clockwise triangles of a quad whose corners are listed (bl, br, tr, tl).
QUAD_TRIS = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)

# GL comparison functions as numpy operators: a FUNC b (a = incoming / reference side).
FUNC_OPS = {
    "never": lambda a, b: np.zeros(np.broadcast(a, b).shape, bool),
    "<": operator.lt,
    "==": operator.eq,
    "<=": operator.le,
    ">": operator.gt,
    "!=": operator.ne,
    ">=": operator.ge,
    "always": lambda a, b: np.ones(np.broadcast(a, b).shape, bool),
}
FUNCS = tuple(FUNC_OPS)
STENCIL_OPS = ("keep", "zero", "replace", "incr", "incr_wrap", "decr", "decr_wrap", "invert")


def stencil_op_ref(op: str, s: np.ndarray, ref: int) -> np.ndarray:
    """GL's stencil operation on 8-bit values ``s`` (ref already clamped to [0, 255])."""
    s = np.asarray(s).astype(np.int64)
    out = {
        "keep": s,
        "zero": np.zeros_like(s),
        "replace": np.full_like(s, ref),
        "incr": np.minimum(s + 1, 255),
        "incr_wrap": (s + 1) % 256,
        "decr": np.maximum(s - 1, 0),
        "decr_wrap": (s - 1) % 256,
        "invert": 255 - s,
    }[op]
    return out.astype(np.uint8)


def quad_positions(z: float = 0.0, x0: float = -1.0, y0: float = -1.0, x1: float = 1.0,
                   y1: float = 1.0, w=1.0) -> np.ndarray:
    """(4, 4) clip positions of an NDC rectangle at NDC depth ``z``, corners (bl, br, tr,
    tl); ``w`` a scalar or one value per corner (clip = ndc * w)."""
    w = np.broadcast_to(np.asarray(w, dtype=np.float64), (4,))
    ndc = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
    pos = np.empty((4, 4), dtype=np.float32)
    pos[:, 0:2] = ndc * w[:, None]
    pos[:, 2] = z * w
    pos[:, 3] = w
    return pos


def quad(ctx: softocc.BaseContext, z: float = 0.0, name: str | None = None,
         **kw: object) -> softocc.Mesh:
    """A mesh of a quad (default: the whole clip volume's x/y extent) at NDC depth ``z``."""
    return ctx.mesh(quad_positions(z, **kw), QUAD_TRIS, name=name)


def pixel_rect(ctx: softocc.BaseContext, x: int, y: int, w: int, h: int, z: float = 0.0,
               name: str | None = None) -> softocc.Mesh:
    """A quad covering exactly pixels [x, x+w) x [y, y+h) (full-framebuffer viewport)."""
    W, H = ctx.size
    return quad(ctx, z, name=name, x0=2 * x / W - 1, x1=2 * (x + w) / W - 1,
                y0=2 * y / H - 1, y1=2 * (y + h) / H - 1)


def window_depth(z_ndc: float) -> np.float32:
    """Window depth of NDC ``z`` (depth range [0, 1]) for values exact in float32."""
    return np.float32(np.float32(z_ndc) * np.float32(0.5) + np.float32(0.5))


def set_stencil(ctx: softocc.BaseContext, values: np.ndarray) -> None:
    """Load a (H, W) stencil image with one scissored clear per pixel (state restored)."""
    saved_scissor, saved_mask = ctx.scissor, ctx.stencil_write_mask
    ctx.stencil_write_mask = 0xFF
    values = np.asarray(values)
    for y in range(values.shape[0]):
        for x in range(values.shape[1]):
            ctx.scissor = (x, y, 1, 1)
            ctx.clear(stencil=int(values[y, x]))
    ctx.scissor = saved_scissor
    ctx.stencil_write_mask = saved_mask


def set_depth_columns(ctx: softocc.BaseContext, values) -> None:
    """Load depth ``values[i]`` into pixel column i with scissored clears (state restored)."""
    saved_scissor, saved_mask = ctx.scissor, ctx.depth_mask
    ctx.depth_mask = True
    for x, v in enumerate(values):
        ctx.scissor = (x, 0, 1, ctx.height)
        ctx.clear(depth=float(v))
    ctx.scissor = saved_scissor
    ctx.depth_mask = saved_mask


def unorm8_llvmpipe(c) -> np.ndarray:
    """Float -> unorm8 as Mesa's llvmpipe stores it in RGBA8: the float32 product
    clamp(c, 0, 1) * 255 rounded to nearest, ties to even."""
    c = np.clip(np.asarray(c, dtype=np.float32), np.float32(0), np.float32(1))
    return np.rint(c * np.float32(255.0)).astype(np.uint8)


def figure_glb(tmp_path: Path) -> Path:
    """A y-up glTF figure without lights or camera: a 1 x 2 x 0.5 box standing on y = 0,
    one node named "figure"."""
    import trimesh

    m = trimesh.creation.box(extents=[1, 2, 0.5])
    m.apply_translation([0, 1, 0])
    sc = trimesh.Scene()
    sc.add_geometry(m, node_name="figure", geom_name="figure")
    f = tmp_path / "figure.glb"
    sc.export(f)
    return f


def examples(share: float) -> int:
    """A property test's example count: ``share`` of the loaded hypothesis profile's
    ``max_examples`` (the "ci" profile's 200 in CI, fewer in "dev" and "fast"), at least 5;
    expensive tests take a small share, cheap ones more."""
    from hypothesis import settings

    return max(5, round(settings.default.max_examples * share))


# ---------------------------------------------------------------------------------------
# Scene files for the CLI, animation and tool tests, written from their fields.


def toml_table(header: str, **fields: object) -> str:
    """One TOML table: ``header`` as written (``"[camera]"``, ``"[[object]]"``) and a
    ``key = value`` line per field (numbers, strings, booleans and lists of them, whose
    JSON spelling is their TOML spelling)."""
    import json

    return "\n" + "\n".join([header, *(f"{k} = {json.dumps(v)}" for k, v in fields.items())]) + "\n"


def camera_toml(eye: list, target: list, **fields: object) -> str:
    """A ``[camera]`` table."""
    return toml_table("[camera]", eye=eye, target=target, **fields)


def object_toml(name: str, primitive: str, **fields: object) -> str:
    """An ``[[object]]`` table of a primitive."""
    return toml_table("[[object]]", name=name, primitive=primitive, **fields)


def lamp_toml(center: list | None = None, intensity: float = 10.0,
              name: str | None = "lamp") -> str:
    """A 1 x 1 quad light facing down (``center`` default 4 above the origin), named
    ``name`` (none when None)."""
    named = {} if name is None else {"name": name}
    return toml_table("[[light]]", **named, primitive="quad", size=[1, 1],
                      center=center or [0, 0, 4], normal=[0, 0, -1], intensity=intensity)


def require_module(name: str, hint: str) -> None:
    """Import ``name`` or skip the calling test module (at import time) with ``hint``;
    under CI=true a missing module is a failure instead (CI installs the test extras)."""
    import importlib
    import os

    import pytest

    try:
        importlib.import_module(name)
    except ImportError:
        if os.environ.get("CI") == "true":
            raise
        pytest.skip(f"{name} is not installed ({hint})", allow_module_level=True)


def load_tool(name: str) -> ModuleType:
    """The command-line tool ``tools/<name>.py`` imported as a module (tools/ is no
    package: its files are fronts run as scripts)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
