"""``softocc.sample``: the staged per-vertex area-light visibility algorithm on a scene.

It speaks only the public pipeline API (contexts, meshes, batches, queries), so it runs
unchanged on the software backend and on the moderngl adapter.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace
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


@dataclass(frozen=True)
class SampleOptions:
    """Every setting of ``sample()``, validated once when made (``ValueError`` naming the
    bad one); the keywords of ``sample()`` build one.  Fields as ``sample()`` documents
    them; ``mode`` None is the scene's default (resolved by ``for_scene``)."""

    method: str = "hq"
    resolution: int | str = 32
    backend: str = "soft"
    mode: str | None = None
    occluders: str = "all"
    c_deg: float = 10.0
    progress: bool = False
    chunk: int = 8192
    cluster: int = 1024
    reuse: tuple | None = None
    estimator: str = "ratio"
    tolerance: float = 1e-3
    receivers: tuple[str, ...] | None = None
    client: object = None
    store: str | Path | None = None

    def __post_init__(self) -> None:
        if self.receivers is not None and not isinstance(self.receivers, tuple):
            object.__setattr__(self, "receivers", tuple(self.receivers))
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; expected one of {METHODS}")
        if self.occluders not in ("all", "receivers"):
            raise ValueError(f"occluders must be 'all' or 'receivers', got {self.occluders!r}")
        r = self.resolution
        if r != "auto" and (isinstance(r, bool) or not isinstance(r, (int, np.integer))
                            or not 1 <= r <= 4096):
            raise ValueError(f"resolution must be an integer in [1, 4096] or 'auto', got "
                             f"{r!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}; expected one of "
                             f"{ESTIMATORS}")
        t = self.tolerance
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating)) or not 0 < t < 1:
            raise ValueError(f"tolerance must be a relative error in (0, 1), got {t!r}")
        if self.mode is not None and self.mode not in ("perspective", "global"):
            raise ValueError(f"mode must be 'perspective' or 'global', got {self.mode!r}")
        c = self.cluster
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 1:
            raise ValueError(f"cluster must be a positive integer, got {c!r}")
        if not 0.0 < self.c_deg < 90.0:
            raise ValueError(f"c_deg must lie in (0, 90) degrees, got {self.c_deg}")
        if self.reuse is not None and (self.method != "hq" or self.occluders != "all"
                                       or r == "auto"):
            raise ValueError("reuse (minimal recomputation) works with method='hq', "
                             "occluders='all' and a fixed resolution only")
        if self.client is None and self.store is not None:
            raise ValueError("store (chunked results on disk) needs a client")
        if self.client is not None and self.reuse is not None:
            raise ValueError("reuse (minimal recomputation) runs in one process: no client")

    def for_scene(self, scene) -> SampleOptions:  # noqa: ANN001 - softocc.scene.Scene
        """These options with ``mode`` resolved for ``scene`` and the checks that need the
        scene made: a camera for perspective mode, one radiance for lq's weighted
        estimator."""
        mode = self.mode or scene.mode
        if mode == "perspective" and scene.camera is None:
            raise ValueError("perspective mode needs a camera in the scene")
        if self.method == "lq" and self.estimator == "weighted" and len({
                (lt.intensity, *np.asarray(lt.color, dtype=float).tolist())
                for lt in scene.lights}) > 1:
            raise ValueError("estimator='weighted' with method='lq' needs lights of one "
                             "radiance and color: lq counts every light in one query")
        return replace(self, mode=mode)

    @property
    def weighted(self) -> bool:
        """Whether the queries are weighted: every estimator but "ratio", and lq always
        (its one query mixes lights seen anywhere in its 170-degree view, so its counts
        weigh a pixel at the rim ~1/cos^3 more per steradian than one on the axis)."""
        return self.estimator != "ratio" or self.method == "lq"


def sample(scene, method: str = "hq", resolution: int | str = 32, backend: str = "soft",  # noqa: ANN001 - softocc.scene.Scene
           mode: str | None = None, occluders: str = "all", c_deg: float = 10.0,
           progress: bool = False, chunk: int = 8192, cluster: int = 1024,
           reuse: tuple | None = None, estimator: str = "ratio",
           tolerance: float = 1e-3, receivers: list[str] | None = None,
           client: object = None, store: str | Path | None = None,
           options: SampleOptions | None = None) -> SampleResult:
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
    if options is None:
        options = SampleOptions(method, resolution, backend, mode, occluders, c_deg, progress,
                                chunk, cluster, reuse, estimator, tolerance,
                                None if receivers is None else tuple(receivers), client, store)
    opts = options.for_scene(scene)
    if opts.client is not None:
        from . import distributed

        distributed.check(opts.client)  # an unreachable scheduler fails before stages 1-4
    st = _Scene(scene, opts)
    stats: dict = {}
    visible, view_pass, light_on = view_stages(st, opts, stats)
    receivers_obj, occluder_obj, culled_by = light_stage_3(st, opts, visible, view_pass,
                                                           light_on, stats)
    points, normals, sampled, per_object = back_faces(st, opts, receivers_obj, stats)
    t = _clock()
    shared, rows = build_jobs(st, opts, points, normals, sampled, light_on, occluder_obj)
    setup = time.perf_counter() - t[0]
    part = run_queries(st, opts, shared, rows)
    t_result = time.perf_counter()
    result = results(st, opts, points, normals, sampled, per_object, culled_by, light_on,
                     rows, part, stats)
    stats["5-7 per vertex"] |= _lap(t)
    stats["5-7 per vertex"]["setup seconds"] = setup
    stats["5-7 per vertex"]["result seconds"] = time.perf_counter() - t_result
    return result


class _Scene:
    """What the stages read of the scene: its objects and lights (lists), their bounds
    (K, 2, 3), the scene's diagonal ``scale``, the camera (None in global mode) and the
    light frusta's ``depth`` (world units)."""

    def __init__(self, scene, opts: SampleOptions) -> None:  # noqa: ANN001
        self.scene = scene
        self.objects, self.lights = list(scene.objects), list(scene.lights)
        K = len(self.objects)
        self.bounds = np.array([o.bounds for o in self.objects]).reshape(K, 2, 3)
        self.scale = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
        self.cam = scene.camera if opts.mode == "perspective" else None
        self.depth = (self.cam.far - self.cam.near) if self.cam is not None else 2.0 * self.scale


def view_stages(st: _Scene, opts: SampleOptions,
                stats: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stages 1 and 2 (perspective only): (visible (K,) bool after both, visible after
    stage 1 alone (K,), light_on (L,) bool: the lights whose influence the camera sees).
    Every object and light is kept in global mode."""
    K, L = len(st.objects), len(st.lights)
    visible = np.ones(K, dtype=bool)
    light_on = np.ones(L, dtype=bool)
    view_pass = visible
    cam = st.cam
    if cam is None:
        return visible, view_pass, light_on
    diagnostics.check_camera(st.scene)
    t = _clock()
    visible = view.view_cull(cam, st.bounds)
    view_pass = visible.copy()
    cam_mvp = view.camera_matrix(cam)
    for i, light in enumerate(st.lights):
        sides = light_stage.light_sides(light)
        if sides and light_stage.enters_stage3(light):
            light_on[i] = any(view.points_in_frustum(cam_mvp, light_stage.frustum_corners(
                light_stage.light_frustum(light, n, st.depth, opts.c_deg))) for n in sides)
    stats["1 view frustum"] = {"objects in": K, "objects out": int(visible.sum()),
                               "lights in": L, "lights out": int(light_on.sum()), **_lap(t)}
    t = _clock()
    before = visible.copy()
    visible = view.view_occlusion(cam, st.objects, visible, opts.backend)
    stats["2 view occlusion"] = {"objects in": int(before.sum()),
                                 "objects out": int(visible.sum()),
                                 "queries": int(before.sum()), **_lap(t)}
    return visible, view_pass, light_on


def light_stage_3(st: _Scene, opts: SampleOptions, visible: np.ndarray,
                  view_pass: np.ndarray, light_on: np.ndarray,
                  stats: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 3, light frusta (every mode): (receiver objects (K,) bool, occluder objects
    (K,) bool, culled_by (K,) int64: the stage that removed each object, 0 if kept), the
    receivers narrowed to ``opts.receivers`` when named."""
    K = len(st.objects)
    t = _clock()
    active = [light for light, on in zip(st.lights, light_on, strict=True) if on]
    in_light = (light_stage.light_cull(active, st.bounds, st.depth, opts.c_deg) if active
                else np.zeros(K, dtype=bool))
    receivers_obj = visible & in_light
    culled_by = np.zeros(K, dtype=np.int64)
    if st.cam is not None:
        culled_by[~view_pass] = 1
        culled_by[view_pass & ~visible] = 2
    culled_by[(culled_by == 0) & ~in_light] = 3
    occluder_obj = in_light if opts.occluders == "all" else receivers_obj
    stats["3 light frustum"] = {"objects in": int(visible.sum()),
                                "objects out": int(receivers_obj.sum()),
                                "occluders": int(occluder_obj.sum()), **_lap(t)}
    if opts.receivers is not None:
        names = [o.name for o in st.objects]
        unknown = sorted(set(opts.receivers) - set(names))
        if unknown:
            raise ValueError(f"receivers names no object of the scene: {unknown}")
        receivers_obj = receivers_obj & np.isin(names, list(opts.receivers))
    return receivers_obj, occluder_obj, culled_by


def back_faces(st: _Scene, opts: SampleOptions, receivers_obj: np.ndarray,
               stats: dict) -> tuple[np.ndarray, ...]:
    """Stage 4, back faces of the receivers (perspective only), and the unique receiver
    vertices: ``unique_receivers``' (points, normals, sampled, object rows)."""
    t = _clock()
    faces = []
    cam = st.cam
    for k, o in enumerate(st.objects):
        if not receivers_obj[k]:
            faces.append(np.zeros(len(o.triangles), dtype=bool))
        elif cam is not None and not getattr(o, "two_sided", False):
            faces.append(view.backface_cull(np.asarray(cam.eye), o.positions, o.triangles))
        else:
            faces.append(np.ones(len(o.triangles), dtype=bool))
    points, normals, sampled, per_object = unique_receivers(st.objects, faces)
    n_faces = int(sum(len(o.triangles) for k, o in enumerate(st.objects) if receivers_obj[k]))
    stats["4 back faces"] = {"faces in": n_faces, "faces out": int(sum(f.sum() for f in faces)),
                             "vertices out": int(sampled.sum()), "skipped": cam is None,
                             **_lap(t)}
    return points, normals, sampled, per_object


def build_jobs(st: _Scene, opts: SampleOptions, points: np.ndarray, normals: np.ndarray,
               sampled: np.ndarray, light_on: np.ndarray,
               occluder_obj: np.ndarray) -> tuple[Stage57, Rows]:
    """Stage 5's inputs: per sampled vertex the light tests and the analytic unshadowed
    irradiance (``Rows``), and what every row shares (``Stage57``: settings, lights,
    occluder clusters and their hierarchy)."""
    lights, objects = st.lights, st.objects
    L = len(lights)
    sv = np.flatnonzero(sampled)
    scale = st.scale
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
    colors = _colors(lights)
    # Occluders as clusters: a frustum skips the parts of a large mesh it cannot see.
    # Meshes relative to the scene's centre (float64 before the float32 cast): a scene far
    # from the world origin keeps its precision.
    origin = np.asarray(st.scene.bounds, dtype=np.float64).mean(axis=0)
    occ_parts, occ_bounds = [], []
    for k, o in enumerate(objects):
        if occluder_obj[k]:
            for i, (pos, tri, bb) in enumerate(clusters(o.positions, o.triangles,
                                                        opts.cluster)):
                occ_parts.append((pos - origin, tri, f"{o.name}#{i}"))
                occ_bounds.append(bb)
    occ_bounds = np.array(occ_bounds).reshape(-1, 2, 3)
    corners, centers = vx.light_boxes(lights) if L else (np.zeros((0, 8, 3)), np.zeros((0, 3)))
    far = None
    if opts.method != "hq":
        far = np.zeros(len(sv))
        for i in range(L):
            far = np.maximum(far, np.linalg.norm(corners[i][None] - rec.eyes[:, None],
                                                 axis=2).max(axis=1) * 2.0)
        far = np.maximum(far, 2 * rec.near)
    shared = Stage57(opts.method, opts.resolution, opts.estimator, opts.tolerance, opts.chunk,
                     opts.backend, opts.c_deg, opts.weighted, lights, occ_parts, occ_bounds,
                     corners, centers, origin, vx.light_cones(lights), colors.mean(axis=1))
    return shared, Rows(rec, sides, e_un, far)


def run_queries(st: _Scene, opts: SampleOptions, shared: Stage57, rows: Rows) -> RowsResult:
    """Stages 5-7's queries over every row: here (``run_rows``), or on the Dask cluster
    of ``opts.client`` (``softocc.distributed``), with the minimal recomputation of
    ``opts.reuse``."""
    if opts.client is not None:
        from . import distributed

        return distributed.run(opts.client, shared, rows, progress=opts.progress,
                               store=opts.store)
    bar = _Progress(f"sampling ({opts.method})") if opts.progress else None
    reuse = opts.reuse
    keep_old = None if reuse is None else (
        lambda pts, nrm, jl, mvps: _reusable(reuse, st.scene, opts.method, opts.resolution,
                                             opts.mode, opts.occluders, opts.c_deg,
                                             opts.estimator, pts, nrm, jl, mvps))
    part = run_rows(shared, rows, bar, reuse=keep_old)
    if bar is not None:
        bar.close()
    return part


def results(st: _Scene, opts: SampleOptions, points: np.ndarray, normals: np.ndarray,
            sampled: np.ndarray, per_object: list, culled_by: np.ndarray,
            light_on: np.ndarray, rows: Rows, part: RowsResult, stats: dict) -> SampleResult:
    """The counts scattered into every receiver row, the estimators' visibility and
    irradiance, the diagnostics' warnings and the "5-7 per vertex" stats: the
    ``SampleResult``."""
    method, estimator, resolution = opts.method, opts.estimator, opts.resolution
    lights = st.lights
    L = len(lights)
    V = len(points)
    sv = np.flatnonzero(sampled)
    sides, e_un = rows.sides, rows.e_un
    ncol = 1 if method == "lq" else L
    weighted = opts.weighted
    colors = _colors(lights)
    out = _Counts(V, ncol, weighted)
    out.put(sv, slice(None), part.counts, part.unoccluded, part.w_occluded,
            part.w_unoccluded, part.resolution)
    out.known[sv] = part.known
    if part.lq is not None:
        vertex, pixels, in_view, lit = part.lq
        diagnostics.check_lq(pixels, in_view, lit, e_un[vertex], part.resolution[vertex, 0],
                             part.known[vertex, 0], resolution, opts.c_deg)
    auto = part.run.get("auto")
    if auto is not None and auto["modelled error"] > auto["budget"] * (1 + 1e-9):
        reach = auto["modelled error"] / max(auto["budget"] / opts.tolerance, 1e-300)
        # (lq's ratio estimator is weighted: no footprint bias.)
        why = ("the ratio estimator's footprint bias, which no resolution removes; "
               "estimator='weighted_ratio' converges"
               if estimator == "ratio" and method != "lq" else
               f"what R = {AUTO_LEVELS[-1]} reaches")
        warnings.warn(f"tolerance {opts.tolerance:g} is below the error modelled for this "
                      f"scene at best ({reach:.2g}): {why}",
                      stacklevel=diagnostics._outside_level())
    counts, unocc = out.counts, out.unoccluded
    lit_pairs = int((sides >= 0).sum())
    run = {"reused": 0, "jobs per resolution": {}, "auto": None, "distributed": None,
           **part.run}
    if resolution != "auto":
        run["jobs per resolution"] = {int(resolution): run["jobs"]} if run["jobs"] else {}
    stats["5-7 per vertex"] = {"vertices in": int(len(sv)),
                               "vertex-light pairs lit": lit_pairs,
                               "vertex-light pairs unlit":
                                   int(light_on.sum()) * len(sv) - lit_pairs,
                               **run, "fragments": int(counts.sum() + unocc.sum()),
                               "occluders": opts.occluders, "c_deg": opts.c_deg,
                               "resolution": resolution, "estimator": estimator,
                               # filled by sample(), which times this function too
                               "setup seconds": 0.0, "result seconds": 0.0,
                               "backend": opts.backend}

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
        # one query mixes the lights, which therefore share one radiance (checked).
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
                        unshadowed, names, method, resolution, opts.mode, per_object,
                        culled_by, stats, estimator, out.resolution, out.w_occluded,
                        out.w_unoccluded, known)


def _colors(lights: list) -> np.ndarray:
    """(L, 3) the lights' linear colours."""
    return np.array([np.asarray(lt.color, dtype=np.float64) for lt in lights]).reshape(-1, 3)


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
