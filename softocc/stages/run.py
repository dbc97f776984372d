"""Stages 5-7 over receiver rows: the passes of each method (hq, lq, lq5) run at their
resolution(s), their counts scattered into the result's rows.

``run_rows`` is what ``softocc.sample`` and each Dask task (``softocc.distributed``) call
on their rows; ``Stage57`` is what every row shares, ``Rows`` the per-row inputs.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from .. import diagnostics
from ..auto import AUTO_PILOT, auto_pass_levels, auto_penumbra
from ..geometry import box_tree, boxes_in_frusta
from . import vertex as vx


@dataclass
class Stage57:
    """What stages 5-7 share across every receiver row: the settings (as ``sample()``
    took them), the lights, the occluder clusters ``occ_parts`` ((positions relative to
    ``origin``, triangles, name) each) with their world bounds ``occ_bounds`` (K, 2, 3),
    the lights' box ``corners`` (L, 8, 3) and ``centers`` (L, 3), their spot ``cones``
    (``vx.light_cones``) and ``color_mean`` (L,) (the mean of each light's colour, which
    scales its irradiance for resolution="auto").  World units throughout."""

    method: str
    resolution: int | str
    estimator: str
    tolerance: float
    chunk: int
    backend: str
    c_deg: float
    weighted: bool
    lights: list
    occ_parts: list
    occ_bounds: np.ndarray
    corners: np.ndarray
    centers: np.ndarray
    origin: np.ndarray
    cones: np.ndarray
    color_mean: np.ndarray
    occ_tree: tuple | None = None  # geometry.box_tree of occ_bounds: the per-job cull's

    def __post_init__(self) -> None:
        if self.occ_tree is None and len(self.occ_bounds):
            self.occ_tree = box_tree(self.occ_bounds)

    @property
    def auto_model(self) -> str:
        """The estimator whose AUTO_MODEL table resolution="auto" uses: lq's "ratio" is
        weighted (no footprint bias), which is "weighted_ratio"."""
        return ("weighted_ratio" if self.method == "lq" and self.estimator == "ratio"
                else self.estimator)

    @property
    def ncol(self) -> int:
        """Result columns: one per light, lq's one combined column."""
        return 1 if self.method == "lq" else len(self.lights)


@dataclass
class Rows:
    """Stages 5-7's per-row inputs, S sampled receiver vertices: ``rec``, the lit side of
    each light ``sides`` (S, L) (-1: unlit), the unshadowed irradiance ``e_un`` (S, L)
    (radiance units x sr) and, for lq and lq5, each row's ``far`` plane (S,) (world
    units; None for hq).  Every row's results depend on its own inputs only, so any
    split of the rows gives the same bits (``resolution="auto"`` aside: its levels come
    from every job's pilot, see ``run_rows``)."""

    rec: vx.Receivers
    sides: np.ndarray
    e_un: np.ndarray
    far: np.ndarray | None

    def __len__(self) -> int:
        return len(self.sides)

    def slice(self, a: int, b: int) -> Rows:
        """Rows a ... b - 1."""
        r = self.rec
        return Rows(vx.Receivers(r.points[a:b], r.normals[a:b], r.eyes[a:b], r.near[a:b]),
                    self.sides[a:b], self.e_un[a:b], None if self.far is None
                    else self.far[a:b])


@dataclass
class RowsResult:
    """``run_rows``' outputs for S rows and the result's columns: ``counts``,
    ``unoccluded``, ``resolution`` (S, ncol) int64, ``w_occluded`` / ``w_unoccluded``
    (S, ncol) float64 sr (None unless weighted), ``known`` (S, ncol) bool; ``run``: the
    counters of the "5-7 per vertex" stats; ``lq``: for lq the diagnostics' inputs per job
    (row (J,), footprint pixels (J, L), in_view (J, L), lit (J, L)), else None.
    ``pilots``: with ``pilot_only`` (resolution="auto"), per pass the pilot's
    ``(res, found, e_job, penumbra, shadowed)`` (see ``_Runner.scatter``) instead."""

    counts: np.ndarray
    unoccluded: np.ndarray
    resolution: np.ndarray
    w_occluded: np.ndarray | None
    w_unoccluded: np.ndarray | None
    known: np.ndarray
    run: dict
    lq: tuple | None = None
    pilots: list | None = None


def run_rows(shared: Stage57, rows: Rows, bar: _Progress | None = None,
             levels: dict | None = None, pilot_only: bool = False,
             reuse=None, contexts: dict | None = None) -> RowsResult:  # noqa: ANN001
    """Stages 5-7 on ``rows`` alone: build their passes, run them, return their results.

    ``resolution="auto"`` draws the jobs an occluder reaches at AUTO_PILOT, then picks each
    job's R from the pilots of *every* job of its pass (``auto_pass_levels``), so a caller
    that splits the rows runs them twice: first with ``pilot_only`` (per pass the pilot's
    results and what the level choice needs, in ``pilots``), then with ``levels``:
    ``{"passes": [(pilot res, pilot found, final res) per pass], "run": the first round's
    counters}``, the final res this rows' slice of ``auto_pass_levels`` over all the rows'
    pilots concatenated in row order; only the jobs whose R changed are drawn again.
    ``reuse(points, normals, lights, mvps) -> (keep, old)``: hq's minimal recomputation
    (``_reusable``).  ``contexts``: a dict of contexts by R to draw on (kept
    by the caller across calls; a fresh one by default)."""
    n = len(rows)
    local = np.arange(n)
    out = _Counts(n, shared.ncol, shared.weighted)
    runner = _Runner(shared, bar, rows.rec, rows.e_un * shared.color_mean[None], levels,
                     pilot_only)
    if contexts is not None:
        runner.contexts = contexts
    rec, sides, corners, centers = rows.rec, rows.sides, shared.corners, shared.centers
    max_half_tan = float(np.tan(np.radians(90.0 - shared.c_deg / 2)))
    lq = None
    if shared.method == "hq":
        p, jv, jl = vx.hq_pass(rec, sides, corners, centers, max_half_tan)
        if reuse is not None:
            keep, old = reuse(rec.points[jv], rec.normals[jv], jl, p.mvps)
            out.put(jv[keep], jl[keep], *(a[keep] for a in old),
                    np.full(int(keep.sum()), shared.resolution))
            runner.run["reused"] = int(keep.sum())
            p, jv, jl = p.subset(~keep), jv[~keep], jl[~keep]
        runner.scatter(p, [(0, np.arange(len(jv)), jl)], out, local)
    elif shared.method == "lq":
        p = vx.lq_pass(rec, sides, rows.far, shared.c_deg)
        half_tan = float(np.tan(np.radians(180.0 - shared.c_deg) / 2))
        intensity = np.array([lt.intensity for lt in shared.lights])
        pixels, in_view = diagnostics.lq_footprint(
            p.mvps, rec.points[p.vertex], rec.normals[p.vertex], centers,
            rows.e_un[p.vertex] / np.maximum(intensity, 1e-300), half_tan)
        lit = sides[p.vertex] >= 0
        runner.scatter(p, [(0, np.arange(len(p.vertex)), np.zeros(len(p.vertex), int))],
                       out, local, diagnostics.lq_resolution(pixels, lit & in_view))
        lq = (p.vertex, pixels, in_view, lit)
    else:
        camera, cam_mvps = vx.lq5_assign(rec, sides, corners, centers, rows.far)
        p, jc = vx.lq5_pass(rec, sides, camera, cam_mvps)
        assign = []
        for i in range(len(shared.lights)):
            (mine,) = np.nonzero(camera[p.vertex, i] == jc)
            assign.append((i, mine, np.full(len(mine), i)))
        runner.scatter(p, assign, out, local)
        fallback = (camera < 0) & (sides >= 0)
        runner.run["hq fallbacks"] = int(fallback.sum())
        if fallback.any():
            p, jv, jl = vx.hq_pass(rec, np.where(fallback, sides, -1), corners, centers,
                                   max_half_tan)
            runner.scatter(p, [(0, np.arange(len(jv)), jl)], out, local)
    return RowsResult(out.counts, out.unoccluded, out.resolution, out.w_occluded,
                      out.w_unoccluded, out.known, runner.run, lq, runner.pilots)


class _Counts:
    """The per-(vertex, column) outputs of stages 5-7, filled pass by pass."""

    def __init__(self, V: int, ncol: int, weighted: bool) -> None:
        self.counts = np.zeros((V, ncol), dtype=np.int64)
        self.unoccluded = np.zeros((V, ncol), dtype=np.int64)
        self.resolution = np.zeros((V, ncol), dtype=np.int64)
        self.w_occluded = np.zeros((V, ncol)) if weighted else None
        self.w_unoccluded = np.zeros((V, ncol)) if weighted else None
        self.known = np.zeros((V, ncol), dtype=bool)

    def put(self, rows: np.ndarray, cols: np.ndarray, occ: np.ndarray, unocc: np.ndarray,
            w_occ: np.ndarray | None, w_unocc: np.ndarray | None, res: np.ndarray) -> None:
        self.counts[rows, cols] = occ
        self.unoccluded[rows, cols] = unocc
        self.resolution[rows, cols] = res
        if self.w_occluded is not None:
            self.w_occluded[rows, cols] = w_occ
            self.w_unoccluded[rows, cols] = w_unocc


class _Runner:
    """Runs passes at their resolution(s): one context (and its meshes) per R, jobs split
    by the R that ``resolution="auto"`` picks for them; collects the statistics."""

    def __init__(self, shared: Stage57, bar: _Progress | None, rec: vx.Receivers,
                 e_un: np.ndarray, levels: dict | None, pilot_only: bool) -> None:
        from .. import create_context

        self.create_context, self.backend = create_context, shared.backend
        self.occ_parts, self.occ_bounds = shared.occ_parts, shared.occ_bounds
        self.occ_tree = shared.occ_tree
        self.lights, self.chunk = shared.lights, shared.chunk
        self.bar, self.rec, self.e_un = bar, rec, e_un
        self.tick = None if bar is None else bar.update
        self.corners, self.origin, self.cones = shared.corners, shared.origin, shared.cones
        self.resolution, self.tolerance = shared.resolution, shared.tolerance
        self.estimator, self.weighted = shared.auto_model, shared.weighted
        # Given auto levels (with the pilots), one per pass in order; or, pilot_only, each
        # pass's pilot.
        self.levels = None if levels is None else list(levels["passes"])
        self.pilots = [] if pilot_only else None
        self.contexts: dict[int, tuple] = {}
        self.run = {"jobs": 0, "queries": 0, "queries known without drawing": 0,
                    "occluder_draws": 0, "hq fallbacks": 0, "query seconds": 0.0}
        if levels is not None:  # the first round's counters (its pilots' draws)
            self.run |= {k: v for k, v in levels["run"].items() if not isinstance(v, dict)}
        if shared.resolution == "auto" and not pilot_only:
            self.run["jobs per resolution"] = {}
            if levels is None:  # the caller of a split run sums these itself
                self.run["auto"] = {"pilot jobs": 0, "penumbra jobs": 0, "redrawn": 0,
                                    "modelled error": 0.0, "budget": 0.0}

    def context(self, R: int) -> tuple:
        """(context, occluder meshes, light meshes) of an R x R viewport."""
        if R not in self.contexts:
            ctx = self.create_context(R, R, backend=self.backend)
            occ = [ctx.mesh(pos, tri, name=name) for pos, tri, name in self.occ_parts]
            lights = [ctx.mesh(np.asarray(lt.positions, np.float64) - self.origin,
                               lt.triangles, name=lt.name) for lt in self.lights]
            self.contexts[R] = ctx, occ, lights, ctx.mesh(*vx.HORIZON, name="horizon")
        return self.contexts[R]

    def scatter(self, p: vx.Pass, assign: list, out: _Counts, sv: np.ndarray,
                least: np.ndarray | None = None) -> None:
        """Run pass ``p`` and store group g's result of jobs ``jobs`` in column ``cols``
        of the receivers' rows, for each (g, jobs, cols) of ``assign``.  ``least`` (J,):
        the smallest R resolution="auto" may give each job."""
        J = len(p)
        G = p.n_groups
        if self.bar is not None:
            self.bar.add(J)
        found = (np.zeros((J, G), np.int64), np.zeros((J, G), np.int64), np.zeros((J, G)),
                 np.zeros((J, G)))
        if self.resolution == "auto":
            if self.levels is not None:
                # The second round of a split run: the pilots are the first round's.
                res0, found, res = self.levels.pop(0)
                found = tuple(np.array(a) for a in found)
            else:
                # No occluder reaches the frustum: visibility 1 without drawing anything.
                free = ~self._reached(p)
                self.run["queries known without drawing"] += 2 * G * int(free.sum())
                if self.tick is not None:
                    self.tick(int(free.sum()))  # done already
                res0 = np.where(free, 0, AUTO_PILOT)
                if least is not None:
                    res0 = np.where(free, 0, np.maximum(res0, least))
                self._draw(p, res0, np.flatnonzero(~free), found, self.tick)
                pilot = (res0, found, *self._auto_pilot(p, free, found))
                if self.pilots is not None:
                    self.pilots.append(pilot)
                    return
                (res,), stats = auto_pass_levels([pilot], self.tolerance, self.estimator)
                for k, v in stats.items():
                    self.run["auto"][k] += v
            self._draw(p, res, np.flatnonzero(res != res0), found, None)
            per = self.run["jobs per resolution"]
            for R in np.unique(res[res > 0]):
                per[int(R)] = per.get(int(R), 0) + int((res == R).sum())
        else:
            res = np.full(J, self.resolution)
            self._draw(p, res, np.arange(J), found, self.tick)
        occ, unocc, w_occ, w_unocc = found
        for g, jobs, cols in assign:
            out.put(sv[p.vertex[jobs]], cols, occ[jobs, g], unocc[jobs, g], w_occ[jobs, g],
                    w_unocc[jobs, g], res[jobs])
            out.known[sv[p.vertex[jobs]], cols] = res[jobs] == 0

    def _reached(self, p: vx.Pass) -> np.ndarray:
        """(J,) bool: some occluder cluster meets the job's frustum above its receiver
        plane (the cull ``run_pass`` makes), chunk by chunk."""
        J = len(p)
        out = np.zeros(J, dtype=bool)
        if not len(self.occ_bounds):
            return out
        rec = self.rec
        for j0 in range(0, J, self.chunk):
            j1 = min(J, j0 + self.chunk)
            v = p.vertex[j0:j1]
            planes = vx.receiver_planes(rec.normals[v], rec.points[v], rec.near[v] * 0.05,
                                        p.members(slice(j0, j1)), self.corners)
            out[j0:j1] = boxes_in_frusta(p.frusta(slice(j0, j1)), self.occ_bounds,
                                         planes, self.occ_tree, by_box=True).any(axis=0)
        return out

    def _draw(self, p: vx.Pass, res: np.ndarray, jobs: np.ndarray, found: tuple,
              tick) -> None:  # noqa: ANN001
        """Run the jobs ``jobs`` of pass ``p``, each at its R ``res[job]``, and write their
        counts and weighted sums into the (J, G) arrays ``found``; ``tick``: the progress
        callback or None."""
        for R in np.unique(res[jobs]):
            sel = jobs[res[jobs] == R]
            ctx, occ_meshes, light_meshes, horizon = self.context(int(R))
            r = vx.run_pass(ctx, p.subset(sel), occ_meshes, self.occ_bounds, light_meshes,
                            self.chunk, tick, self.weighted, self.rec, self.corners,
                            self.origin, horizon, self.cones, self.occ_tree)
            found[0][sel], found[1][sel] = r.occluded, r.unoccluded
            if r.w_occluded is not None:
                found[2][sel], found[3][sel] = r.w_occluded, r.w_unoccluded
            for key in ("jobs", "queries", "queries known without drawing", "occluder_draws",
                        "query seconds"):
                self.run[key] += r.stats[key]

    def _auto_pilot(self, p: vx.Pass, free: np.ndarray, found: tuple) -> tuple:
        """resolution="auto" after the pilot: per job the unshadowed irradiance its groups
        cover (J,), its class (J,) bool (penumbra: a partial shadow on the light, or too few
        light pixels to tell) and the shadowed irradiance (J, G) estimated from the pilot's
        fractions, which the tolerance is relative to."""
        occ, unocc, w_occ, w_unocc = found
        J, G = occ.shape
        e = np.zeros((J, G))  # the unshadowed irradiance each job's groups cover
        for j0 in range(0, J, self.chunk):
            j1 = min(J, j0 + self.chunk)
            v = p.vertex[j0:j1]
            for g, group in enumerate(p.members(slice(j0, j1))):
                for light, _, on in group:
                    e[j0:j1, g] += on * self.e_un[v, light]
        a, b = (w_occ, w_unocc) if self.weighted else (occ, unocc)
        frac = np.where(free[:, None], 1.0, a / np.where(b > 0, b, 1.0))
        penumbra = auto_penumbra(e, a, b, unocc, self.estimator).any(axis=1)
        return e.sum(axis=1), penumbra, e * frac


# Seconds between the progress lines written when stderr is not a terminal.
PROGRESS_INTERVAL = 5.0
LINE_FORMAT = "{desc}: {n_fmt}/{total_fmt} {unit}s ({percentage:.0f}%), {elapsed} elapsed, " \
    "ETA {remaining}"


class _Progress:
    """Jobs done out of the jobs known so far, with an ETA, on stderr: a tqdm bar on a
    terminal; elsewhere (a log, a pipe) a plain line every PROGRESS_INTERVAL seconds and a
    last one at the end, so a log gets lines, not carriage returns."""

    def __init__(self, desc: str) -> None:
        from tqdm import tqdm

        self.desc, self.n, self.total, self.shown = desc, 0, 0, None
        self.start = self.last = time.perf_counter()
        self.bar = (tqdm(desc=desc, total=0, unit="job", leave=False)
                    if sys.stderr.isatty() else None)

    def add(self, jobs: int) -> None:
        """Jobs about to be run join the total."""
        self.total += jobs
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.refresh()

    def update(self, jobs: int) -> None:
        """``jobs`` more are done."""
        self.n += jobs
        if self.bar is not None:
            self.bar.update(jobs)
        elif time.perf_counter() - self.last >= PROGRESS_INTERVAL:
            self._line()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.shown is not None and self.shown != self.n:
            self._line()  # a log that had lines gets the last one too

    def _line(self) -> None:
        from tqdm import tqdm

        self.last = time.perf_counter()
        self.shown = self.n
        print(tqdm.format_meter(self.n, max(self.total, 1), self.last - self.start,
                                prefix=self.desc, unit="job", bar_format=LINE_FORMAT),
              file=sys.stderr, flush=True)
