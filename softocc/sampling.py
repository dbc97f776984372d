"""``softocc.sample``: the staged per-vertex area-light visibility algorithm on a scene.

It speaks only the public pipeline API (contexts, meshes, batches, queries), so it runs
unchanged on the software backend and on the moderngl adapter.
"""

from __future__ import annotations

import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import diagnostics, kernel_cache
from .auto import (
    AUTO_LEVELS,
    AUTO_PILOT,
    auto_pass_levels,
    auto_penumbra,
)
from .geometry import boxes_in_frusta, clusters
from .lighting import polygon_irradiance
from .result import SampleResult
from .stages import light as light_stage
from .stages import vertex as vx
from .stages import view

METHODS = ("hq", "lq", "lq5")
ESTIMATORS = ("ratio", "weighted", "weighted_ratio")



def unique_receivers(objects: list, faces: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Unique (position, normal) vertices of ``objects``; ``faces[k]`` (M_k,) bool marks
    the faces that survived culling.  Returns (points (V, 3), normals (V, 3), sampled (V,)
    bool: used by a surviving face, object_vertices: per object (N_k,) row in the result)."""
    rows = np.concatenate([np.hstack([o.positions, o.normals]) for o in objects]) \
        if objects else np.zeros((0, 6))
    # Unique rows by their bytes (several times quicker than np.unique(axis=0)); + 0.0
    # turns -0.0 into 0.0 first, so equal values are equal bytes.
    rows = np.ascontiguousarray(rows, dtype=np.float64) + 0.0
    _, first, inverse = np.unique(rows.view(np.dtype((np.void, 48))).ravel(),
                                  return_index=True, return_inverse=True)
    uniq = rows[first]
    inverse = inverse.reshape(-1)
    sampled = np.zeros(len(uniq), dtype=bool)
    per_object = []
    start = 0
    for o, keep in zip(objects, faces, strict=True):
        idx = inverse[start:start + len(o.positions)]
        per_object.append(idx)
        sampled[idx[o.triangles[keep].reshape(-1)]] = True
        start += len(o.positions)
    return uniq[:, :3], uniq[:, 3:], sampled, per_object


def sample(scene, method: str = "hq", resolution: int | str = 32, backend: str = "soft",  # noqa: ANN001 - softocc.scene.Scene
           mode: str | None = None, occluders: str = "all", c_deg: float = 10.0,
           progress: bool = False, chunk: int = 8192, cluster: int = 1024,
           reuse: tuple | None = None, estimator: str = "ratio",
           tolerance: float = 1e-3, receivers: list[str] | None = None,
           client: object = None, store: str | Path | None = None) -> SampleResult:
    """Run stages 1-7 on ``scene`` and return the per-vertex ``SampleResult``.

    ``method``: "hq", "lq" or "lq5"; ``resolution``: the side R of each query's R x R
    viewport, or "auto": jobs no occluder reaches are decided without drawing, the others
    drawn at AUTO_PILOT and those whose modelled error needs it drawn again at up to 256
    (``auto_resolution``), for a mean irradiance error (over the sampled vertices, relative
    to their mean shadowed irradiance, as ``tools/bench.py`` measures it) of at most
    ``tolerance``; a warning says when the error model cannot reach it (an lq job gets at
    least the R at which each of its lights covers 4 pixels, up to 1024); ``estimator``:
    "ratio" (analytic unshadowed irradiance x visibility: the seed's counts made physical;
    ``lq``'s visibility is already weighted, so there it equals "weighted_ratio") or
    "weighted" (weighted queries summing each visible light pixel's solid
    angle x receiver cosine: unbiased as R grows) or "weighted_ratio" (the analytic
    unshadowed irradiance x the weighted queries' visible fraction; the most accurate per
    pixel); ``mode``: "perspective" (needs a
    camera) or "global" (every vertex, stages 1, 2 and 4 skipped), default by whether
    the scene has a camera; ``occluders``: "all"
    (every object that survives stage 3 casts shadows) or "receivers" (the seed's
    behaviour: only the objects left in the array, so objects the camera culled cast no
    shadows); ``c_deg``: the constant C of the 180 - C fields of view; ``cluster``: the
    largest occluder cluster, in triangles (large meshes are split so that each query
    frustum draws only the clusters it can see); ``chunk``: jobs per batch.

    ``receivers``: names of the only objects whose vertices are sampled (default every
    object); the others still cast shadows.

    ``reuse=(old_scene, old_result)`` is the seed's unfinished "minimal recomputation"
    for a scene that changed (``hq`` only, same settings, light meshes (their intensity and
    colour may change), camera and scene bounds): a (vertex, light)
    query pair runs again only when the vertex is new or its frustum meets the old or new
    bounds of an object that changed; every other pair keeps its old counts, which equal
    what a full run would give.  ``result.stats`` counts the reused pairs.

    ``progress=True`` shows the jobs done of the total, with an ETA, on stderr.  Where the
    result would be silently wrong, ``UserWarning``s name the cause (``softocc.diagnostics``:
    lq's lights too small for its view or outside it, a light no query saw, a light facing
    away from everything, an all-zero result, a camera inside a closed object).  Each
    stage's stats give its "seconds" and the "compile seconds" numba spent in it.

    ``client``: run stages 5-7 on a Dask cluster (``softocc.distributed``, the extra
    ``softocc[dask]``): a ``dask.distributed.Client``, a scheduler address
    ("tcp://host:port") or "local" (a ``LocalCluster`` on this machine); stages 1-4 run
    here, chunks of receiver rows run on the workers, and the result is bit-identical to
    the single-process one.  ``store``: with ``client``, a directory the workers write
    each chunk's results to (one .npz per chunk), which a rerun with the same scene and
    settings resumes, skipping the chunks already there.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")
    if occluders not in ("all", "receivers"):
        raise ValueError(f"occluders must be 'all' or 'receivers', got {occluders!r}")
    if resolution != "auto" and (
            isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer))
            or not 1 <= resolution <= 4096):
        raise ValueError(f"resolution must be an integer in [1, 4096] or 'auto', got "
                         f"{resolution!r}")
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; expected one of {ESTIMATORS}")
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.floating)) \
            or not 0 < tolerance < 1:
        raise ValueError(f"tolerance must be a relative error in (0, 1), got {tolerance!r}")
    mode = mode or scene.mode
    if mode not in ("perspective", "global"):
        raise ValueError(f"mode must be 'perspective' or 'global', got {mode!r}")
    if mode == "perspective" and scene.camera is None:
        raise ValueError("perspective mode needs a camera in the scene")
    if isinstance(cluster, bool) or not isinstance(cluster, (int, np.integer)) or cluster < 1:
        raise ValueError(f"cluster must be a positive integer, got {cluster!r}")
    if not 0.0 < c_deg < 90.0:
        raise ValueError(f"c_deg must lie in (0, 90) degrees, got {c_deg}")
    if reuse is not None and (method != "hq" or occluders != "all" or resolution == "auto"):
        raise ValueError("reuse (minimal recomputation) works with method='hq', "
                         "occluders='all' and a fixed resolution only")
    if method == "lq" and estimator == "weighted" and len({
            (lt.intensity, *np.asarray(lt.color, dtype=float).tolist())
            for lt in scene.lights}) > 1:
        raise ValueError("estimator='weighted' with method='lq' needs lights of one radiance "
                         "and color: lq counts every light in one query")
    if client is None and store is not None:
        raise ValueError("store (chunked results on disk) needs a client")
    if client is not None:
        if reuse is not None:
            raise ValueError("reuse (minimal recomputation) runs in one process: no client")
        from . import distributed

        distributed.check(client)  # an unreachable scheduler fails before stages 1-4

    objects, lights = list(scene.objects), list(scene.lights)
    K, L = len(objects), len(lights)
    stats: dict = {}
    bounds = np.array([o.bounds for o in objects]).reshape(K, 2, 3)
    scale = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
    cam = scene.camera if mode == "perspective" else None
    depth = (cam.far - cam.near) if cam is not None else 2.0 * scale

    # Stages 1 and 2: what the camera sees (perspective only).
    visible = np.ones(K, dtype=bool)
    light_on = np.ones(L, dtype=bool)
    if cam is not None:
        diagnostics.check_camera(scene)
        t = _clock()
        visible = view.view_cull(cam, bounds)
        view_pass = visible.copy()
        cam_mvp = view.camera_matrix(cam)
        for i, light in enumerate(lights):
            sides = light_stage.light_sides(light)
            if sides and light_stage.enters_stage3(light):
                light_on[i] = any(view.points_in_frustum(cam_mvp, light_stage.frustum_corners(
                    light_stage.light_frustum(light, n, depth, c_deg))) for n in sides)
        stats["1 view frustum"] = {"objects in": K, "objects out": int(visible.sum()),
                                   "lights in": L, "lights out": int(light_on.sum()),
                                   **_lap(t)}
        t = _clock()
        before = visible.copy()
        visible = view.view_occlusion(cam, objects, visible, backend)
        stats["2 view occlusion"] = {"objects in": int(before.sum()),
                                     "objects out": int(visible.sum()),
                                     "queries": int(before.sum()),
                                     **_lap(t)}

    # Stage 3: light frusta (every mode).
    t = _clock()
    active = [light for light, on in zip(lights, light_on, strict=True) if on]
    in_light = light_stage.light_cull(active, bounds, depth, c_deg) if active \
        else np.zeros(K, dtype=bool)
    receivers_obj = visible & in_light
    culled_by = np.zeros(K, dtype=np.int64)
    if cam is not None:
        culled_by[~view_pass] = 1
        culled_by[view_pass & ~visible] = 2
    culled_by[(culled_by == 0) & ~in_light] = 3
    occluder_obj = in_light if occluders == "all" else receivers_obj
    stats["3 light frustum"] = {"objects in": int(visible.sum()),
                                "objects out": int(receivers_obj.sum()),
                                "occluders": int(occluder_obj.sum()),
                                **_lap(t)}

    if receivers is not None:
        names = [o.name for o in objects]
        unknown = sorted(set(receivers) - set(names))
        if unknown:
            raise ValueError(f"receivers names no object of the scene: {unknown}")
        receivers_obj = receivers_obj & np.isin(names, list(receivers))

    # Stage 4: back faces of the receivers (perspective only).
    t = _clock()
    faces = []
    for k, o in enumerate(objects):
        if not receivers_obj[k]:
            faces.append(np.zeros(len(o.triangles), dtype=bool))
        elif cam is not None and not getattr(o, "two_sided", False):
            faces.append(view.backface_cull(np.asarray(cam.eye), o.positions, o.triangles))
        else:
            faces.append(np.ones(len(o.triangles), dtype=bool))
    points, normals, sampled, per_object = unique_receivers(objects, faces)
    n_faces = int(sum(len(o.triangles) for k, o in enumerate(objects) if receivers_obj[k]))
    stats["4 back faces"] = {"faces in": n_faces, "faces out": int(sum(f.sum() for f in faces)),
                             "vertices out": int(sampled.sum()),
                             "skipped": cam is None, **_lap(t)}

    # Stages 5-7: per-vertex light tests, frusta, occluder culling, occlusion queries.
    t = _clock()
    V = len(points)
    sv = np.flatnonzero(sampled)
    rec = vx.Receivers(points[sv], normals[sv], points[sv] + normals[sv] * (1e-5 * scale),
                       np.full(len(sv), 1e-4 * scale))
    sides = np.full((len(sv), L), -1)
    for i, light in enumerate(lights):
        if light_on[i]:
            sides[:, i] = light_stage.lit_sides(light, rec.points, rec.normals)
    on = np.flatnonzero(light_on)
    every = np.concatenate([o.positions for o in objects])
    diagnostics.check_reach([lights[i].name for i in on], (sides[:, on] >= 0).any(axis=0),
                            [_in_front(lights[i], every) for i in on], len(sv))
    # The analytic unshadowed irradiance first: the ratio estimator scales it, and the
    # automatic resolution spends pixels where it is large.
    e_un = np.zeros((len(sv), L))
    for i, light in enumerate(lights):
        lit = sides[:, i] >= 0
        if lit.any():
            e_un[lit, i] = polygon_irradiance(rec.points[lit], rec.normals[lit],
                                              light.positions, light.triangles,
                                              light.intensity, light.two_sided,
                                              light.normal, light.angle)
        if light.kind == "spot":
            # No point of the spot's light reaches the vertex within its cone: no query.
            sides[e_un[:, i] == 0, i] = -1
    colors = np.array([np.asarray(lt.color, dtype=np.float64) for lt in lights]).reshape(L, 3)
    ncol = 1 if method == "lq" else L
    # lq's one query mixes lights seen anywhere in its 170-degree view, so its counts weigh
    # a pixel at the rim ~1/cos^3 more per steradian than one on the axis: its result is
    # always the weighted queries' (solid angle x receiver cosine) fraction.
    weighted = estimator != "ratio" or method == "lq"
    # Occluders as clusters: a frustum skips the parts of a large mesh it cannot see.
    # Meshes relative to the scene's centre (float64 before the float32 cast): a scene far
    # from the world origin keeps its precision.
    origin = np.asarray(scene.bounds, dtype=np.float64).mean(axis=0)
    occ_parts, occ_bounds = [], []
    for k, o in enumerate(objects):
        if occluder_obj[k]:
            for i, (pos, tri, bb) in enumerate(clusters(o.positions, o.triangles, cluster)):
                occ_parts.append((pos - origin, tri, f"{o.name}#{i}"))
                occ_bounds.append(bb)
    occ_bounds = np.array(occ_bounds).reshape(-1, 2, 3)
    corners, centers = vx.light_boxes(lights) if L else (np.zeros((0, 8, 3)), np.zeros((0, 3)))
    far = None
    if method != "hq":
        far = np.zeros(len(sv))
        for i in range(L):
            far = np.maximum(far, np.linalg.norm(corners[i][None] - rec.eyes[:, None],
                                                 axis=2).max(axis=1) * 2.0)
        far = np.maximum(far, 2 * rec.near)
    shared = Stage57(method, resolution, estimator, tolerance, chunk, backend, c_deg, weighted,
                     lights, occ_parts, occ_bounds, corners, centers, origin,
                     vx.light_cones(lights), colors.mean(axis=1))
    rows = Rows(rec, sides, e_un, far)
    if client is not None:
        part = distributed.run(client, shared, rows, progress=progress, store=store)
    else:
        bar = _Progress(f"sampling ({method})") if progress else None
        keep_old = None if reuse is None else (
            lambda pts, nrm, jl, mvps: _reusable(reuse, scene, method, resolution, mode,
                                                 occluders, c_deg, estimator, pts, nrm, jl,
                                                 mvps))
        part = run_rows(shared, rows, bar, reuse=keep_old)
        if bar is not None:
            bar.close()
    out = _Counts(V, ncol, weighted)
    out.put(sv, slice(None), part.counts, part.unoccluded, part.w_occluded,
            part.w_unoccluded, part.resolution)
    out.known[sv] = part.known
    if part.lq is not None:
        vertex, pixels, in_view, lit = part.lq
        diagnostics.check_lq(pixels, in_view, lit, e_un[vertex], part.resolution[vertex, 0],
                             part.known[vertex, 0], resolution, c_deg)
    auto = part.run.get("auto")
    if auto is not None and auto["modelled error"] > auto["budget"] * (1 + 1e-9):
        reach = auto["modelled error"] / max(auto["budget"] / tolerance, 1e-300)
        # (lq's ratio estimator is weighted: no footprint bias.)
        why = ("the ratio estimator's footprint bias, which no resolution removes; "
               "estimator='weighted_ratio' converges"
               if estimator == "ratio" and method != "lq" else
               f"what R = {AUTO_LEVELS[-1]} reaches")
        warnings.warn(f"tolerance {tolerance:g} is below the error modelled for this scene "
                      f"at best ({reach:.2g}): {why}", stacklevel=2)
    counts, unocc = out.counts, out.unoccluded
    lit_pairs = int((sides >= 0).sum())
    stats["5-7 per vertex"] = {"vertices in": int(len(sv)),
                               "vertex-light pairs lit": lit_pairs,
                               "vertex-light pairs unlit":
                                   int(light_on.sum()) * len(sv) - lit_pairs,
                               **part.run, "fragments": int(counts.sum() + unocc.sum()),
                               "occluders": occluders, "c_deg": c_deg,
                               "resolution": resolution, "estimator": estimator,
                               "backend": backend, **_lap(t)}

    # Visibility and irradiance; a pair known without drawing (no occluder in its frustum,
    # resolution="auto") is fully visible.
    known = out.known
    fraction = np.where(known, 1.0, out.w_occluded / np.where(out.w_unoccluded > 0,
                                                              out.w_unoccluded, 1.0)) \
        if weighted else None
    visibility = fraction if method == "lq" else np.where(known, 1.0,
                                                          counts / np.maximum(unocc, 1))
    unshadowed = np.zeros((V, L, 3))
    unshadowed[sv] = e_un[:, :, None] * colors[None]
    base = unshadowed.sum(axis=1, keepdims=True) if method == "lq" else unshadowed
    if estimator == "weighted":
        # L * (cosine-weighted solid angle of the visible light pixels) per light; lq's
        # one query mixes the lights, which therefore share one radiance (checked above).
        radiance = (np.array([lt.intensity for lt in lights])[:, None] * colors)[:ncol]
        irradiance = np.where(known[:, :, None], base,
                              out.w_occluded[:, :, None] * radiance[None])
    elif estimator == "weighted_ratio":
        irradiance = base * fraction[:, :, None]
    else:
        irradiance = base * visibility[:, :, None]
    if method != "lq":  # lq's lights share a column: check_lq looked at them one by one
        diagnostics.check_coverage([lt.name for lt in lights], sides >= 0, e_un,
                                   unocc[sv], known[sv], out.resolution[sv])
    diagnostics.check_all_zero(irradiance, culled_by, len(sv), lit_pairs)
    names = ["+".join(lt.name for lt in lights)] if method == "lq" else [lt.name for lt in lights]
    return SampleResult(points, normals, sampled, counts, unocc, visibility, irradiance,
                        unshadowed, names, method, resolution, mode, per_object, culled_by,
                        stats, estimator, out.resolution, out.w_occluded, out.w_unoccluded,
                        known)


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
        from . import create_context

        self.create_context, self.backend = create_context, shared.backend
        self.occ_parts, self.occ_bounds = shared.occ_parts, shared.occ_bounds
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
                    "occluder_draws": 0, "hq fallbacks": 0}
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
        J = len(p.vertex)
        G = len(p.groups)
        if self.bar is not None:
            self.bar.add(J)
        # Half the eye's offset: the receiver's own plane is culled, the eye is above.
        planes = vx.receiver_planes(p, self.rec, self.corners, self.rec.near * 0.05)
        # Jobs with a light not wholly above the receiver's plane hide the part below it.
        quads, straddle = vx.horizon_quads(p.mvps, self.rec.normals[p.vertex],
                                           ~planes[:, :3].any(axis=1))
        found = (np.zeros((J, G), np.int64), np.zeros((J, G), np.int64), np.zeros((J, G)),
                 np.zeros((J, G)))
        hz = (quads, straddle)
        if self.resolution == "auto":
            # No occluder reaches the frustum: visibility 1 without drawing anything.
            inside = (boxes_in_frusta(p.mvps, self.occ_bounds, planes)
                      if len(self.occ_bounds) else np.zeros((J, 0), dtype=bool))
            free = ~inside.any(axis=1)
            if self.levels is not None:
                # The second round of a split run: the pilots are the first round's.
                res0, found, res = self.levels.pop(0)
                found = tuple(np.array(a) for a in found)
            else:
                self.run["queries known without drawing"] += 2 * G * int(free.sum())
                if self.tick is not None:
                    self.tick(int(free.sum()))  # done already
                res0 = np.where(free, 0, AUTO_PILOT)
                if least is not None:
                    res0 = np.where(free, 0, np.maximum(res0, least))
                self._draw(p, res0, np.flatnonzero(~free), planes, hz, inside, found,
                           self.tick)
                pilot = (res0, found, *self._auto_pilot(p, free, found))
                if self.pilots is not None:
                    self.pilots.append(pilot)
                    return
                (res,), stats = auto_pass_levels([pilot], self.tolerance, self.estimator)
                for k, v in stats.items():
                    self.run["auto"][k] += v
            self._draw(p, res, np.flatnonzero(res != res0), planes, hz, inside, found, None)
            per = self.run["jobs per resolution"]
            for R in np.unique(res[res > 0]):
                per[int(R)] = per.get(int(R), 0) + int((res == R).sum())
        else:
            res = np.full(J, self.resolution)
            # run_pass culls chunk by chunk
            self._draw(p, res, np.arange(J), planes, hz, None, found, self.tick)
        occ, unocc, w_occ, w_unocc = found
        for g, jobs, cols in assign:
            out.put(sv[p.vertex[jobs]], cols, occ[jobs, g], unocc[jobs, g], w_occ[jobs, g],
                    w_unocc[jobs, g], res[jobs])
            out.known[sv[p.vertex[jobs]], cols] = res[jobs] == 0

    def _draw(self, p: vx.Pass, res: np.ndarray, jobs: np.ndarray, planes: np.ndarray,
              hz: tuple, inside: np.ndarray | None, found: tuple, tick) -> None:  # noqa: ANN001
        """Run the jobs ``jobs`` of pass ``p``, each at its R ``res[job]``, and write their
        counts and weighted sums into the (J, G) arrays ``found``; ``hz``: the horizon's
        (quads, straddle) of every job of ``p``; ``tick``: the progress callback or None."""
        quads, straddle = hz
        for R in np.unique(res[jobs]):
            sel = jobs[res[jobs] == R]
            ctx, occ_meshes, light_meshes, horizon = self.context(int(R))
            sub = p.subset(sel)
            r = vx.run_pass(ctx, sub, occ_meshes, self.occ_bounds, light_meshes, self.chunk,
                            tick, self.rec.normals[sub.vertex]
                            if self.weighted else None, planes[sel],
                            self.origin, (horizon, quads[sel], straddle[sel]),
                            None if inside is None else inside[sel], self.cones)
            found[0][sel], found[1][sel] = r.occluded, r.unoccluded
            if r.w_occluded is not None:
                found[2][sel], found[3][sel] = r.w_occluded, r.w_unoccluded
            for key in ("jobs", "queries", "queries known without drawing", "occluder_draws"):
                self.run[key] += r.stats[key]

    def _auto_pilot(self, p: vx.Pass, free: np.ndarray, found: tuple) -> tuple:
        """resolution="auto" after the pilot: per job the unshadowed irradiance its groups
        cover (J,), its class (J,) bool (penumbra: a partial shadow on the light, or too few
        light pixels to tell) and the shadowed irradiance (J, G) estimated from the pilot's
        fractions, which the tolerance is relative to."""
        occ, unocc, w_occ, w_unocc = found
        J, G = occ.shape
        e = np.zeros((J, G))  # the unshadowed irradiance each job's groups cover
        for g, group in enumerate(p.groups):
            for light, _, on in group:
                e[:, g] += on * self.e_un[p.vertex, light]
        a, b = (w_occ, w_unocc) if self.weighted else (occ, unocc)
        frac = np.where(free[:, None], 1.0, a / np.where(b > 0, b, 1.0))
        penumbra = auto_penumbra(e, a, b, unocc, self.estimator).any(axis=1)
        return e.sum(axis=1), penumbra, e * frac



def _same_mesh(a, b) -> bool:  # noqa: ANN001 - scene objects or lights
    return (a.name == b.name and np.array_equal(a.positions, b.positions)
            and np.array_equal(a.triangles, b.triangles))


def _reusable(reuse: tuple, scene, method: str, resolution: int, mode: str,  # noqa: ANN001
              occluders: str, c_deg: float, estimator: str, pts: np.ndarray, nrm: np.ndarray,
              light: np.ndarray, mvps: np.ndarray) -> tuple[np.ndarray, tuple]:
    """Which hq jobs (vertex ``pts``/``nrm``, ``light``, frustum ``mvps``) can keep their
    results from ``reuse = (old_scene, old_result)``; returns (keep, (old counts, old
    unoccluded, old weighted, old weighted unoccluded)) per job."""
    old_scene, old = reuse
    J = len(light)
    zeros = np.zeros(J, np.int64), np.zeros(J, np.int64), np.zeros(J), np.zeros(J)
    none = np.zeros(J, dtype=bool), zeros
    # With occluders="receivers" a change can alter which *unchanged* objects occlude
    # (stage 2), so only "all" is safe.
    old_run = old.stats.get("5-7 per vertex", {})
    same_settings = (old.method == method and old.resolution == resolution
                     and old.mode == mode and occluders == "all"
                     and old.estimator == estimator
                     and old_run.get("occluders") == "all" and old_run.get("c_deg") == c_deg)
    lights_same = len(old_scene.lights) == len(scene.lights) and all(
        _same_mesh(a, b) and a.kind == b.kind and a.two_sided == b.two_sided
        and a.angle == b.angle for a, b in zip(old_scene.lights, scene.lights, strict=True))
    ca, cb = old_scene.camera, scene.camera
    cams_same = (ca is None) == (cb is None) and (cb is None or all(
        np.array_equal(np.asarray(getattr(ca, f)), np.asarray(getattr(cb, f)))
        for f in ("eye", "target", "up", "fov_y", "near", "far", "size")))
    # The scene's bounds place the float32 meshes (their centre) and the eyes' offsets (their
    # size): a move that changes them changes every query.  Intensity and colour scale the
    # irradiance only, never a count, so lights_same ignores them.
    if not (same_settings and lights_same and cams_same
            and np.array_equal(old_scene.bounds, scene.bounds)):
        return none
    old_objs = {o.name: o for o in old_scene.objects}
    new_objs = {o.name: o for o in scene.objects}
    changed = [o.bounds for n, o in old_objs.items()
               if n not in new_objs or not _same_mesh(o, new_objs[n])]
    changed += [o.bounds for n, o in new_objs.items()
                if n not in old_objs or not _same_mesh(o, old_objs[n])]
    # Old rows by exact (position, normal).
    index = {tuple(r): i for i, r in enumerate(np.hstack([old.positions, old.normals]))}
    rows = np.array([index.get(tuple(r), -1) for r in np.hstack([pts, nrm])], dtype=np.int64)
    keep = (rows >= 0) & old.sampled[np.maximum(rows, 0)]
    if changed:
        keep &= ~boxes_in_frusta(mvps, np.array(changed)).any(axis=1)
    r = np.maximum(rows, 0)
    weighted = (zeros[2:] if old.weighted is None
                else (old.weighted[r, light], old.weighted_unoccluded[r, light]))
    return keep, (old.counts[r, light], old.unoccluded[r, light], *weighted)


def _in_front(light, points: np.ndarray) -> bool:  # noqa: ANN001 - softocc.scene.Light
    """Whether any of ``points`` (V, 3) lies in front of an emitting plane of ``light``
    (an omni light emits every way)."""
    sides = light_stage.light_sides(light)
    c = np.asarray(light.center, dtype=np.float64)
    return not sides or any(bool(((points - c) @ n > 0).any()) for n in sides)


def _compiled() -> float:
    # numba's compile events, timed for the whole process (kernel_cache): a stage's share
    # is the difference across it.  A kernel loaded from the on-disk cache is no compile.
    return kernel_cache.COMPILES.seconds


def _clock() -> tuple[float, float]:
    """A stage's start: (wall clock, compile time so far), seconds."""
    return time.perf_counter(), _compiled()


def _lap(start: tuple[float, float]) -> dict:
    """The stats of a stage begun at ``start``: "seconds" (wall time, compiling included)
    and "compile seconds" (the part numba spent compiling kernels)."""
    return {"seconds": time.perf_counter() - start[0], "compile seconds": _compiled() - start[1]}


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
