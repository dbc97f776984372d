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

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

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
from .jobs import receiver_planes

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
    which query group; filled by the approach, run by ``run_pass`` chunk by chunk.

    Nothing per job is stored but the receiver index: ``frusta`` and ``members`` build a
    chunk's matrices and group masks on demand (from the approach's per-job arrays), so a
    pass's memory is O(jobs) integers, not jobs x (4 x 4 matrices + masks per light)."""

    vertex: np.ndarray  # (J,) receiver index
    n_groups: int
    build_frusta: Callable[[np.ndarray], np.ndarray]
    # (base job indices (n,)) -> (n, 4, 4) float64 world -> clip
    build_members: Callable[[np.ndarray], list[list[tuple[int, int, np.ndarray]]]]
    # (base job indices (n,)) -> groups[g] = [(light index, side, enabled (n,) bool), ...]:
    # one query pair per group
    jobs: np.ndarray  # (J,) the base job index of each job (a subset keeps its origin's)
    along_normal: float | None = None
    # lq: every frustum looks along its receiver's normal with this tan(fov / 2), so one
    # weight image (``normal_weights``) serves every job

    def __len__(self) -> int:
        return len(self.vertex)

    def frusta(self, sel: slice | np.ndarray = slice(None)) -> np.ndarray:
        """(n, 4, 4) float64 world -> clip matrices of the jobs ``sel``."""
        return self.build_frusta(self.jobs[sel])

    def members(self, sel: slice | np.ndarray = slice(None)) -> list:
        """The query groups of the jobs ``sel``: per group [(light, side, (n,) bool)]."""
        return self.build_members(self.jobs[sel])

    @property
    def mvps(self) -> np.ndarray:
        """Every job's matrix (J, 4, 4) at once (for tests and small passes)."""
        return self.frusta()

    @property
    def groups(self) -> list:
        """Every job's group masks at once (for tests and small passes)."""
        return self.members()

    def subset(self, sel: np.ndarray) -> Pass:
        """The pass of the jobs ``sel`` (a (J,) bool mask or job indices), in order."""
        return Pass(self.vertex[sel], self.n_groups, self.build_frusta, self.build_members,
                    self.jobs[sel], self.along_normal)


def _stored_frusta(mvps: np.ndarray, jobs: np.ndarray) -> np.ndarray:
    return mvps[jobs]


def _stored_members(groups: list, jobs: np.ndarray) -> list:
    return [[(li, s, np.ascontiguousarray(m[jobs])) for li, s, m in g] for g in groups]


def stored_pass(mvps: np.ndarray, vertex: np.ndarray, groups: list,
                along_normal: float | None = None) -> Pass:
    """A pass of given per-job matrices ``mvps`` (J, 4, 4) float64 and query ``groups``
    (per group [(light, side, (J,) bool)]) for receivers ``vertex`` (J,)."""
    return Pass(np.asarray(vertex), len(groups), partial(_stored_frusta, mvps),
                partial(_stored_members, groups), np.arange(len(vertex)), along_normal)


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


def job_cones(groups: list, n: int, cones: np.ndarray) -> dict[int, np.ndarray]:
    """Per query group with a spot, the cone (n, 4) of each of the ``n`` jobs' light
    (``light_cones`` rows; -2 cosine where none) for ``groups`` (``Pass.members``): a
    job's weight image is the spot's when the spot is the only light it counts in that
    group.  A group mixing a spot with other lights in one job (``lq``) has no one cone
    per pixel and keeps the plain weights there."""
    out = {}
    for g, group in enumerate(groups):
        c = np.zeros((n, 4))
        c[:, 3] = -2.0
        count = np.zeros(n, dtype=np.int64)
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


def run_pass(ctx, p: Pass, occluders: list, occ_bounds: np.ndarray, lights: list,  # noqa: ANN001 - a context
             chunk: int = 8192, progress=None, weighted: bool = False,  # noqa: ANN001
             rec: Receivers | None = None, light_corners: np.ndarray | None = None,
             origin: np.ndarray | None = None, horizon=None,  # noqa: ANN001 - a mesh
             cones: np.ndarray | None = None, tree: tuple | None = None) -> PassResult:
    """Run a pass's jobs in batches of ``chunk`` on ``ctx`` (meshes made on it); returns
    the counts per job and query group.  Each chunk's matrices, group masks, receiver
    planes, horizon quads and occluder cull are built for that chunk alone (memory
    O(chunk)); every job's results depend on its own inputs only, so the chunking never
    changes a bit.

    ``weighted``: the light queries are weighted by ``form_factor_weights`` of the
    receivers' normals (the R x R viewport is ctx's size; one ``normal_weights`` image for
    every job of a pass with ``along_normal``).  ``rec``: the receivers ``p.vertex`` index
    (needed with ``weighted``, ``light_corners`` or ``horizon``).  ``light_corners``
    (L, 8, 3): with them each job gets its receiver plane (``jobs.receiver_planes``,
    raised by 5 % of the eye's offset: the receiver's own plane is culled, the eye is
    above it) and occluders wholly below it are skipped.  ``origin`` (3,): the world point
    the meshes' positions are relative to (the frusta map world coordinates; the draws get
    ``mvp @ translate(origin)``, made in float64, so a scene far from the world origin
    keeps float32 precision).  ``horizon``: the ``HORIZON`` mesh on ctx: drawn into depth
    by ``horizon_quads`` before both light queries of the jobs whose lights are not wholly
    above the receiver's plane, it hides the part of a light below that plane from both
    counts alike (that part gives no irradiance; without it only the occluded count would
    lose it, behind the receiver's own surface).  ``cones`` (L, 2, 4): ``light_cones`` of
    the lights, which a weighted query's weights carry.  ``tree``: ``box_tree`` of
    ``occ_bounds``, which makes the cull logarithmic in the clusters (same result)."""
    J = len(p)
    G = p.n_groups
    occluded = np.zeros((J, G), dtype=np.int64)
    unoccluded = np.zeros((J, G), dtype=np.int64)
    w_occ = np.zeros((J, G)) if weighted else None
    w_unocc = np.zeros((J, G)) if weighted else None
    shared = (normal_weights(p.along_normal, ctx.width)
              if weighted and p.along_normal is not None else None)
    spots = weighted and cones is not None and bool((cones[..., 3] > -1.0).any())
    # Per-job weights as their closed form, computed in the compiled pass (the same bits
    # as form_factor_weights' images; backends other than the software one get the images).
    in_kernel = ctx.width == ctx.height and getattr(ctx, "backend", None) == "soft"
    if weighted and (shared is None or spots) and not in_kernel:
        # Weight images are n x R x R floats, one more per group with a spot: keep a
        # chunk's to about 16 MB.
        empty = p.members(np.zeros(0, dtype=np.int64))
        spot_groups = sum(any(cones[li, si, 3] > -1.0 for li, si, _ in g)
                          for g in empty) if spots else 0
        images = max(1, (shared is None) + spot_groups)
        chunk = max(16, min(chunk, 2 ** 22 // (ctx.width * ctx.height * images)))
    drawn = 0
    known = 0
    ran = 0.0  # seconds in the batches' runs: the queries themselves
    to_world = np.eye(4)
    if origin is not None:
        to_world[:3, 3] = origin
    for j0 in range(0, J, chunk):
        j1 = min(J, j0 + chunk)
        n = j1 - j0
        v = p.vertex[j0:j1]
        world = p.frusta(slice(j0, j1))
        groups = p.members(slice(j0, j1))
        mvps = (world @ to_world).astype(np.float32)
        planes = None
        if light_corners is not None:
            planes = receiver_planes(rec.normals[v], rec.points[v], rec.near[v] * 0.05,
                                     groups, light_corners)
        wts = (_weight_images(ctx.width, world, rec.normals[v], shared, groups,
                              cones if spots else None, in_kernel)
               if weighted else [None] * G)
        # (K, n): each cluster's jobs contiguous, for its draw's enabled mask.
        by_cluster = (boxes_in_frusta(world, occ_bounds, planes, tree, by_box=True)
                      if len(occluders) else np.zeros((0, n), dtype=bool))
        # A job whose frustum no occluder enters needs no second query: the occluded count
        # is the unoccluded one (the same light, the same cleared depth).
        occluded_job = by_cluster.any(axis=0)
        b = ctx.batch(n)
        b.color_mask = (False, False, False, False)
        b.depth_test = True
        b.depth_func = "<"
        b.cull_face = None
        b.depth_mask = True
        b.clear(depth=1.0)
        if horizon is not None:
            # Jobs with a light not wholly above the receiver's plane hide the part below.
            wanted = (~planes[:, :3].any(axis=1) if planes is not None
                      else np.ones(n, dtype=bool))
            quads, on = horizon_quads(world, rec.normals[v], wanted)
            if on.any():
                b.draw(horizon, mvp=quads.astype(np.float32), enabled=on)
        b.depth_mask = False
        qu = [_count_lights(b, grp, mvps, lights, None, w)
              for grp, w in zip(groups, wts, strict=True)]
        b.cull_face = None
        b.depth_mask = True
        # Only the clusters some job sees are recorded.
        for k in np.flatnonzero(by_cluster.any(axis=1)):
            b.draw(occluders[k], mvp=mvps, enabled=by_cluster[k])
        drawn += int(np.count_nonzero(by_cluster))
        b.depth_mask = False
        qo = [_count_lights(b, grp, mvps, lights, occluded_job, w)
              for grp, w in zip(groups, wts, strict=True)]
        t = time.perf_counter()
        b.run()
        ran += time.perf_counter() - t
        for g in range(G):
            unoccluded[j0:j1, g] = qu[g].result
            occluded[j0:j1, g] = np.where(occluded_job, qo[g].result, qu[g].result)
            if weighted:
                w_unocc[j0:j1, g] = qu[g].weighted
                w_occ[j0:j1, g] = np.where(occluded_job, qo[g].weighted, qu[g].weighted)
        known += int((~occluded_job).sum()) * G
        if progress is not None:
            progress(n)
    return PassResult(occluded, unoccluded, w_occ, w_unocc,
                      {"jobs": J, "queries": 2 * J * G - known,
                       "queries known without drawing": known, "occluder_draws": drawn,
                       "query seconds": ran})


def _weight_images(R: int, world: np.ndarray, normals: np.ndarray,
                   shared: np.ndarray | None, groups: list,
                   cones: np.ndarray | None, closed: bool) -> list:
    """The weights of a chunk's queries, one entry per group: ``shared`` (R, R) when
    every job looks along its normal, else each job's form-factor weights of its frustum
    ``world`` (n, 4, 4) and receiver ``normals`` (n, 3) -- as ``FormFactorWeights`` (the
    closed form, evaluated in the compiled pass) when ``closed``, else as
    ``form_factor_weights``' (n, R, R) images; a group with a spot gets its jobs' spot
    cones too."""
    def weigh(c: np.ndarray | None = None) -> object:
        return (FormFactorWeights(world, normals, c) if closed
                else form_factor_weights(world, normals, R, c))

    plain = shared if shared is not None else weigh()
    wts = [plain] * len(groups)
    if cones is not None:
        for g, c in job_cones(groups, len(normals), cones).items():
            wts[g] = weigh(c)
    return wts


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


def _count_lights(b, group: list, mvps: np.ndarray, lights: list,  # noqa: ANN001 - a batch
                  only: np.ndarray | None, weights: np.ndarray | None):  # noqa: ANN202
    q = b.query("samples_passed", weights=weights)
    with q:
        for light, side, enabled in group:
            on = enabled if only is None else enabled & only
            on = np.ascontiguousarray(on)
            if on.any():
                b.cull_face = CULL_FOR_SIDE[side]
                b.draw(lights[light], mvp=mvps, enabled=on)
    return q


def hq_pass(rec: Receivers, sides: np.ndarray, light_corners: np.ndarray,
            light_centers: np.ndarray, max_half_tan: float) -> tuple[Pass, np.ndarray, np.ndarray]:
    """The high quality approach: a job per (vertex, light) with sides[v, l] >= 0 (V, L).
    Returns (pass, vertex (J,), light (J,)); each job counts its own light in one group.
    The frusta are fitted chunk by chunk when the pass runs (``Pass.frusta``)."""
    v, light = np.nonzero(sides >= 0)
    side_of_job = sides[v, light]
    frusta = partial(_hq_frusta, rec.eyes, rec.near, v, light, light_centers, light_corners,
                     float(max_half_tan))
    members = partial(_hq_members, light, side_of_job, sides.shape[1])
    return Pass(v, 1, frusta, members, np.arange(len(v))), v, light


def _hq_frusta(eyes: np.ndarray, near: np.ndarray, vertex: np.ndarray, light: np.ndarray,
               centers: np.ndarray, corners: np.ndarray, max_half_tan: float,
               jobs: np.ndarray) -> np.ndarray:
    v, lo = vertex[jobs], light[jobs]
    return fit_frusta(eyes[v], centers[lo], corners[lo], near[v], max_half_tan)[0]


def _hq_members(light: np.ndarray, side: np.ndarray, L: int, jobs: np.ndarray) -> list:
    # One row per (light, side), in that order: each job's own light and side.
    code = light[jobs] * 2 + side[jobs]
    masks = code[None, :] == np.arange(2 * L)[:, None]
    return [[(lo, s, masks[2 * lo + s]) for lo in range(L) for s in (0, 1)]]


def lq_pass(rec: Receivers, sides: np.ndarray, far: np.ndarray, c_deg: float) -> Pass:
    """The low quality approach: a job per vertex with a lit light, a frustum along the
    normal of 180 - C degrees, far plane behind the farthest light; one combined group."""
    (v,) = np.nonzero((sides >= 0).any(axis=1))
    half_tan = np.tan(np.radians(180.0 - c_deg) / 2)
    view = look_at(rec.eyes[v], rec.normals[v])
    mvps = perspective(np.full(len(v), half_tan), rec.near[v], far[v]) @ view
    group = [(lo, s, np.ascontiguousarray(sides[v, lo] == s))
             for lo in range(sides.shape[1]) for s in (0, 1)]
    return stored_pass(mvps, v, [group], float(half_tan))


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
    return stored_pass(cam_mvps[v, c], v, groups), c


def light_boxes(lights: list) -> tuple[np.ndarray, np.ndarray]:
    """(L, 8, 3) bounding-box corners and (L, 3) centres of the lights."""
    return (np.array([box_corners(light.bounds) for light in lights]),
            np.array([np.asarray(light.center, dtype=np.float64) for light in lights]))
