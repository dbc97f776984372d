"""The API both backends share: GL state, meshes, draws, clears, queries, conditional render.

``BaseContext`` holds the GL rules (state validation, the occlusion-query binding point, the
errors GL raises) and forwards each accepted command to its backend through four hooks
(``_exec_draw``, ``_exec_clear``, ``_exec_query``, ``_exec_condition``).  The software
context runs a command at once; a ``Batch`` records it to run many jobs in one call; the
moderngl adapter issues the GL calls.  Because the rules live here, every backend raises the
same ``GLError`` and ``ValueError`` for the same misuse.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GLError
from .items import ItemHistogram, histogram
from .mesh import Mesh, as_float_array, as_matrix, as_rgba
from .state import (
    CULL_MODES,
    FRONT_FACES,
    MAX_SIZE,
    GLState,
    check_rect,
    check_samples,
    flag_setter,
    func_code,
    op_code,
)

QUERY_TARGETS = ("samples_passed", "any_samples_passed", "any_samples_passed_conservative")


def check_size(width: object, height: object) -> tuple[int, int]:
    """Validate a framebuffer size: integers in [1, MAX_SIZE]."""
    sizes = []
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"framebuffer {name} must be an integer, got {v!r}")
        if not 1 <= int(v) <= MAX_SIZE:
            raise ValueError(f"framebuffer {name} must lie in [1, {MAX_SIZE}], got {v}")
        sizes.append(int(v))
    return sizes[0], sizes[1]


def to_unorm8(rgba: np.ndarray) -> np.ndarray:
    """Float RGBA -> uint8 as llvmpipe stores it in an RGBA8 buffer:
    round-half-even(float32(clamp(c, 0, 1) * 255))."""
    key = rgba.tobytes()
    out = _UNORM8.get(key)
    if out is None:
        c = np.clip(rgba.astype(np.float32), np.float32(0.0), np.float32(1.0))
        out = np.rint(c * np.float32(255.0)).astype(np.uint8)
        if len(_UNORM8) < 4096:
            _UNORM8[key] = out
    return out


_UNORM8: dict[bytes, np.ndarray] = {}
# Validated clear depths: Python float -> the clamped float32 value (as a float).  Keyed
# by float; zeros are not cached (-0.0 == 0.0 as keys, but they clamp to different bits).
_CLEAR_DEPTH: dict[float, float] = {}


class Query:
    """An occlusion query: ``samples_passed`` (int), ``any_samples_passed`` or
    ``any_samples_passed_conservative`` (bool).  Use ``with q:`` or ``begin()``/``end()``.

    In a batch, ``result`` is an array with one value per job.

    A *weighted* query (``weights=``, beyond GL's counter) also sums, over the fragments
    that pass, the weight image's value at each fragment's pixel: ``weighted``.
    """

    # Until a begin sets them, a query reads these class-level values (a query is made
    # per sample, so the fewer attributes its constructor writes, the better).
    status = "new"  # "new" -> "active" -> "ended" (-> "active" again on re-begin)
    draws = 0
    _count: Any = 0
    _wsum: Any = 0.0
    _fragments: np.ndarray | None = None
    _log_draws: list[dict] = []  # never appended to: each begin gives the query its own

    def __init__(self, owner: BaseContext, target: str, record: bool,
                 weights: np.ndarray | None = None) -> None:
        self._owner = owner
        self.target = target
        self.record = record if record is False else bool(record)
        self.weights = weights

    def begin(self) -> None:
        """glBeginQuery: reset the counter and start counting."""
        self._owner._begin_query(self)

    def end(self) -> None:
        """glEndQuery: stop counting; the result becomes available."""
        self._owner._end_query(self)

    def __enter__(self) -> Query:
        self._owner._begin_query(self)  # begin(), one call less
        return self

    def __exit__(self, *exc: object) -> None:
        if self.status == "active":
            self._owner._end_query(self)

    def _check_readable(self, what: str) -> None:
        if self.status == "new":
            raise GLError("INVALID_OPERATION", f"{what} of a query that was never begun")
        if self.status == "active":
            raise GLError("INVALID_OPERATION", f"{what} of a query that is still active")

    @property
    def available(self) -> bool:
        """QUERY_RESULT_AVAILABLE: whether ``result`` can be read without waiting."""
        self._check_readable("QUERY_RESULT_AVAILABLE")
        return self._owner._query_available(self)

    @property
    def result(self) -> Any:
        """QUERY_RESULT (waits): passed samples (int) or whether any passed (bool)."""
        if self.status != "ended":
            self._check_readable("QUERY_RESULT")
        owner = self._owner
        count = self._count if owner._counts_ready else owner._query_count(self)
        if type(count) is int:  # the software context's count
            return count if self.target == "samples_passed" else count > 0
        if self.target == "samples_passed":
            return count if isinstance(count, np.ndarray) else int(count)
        return count > 0 if isinstance(count, np.ndarray) else bool(count > 0)

    @property
    def weighted(self) -> Any:
        """With ``weights=``: the sum of the weight image over every fragment that passed
        (a pixel counts once per fragment), float64 (a batch gives (J,) float64), in the
        weights' units."""
        if self.weights is None:
            raise ValueError("weighted sums exist only for queries made with weights=")
        self._check_readable("weighted")
        self._owner._query_count(self)
        w = self._wsum
        return w if isinstance(w, np.ndarray) else float(w)

    @property
    def fragments(self) -> np.ndarray:
        """With ``record=True``: (H, W) uint32 count of fragments that passed inside this
        query, per pixel, rows bottom-up (a batch gives (J, H, W)); sums to the count."""
        if not self.record:
            raise ValueError("fragments are recorded only for queries made with record=True")
        self._check_readable("fragments")
        self._owner._query_count(self)
        assert self._fragments is not None
        return self._fragments

    def __repr__(self) -> str:
        return f"Query({self.target!r}, status={self.status!r})"


class QueryLog:
    """Every ended query, in order: target, result, draws (mesh, triangles, passed
    fragments, GL state).  ``save`` writes JSON or CSV; ``diff`` finds where two runs part."""

    def __init__(self, entries: list[dict] | None = None) -> None:
        self.entries: list[dict] = entries if entries is not None else []

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, i: int) -> dict:
        return self.entries[i]

    def to_json(self) -> str:
        """Return the log as a JSON string."""
        return json.dumps(self.entries, indent=1)

    def to_csv(self) -> str:
        """Return one CSV row per draw inside a query (query index, target, result, draw
        index, mesh, triangles, passed, state as JSON)."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["query", "target", "result", "draw", "mesh", "triangles", "passed", "state"])
        for e in self.entries:
            for k, d in enumerate(e["draws"] or [{}]):
                w.writerow([e["index"], e["target"], json.dumps(e["result"]), k,
                            d.get("mesh", ""), d.get("triangles", ""),
                            json.dumps(d.get("passed", "")), json.dumps(d.get("state", {}))])
        return buf.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write the log to ``path`` (``.csv`` for CSV, anything else JSON); returns it."""
        path = Path(path)
        path.write_text(self.to_csv() if path.suffix.lower() == ".csv" else self.to_json())
        return path

    @classmethod
    def load(cls, path: str | Path) -> QueryLog:
        """Read a log written by ``save`` as JSON."""
        try:
            return cls(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a softocc query log ({e})") from None

    def diff(self, other: QueryLog) -> dict | None:
        """Return the first entry pair that differs as {"index", "ours", "theirs"}, or None."""
        for i in range(max(len(self), len(other))):
            a = self.entries[i] if i < len(self) else None
            b = other.entries[i] if i < len(other) else None
            if a != b:
                return {"index": i, "ours": a, "theirs": b}
        return None


class BaseContext:
    """GL state and rules shared by every backend; see the module docstring."""

    backend = "base"
    # A backend whose _exec_query does nothing at end says so (one call less per query);
    # one whose counts are always in q._count says so (result reads it directly).
    _query_end_hook = True
    _counts_ready = False

    def __init__(self, width: int, height: int, log_queries: bool = False,
                 samples: int = 1) -> None:
        self.width, self.height = check_size(width, height)
        self.samples: int = check_samples(samples)
        self._state = GLState(self.width, self.height, samples=self.samples)
        self._active: Query | None = None
        self._condition: Query | None = None
        self.log_queries = bool(log_queries)
        self.query_log = QueryLog()

    # ---- state -------------------------------------------------------------------------
    @property
    def size(self) -> tuple[int, int]:
        """Framebuffer (width, height) in pixels."""
        return self.width, self.height

    @property
    def viewport(self) -> tuple[int, int, int, int]:
        """glViewport (x, y, w, h) in window pixels; defaults to the whole framebuffer."""
        return self._state.viewport

    @viewport.setter
    def viewport(self, value: tuple[int, int, int, int]) -> None:
        self._state.viewport = check_rect(value, "viewport")

    @property
    def scissor(self) -> tuple[int, int, int, int] | None:
        """Scissor box (x, y, w, h), or None when the scissor test is off."""
        return self._state.scissor

    @scissor.setter
    def scissor(self, value: tuple[int, int, int, int] | None) -> None:
        self._state.scissor = None if value is None else check_rect(value, "scissor")

    @property
    def color_mask(self) -> tuple[bool, bool, bool, bool]:
        """glColorMask (r, g, b, a)."""
        return self._state.color_mask

    @color_mask.setter
    def color_mask(self, value: tuple[bool, bool, bool, bool]) -> None:
        v = tuple(value)
        if len(v) != 4:
            raise ValueError(f"color_mask must be 4 booleans, got {value!r}")
        self._state.color_mask = tuple(bool(c) for c in v)  # type: ignore[assignment]

    @property
    def depth_test(self) -> bool:
        """GL_DEPTH_TEST enabled."""
        return self._state.depth_test

    # Setter: self._state.depth_test = bool(value).
    depth_test = depth_test.setter(flag_setter("depth_test"))  # type: ignore[attr-defined]  # fast setter

    @property
    def depth_func(self) -> str:
        """glDepthFunc: '<' '<=' '==' '>=' '>' '!=' 'always' 'never'."""
        return self._state.depth_func

    @depth_func.setter
    def depth_func(self, value: str) -> None:
        func_code(value, "depth func")
        self._state.depth_func = value

    @property
    def depth_mask(self) -> bool:
        """glDepthMask: whether passing fragments (and clears) write depth."""
        return self._state.depth_mask

    # Setter: self._state.depth_mask = bool(value).
    depth_mask = depth_mask.setter(flag_setter("depth_mask"))  # type: ignore[attr-defined]  # fast setter

    @property
    def stencil_test(self) -> bool:
        """GL_STENCIL_TEST enabled."""
        return self._state.stencil_test

    # Setter: self._state.stencil_test = bool(value).
    stencil_test = stencil_test.setter(flag_setter("stencil_test"))  # type: ignore[attr-defined]  # fast setter

    def stencil_func(self, func: str, ref: int, mask: int = 0xFF,
                     face: str = "front_and_back") -> None:
        """glStencilFuncSeparate: pass when (ref & mask) FUNC (stencil & mask)."""
        func_code(func, "stencil func")
        ref = self._check_int(ref, "stencil ref")
        mask = self._check_int(mask, "stencil mask")
        for f in self._state.faces(face):
            f.func, f.ref, f.mask = func, ref, mask

    def stencil_op(self, sfail: str, dpfail: str, dppass: str,
                   face: str = "front_and_back") -> None:
        """glStencilOpSeparate: ops on stencil fail, depth fail, depth pass."""
        for op in (sfail, dpfail, dppass):
            op_code(op)
        for f in self._state.faces(face):
            f.sfail, f.dpfail, f.dppass = sfail, dpfail, dppass

    def stencil_mask(self, mask: int, face: str = "front_and_back") -> None:
        """glStencilMaskSeparate: which stencil bits draws of ``face`` may write."""
        mask = self._check_int(mask, "stencil write mask")
        for f in self._state.faces(face):
            f.write_mask = mask

    @property
    def stencil_write_mask(self) -> int:
        """glStencilMask for both faces (reads the front face's mask)."""
        return self._state.front.write_mask

    @stencil_write_mask.setter
    def stencil_write_mask(self, value: int) -> None:
        self.stencil_mask(value)

    @property
    def cull_face(self) -> str | None:
        """None (GL_CULL_FACE off) or 'back', 'front', 'front_and_back'."""
        return self._state.cull_face

    @cull_face.setter
    def cull_face(self, value: str | None) -> None:
        if not isinstance(value, (str, type(None))) or value not in CULL_MODES:
            raise ValueError(f"unknown cull_face {value!r}; expected one of {list(CULL_MODES)}")
        self._state.cull_face = value

    @property
    def front_face(self) -> str:
        """glFrontFace: 'ccw' or 'cw' (window coordinates, y up)."""
        return self._state.front_face

    @front_face.setter
    def front_face(self, value: str) -> None:
        if not isinstance(value, str) or value not in FRONT_FACES:
            raise ValueError(f"unknown front_face {value!r}; expected 'ccw' or 'cw'")
        self._state.front_face = value

    @staticmethod
    def _check_int(v: object, what: str) -> int:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{what} must be an integer, got {v!r}")
        return int(v)

    # ---- objects -----------------------------------------------------------------------
    def mesh(self, positions: object, triangles: object, name: str | None = None) -> Mesh:
        """Make a mesh from (N, 3) or (N, 4) float positions and (M, 3) integer triangles."""
        m = Mesh(positions, triangles, name)
        self._adopt_mesh(m)
        return m

    def _adopt_mesh(self, mesh: Mesh) -> None:
        mesh._owner = self

    def query(self, target: str = "samples_passed", record: bool = False,
              weights: object = None) -> Query:
        """Make an occlusion query of ``target``; ``record=True`` also keeps the per-pixel
        image of passing fragments (``Query.fragments``).  ``weights``: an (H, W) image of
        finite floats (rows bottom-up; a batch also takes (J, H, W), one per job) makes a
        weighted ``samples_passed`` query: ``Query.weighted`` sums the image over the
        passing fragments."""
        if target not in QUERY_TARGETS:
            raise ValueError(f"unknown query target {target!r}; expected one of {QUERY_TARGETS}")
        w = None
        if weights is not None:
            if target != "samples_passed":
                raise ValueError(f"weights need the samples_passed target, not {target!r}")
            if record:
                raise ValueError("a query is either weighted or recording, not both")
            w = self._check_weights(weights)
        return Query(self, target, record, w)

    def items(self, weights: object = None) -> ItemHistogram:
        """The item histogram of the color buffer now (see ``softocc.pipeline.items``):
        each item id seen (R << 16 | G << 8 | B of a pixel, 0 = none) with the sum of
        ``weights`` (an (H, W) image of finite floats, rows bottom-up; 1 per pixel when
        None) over the pixels that show it; one job.  Single-sample contexts only."""
        self._check_single_sample()
        w = None if weights is None else self._check_weights(weights)
        return histogram(self.read_color()[None], w)

    def read_color(self) -> np.ndarray:
        raise NotImplementedError

    def _check_single_sample(self) -> None:
        """Item buffers need one sample per pixel: a resolved color mixes the ids of the
        items sharing an edge pixel."""
        if self.samples != 1:
            raise ValueError(f"item buffers need a single-sample context; this one has "
                             f"samples={self.samples}")

    def _check_weights(self, weights: object) -> np.ndarray:
        """The (H, W) float32 weight image, or a ValueError naming what is wrong."""
        return as_float_array(weights, "weights", (self.height, self.width))

    # ---- commands ----------------------------------------------------------------------
    def _check_mesh(self, mesh: object) -> Mesh:
        if not isinstance(mesh, Mesh):
            raise ValueError(f"draw needs a Mesh made by ctx.mesh(), got {type(mesh).__name__}")
        if getattr(mesh, "_owner", None) is not self._mesh_owner():
            raise ValueError(f"{mesh!r} belongs to another context")
        return mesh

    def _mesh_owner(self) -> BaseContext:
        return self

    def _check_mvp(self, mvp: object) -> np.ndarray | None:
        return None if mvp is None else as_matrix(mvp)

    def draw(self, mesh: Mesh, mvp: object = None, color: object = (1, 1, 1, 1),
             colors: object = None) -> None:
        """Draw ``mesh``'s triangles: clip = mvp @ [x, y, z, 1] (positions are clip
        coordinates when ``mvp`` is None); flat ``color`` RGBA or per-vertex ``colors``
        (N, 3|4), interpolated perspective-correctly.  Counts into the active query."""
        mesh = self._check_mesh(mesh)
        m = self._check_mvp(mvp)
        rgba = as_rgba(color)
        vcol = None
        if colors is not None:
            c = np.asarray(colors)
            if c.ndim != 2 or c.shape[0] != mesh.n_vertices or c.shape[1] not in (3, 4):
                raise ValueError(
                    f"colors must have shape ({mesh.n_vertices}, 3|4) for {mesh!r}, got {c.shape}")
            vcol = as_float_array(c, "colors", (None, c.shape[1]))
            if vcol.shape[1] == 3:
                vcol = np.concatenate([vcol, np.ones((vcol.shape[0], 1), np.float32)], axis=1)
        self._exec_draw(mesh, m, rgba, vcol)

    def clear(self, color: object = None, depth: float | None = None,
              stencil: int | None = None) -> None:
        """glClear of the buffers given (all three, to (0,0,0,0), 1.0 and 0, when none is
        given), honouring the scissor box, color mask, depth mask and stencil write mask."""
        if color is None and depth is None and stencil is None:
            color, depth, stencil = (0, 0, 0, 0), 1.0, 0
        rgba = None if color is None else as_rgba(color, "clear color")
        z = None
        if depth is not None:
            z = _CLEAR_DEPTH.get(depth) if type(depth) is float else None
            if z is None:
                if isinstance(depth, bool) or not isinstance(depth, (int, float, np.number)):
                    raise ValueError(f"clear depth must be a number, got {depth!r}")
                if not np.isfinite(depth):
                    raise ValueError(f"clear depth must be finite, got {depth!r}")
                z = float(np.float32(min(max(float(depth), 0.0), 1.0)))  # glClearDepth clamps
                if type(depth) is float and depth != 0.0 and len(_CLEAR_DEPTH) < 4096:
                    _CLEAR_DEPTH[depth] = z
        # glClearStencil keeps the low bits that fit the stencil buffer.
        s = None if stencil is None else self._check_int(stencil, "clear stencil") & 0xFF
        self._exec_clear(rgba, z, s)

    def _begin_query(self, q: Query) -> None:
        if q._owner is not self:
            raise ValueError("this query belongs to another context")
        if self._active is not None:
            raise GLError("INVALID_OPERATION",
                          f"glBeginQuery({q.target}) while a {self._active.target} query is "
                          "active: the occlusion targets share one binding point")
        if q.status == "active":
            raise GLError("INVALID_OPERATION", "glBeginQuery on a query that is already active")
        if self._condition is q:
            raise GLError("INVALID_OPERATION", "glBeginQuery on the query used by the active "
                          "conditional render")
        q.status = "active"
        q.draws = 0
        q._log_draws = []
        self._active = q
        self._exec_query(q, True)  # begin

    def _end_query(self, q: Query) -> None:
        if self._active is None:
            raise GLError("INVALID_OPERATION", "glEndQuery with no occlusion query active")
        if self._active is not q:
            raise GLError("INVALID_OPERATION", "glEndQuery: this query is not the active one")
        if self._query_end_hook:
            self._exec_query(q, False)  # end
        self._active = None
        q.status = "ended"
        if self.log_queries:
            self._log(q)

    def _log(self, q: Query) -> None:
        result = q.result
        entry = {
            "index": len(self.query_log),
            "target": q.target,
            "result": result.tolist() if isinstance(result, np.ndarray) else result,
            "draws": q._log_draws,
        }
        if q.weights is not None:
            w = q.weighted
            entry["weighted"] = w.tolist() if isinstance(w, np.ndarray) else w
        self.query_log.entries.append(entry)

    def _note_draw(self, mesh: Mesh, passed: Any) -> None:
        """Bookkeeping after a draw inside the active query (count of draws, the log)."""
        q = self._active
        if q is None:
            return
        q.draws += 1
        if self.log_queries:
            q._log_draws.append({
                "mesh": mesh.name,
                "triangles": mesh.n_triangles,
                "passed": passed.tolist() if isinstance(passed, np.ndarray) else passed,
                "state": self._state.describe(),
            })

    @contextlib.contextmanager
    def conditional_render(self, q: Query, mode: str = "wait") -> Iterator[None]:
        """glBeginConditionalRender / glEndConditionalRender: inside, draws and clears are
        discarded when ``q``'s result is 0 / False.  ``mode``: 'wait' or 'no_wait' (the
        result is always known here, so both behave as 'wait')."""
        if mode not in ("wait", "no_wait"):
            raise ValueError(f"unknown conditional render mode {mode!r}")
        if not isinstance(q, Query) or q._owner is not self:
            raise ValueError("conditional_render needs a query of this context")
        if self._condition is not None:
            raise GLError("INVALID_OPERATION", "conditional render is already active")
        if q.status == "new":
            raise GLError("INVALID_VALUE", "glBeginConditionalRender: the query was never begun")
        if q.status == "active":
            raise GLError("INVALID_OPERATION",
                          "glBeginConditionalRender: the query is still active")
        self._condition = q
        self._exec_condition(q)
        try:
            yield
        finally:
            self._condition = None
            self._exec_condition(None)

    # ---- backend hooks -----------------------------------------------------------------
    def _exec_draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
                   vcol: np.ndarray | None) -> None:
        raise NotImplementedError

    def _exec_clear(self, rgba: np.ndarray | None, depth: float | None,
                    stencil: int | None) -> None:
        raise NotImplementedError

    def _exec_query(self, q: Query, begin: bool) -> None:
        raise NotImplementedError

    def _exec_condition(self, q: Query | None) -> None:
        raise NotImplementedError

    def _run_batch(self, batch: Any) -> tuple:
        """Run a recorded ``Batch``: (counts, recorded fragments, weighted sums, item
        histograms); see ``Batch.run``."""
        raise NotImplementedError

    def _query_count(self, q: Query) -> Any:
        return q._count

    def _query_available(self, q: Query) -> bool:
        return True
