"""``softocc.sample``: the staged per-vertex area-light visibility algorithm on a scene.

It speaks only the public pipeline API (contexts, meshes, batches, queries), so it runs
unchanged on the software backend and on the moderngl adapter.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from . import diagnostics, kernel_cache
from .auto import AUTO_LEVELS
from .geometry import boxes_in_frusta, clusters
from .lighting import polygon_irradiance
from .result import SampleResult
from .stages import light as light_stage
from .stages import vertex as vx
from .stages import view
from .stages.run import (  # noqa: F401 - re-exported: their home before stages/run.py
    LINE_FORMAT,
    PROGRESS_INTERVAL,
    Rows,
    RowsResult,
    Stage57,
    _Counts,
    _Progress,
    run_rows,
)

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
