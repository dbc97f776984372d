"""Meshes and the validation of everything array-shaped that crosses the API boundary."""

from __future__ import annotations

import functools
import itertools
import math
import sys

import numpy as np

_ids = itertools.count()


def _numeric(a: np.ndarray, what: str) -> None:
    if a.dtype == object or a.dtype.kind not in "iuf":
        raise ValueError(f"{what} must be a numeric (integer or float) array, got dtype {a.dtype}")


def as_float_array(value: object, what: str, shape: tuple) -> np.ndarray:
    """Return ``value`` as a C-contiguous float32 array of ``shape`` (None = any length),
    or raise ValueError naming what is wrong: shape, dtype, NaN or infinity."""
    a = np.asarray(value)
    _numeric(a, what)
    if a.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, a.shape, strict=True)
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{what} must have shape {want}, got {a.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(out).all():
        bad = int(np.count_nonzero(~np.isfinite(out)))
        raise ValueError(f"{what} holds {bad} NaN or infinite value(s) (after float32 conversion)")
    return out


def as_matrix(value: object, what: str = "mvp") -> np.ndarray:
    """Validate a 4x4 matrix (clip = M @ [x, y, z, 1]) and return it as float32."""
    if (type(value) is np.ndarray and value.dtype is _F32 and value.shape == (4, 4)
            and value.flags.c_contiguous):
        # The per-query hot path: only finiteness to check (a float64 sum cannot overflow
        # for float32 entries, and NaN or infinity propagate into it; Python floats are
        # several times quicker than a numpy reduction for 16 values).  The bits of the
        # last finite matrix are remembered: a query draws twice with the same matrix.
        bits = value.tobytes()
        if bits == _LAST_FINITE[0]:
            return value
        if (len(bits[HIGH_BYTES].translate(None, TOP_BYTES)) == 16
                or math.isfinite(sum(value.ravel().tolist()))):
            _LAST_FINITE[0] = bits
            return value
    return as_float_array(value, what, (4, 4))


_F32 = np.dtype(np.float32)
_LAST_FINITE = [b""]
# A float32 is NaN or infinite only when its top byte (sign and 7 exponent bits) is 0x7F
# or 0xFF: when no element's is, the 16 are finite without converting them (quicker than
# the exact check, which only the rare rest, |x| >= 2^127 or not finite, takes).
HIGH_BYTES = slice(3 if sys.byteorder == "little" else 0, None, 4)
TOP_BYTES = bytes((0x7F, 0xFF))


@functools.lru_cache(maxsize=256)
def _rgba_cached(value: tuple, what: str) -> np.ndarray:
    out = _as_rgba(value, what)
    out.flags.writeable = False
    return out


def as_rgba(value: object, what: str = "color") -> np.ndarray:
    """Validate an RGB or RGBA color of floats in any range and return (4,) float32
    (alpha 1 when only three components are given)."""
    if type(value) is tuple:
        try:
            return _rgba_cached(value, what)
        except TypeError:  # unhashable items: validate without the cache
            pass
    return _as_rgba(value, what)


def _as_rgba(value: object, what: str) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim != 1 or a.shape[0] not in (3, 4):
        raise ValueError(f"{what} must be 3 or 4 numbers (RGBA), got {value!r}")
    c = as_float_array(a, what, (a.shape[0],))
    return c if c.shape[0] == 4 else np.append(c, np.float32(1.0))


# Triangles from which a draw outside a batch runs on every thread (raster.draw_parallel):
# below, the start of the threads would cost more than it saves.
PARALLEL_TRIS = 4096


class Mesh:
    """A triangle mesh on a context: ``positions`` (N, 4) float32 (w = 1 when given as
    (N, 3); a read-only view of the components, which the kernels read row by row) and
    ``triangles`` (M, 3) int32 indices into them.  Immutable once made."""

    _owner: object = None  # the context that made it (set by ctx.mesh)

    def __init__(self, positions: object, triangles: object, name: str | None = None) -> None:
        pos = np.asarray(positions)
        if pos.ndim != 2 or pos.shape[1] not in (3, 4):
            raise ValueError(f"positions must have shape (N, 3) or (N, 4), got {pos.shape}")
        pos = as_float_array(pos, "positions", (None, pos.shape[1]))
        if pos.shape[1] == 3:
            pos = np.concatenate([pos, np.ones((pos.shape[0], 1), np.float32)], axis=1)
        tri = np.asarray(triangles)
        if tri.ndim != 2 or tri.shape[1] != 3:
            raise ValueError(f"triangles must have shape (M, 3), got {tri.shape}")
        if tri.dtype == bool or tri.dtype.kind not in "iu":
            raise ValueError(f"triangles must be an integer array, got dtype {tri.dtype}")
        if tri.size and (tri.min() < 0 or tri.max() >= pos.shape[0]):
            raise ValueError(
                f"triangle indices must lie in [0, {pos.shape[0] - 1}], "
                f"got range [{tri.min()}, {tri.max()}]"
            )
        # The software kernels read the components row by row (4, N): the vertex stage
        # then loads unit strides (see raster.setup.vertex_stage); ``positions`` is the
        # (N, 4) view of the same memory.
        self._soa = np.ascontiguousarray(pos.T)
        self._soa.flags.writeable = False
        self.positions = self._soa.T
        self._nv = pos.shape[0]  # n_vertices, as a plain attribute for the draw path
        self._big = tri.shape[0] >= PARALLEL_TRIS  # drawn on every thread when it can be
        self.triangles = np.ascontiguousarray(tri, dtype=np.int32)
        self.triangles.flags.writeable = False
        self.id = next(_ids)
        self.name = name if name is not None else f"mesh{self.id}"

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return int(self.positions.shape[0])

    @property
    def n_triangles(self) -> int:
        """Number of triangles M."""
        return int(self.triangles.shape[0])

    def __repr__(self) -> str:
        return f"Mesh({self.name!r}, {self.n_vertices} vertices, {self.n_triangles} triangles)"
