"""``softocc.sample``: the staged per-vertex area-light visibility algorithm on a scene.

It speaks only the public pipeline API (contexts, meshes, batches, queries), so it runs
unchanged on the software backend and on the moderngl adapter.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .lighting import polygon_irradiance
from .stages import light as light_stage
from .stages import vertex as vx
from .stages import view
from .stages.frusta import boxes_in_frusta, clusters

METHODS = ("hq", "lq", "lq5")


@dataclass
class SampleResult:
    """Per-vertex results.  V = unique receiver vertices considered (position and normal),
    L = lights (one combined column for ``lq``).

    ``counts`` / ``unoccluded`` (V, L) int64: light fragments that passed with occluders /
    without them, at ``resolution``; ``visibility`` = counts / unoccluded (0 where nothing
    was counted): the fraction of the light's *image-plane footprint* that is unoccluded,
    which weighs each piece of the light by its projected size in the query frustum (not
    the area-uniform visibility, not irradiance); ``irradiance`` (V, L, 3): Lambert's
    analytic unshadowed irradiance of the light's polygons (radiance x color) times that
    visibility, in the scene's radiance units times steradians; ``unshadowed`` (V, L, 3)
    the analytic irradiance alone.  ``object_vertices[k]`` maps object k's vertices to
    rows; ``culled_by[k]`` is the stage (1, 2 or 3) that removed object k, 0 if kept.
    """

    positions: np.ndarray
    normals: np.ndarray
    sampled: np.ndarray
    counts: np.ndarray
    unoccluded: np.ndarray
    visibility: np.ndarray
    irradiance: np.ndarray
    unshadowed: np.ndarray
    light_names: list[str]
    method: str
    resolution: int
    mode: str
    object_vertices: list[np.ndarray]
    culled_by: np.ndarray
    stats: dict = field(default_factory=dict)

    def save_npz(self, path: str | Path) -> Path:
        """Write the result arrays (positions, normals, sampled, counts, unoccluded,
        visibility, irradiance, light_names) to ``path`` (.npz); returns the path."""
        path = Path(path)
        np.savez_compressed(path, positions=self.positions, normals=self.normals,
                            sampled=self.sampled, counts=self.counts,
                            unoccluded=self.unoccluded, visibility=self.visibility,
                            irradiance=self.irradiance, light_names=np.array(self.light_names))
        return path


def unique_receivers(objects: list, faces: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Unique (position, normal) vertices of ``objects``; ``faces[k]`` (M_k,) bool marks
    the faces that survived culling.  Returns (points (V, 3), normals (V, 3), sampled (V,)
    bool: used by a surviving face, object_vertices: per object (N_k,) row in the result)."""
    rows = np.concatenate([np.hstack([o.positions, o.normals]) for o in objects]) \
        if objects else np.zeros((0, 6))
    uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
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


def sample(scene, method: str = "hq", resolution: int = 32, backend: str = "soft",  # noqa: ANN001 - softocc.scene.Scene
           mode: str | None = None, occluders: str = "all", c_deg: float = 10.0,
           progress: bool = False, chunk: int = 8192, cluster: int = 1024,
           reuse: tuple | None = None) -> SampleResult:
    """Run stages 1-7 on ``scene`` and return the per-vertex ``SampleResult``.

    ``method``: "hq", "lq" or "lq5"; ``resolution``: the side R of each query's R x R
    viewport; ``mode``: "perspective" (needs a camera) or "global" (every vertex, stages 1,
    2 and 4 skipped), default by whether the scene has a camera; ``occluders``: "all"
    (every object that survives stage 3 casts shadows) or "receivers" (the seed's
    behaviour: only the objects left in the array, so objects the camera culled cast no
    shadows); ``c_deg``: the constant C of the 180 - C fields of view; ``cluster``: the
    largest occluder cluster, in triangles (large meshes are split so that each query
    frustum draws only the clusters it can see); ``chunk``: jobs per batch.

    ``reuse=(old_scene, old_result)`` is the seed's unfinished "minimal recomputation"
    for a scene that changed (``hq`` only, same settings and lights): a (vertex, light)
    query pair runs again only when the vertex is new or its frustum meets the old or new
    bounds of an object that changed; every other pair keeps its old counts, which equal
    what a full run would give.  ``result.stats`` counts the reused pairs.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")
    if occluders not in ("all", "receivers"):
        raise ValueError(f"occluders must be 'all' or 'receivers', got {occluders!r}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) \
            or not 1 <= resolution <= 4096:
        raise ValueError(f"resolution must be an integer in [1, 4096], got {resolution!r}")
    mode = mode or scene.mode
    if mode not in ("perspective", "global"):
        raise ValueError(f"mode must be 'perspective' or 'global', got {mode!r}")
    if mode == "perspective" and scene.camera is None:
        raise ValueError("perspective mode needs a camera in the scene")
    if isinstance(cluster, bool) or not isinstance(cluster, (int, np.integer)) or cluster < 1:
        raise ValueError(f"cluster must be a positive integer, got {cluster!r}")
    if not 0.0 < c_deg < 90.0:
        raise ValueError(f"c_deg must lie in (0, 90) degrees, got {c_deg}")
    if reuse is not None and (method != "hq" or occluders != "all"):
        raise ValueError("reuse (minimal recomputation) works with method='hq' and "
                         "occluders='all' only")

    from . import create_context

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
        t = time.perf_counter()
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
                                   "seconds": time.perf_counter() - t}
        t = time.perf_counter()
        before = visible.copy()
        visible = view.view_occlusion(cam, objects, visible, backend)
        stats["2 view occlusion"] = {"objects in": int(before.sum()),
                                     "objects out": int(visible.sum()),
                                     "queries": int(before.sum()),
                                     "seconds": time.perf_counter() - t}

    # Stage 3: light frusta (every mode).
    t = time.perf_counter()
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
                                "seconds": time.perf_counter() - t}

    # Stage 4: back faces of the receivers (perspective only).
    t = time.perf_counter()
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
                             "skipped": cam is None, "seconds": time.perf_counter() - t}

    # Stages 5-7: per-vertex light tests, frusta, occluder culling, occlusion queries.
    t = time.perf_counter()
    V = len(points)
    sv = np.flatnonzero(sampled)
    rec = vx.Receivers(points[sv], normals[sv], points[sv] + normals[sv] * (1e-5 * scale),
                       np.full(len(sv), 1e-4 * scale))
    sides = np.full((len(sv), L), -1)
    for i, light in enumerate(lights):
        if light_on[i]:
            sides[:, i] = light_stage.lit_sides(light, rec.points, rec.normals)
    ncol = 1 if method == "lq" else L
    counts = np.zeros((V, ncol), dtype=np.int64)
    unocc = np.zeros((V, ncol), dtype=np.int64)
    ctx = create_context(resolution, resolution, backend=backend)
    # Occluders as clusters: a frustum skips the parts of a large mesh it cannot see.
    occ_meshes, occ_bounds = [], []
    for k, o in enumerate(objects):
        if occluder_obj[k]:
            for i, (pos, tri, bb) in enumerate(clusters(o.positions, o.triangles, cluster)):
                occ_meshes.append(ctx.mesh(pos, tri, name=f"{o.name}#{i}"))
                occ_bounds.append(bb)
    occ_bounds = np.array(occ_bounds).reshape(-1, 2, 3)
    light_meshes = [ctx.mesh(lt.positions, lt.triangles, name=lt.name) for lt in lights]
    corners, centers = vx.light_boxes(lights) if L else (np.zeros((0, 8, 3)), np.zeros((0, 3)))
    bar = _progress(progress, method)
    tick = None if bar is None else bar.update
    run = {"jobs": 0, "queries": 0, "queries known without drawing": 0, "occluder_draws": 0,
           "hq fallbacks": 0}

    def add(r: dict) -> None:
        for key in ("jobs", "queries", "queries known without drawing", "occluder_draws"):
            run[key] += r[key]

    max_half_tan = float(np.tan(np.radians(90.0 - c_deg / 2)))
    if method == "hq":
        p, jv, jl = vx.hq_pass(rec, sides, corners, centers, max_half_tan)
        keep = np.zeros(len(jv), dtype=bool)
        if reuse is not None:
            keep, old_counts, old_unocc = _reusable(reuse, scene, method, resolution, mode,
                                                    occluders, c_deg, points[sv[jv]],
                                                    normals[sv[jv]], jl, p.mvps)
            counts[sv[jv[keep]], jl[keep]] = old_counts[keep]
            unocc[sv[jv[keep]], jl[keep]] = old_unocc[keep]
            run["reused"] = int(keep.sum())
            p = vx.Pass(p.mvps[~keep], p.vertex[~keep],
                        [[(li, s, m[~keep]) for li, s, m in g] for g in p.groups])
            jv, jl = jv[~keep], jl[~keep]
        o, u, r = vx.run_pass(ctx, p, occ_meshes, occ_bounds, light_meshes, chunk, tick)
        counts[sv[jv], jl] = o[:, 0]
        unocc[sv[jv], jl] = u[:, 0]
        add(r)
    else:
        far = np.zeros(len(sv))
        for i in range(L):
            far = np.maximum(far, np.linalg.norm(corners[i][None] - rec.eyes[:, None],
                                                 axis=2).max(axis=1) * 1.01)
        far = np.maximum(far, 2 * rec.near)
        if method == "lq":
            p = vx.lq_pass(rec, sides, far, c_deg)
            o, u, r = vx.run_pass(ctx, p, occ_meshes, occ_bounds, light_meshes, chunk, tick)
            counts[sv[p.vertex], 0] = o[:, 0]
            unocc[sv[p.vertex], 0] = u[:, 0]
            add(r)
        else:
            camera, cam_mvps = vx.lq5_assign(rec, sides, corners, centers, far)
            p, jc = vx.lq5_pass(rec, sides, camera, cam_mvps)
            o, u, r = vx.run_pass(ctx, p, occ_meshes, occ_bounds, light_meshes, chunk, tick)
            add(r)
            for i in range(L):
                mine = camera[p.vertex, i] == jc
                counts[sv[p.vertex[mine]], i] = o[mine, i]
                unocc[sv[p.vertex[mine]], i] = u[mine, i]
            fallback = (camera < 0) & (sides >= 0)
            run["hq fallbacks"] = int(fallback.sum())
            if fallback.any():
                fb_sides = np.where(fallback, sides, -1)
                p, jv, jl = vx.hq_pass(rec, fb_sides, corners, centers, max_half_tan)
                o, u, r = vx.run_pass(ctx, p, occ_meshes, occ_bounds, light_meshes, chunk, tick)
                counts[sv[jv], jl] = o[:, 0]
                unocc[sv[jv], jl] = u[:, 0]
                add(r)
    if bar is not None:
        bar.close()
    stats["5-7 per vertex"] = {"vertices in": int(len(sv)),
                               "vertex-light pairs lit": int((sides >= 0).sum()),
                               **run, "fragments": int(counts.sum() + unocc.sum()),
                               "occluders": occluders, "c_deg": c_deg,
                               "resolution": resolution, "backend": backend,
                               "seconds": time.perf_counter() - t}

    # Visibility and irradiance.
    with np.errstate(invalid="ignore", divide="ignore"):
        visibility = np.where(unocc > 0, counts / np.maximum(unocc, 1), 0.0)
    unshadowed = np.zeros((V, L, 3))
    for i, light in enumerate(lights):
        if not light_on[i] or not len(sv):
            continue
        lit = sides[:, i] >= 0
        e = np.zeros(len(sv))
        if lit.any():
            e[lit] = polygon_irradiance(rec.points[lit], rec.normals[lit], light.positions,
                                        light.triangles, light.intensity,
                                        two_sided=light.two_sided)
        unshadowed[sv, i] = e[:, None] * np.asarray(light.color, dtype=np.float64)[None]
    if method == "lq":
        irradiance = unshadowed.sum(axis=1, keepdims=True) * visibility[:, :, None]
        names = ["+".join(lt.name for lt in lights)]
    else:
        irradiance = unshadowed * visibility[:, :, None]
        names = [lt.name for lt in lights]
    return SampleResult(points, normals, sampled, counts, unocc, visibility, irradiance,
                        unshadowed, names, method, int(resolution), mode, per_object, culled_by,
                        stats)


def _same_mesh(a, b) -> bool:  # noqa: ANN001 - scene objects or lights
    return (a.name == b.name and np.array_equal(a.positions, b.positions)
            and np.array_equal(a.triangles, b.triangles))


def _reusable(reuse: tuple, scene, method: str, resolution: int, mode: str,  # noqa: ANN001
              occluders: str, c_deg: float, pts: np.ndarray, nrm: np.ndarray,
              light: np.ndarray, mvps: np.ndarray) -> tuple[np.ndarray, ...]:
    """Which hq jobs (vertex ``pts``/``nrm``, ``light``, frustum ``mvps``) can keep their
    counts from ``reuse = (old_scene, old_result)``; returns (keep, old counts, old
    unoccluded) per job."""
    old_scene, old = reuse
    J = len(light)
    none = np.zeros(J, dtype=bool), np.zeros(J, np.int64), np.zeros(J, np.int64)
    # With occluders="receivers" a change can alter which *unchanged* objects occlude
    # (stage 2), so only "all" is safe.
    old_run = old.stats.get("5-7 per vertex", {})
    same_settings = (old.method == method and old.resolution == resolution
                     and old.mode == mode and occluders == "all"
                     and old_run.get("occluders") == "all" and old_run.get("c_deg") == c_deg)
    lights_same = len(old_scene.lights) == len(scene.lights) and all(
        _same_mesh(a, b) and a.kind == b.kind and a.two_sided == b.two_sided
        and a.angle == b.angle for a, b in zip(old_scene.lights, scene.lights, strict=True))
    ca, cb = old_scene.camera, scene.camera
    cams_same = (ca is None) == (cb is None) and (cb is None or all(
        np.array_equal(np.asarray(getattr(ca, f)), np.asarray(getattr(cb, f)))
        for f in ("eye", "target", "up", "fov_y", "near", "far", "size")))
    if not (same_settings and lights_same and cams_same):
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
    return keep, old.counts[r, light], old.unoccluded[r, light]


def _progress(enabled: bool, method: str):  # noqa: ANN202 - a tqdm update or None
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(desc=f"sampling ({method})", unit="job", leave=False)
