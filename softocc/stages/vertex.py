"""Stages 5-7: per-vertex back-face and frustum culling and occlusion testing.

Every unique receiver vertex gets one or more frusta (a job each in one batch); inside a
job the light is drawn into an empty depth buffer under a ``samples_passed`` query (the
unoccluded count), the occluders that pass the job's frustum cull are drawn into depth,
and the light is counted again (the occluded count).  Color writes are off; the light is
drawn with depth writes off and its far faces culled (the side facing the vertex emits).

Approaches (the seed's): ``hq`` one frustum per vertex and light, looking at the light's
centre and fitted around its bounding box; ``lq`` one frustum per vertex along its normal
with a field of view of 180 - C degrees, all lights in one query; ``lq5`` the cube-map-like
variant: a front and four side frusta of 90 degrees, each light counted by the one camera
that contains its whole bounding box and whose axis is nearest the light's centre, lights
that no camera contains falling back to ``hq``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frusta import box_corners, boxes_in_frusta, fit_frusta, look_at, perspective, robust_up

CULL_FOR_SIDE = ("back", "front")  # side 0: the vertex sees the light's front faces


@dataclass
class Receivers:
    """Unique receiver vertices: world ``points`` (V, 3), unit ``normals`` (V, 3), and the
    offset eyes the frusta start from (a hair along the normal, so the receiver's own
    surface through the vertex is seen edge-on, not in front of the near plane)."""

    points: np.ndarray
    normals: np.ndarray
    eyes: np.ndarray
    near: np.ndarray


@dataclass
class Pass:
    """One batch of jobs: per job a frustum and which (light, side) draws it counts in
    which query group; filled by the approach, run by ``run_pass``."""

    mvps: np.ndarray  # (J, 4, 4) float64
    vertex: np.ndarray  # (J,) receiver index
    groups: list[list[tuple[int, int, np.ndarray]]] = field(default_factory=list)
    # groups[g] = [(light index, side, enabled (J,) bool), ...]: one query pair per group


def run_pass(ctx, p: Pass, occluders: list, occ_bounds: np.ndarray, lights: list,  # noqa: ANN001
             chunk: int = 8192, progress=None) -> tuple[np.ndarray, np.ndarray, dict]:  # noqa: ANN001
    """Run a pass's jobs in batches of ``chunk`` on ``ctx`` (meshes made on it); returns
    (occluded (J, G), unoccluded (J, G)) int64 counts per query group and stats."""
    J = len(p.vertex)
    G = len(p.groups)
    occluded = np.zeros((J, G), dtype=np.int64)
    unoccluded = np.zeros((J, G), dtype=np.int64)
    drawn = 0
    known = 0
    for j0 in range(0, J, chunk):
        j1 = min(J, j0 + chunk)
        mvps = p.mvps[j0:j1].astype(np.float32)
        enabled = (boxes_in_frusta(p.mvps[j0:j1], occ_bounds) if len(occluders)
                   else np.zeros((j1 - j0, 0), dtype=bool))
        # A job whose frustum no occluder enters needs no second query: the occluded count
        # is the unoccluded one (the same light, the same cleared depth).
        occluded_job = enabled.any(axis=1)
        b = ctx.batch(j1 - j0)
        b.color_mask = (False, False, False, False)
        b.depth_test = True
        b.depth_func = "<"
        b.cull_face = None
        b.depth_mask = True
        b.clear(depth=1.0)
        b.depth_mask = False
        qu = [_count_lights(b, grp, j0, j1, mvps, lights, None) for grp in p.groups]
        b.cull_face = None
        b.depth_mask = True
        for k, mesh in enumerate(occluders):
            on = enabled[:, k]
            if on.any():
                b.draw(mesh, mvp=mvps, enabled=np.ascontiguousarray(on))
                drawn += int(on.sum())
        b.depth_mask = False
        qo = [_count_lights(b, grp, j0, j1, mvps, lights, occluded_job) for grp in p.groups]
        b.run()
        for g in range(G):
            unoccluded[j0:j1, g] = qu[g].result
            occluded[j0:j1, g] = np.where(occluded_job, qo[g].result, qu[g].result)
        known += int((~occluded_job).sum()) * G
        if progress is not None:
            progress(j1 - j0)
    return occluded, unoccluded, {"jobs": J, "queries": 2 * J * G - known,
                                  "queries known without drawing": known,
                                  "occluder_draws": drawn}


def _count_lights(b, group, j0: int, j1: int, mvps: np.ndarray, lights: list,  # noqa: ANN001, ANN202
                  only: np.ndarray | None):
    q = b.query("samples_passed")
    with q:
        for light, side, enabled in group:
            on = enabled[j0:j1] if only is None else enabled[j0:j1] & only
            on = np.ascontiguousarray(on)
            if on.any():
                b.cull_face = CULL_FOR_SIDE[side]
                b.draw(lights[light], mvp=mvps, enabled=on)
    return q


def hq_pass(rec: Receivers, sides: np.ndarray, light_corners: np.ndarray,
            light_centers: np.ndarray, max_half_tan: float) -> tuple[Pass, np.ndarray, np.ndarray]:
    """The high quality approach: a job per (vertex, light) with sides[v, l] >= 0 (V, L).
    Returns (pass, vertex (J,), light (J,)); each job counts its own light in one group."""
    v, light = np.nonzero(sides >= 0)
    mvps, _, _ = fit_frusta(rec.eyes[v], light_centers[light], light_corners[light],
                            rec.near[v], max_half_tan)
    side_of_job = sides[v, light]
    group = [(lo, s, (light == lo) & (side_of_job == s))
             for lo in range(sides.shape[1]) for s in (0, 1)]
    return Pass(mvps, v, [group]), v, light


def lq_pass(rec: Receivers, sides: np.ndarray, far: np.ndarray, c_deg: float) -> Pass:
    """The low quality approach: a job per vertex with a lit light, a frustum along the
    normal of 180 - C degrees, far plane behind the farthest light; one combined group."""
    (v,) = np.nonzero((sides >= 0).any(axis=1))
    half_tan = np.tan(np.radians(180.0 - c_deg) / 2)
    view = look_at(rec.eyes[v], rec.normals[v])
    mvps = perspective(np.full(len(v), half_tan), rec.near[v], far[v]) @ view
    group = [(lo, s, np.ascontiguousarray(sides[v, lo] == s))
             for lo in range(sides.shape[1]) for s in (0, 1)]
    return Pass(mvps, v, [group])


def cube_axes(normals: np.ndarray) -> np.ndarray:
    """(V, 5, 3) axes of the lq5 cameras: the normal, then +-t1, +-t2 of a tangent basis."""
    t2 = robust_up(normals)
    t1 = np.cross(t2, normals)
    return np.stack([normals, t1, -t1, t2, -t2], axis=1)


def lq5_assign(rec: Receivers, sides: np.ndarray, light_corners: np.ndarray,
               light_centers: np.ndarray, far: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pick each lit (vertex, light)'s camera: among the five 90-degree cameras that
    contain the light's whole bounding box, the one whose axis is nearest the direction to
    the light's centre; -1 when none contains it (the pair falls back to hq).  Returns
    (camera (V, L) int, mvps (V, 5, 4, 4))."""
    V, L = sides.shape
    axes = cube_axes(rec.normals)
    eyes = np.repeat(rec.eyes[:, None], 5, axis=1)
    view = look_at(eyes, axes)
    mvps = perspective(np.ones((V, 5)), rec.near[:, None], far[:, None]) @ view
    camera = np.full((V, L), -1)
    for lo in range(L):
        corners = np.concatenate([light_corners[lo], np.ones((8, 1))], axis=1)
        clip = np.einsum("vcab,kb->vcka", mvps, corners)
        x, y, z, w = clip[..., 0], clip[..., 1], clip[..., 2], clip[..., 3]
        inside = ((np.abs(x) <= w) & (np.abs(y) <= w) & (np.abs(z) <= w) & (w > 0)).all(-1)
        d = light_centers[lo] - rec.points
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        score = np.where(inside, np.einsum("vci,vi->vc", axes, d), -np.inf)
        best = np.argmax(score, axis=1)
        ok = np.isfinite(score[np.arange(V), best]) & (sides[:, lo] >= 0)
        camera[ok, lo] = best[ok]
    return camera, mvps


def lq5_pass(rec: Receivers, sides: np.ndarray, camera: np.ndarray,
             cam_mvps: np.ndarray) -> tuple[Pass, np.ndarray]:
    """Jobs for the (vertex, camera) pairs that count at least one light; one query group
    per light (each light counted by its own camera only).  Returns (pass, camera (J,))."""
    V, L = sides.shape
    used = np.zeros((V, 5), dtype=bool)
    for lo in range(L):
        ok = camera[:, lo] >= 0
        used[np.flatnonzero(ok), camera[ok, lo]] = True
    v, c = np.nonzero(used)
    groups = [[(lo, s, np.ascontiguousarray((camera[v, lo] == c) & (sides[v, lo] == s)))
               for s in (0, 1)] for lo in range(L)]
    return Pass(cam_mvps[v, c], v, groups), c


def light_boxes(lights: list) -> tuple[np.ndarray, np.ndarray]:
    """(L, 8, 3) bounding-box corners and (L, 3) centres of the lights."""
    return (np.array([box_corners(light.bounds) for light in lights]),
            np.array([np.asarray(light.center, dtype=np.float64) for light in lights]))
