"""Batches: one recorded command list, run as many independent jobs in one call.

The per-vertex sampling pattern is thousands of tiny queries that differ only in their
matrices.  A batch records the commands once, with the state API of a context, and takes
per-job arrays where jobs differ: ``mvp`` of shape (J, 4, 4) and ``enabled`` (J,) per
draw.  ``run()`` (or reading any result) executes all J jobs; each starts from a copy of
the context's framebuffer as it is then, and none changes it.  A job's results equal those
of the same calls made one by one on a fresh copy of the context.

    b = ctx.batch(jobs=len(mvps))
    b.clear(depth=1.0)
    b.draw(occluders, mvp=mvps)
    b.depth_mask = False
    q = b.query("samples_passed")
    with q:
        b.draw(light, mvp=mvps)
    counts = q.result            # (J,) int64

``b.items(weights=W)`` reduces each job's color buffer, at that point of the command list,
to a sparse histogram of item ids (see softocc.pipeline.items): ``.result`` is an
``ItemHistogram`` with one row per job.  The compiled pass keeps up to H x W entries per
job and items command until it compresses them: 12 bytes x J x H x W.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry import form_factor_table, form_factor_weights
from .context import BaseContext, Query
from .items import ItemHistogram
from .mesh import Mesh, as_float_array


@dataclass(frozen=True)
class FormFactorWeights:
    """Per-job weights of a weighted query given by their closed form instead of an image:
    ``geometry.form_factor_weights(mvps, normals, R, cones)``, pixel solid angle times the
    receiver's cosine (and a spot's cone), for (J, 4, 4) float64 world-to-clip ``mvps``
    of symmetric perspective frusta on the whole R x R framebuffer, (J, 3) unit world
    ``normals``, optional (J, 4) ``cones``.  The software backend computes each job's
    weights inside the compiled pass, only where its queries' draws can reach, once per
    job for every query that shares the object: the same float32 weights as the image,
    so the same sums bit for bit; other backends get the image.

        ff = FormFactorWeights(mvps, normals)
        q = b.query("samples_passed", weights=ff)
    """

    mvps: np.ndarray
    normals: np.ndarray
    cones: np.ndarray | None = None

    def image(self, R: int) -> np.ndarray:
        """The (J, R, R) float32 weight images (rows bottom-up)."""
        return form_factor_weights(self.mvps, self.normals, R, self.cones)

    def table(self) -> np.ndarray:
        """(J, 8) float64: the per-job constants the compiled pass reads
        (``geometry.form_factor_table``)."""
        return form_factor_table(self.mvps, self.normals, self.cones)


class Items:
    """A batch's items command; ``result`` (running the batch if it has not run) is the
    ``ItemHistogram`` of every job's color buffer at that point."""

    def __init__(self, batch: Batch, weights: np.ndarray | None) -> None:
        self._batch = batch
        self.weights = weights
        self._result: ItemHistogram | None = None

    @property
    def result(self) -> ItemHistogram:
        """(J jobs) the item ids each job's color buffer showed, with summed weights."""
        self._batch.run()
        assert self._result is not None
        return self._result


class Batch(BaseContext):
    """A recorder of commands for ``jobs`` independent jobs on ``ctx``'s framebuffer size;
    the state starts as ``ctx``'s state when the batch is made."""

    # Skip the draws that cannot change any result (softocc.raster.cull: the same results
    # bit for bit).  False (on a batch, or on the class for every batch) runs every draw:
    # for tests and comparisons.
    cull: bool = True

    def __init__(self, ctx: BaseContext, jobs: int) -> None:
        jobs = self._check_int(jobs, "jobs")
        if jobs < 1:
            raise ValueError(f"a batch needs at least one job, got {jobs}")
        super().__init__(ctx.width, ctx.height, log_queries=ctx.log_queries,
                         samples=ctx.samples)
        self.backend = ctx.backend
        self.jobs = jobs
        self._parent = ctx
        self._state = ctx._state.copy()
        self.commands: list[tuple] = []
        # One result slot per begin, so that a query begun twice keeps both results.
        self.slots: list[Query] = []
        self._slot: dict[Query, int] = {}
        self._ended: list[tuple[Query, int, list]] = []
        self.item_slots: list[Items] = []
        self._ran = False
        # After the run, per reason the number of draws (job by job) made and not made,
        # on backends that cull (``{}`` on the others).
        self.draw_stats: dict[str, int] = {}

    def _mesh_owner(self) -> BaseContext:
        return self._parent

    def _adopt_mesh(self, mesh: Mesh) -> None:
        self._parent._adopt_mesh(mesh)

    def _check_open(self) -> None:
        if self._ran:
            raise ValueError("this batch has already run; record a new batch")

    def _check_mvp(self, mvp: object) -> np.ndarray | None:
        if mvp is None:
            return None
        a = np.asarray(mvp)
        if a.ndim == 3:
            if a.shape != (self.jobs, 4, 4):
                raise ValueError(f"per-job mvp must have shape ({self.jobs}, 4, 4), got {a.shape}")
            return as_float_array(a, "mvp", (self.jobs, 4, 4))
        return super()._check_mvp(mvp)

    def draw(self, mesh: Mesh, mvp: object = None, color: object = (1, 1, 1, 1),
             colors: object = None, enabled: object = None) -> None:
        """Record a draw for every job: ``mvp`` (4, 4) shared or (J, 4, 4) per job;
        ``enabled`` (J,) bool skips the draw in the jobs where it is False."""
        self._check_open()
        if enabled is None:
            self._enabled = None
        else:
            e = np.asarray(enabled)
            if e.shape != (self.jobs,) or e.dtype != bool:
                raise ValueError(f"enabled must be a ({self.jobs},) bool array, got "
                                 f"{e.dtype} {e.shape}")
            self._enabled = np.ascontiguousarray(e)
        super().draw(mesh, mvp, color, colors)

    def _exec_draw(self, mesh: Mesh, mvp: np.ndarray | None, rgba: np.ndarray,
                   vcol: np.ndarray | None) -> None:
        self.commands.append(("draw", mesh, mvp, rgba, vcol, self._state.pack(),
                              getattr(self, "_enabled", None)))
        self._enabled = None
        self._note_draw(mesh, None)

    def clear(self, color: object = None, depth: float | None = None,
              stencil: int | None = None) -> None:
        """Record a clear for every job (see BaseContext.clear)."""
        self._check_open()
        super().clear(color, depth, stencil)

    def _exec_clear(self, rgba: np.ndarray | None, depth: float | None,
                    stencil: int | None) -> None:
        self.commands.append(("clear", self._state.pack(), rgba, depth, stencil))

    def _check_weights(self, weights: object) -> Any:
        last = getattr(self, "_last_weights", None)
        if last is not None and last[0] is weights:
            return last[1]  # the same array for another query: validated already
        if isinstance(weights, FormFactorWeights):
            out: Any = self._check_form_factor(weights)
            self._last_weights: tuple[object, Any] = (weights, out)
            return out
        a = np.asarray(weights)
        if a.ndim == 3:
            out = as_float_array(a, "weights", (self.jobs, self.height, self.width))
        else:
            out = super()._check_weights(weights)
        self._last_weights = (weights, out)
        return out

    def _check_form_factor(self, ff: FormFactorWeights) -> FormFactorWeights | np.ndarray:
        """A valid ``FormFactorWeights`` (float64 copies), or its images on a backend
        other than the software one; ValueError naming what is wrong."""
        if self.width != self.height:
            raise ValueError("form-factor weights need a square framebuffer, got "
                             f"{self.width} x {self.height}")
        J = self.jobs
        mvps = np.asarray(ff.mvps, dtype=np.float64)
        normals = np.asarray(ff.normals, dtype=np.float64)
        cones = None if ff.cones is None else np.asarray(ff.cones, dtype=np.float64)
        for name, a, shape in (("mvps", mvps, (J, 4, 4)), ("normals", normals, (J, 3)),
                               ("cones", cones, (J, 4))):
            if a is not None and (a.shape != shape or not np.isfinite(a).all()):
                raise ValueError(f"form-factor {name} must be finite, of shape {shape}, got "
                                 f"{a.shape}")
        checked = FormFactorWeights(np.ascontiguousarray(mvps), np.ascontiguousarray(normals),
                                    None if cones is None else np.ascontiguousarray(cones))
        if self.backend != "soft":
            return checked.image(self.width)
        return checked

    def items(self, weights: object = None) -> Items:  # type: ignore[override]
        """Record an items command: each job's color buffer, as it is here, reduced to
        the histogram of its item ids weighted by ``weights`` ((H, W) shared or (J, H, W)
        per job; 1 per pixel when None).  Returns the handle whose ``result`` is the
        ``ItemHistogram``."""
        self._check_open()
        self._check_single_sample()
        h = Items(self, None if weights is None else self._check_weights(weights))
        self.commands.append(("items", h, len(self.item_slots)))
        self.item_slots.append(h)
        return h

    def _begin_query(self, q: Query) -> None:
        self._check_open()
        super()._begin_query(q)

    def _exec_query(self, q: Query, begin: bool) -> None:
        if begin:
            self._slot[q] = len(self.slots)
            self.slots.append(q)
        self.commands.append(("begin" if begin else "end", q, self._slot[q]))

    def _exec_condition(self, q: Query | None) -> None:
        self._check_open()
        self.commands.append(("condition", q, None if q is None else self._slot[q]))

    def _log(self, q: Query) -> None:
        # Logged after the run, when results exist.
        self._ended.append((q, self._slot[q], q._log_draws))

    def run(self) -> None:
        """Execute every job (once); results become readable.  The backend's
        ``_run_batch(batch)`` returns (counts (J, len(slots)) int64, {slot: (J, H, W)
        uint32 fragments of recording queries}, weighted sums (J, len(slots)) float64, one
        ItemHistogram per items command)."""
        if self._ran:
            return
        if self._active is not None:
            raise ValueError("cannot run a batch while one of its queries is active")
        counts, frags, wsums, items = self._parent._run_batch(self)
        self._ran = True
        for h, hist in zip(self.item_slots, items, strict=True):
            h._result = hist
        for q, slot in self._slot.items():  # each query's latest begin
            q._count = counts[:, slot]
            q._wsum = wsums[:, slot]
            if q.record:
                q._fragments = frags[slot]
        for q, slot, draws in self._ended:
            res = counts[:, slot] if q.target == "samples_passed" else counts[:, slot] > 0
            entry = {
                "index": len(self._parent.query_log),
                "target": q.target,
                "jobs": self.jobs,
                "result": res.tolist(),
                "draws": draws,
            }
            if q.weights is not None:
                entry["weighted"] = wsums[:, slot].tolist()
            self._parent.query_log.entries.append(entry)

    def _query_count(self, q: Query) -> Any:
        self.run()
        return q._count

    def _query_available(self, q: Query) -> bool:
        return self._ran

    def __enter__(self) -> Batch:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if exc_type is None:
            self.run()
