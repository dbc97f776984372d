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

from ..geometry import (
    box_corners,
    boxes_in_frusta,
    cube_axes,
    fit_frusta,
    form_factor_weights,
    look_at,
    perspective,
)
from ..pipeline.batch import FormFactorWeights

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
    along_normal: float | None = None
    # lq: every frustum looks along its receiver's normal with this tan(fov / 2), so one
    # weight image (``normal_weights``) serves every job

    def subset(self, sel: np.ndarray) -> Pass:
        """The pass of the jobs ``sel`` (a (J,) bool mask or job indices), in order."""
        return Pass(self.mvps[sel], self.vertex[sel],
                    [[(li, s, np.ascontiguousarray(m[sel])) for li, s, m in g]
                     for g in self.groups], self.along_normal)


@dataclass
class PassResult:
    """Per job and query group (J, G): light fragments counted with occluders and without
    (int64), and for a weighted pass the sums of the weights over them (float64, the
    cosine-weighted solid angle in steradians; None otherwise)."""

    occluded: np.ndarray
    unoccluded: np.ndarray
    w_occluded: np.ndarray | None
    w_unoccluded: np.ndarray | None
    stats: dict


def light_cones(lights: list) -> np.ndarray:
    """(L, 2, 4) per light (``softocc.scene.Light``) and side (0: its normal's side, 1: the
    back of a two-sided light) the spot cone that a weighted query's weights carry: the
    unit world emission axis (the light's normal, negated for the back) and the cosine of
    the half-angle; a cosine of -2 for lights without a cone (area, omni)."""
    out = np.zeros((len(lights), 2, 4))
    out[:, :, 3] = -2.0
    for i, light in enumerate(lights):
        if light.kind == "spot":
            n = np.asarray(light.normal, dtype=np.float64)
            out[i, 0, :3], out[i, 1, :3] = n, -n
            out[i, :, 3] = np.cos(np.radians(light.angle) / 2)
    return out


def job_cones(p: Pass, cones: np.ndarray) -> dict[int, np.ndarray]:
    """Per query group with a spot, the cone (J, 4) of each job's light (``light_cones``
    rows; -2 cosine where none): a job's weight image is the spot's when the spot is the
    only light it counts in that group.  A group mixing a spot with other lights in one
    job (``lq``) has no one cone per pixel and keeps the plain weights there."""
    out = {}
    for g, group in enumerate(p.groups):
        c = np.zeros((len(p.vertex), 4))
        c[:, 3] = -2.0
        count = np.zeros(len(p.vertex), dtype=np.int64)
        for light, side, on in group:
            count += on
            if cones[light, side, 3] > -1.0:
                c[on] = cones[light, side]
        c[count > 1, 3] = -2.0
        if (c[:, 3] > -1.0).any():
            out[g] = c
    return out


def normal_weights(half_tan: float, R: int) -> np.ndarray:
    """The (R, R) float32 ``form_factor_weights`` of a frustum that looks along the
    receiver's normal with tan(fov / 2) = ``half_tan``: pixel solid angle x cosine,
    dA / (1 + u^2 + v^2)^2 at image-plane point (u, v), the same for every such job."""
    view_normal = np.array([[0.0, 0.0, -1.0]])  # the view's forward axis
    return form_factor_weights(perspective(half_tan, 1.0, 2.0)[None], view_normal, R)[0]


def run_pass(ctx, p: Pass, occluders: list, occ_bounds: np.ndarray, lights: list,
             chunk: int = 8192, progress=None,
             normals: np.ndarray | None = None, planes: np.ndarray | None = None,
             origin: np.ndarray | None = None, horizon: tuple | None = None,
             inside: np.ndarray | None = None, cones: np.ndarray | None = None) -> PassResult:
    """Run a pass's jobs in batches of ``chunk`` on ``ctx`` (meshes made on it); returns
    the counts per job and query group.  With receiver ``normals`` (J, 3) the light
    queries are weighted by ``form_factor_weights`` (the R x R viewport is ctx's size;
    one ``normal_weights`` image for every job of a pass with ``along_normal``).
    ``planes`` (J, 4): per job a world plane (``receiver_planes``) whose negative side
    holds nothing that can occlude the job's lights; occluders wholly there are skipped.
    ``origin`` (3,): the world point the meshes' positions are relative to (``p.mvps`` map
    world coordinates; the draws get ``mvp @ translate(origin)``, made in float64, so a
    scene far from the world origin keeps float32 precision).  ``horizon`` = (mesh,
    (J, 4, 4) clip-space matrices, (J,) bool) of ``horizon_quads``: drawn into depth
    before both light queries of the jobs marked, it hides the part of a light below the
    receiver's plane from both counts alike (that part gives no irradiance; without it
    only the occluded count would lose it, behind the receiver's own surface).
    ``inside`` (J, K) bool: the occluder cull (``boxes_in_frusta`` with ``planes``) when
    the caller has it already.  ``cones`` (L, 2, 4): ``light_cones`` of the lights, which
    a weighted query's weights carry."""
    J = len(p.vertex)
    G = len(p.groups)
    occluded = np.zeros((J, G), dtype=np.int64)
    unoccluded = np.zeros((J, G), dtype=np.int64)
    weighted = normals is not None
    w_occ = np.zeros((J, G)) if weighted else None
    w_unocc = np.zeros((J, G)) if weighted else None
    shared = (normal_weights(p.along_normal, ctx.width)
              if weighted and p.along_normal is not None else None)
    group_cones = (job_cones(p, cones) if weighted and cones is not None
                   and (cones[..., 3] > -1.0).any() else None)
    # Per-job weights as their closed form, computed in the compiled pass (the same bits
    # as form_factor_weights' images; backends other than the software one get the images).
    in_kernel = ctx.width == ctx.height and getattr(ctx, "backend", None) == "soft"
    if weighted and (shared is None or group_cones) and not in_kernel:
        # Weight images are J x R x R floats, one more per group with a spot: keep a
        # chunk's to about 16 MB.
        images = (shared is None) + (0 if group_cones is None else len(group_cones))
        chunk = max(16, min(chunk, 2 ** 22 // (ctx.width * ctx.height * images)))
    drawn = 0
    known = 0
    to_world = np.eye(4)
    if origin is not None:
        to_world[:3, 3] = origin
    for j0 in range(0, J, chunk):
        j1 = min(J, j0 + chunk)
        local = p.mvps[j0:j1] @ to_world
        mvps = local.astype(np.float32)
        wts = [None] * G
        if weighted:
            weigh = FormFactorWeights if in_kernel else _weight_images(ctx.width)
            plain = shared if shared is not None else weigh(p.mvps[j0:j1], normals[j0:j1])
            wts = [plain] * G
            for g, c in (group_cones or {}).items():
                if (c[j0:j1, 3] > -1.0).any():
                    wts[g] = weigh(p.mvps[j0:j1], normals[j0:j1], c[j0:j1])
        if inside is not None:
            enabled = inside[j0:j1]
        elif len(occluders):
            enabled = boxes_in_frusta(p.mvps[j0:j1], occ_bounds,
                                      None if planes is None else planes[j0:j1])
        else:
            enabled = np.zeros((j1 - j0, 0), dtype=bool)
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
        if horizon is not None and horizon[2][j0:j1].any():
            mesh, quads, on = horizon
            b.draw(mesh, mvp=quads[j0:j1].astype(np.float32),
                   enabled=np.ascontiguousarray(on[j0:j1]))
        b.depth_mask = False
        qu = [_count_lights(b, grp, j0, j1, mvps, lights, None, w)
              for grp, w in zip(p.groups, wts, strict=True)]
        b.cull_face = None
        b.depth_mask = True
        for k, mesh in enumerate(occluders):
            on = enabled[:, k]
            if on.any():
                b.draw(mesh, mvp=mvps, enabled=np.ascontiguousarray(on))
                drawn += int(on.sum())
        b.depth_mask = False
        qo = [_count_lights(b, grp, j0, j1, mvps, lights, occluded_job, w)
              for grp, w in zip(p.groups, wts, strict=True)]
        b.run()
        for g in range(G):
            unoccluded[j0:j1, g] = qu[g].result
            occluded[j0:j1, g] = np.where(occluded_job, qo[g].result, qu[g].result)
            if weighted:
                w_unocc[j0:j1, g] = qu[g].weighted
                w_occ[j0:j1, g] = np.where(occluded_job, qo[g].weighted, qu[g].weighted)
        known += int((~occluded_job).sum()) * G
        if progress is not None:
            progress(j1 - j0)
    return PassResult(occluded, unoccluded, w_occ, w_unocc,
                      {"jobs": J, "queries": 2 * J * G - known,
                       "queries known without drawing": known, "occluder_draws": drawn})


def _weight_images(R: int):  # noqa: ANN202 - a FormFactorWeights-like constructor
    """form_factor_weights' (J, R, R) images, called as FormFactorWeights is."""
    return lambda mvps, normals, cones=None: form_factor_weights(mvps, normals, R, cones)


# The unit half-square below the line y = 0: ``horizon_quads`` maps it, per job, onto the
# part of the viewport below the receiver's horizon.
HORIZON = (np.array([[-1, -1, 0], [1, -1, 0], [1, 0, 0], [-1, 0, 0]], dtype=np.float32),
           np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))


def horizon_quads(mvps: np.ndarray, normals: np.ndarray,
                  wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per job, the clip-space matrix (J, 4, 4) float64 that maps ``HORIZON`` onto the
    half-plane of normalised device coordinates whose rays d leave the frustum's eye
    downwards, n . d < 0 (n the receiver's unit world normal, ``normals`` (J, 3)): the
    pixels whose ``form_factor_weights`` are 0.  It lies at window depth 0 (clip z = -w),
    in front of everything else.  Also returns which jobs draw it: the ``wanted`` (J,)
    bool ones whose viewport reaches below the horizon.

    Why in clip space: the receiver's plane moved to the eye (a hair above the receiver)
    projects to a line, so "below the plane" is exactly a half-plane of the image, at
    every resolution and scale; the receiver's plane itself drawn as geometry, a hair
    below the eye, was cut away by the near plane wherever a ray dips below it more
    steeply than ~ atan(eye offset / near), ~6 degrees.

    ``mvps`` (J, 4, 4) world -> clip (float64) of frusta whose eye has clip x = y = w = 0:
    n . (p - eye) is then linear in (x, y, w) of p's clip coordinates, k . (x, y, w) with
    k = A^-T n, A = rows 0, 1, 3 of the matrix's 3 x 3 part."""
    m = np.asarray(mvps, dtype=np.float64)
    A = m[:, [0, 1, 3], :3]
    k = np.linalg.solve(np.transpose(A, (0, 2, 1)), np.asarray(normals, np.float64)[..., None])
    k = k[..., 0]
    g = np.hypot(k[:, 0], k[:, 1])
    # The lowest value of k . (x, y, 1) over the viewport's corners: > 0, nothing below.
    on = np.asarray(wanted, dtype=bool) & (k[:, 2] - np.abs(k[:, 0]) - np.abs(k[:, 1]) <= 0)
    flat = g == 0  # the horizon is at infinity: the whole view is below (where on)
    gx = np.where(flat, 0.0, k[:, 0] / np.where(flat, 1.0, g))
    gy = np.where(flat, 1.0, k[:, 1] / np.where(flat, 1.0, g))
    # The line's signed distance from the centre of the view, kept within the corners'
    # sqrt(2): the quad, 4 along the line either way and 4 below it, then covers every
    # pixel of the view below the line.
    delta = np.clip(np.where(flat, -np.inf, k[:, 2] / np.where(flat, 1.0, g)),
                    -np.sqrt(2.0), np.sqrt(2.0))
    quads = np.zeros((len(m), 4, 4))
    quads[:, 0, 0], quads[:, 1, 0] = 4.0 * gy, -4.0 * gx  # along the line
    quads[:, 0, 1], quads[:, 1, 1] = 4.0 * gx, 4.0 * gy  # across it, towards "above"
    quads[:, 0, 3], quads[:, 1, 3] = -delta * gx, -delta * gy  # the line's nearest point
    quads[:, 2, 3] = -1.0
    quads[:, 3, 3] = 1.0
    return quads, on


def receiver_planes(p: Pass, rec: Receivers, light_corners: np.ndarray,
                    margin: np.ndarray) -> np.ndarray:
    """Per job (J, 4) the receiver's tangent plane, raised by ``margin`` (V,) along the
    normal (below the frustum's eye), when every light the job counts lies wholly above
    it; else a plane that keeps everything.  Why: a segment from the eye to a point of the
    light then stays above the plane, so geometry on or below it (the receiver's own flat
    surroundings, the far side of a convex receiver) cannot occlude the light."""
    J = len(p.vertex)
    n = rec.normals[p.vertex]
    d = -np.einsum("jk,jk->j", n, rec.points[p.vertex]) - margin[p.vertex]
    above = np.ones(J, dtype=bool)
    for group in p.groups:
        for light, _, on in group:
            lowest = (np.einsum("jk,ck->jc", n, light_corners[light]).min(axis=1) + d)
            above &= ~on | (lowest > 0)
    planes = np.zeros((J, 4))
    planes[:, 3] = 1.0
    planes[above, :3] = n[above]
    planes[above, 3] = d[above]
    return planes


def _count_lights(b, group, j0: int, j1: int, mvps: np.ndarray, lights: list,
                  only: np.ndarray | None, weights: np.ndarray | None):
    q = b.query("samples_passed", weights=weights)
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
    return Pass(mvps, v, [group], float(half_tan))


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
