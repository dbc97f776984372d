"""Global illumination: diffuse interreflection gathered with hemicubes through the pipeline.

Every surface takes part.  The direct pass (``softocc.sample``) runs in global mode, so every
object vertex gets its direct irradiance whatever a camera would see; then every vertex,
of the objects and of the lights (emitters reflect too), gathers the light the others
reflect.  Patches are triangles: triangle t reflects the radiance B_t = rho_t E_t / pi of
a Lambertian surface, rho_t its albedo (the material color, or the mean of its texture
over the triangle) and E_t the mean irradiance of its three vertices.  A vertex's
hemicube (a top face along its normal and the upper halves of four side faces) draws
every triangle with its patch id in its color (``softocc.item_colors``) and the lights as
occluders with their own ids, and each pixel adds its delta form factor (Cohen &
Greenberg: dA / (pi (x^2 + y^2 + 1)^2) on the top face, z dA / (pi (x^2 + z^2 + 1)^2) on a
side) to the patch it sees: ``F[v, t]``, stored sparse per receiver (CSR: only the
patches it sees).  All hemicubes of a chunk of vertices run as one batch, each job's
items histogram reduced in the compiled pass (``Batch.items``), so the gathering speaks
only the public API and runs on both backends.

The bounces iterate (Jacobi) E = E_direct + pi sum_t F[v, t] B_t: bounce k adds the light
reflected k times.  By default the solve runs on meshes of its own (``softocc.gi_meshes``):
hidden element receivers on long edges and four sub-patches per patch lit by their own
sampled direct light, so that a large face reflects the light across it, not the mean of
its corners; on large scenes only a lattice subset of the rows gathers and the others'
indirect light is interpolated.  ``client=`` runs the hemicubes on a Dask cluster.
Irradiance is in the unit of ``SampleResult.irradiance``: the scene's radiance unit times
steradians (E = integral of L cos dw, no 1 / pi).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .geometry import (
    area_weighted_normals,
    boxes_in_frusta,
    cube_axes,
    form_factor_weights,
    is_closed,
    look_at,
    perspective,
)
from .gi_meshes import (
    EMITTER_AUTO_MAX,
    EMITTER_TOLERANCE,
    GATHER_AUTO,
    GATHER_AUTO_MIN,
    Rows,
    element_objects,
    emitter_mesh,
    gather_subset,
)
from .pipeline.items import MAX_ITEM, item_colors
from .refine import refine_levels, subdivide

if TYPE_CHECKING:  # annotations only: no import at run time
    from .result import SampleResult
    from .scene import Object, Scene

# The eye of a vertex's hemicube moves this fraction of the mean edge length of its
# triangles into them (along their mean centroid's direction), and this much along its
# normal: a vertex on a concave edge or corner then sees the adjacent wall face-on, not
# edge-on, and with it its whole hemisphere.  The near plane lies closer than any wall.
EYE_INTO_FACE = 0.05
EYE_ABOVE = 0.01
EYE_NEAR = 0.005



def hemicube_frusta(point: np.ndarray, normal: np.ndarray, near: float, far: float,
                    offset: float) -> np.ndarray:
    """(5, 4, 4) float64 MVPs of the hemicube at ``point`` with unit ``normal``: the face
    along the normal, then the four side faces with the normal as their up vector (their
    lower half lies below the surface; the weights are 0 there)."""
    eye = point + normal * offset
    axes = cube_axes(normal[None])[0]
    proj = perspective(1.0, near, far)
    views = [look_at(eye, axes[0], axes[1])] + [look_at(eye, axes[f], normal)
                                                for f in range(1, 5)]
    return np.stack([proj @ v for v in views])


def hemicube_weights(mvps: np.ndarray, normal: np.ndarray, resolution: int) -> np.ndarray:
    """(5, R, R) delta form factors of the hemicube faces ``mvps`` (Cohen & Greenberg's
    dA / (pi (x^2 + y^2 + 1)^2) on the top face, z dA / (pi (x^2 + z^2 + 1)^2) on a side):
    the weighted queries' solid angle x cosine weights divided by pi."""
    return form_factor_weights(mvps, np.repeat(normal[None], len(mvps), axis=0),
                               resolution) / np.float32(np.pi)


def hemicube_layout(resolution: int) -> tuple[np.ndarray, list, list]:
    """The hemicube of side R packed into one R x 3R framebuffer (rows bottom-up): the top
    face in rows 0..R-1, then the upper half of side face f in rows R + f R/2 ... Returns
    (the (3R, R) float32 image of delta form factors, summing to 1 up to pixels; the five
    viewports; the five scissor boxes)."""
    R = resolution
    n = np.array([0.0, 0.0, 1.0])
    w5 = hemicube_weights(hemicube_frusta(np.zeros(3), n, 0.01, 10.0, 0.0), n, R)
    h = R // 2
    image = np.concatenate([w5[0]] + [w5[f][h:] for f in range(1, 5)])
    viewports = [(0, 0, R, R)] + [(0, R + f * h - h, R, R) for f in range(4)]
    scissors = [(0, 0, R, R)] + [(0, R + f * h, R, h) for f in range(4)]
    return np.ascontiguousarray(image, dtype=np.float32), viewports, scissors


@dataclass
class Patches:
    """The scene's triangles as patches, objects first (in order), then lights: ``corners``
    (T, 3) the receiver rows of each triangle's vertices, ``albedo`` (T, 3) linear RGB,
    ``positions`` (T, 3, 3) world coordinates, ``two_sided`` / ``closed`` (T,) per
    triangle's mesh."""

    corners: np.ndarray
    albedo: np.ndarray
    positions: np.ndarray
    two_sided: np.ndarray
    closed: np.ndarray
    mesh: np.ndarray  # (T,) the index of the triangle's mesh (objects, then lights)


@dataclass
class GIResult:
    """Irradiance with interreflection per receiver row: the rows of the direct pass's
    ``result`` (every object vertex, unique by position and normal), then one row per
    light vertex (``light_vertices[l]`` maps light l's vertices to rows).

    ``direct``, ``indirect``, ``total`` (V, 3) float64 per channel, in the unit of
    ``SampleResult.irradiance`` (the scene's radiance unit times steradians: E = integral
    of L cos dw, no 1 / pi), ``direct`` summed over the lights; ``total = direct +
    indirect``.  ``positions`` / ``normals`` (V, 3) world coordinates; ``form_factors``
    the sparse (V, T) hemicube form factors (scipy CSR, T = the patches, object
    triangles then light triangles); ``bounces`` the bounces done and ``changes`` the
    relative change of the total irradiance each made; ``stats`` timings in seconds;
    ``scene`` the scene whose vertices the rows are (refined when ``max_edge`` was
    given)."""

    positions: np.ndarray
    normals: np.ndarray
    direct: np.ndarray
    indirect: np.ndarray
    total: np.ndarray
    result: object  # the direct pass's SampleResult
    scene: object  # the scene of the rows (refined when max_edge was given)
    light_vertices: list[np.ndarray]
    form_factors: object
    patches: Patches
    bounces: int
    changes: list[float] = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    def sample_result(self) -> SampleResult:
        """The direct pass's ``SampleResult`` with the total irradiance as its one
        irradiance column (for the shaded outputs) and the direct and indirect parts in
        ``direct`` / ``indirect`` (for the exports)."""
        n = len(self.result.positions)
        return dataclasses.replace(self.result, irradiance=self.total[:n, None, :],
                                   direct=self.direct[:n], indirect=self.indirect[:n])


def triangle_albedo(obj: Object, samples: int = 6) -> np.ndarray:
    """(M, 3) linear RGB albedo of ``obj``'s triangles: its material color, or the mean of
    its (sRGB) texture over each triangle, sampled at the ``samples`` (samples + 1) / 2
    points of a barycentric grid."""
    mat = obj.material
    tri = np.asarray(obj.triangles)
    if mat.texture is None or obj.uvs is None:
        return np.repeat(np.asarray(mat.color, np.float64)[None], len(tri), axis=0)
    i, j = np.meshgrid(np.arange(samples), np.arange(samples), indexing="ij")
    keep = i + j < samples
    a = (i[keep] + 1 / 3) / samples
    b = (j[keep] + 1 / 3) / samples
    bary = np.stack([a, b, 1 - a - b], axis=1)  # (S, 3), inside the triangle
    uv = np.einsum("sk,mkc->msc", bary, np.asarray(obj.uvs)[tri])
    tex = mat.texture
    th, tw = tex.shape[:2]
    x = np.clip((uv[..., 0] % 1.0) * tw, 0, tw - 1).astype(int)
    y = np.clip((1.0 - uv[..., 1] % 1.0) * th, 0, th - 1).astype(int)
    srgb = tex[y, x, :3] / 255.0
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return linear.mean(axis=1)


def _split(centroids: np.ndarray, idx: np.ndarray, size: int) -> list[np.ndarray]:
    """Sets of at most ``size`` of the triangles ``idx``, by median splits of their
    ``centroids`` (indexed by triangle) along the longest axis."""
    out, stack = [], [idx]
    while stack:
        i = stack.pop()
        if len(i) <= size:
            out.append(i)
            continue
        c = centroids[i]
        axis = int(np.argmax(np.ptp(c, axis=0)))
        order = np.argsort(c[:, axis], kind="stable")
        stack += [i[order[len(i) // 2:]], i[order[:len(i) // 2]]]
    return out


@dataclass
class _Cluster:
    front: object  # Mesh: the triangles, patch ids in their colors
    colors: np.ndarray
    back: object  # Mesh: reversed copies (their back sides)
    back_colors: np.ndarray | None  # None: black (nothing to gather) ...
    bounds: np.ndarray
    plane: np.ndarray | None  # (4,) n, -n.p when the cluster is planar
    inside: np.ndarray | None  # a closed mesh's bounds: only an eye in them sees a back


def _clusters(ctx, patches: Patches, size: int,
              sets: list[np.ndarray] | None = None) -> list[_Cluster]:
    """The patches as meshes of ``ctx`` in clusters of at most ``size`` triangles, one
    mesh per cluster.  A triangle's back side is a reversed copy (drawn with back faces
    culled): black for a one-sided mesh (it hides what lies behind it and reflects
    nothing there), the triangle's own id for a two-sided one.  A closed mesh shows its
    back only to an eye inside it (a vertex under a box standing on the floor).  ``sets``:
    the clusters' patch indices (each of one mesh) instead of median splits."""
    out = []
    pos = patches.positions
    centroids = pos.mean(axis=1)
    for k in np.unique(patches.mesh):
        tri = np.flatnonzero(patches.mesh == k)
        whole = pos[tri].reshape(-1, 3)
        inside = (np.array([whole.min(axis=0), whole.max(axis=0)])
                  if patches.closed[tri[0]] else None)
        mine = (_split(centroids, tri, size) if sets is None else
                [i for i in sets if patches.mesh[i[0]] == k])
        for idx in mine:
            p = pos[idx].reshape(-1, 3)
            ids = np.repeat(idx + 1, 3)
            front = ctx.mesh(p, np.arange(len(p)).reshape(-1, 3))
            lo, hi = p.min(axis=0), p.max(axis=0)
            cross = np.cross(pos[idx, 1] - pos[idx, 0], pos[idx, 2] - pos[idx, 0])
            n = cross.sum(axis=0)
            n /= max(np.linalg.norm(n), 1e-300)
            d = (pos[idx] - pos[idx[0], 0]) @ n
            unit = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-300)
            planar = (np.abs(d).max() <= 1e-6 * max(np.linalg.norm(hi - lo), 1e-300)
                      and (unit @ n).min() > 1 - 1e-9)
            back = ctx.mesh(p, np.arange(len(p)).reshape(-1, 3)[:, ::-1].copy())
            back_colors = item_colors(ids) if patches.two_sided[idx[0]] else None
            out.append(_Cluster(front, item_colors(ids), back, back_colors,
                                np.array([lo, hi]),
                                np.append(n, -n @ pos[idx[0], 0]) if planar else None,
                                inside))
    return out


def _patches(scene, result, light_albedo: float) -> tuple:
    """The ``Patches`` of ``scene`` with object vertices as ``result``'s rows and light
    vertices as new rows after them; returns (patches, light rows per light, positions,
    normals of every row)."""

    n_obj = len(result.positions)
    corners, albedo, tpos, two, closed, mesh = [], [], [], [], [], []
    for k, o in enumerate(scene.objects):
        tri = np.asarray(o.triangles)
        corners.append(result.object_vertices[k][tri])
        albedo.append(triangle_albedo(o))
        tpos.append(np.asarray(o.positions)[tri])
        two.append(np.full(len(tri), o.two_sided))
        closed.append(np.full(len(tri), is_closed(o.positions, tri)))
        mesh.append(np.full(len(tri), k))
    light_rows, lpos, lnorm = [], [], []
    base = n_obj
    for i, lt in enumerate(scene.lights):
        tri = np.asarray(lt.triangles)
        rows = base + np.arange(len(lt.positions))
        light_rows.append(rows)
        lpos.append(np.asarray(lt.positions))
        lnorm.append(area_weighted_normals(np.asarray(lt.positions), tri))
        base += len(lt.positions)
        corners.append(rows[tri])
        albedo.append(np.full((len(tri), 3), float(light_albedo)))
        tpos.append(np.asarray(lt.positions)[tri])
        two.append(np.full(len(tri), lt.two_sided))
        closed.append(np.full(len(tri), lt.kind == "omni"))
        mesh.append(np.full(len(tri), len(scene.objects) + i))
    cat = np.concatenate
    p = Patches(cat(corners), cat(albedo), cat(tpos), cat(two), cat(closed), cat(mesh))
    positions = cat([result.positions, *lpos]) if lpos else result.positions
    normals = cat([result.normals, *lnorm]) if lnorm else result.normals
    return p, light_rows, positions, normals


def hemicube_eyes(positions: np.ndarray, normals: np.ndarray,
                  patches: Patches) -> tuple[np.ndarray, np.ndarray]:
    """Each row's hemicube eye (V, 3) and near-plane distance (V,): moved EYE_INTO_FACE of
    the mean edge length of the row's triangles towards their mean centroid (in the
    tangent plane) and EYE_ABOVE of it along the normal (see the constants)."""
    V = len(positions)
    rows = patches.corners.reshape(-1)
    cen = np.repeat(patches.positions.mean(axis=1), 3, axis=0)
    edges = np.linalg.norm(patches.positions - np.roll(patches.positions, 1, axis=1), axis=2)
    count = np.bincount(rows, minlength=V).astype(np.float64)
    size = np.bincount(rows, np.repeat(edges.mean(axis=1), 3), minlength=V)
    size = size / np.maximum(count, 1)
    size = np.where(count > 0, size, 1.0)
    toward = np.stack([np.bincount(rows, cen[:, c], minlength=V) for c in range(3)], axis=1)
    toward = toward / np.maximum(count, 1)[:, None] - positions
    toward -= np.einsum("vc,vc->v", toward, normals)[:, None] * normals
    length = np.linalg.norm(toward, axis=1)
    # A vertex amid its triangles (a smooth interior vertex) stays where it is.
    unit = np.where((length > 1e-3 * size)[:, None],
                    toward / np.maximum(length, 1e-300)[:, None], 0.0)
    eyes = positions + EYE_INTO_FACE * size[:, None] * unit + EYE_ABOVE * size[:, None] * normals
    return eyes, EYE_NEAR * size


def form_factors(scene: Scene, result: SampleResult, resolution: int = 32, backend: str = "soft",
                 light_albedo: float = 0.8, chunk: int = 1024, cluster: int = 1024,
                 rows: np.ndarray | None = None) -> tuple:
    """The sparse hemicube form factors from every receiver row (``result``'s rows, then
    the lights' vertices; or only the rows ``rows``) to every patch, from hemicubes of
    ``resolution`` (even) pixels a side, ``chunk`` hemicubes per batch.  Returns (F as a
    scipy CSR (V, T) matrix, V the receivers, Patches, light rows, positions, normals)."""
    import scipy.sparse as sp

    check_resolution(resolution)
    patches, light_rows, positions, normals = _patches(scene, result, light_albedo)
    T = len(patches.corners)
    if T > MAX_ITEM:
        raise ValueError(f"{T} patches do not fit a 24-bit item id")
    sel = np.arange(len(positions)) if rows is None else np.asarray(rows, np.int64)
    eyes, near = hemicube_eyes(positions, normals, patches)
    setup = GatherSetup(patches, resolution, backend, cluster, scene_far(scene))
    indptr, indices, data = gather(setup, eyes[sel], near[sel], normals[sel], chunk)
    F = sp.csr_matrix((data, indices, indptr), shape=(len(sel), T))
    return F, patches, light_rows, positions, normals


def check_resolution(resolution: object) -> None:
    """Raise ValueError unless ``resolution`` is a hemicube side: an even integer >= 2."""
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) \
            or resolution < 2 or resolution % 2:
        raise ValueError(f"the hemicube resolution must be an even integer >= 2, got "
                         f"{resolution!r}")


def scene_far(scene: Scene) -> float:
    """The hemicubes' far plane: twice the diagonal of ``scene``'s bounds."""
    return 2.0 * float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))


@dataclass
class GatherSetup:
    """What every hemicube of a gather shares: the patches, the hemicube side
    ``resolution``, the backend, the largest cluster of patches drawn as one mesh, and the
    far plane.  Picklable (a Dask worker builds its own context from it)."""

    patches: Patches
    resolution: int
    backend: str
    cluster: int
    far: float


_GATHER_CACHE: dict = {}




def _gather_state(setup: GatherSetup) -> tuple:
    """(context, clusters, bounds, planes, weights, viewports, scissors) for ``setup``,
    kept for the last setup seen (a worker gathers many chunks of one setup)."""
    from . import create_context

    key = id(setup)
    got = _GATHER_CACHE.get("state")
    if got is not None and got[0] == key and got[1] is setup:
        return got[2]
    R = setup.resolution
    weights, viewports, scissors = hemicube_layout(R)
    ctx = create_context(R, 3 * R, backend=setup.backend)
    clusters = _clusters(ctx, setup.patches, setup.cluster)
    bounds = np.array([c.bounds for c in clusters])
    planes = [c.plane for c in clusters]
    state = (ctx, clusters, bounds, planes, weights, viewports, scissors)
    _GATHER_CACHE["state"] = (key, setup, state)
    return state


def gather(setup: GatherSetup, eyes: np.ndarray, near: np.ndarray, normals: np.ndarray,
           chunk: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hemicube form factors of the receivers at ``eyes`` (V, 3) with near planes
    ``near`` (V,) and unit ``normals`` (V, 3), ``chunk`` hemicubes per batch: CSR arrays
    (indptr (V + 1,) int64, patch indices int64, form factors float32).  Each receiver's
    row depends on its own inputs only: the same bits for any split of the receivers."""
    ctx, clusters, bounds, planes, weights, viewports, scissors = _gather_state(setup)
    V = len(eyes)
    far = setup.far
    axes = cube_axes(normals)  # (V, 5, 3)
    ups = np.stack([axes[:, 1]] + [normals] * 4, axis=1)
    indptr, indices, data = [np.zeros(1, np.int64)], [], []
    for s in range(0, V, chunk):
        e = min(V, s + chunk)
        view = look_at(eyes[s:e, None], axes[s:e], ups[s:e])
        mvps = (perspective(np.ones((e - s, 1)), near[s:e, None], far) @ view)
        b = ctx.batch(jobs=e - s)
        b.depth_test = True
        b.cull_face = "back"
        b.clear(color=(0, 0, 0, 0), depth=1.0)
        # A cluster wholly below the receiver's plane cannot be seen.
        tangent = np.concatenate([normals[s:e], -np.einsum("vc,vc->v", normals[s:e],
                                                            eyes[s:e])[:, None]], axis=1)
        sides = [None if pl is None else eyes[s:e] @ pl[:3] + pl[3] for pl in planes]
        inside = [None if c.inside is None else
                  ((eyes[s:e] >= c.inside[0]) & (eyes[s:e] <= c.inside[1])).all(axis=1)
                  for c in clusters]
        for f in range(5):
            b.viewport, b.scissor = viewports[f], scissors[f]
            m = mvps[:, f].astype(np.float32)
            seen = boxes_in_frusta(mvps[:, f], bounds, tangent)
            for k, c in enumerate(clusters):
                # A planar cluster shows the eye its front or its back, not both.
                front = seen[:, k] if sides[k] is None else seen[:, k] & (sides[k] > 0)
                if front.any():
                    b.draw(c.front, mvp=m, colors=c.colors, enabled=front)
                back = seen[:, k] if sides[k] is None else seen[:, k] & (sides[k] < 0)
                if inside[k] is not None:
                    back &= inside[k]
                if back.any():
                    if c.back_colors is None:
                        b.draw(c.back, mvp=m, color=(0, 0, 0, 0), enabled=back)
                    else:
                        b.draw(c.back, mvp=m, colors=c.back_colors, enabled=back)
        h = b.items(weights=weights).result
        indptr.append(indptr[-1][-1] + h.offsets[1:])
        indices.append(h.ids - 1)
        data.append(h.weights)
    return (np.concatenate(indptr), np.concatenate(indices).astype(np.int64),
            np.concatenate(data)) if indices else (indptr[0], np.zeros(0, np.int64),
                                                   np.zeros(0, np.float32))


def global_illumination(scene: Scene, resolution: int = 32, bounces: int | str = 3,
                        tolerance: float = 1e-3, max_bounces: int = 64,
                        result=None, backend: str = "soft",
                        light_albedo: float = 0.8, chunk: int = 1024,
                        direct: dict | None = None, max_edge: float | None = None,
                        refine: float | tuple[float, int] | None = None,
                        elements: float | str | None = "auto",
                        emitter_split: float | str | None = "auto",
                        client: object = None,
                        gather_at: int | str | None = "auto") -> GIResult:
    """Direct light plus diffuse interreflection at every vertex of ``scene``.

    ``result``: the direct pass (a ``SampleResult`` of every vertex: global mode), else
    ``softocc.sample(scene, mode="global", backend=backend, **direct)`` runs (``direct``:
    sample's method, resolution, estimator ...; default hq, R = 32, weighted_ratio).
    ``resolution``: the hemicubes' side R (even; five faces of R x R, the four side
    faces' upper halves: 3 R^2 pixels a vertex).  ``bounces``: how many times light
    reflects (0: direct only, no hemicubes), or "auto": until the relative change of the
    total irradiance (summed over every vertex and channel) falls below ``tolerance``, at
    most ``max_bounces``.  ``light_albedo``: the diffuse reflectance of the lights'
    surfaces (a light has no material; 0.8 is the default material color).  Light
    vertices receive no direct light (exact for one planar light, which does not light
    its own plane).  ``chunk``: hemicubes per batch.

    ``max_edge``: first split every object's triangles (``subdivide``) until no edge is
    longer (world units): patches are triangles, lit by the mean of their vertices, so a
    coarse mesh (a box of 12 triangles) reflects the mean of its corners and misses its
    gradients.  ``refine=(tol, depth)`` (or ``tol``: depth 3) then refines where the light
    changes: up to ``depth`` times, every edge whose two vertices'
    direct or total irradiance (summed over the channels) differ by more than ``tol``
    times the mean total irradiance of the object vertices is split (``split_edges``:
    crack-free), and the new vertices are sampled (with ``direct``'s settings: with a
    ``result``, give those it was made with).  The refined scene is
    ``GIResult.scene`` (its rows are the result's: export it with its vertex colours);
    ``stats["refine vertices"]`` the object vertices after each level.

    The solve's own meshes, not output: ``elements`` (world units, "auto" or None) splits
    every edge longer than it (auto: ``ELEMENT_RATIO`` x the median edge) into hidden
    receivers that gather like the vertices but are not returned, so a large face (a box
    of two triangles a side) reflects the light across it rather than the mean of its
    corners; ``emitter_split`` (a tolerance >= 0, "auto": ``EMITTER_TOLERANCE`` up to
    ``EMITTER_AUTO_MAX`` object triangles, else None; None: no sub-patches) splits the
    patches' edges whose midpoint's direct light departs from the mean of their ends' by
    more than it x the mean direct irradiance (0: every edge, each patch into four;
    ``emitter_mesh``: a direct pass on the split scene, with ``direct``'s settings), and
    the hemicubes see the sub-patches, each lit by the direct light sampled at its
    corners and the receivers' indirect light interpolated linearly, so the dark strip of
    a wall beside a concave edge is not lit by its patch's mean.  Both "auto"s are off
    when ``result`` is given (its direct light is then the one used; an explicit value
    samples the sub-patches' direct light anew).  ``client``: a
    ``dask.distributed.Client`` or "local": the hemicubes run on its workers in chunks of
    receivers (bit-identical to the single process;
    ``softocc.distributed.gather_distributed``).  ``gather_at`` (an integer, "auto":
    ``GATHER_AUTO`` above ``GATHER_AUTO_MIN`` object rows, else None: every row): only
    about that many rows gather (``gather_subset``: one per lattice cell), every other
    row's indirect light is interpolated from its nearest gathering rows (a hemicube on
    a 200k-triangle terrain costs ~30 ms; docs/gi.md).  Returns a ``GIResult``
    (units there)."""
    from .sampling import sample

    if bounces != "auto" and (isinstance(bounces, bool) or not isinstance(
            bounces, (int, np.integer)) or not 0 <= bounces <= max_bounces):
        raise ValueError(f"bounces must be an integer in [0, {max_bounces}] or 'auto', got "
                         f"{bounces!r}")
    if not 0 < tolerance < 1:
        raise ValueError(f"tolerance must lie in (0, 1), got {tolerance!r}")
    if not 0 <= light_albedo <= 1:
        raise ValueError(f"light_albedo must lie in [0, 1], got {light_albedo!r}")
    if refine is not None:
        tol, depth = refine if isinstance(refine, tuple) else (refine, 3)
        if not (isinstance(tol, (int, float, np.floating)) and tol > 0) or isinstance(
                depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 0:
            raise ValueError(f"refine must be a tolerance > 0 or (tolerance, depth >= 0), "
                             f"got {refine!r}")
    if elements not in ("auto", None) and not (
            isinstance(elements, (int, float, np.floating)) and not isinstance(elements, bool)
            and elements > 0):
        raise ValueError(f"elements must be an edge length > 0, 'auto' or None, got "
                         f"{elements!r}")
    if emitter_split not in ("auto", None) and not (
            isinstance(emitter_split, (int, float, np.floating))
            and not isinstance(emitter_split, bool) and emitter_split >= 0):
        raise ValueError(f"emitter_split must be a tolerance >= 0, 'auto' or None, got "
                         f"{emitter_split!r}")
    if gather_at not in ("auto", None) and (isinstance(gather_at, bool) or not isinstance(
            gather_at, (int, np.integer)) or gather_at < 1):
        raise ValueError(f"gather_at must be a positive integer, 'auto' or None, got "
                         f"{gather_at!r}")
    check_resolution(resolution)
    if result is not None:  # its direct light is the given one: no sub-patches sampled
        elements = None if elements == "auto" else elements
        emitter_split = None if emitter_split == "auto" else emitter_split
    if result is not None and max_edge is not None:
        raise ValueError("max_edge changes the scene first: its direct pass cannot be given")
    if max_edge is not None:
        from .scene.model import Scene

        scene = Scene(tuple(subdivide(o, max_edge) for o in scene.objects), scene.lights,
                      scene.camera, scene.source)
    options = {"estimator": "weighted_ratio", **(direct or {})}

    def direct_pass(scn):
        return sample(scn, mode="global", backend=backend, **options)

    def solve(scn, res) -> GIResult:
        return _solve(scn, res, resolution, bounces, tolerance, max_bounces, backend,
                      light_albedo, chunk, elements, emitter_split, direct_pass, client,
                      gather_at)

    made = False
    if client is not None:
        from .distributed import connect

        client, made = connect(client)
    try:
        return _global_illumination(scene, result, direct_pass, solve, tol if refine
                                    is not None else None, depth if refine is not None
                                    else 0)
    finally:
        if made:
            from .distributed import close

            close(client)


def _global_illumination(scene, result, direct_pass, solve, tol, depth) -> GIResult:
    """``global_illumination`` once its arguments are checked (``tol`` None: no
    refinement)."""
    t = time.perf_counter()
    seconds = None
    if result is None:
        result = direct_pass(scene)
        seconds = time.perf_counter() - t
    elif result.mode != "global" or not all(
            result.sampled[rows].all() for rows, by in zip(result.object_vertices,
                                                           result.culled_by, strict=True)
            if by != 3):  # stage 3 drops only what no light reaches: its direct light is 0
        raise ValueError("global illumination needs the direct light of every vertex: a "
                         "SampleResult of mode='global' sampling every object")
    gi = solve(scene, result)
    if seconds is not None:
        gi.stats = {"direct": seconds, **gi.stats}
    if tol is None:
        return gi
    return refine_levels(gi, tol, depth, direct_pass, solve)


def _solve(scene, result, resolution: int, bounces: int | str, tolerance: float,
           max_bounces: int, backend: str, light_albedo: float, chunk: int,
           elements: float | str | None = None, emitter_split: float | str | None = None,
           direct_pass=None, client=None, gather_at: int | str | None = None) -> GIResult:
    """The form factors and the bounces of ``global_illumination`` on ``result``'s
    direct light (arguments there).

    With hidden elements or emitter sub-patches the hemicubes draw the sub-patches
    (``emitter_mesh``), each lit by the direct light sampled at its corners plus the
    indirect light interpolated linearly from the receivers (the scene's vertices, then
    the lights', then the hidden element vertices), and the receivers gather; the output
    rows are ``result``'s and the lights'."""
    import scipy.sparse as sp

    stats = {}
    t = time.perf_counter()
    n = max_bounces if bounces == "auto" else int(bounces)
    n_obj = len(result.positions)
    objects = element_objects(scene, elements) if n else scene.objects
    split = emitter_split
    if split == "auto":
        split = (EMITTER_TOLERANCE if sum(len(o.triangles) for o in objects)
                 <= EMITTER_AUTO_MAX else None)
    changed = [len(a.positions) for a in objects] != [len(b.positions) for b in scene.objects]
    fine = n > 0 and (split is not None or changed)
    Pr = None
    if not fine:
        patches, light_rows, positions, normals = _patches(scene, result, light_albedo)
        receivers = np.arange(len(positions))
        E_m = np.zeros((len(positions), 3))
        E_m[:n_obj] = np.asarray(result.irradiance).sum(axis=1)
        most = (GATHER_AUTO if n_obj > GATHER_AUTO_MIN else None) if gather_at == "auto" \
            else gather_at
        if n and most is not None and most < n_obj:
            subset, Pr = gather_subset(positions[:n_obj], normals[:n_obj], scene, int(most))
            receivers = np.concatenate([subset, np.arange(n_obj, len(positions))])
            Pr = sp.block_diag([Pr, sp.identity(len(positions) - n_obj)], format="csr")
            stats["receivers"] = len(receivers)
    else:
        own = [len(o.positions) for o in scene.objects]
        n_elem = [len(o.positions) for o in objects]
        if split is None:
            res_e = direct_pass(dataclasses.replace(scene, objects=objects))
            e_rows = np.asarray(res_e.irradiance).sum(axis=1)
            objs_m = objects
            maps = [sp.identity(k, format="csr") for k in n_elem]
            e_dir = [e_rows[r] for r in res_e.object_vertices]
        else:
            objs_m, maps, e_dir = emitter_mesh(objects, scene.lights, float(split),
                                               direct_pass)
        stats["sub-patch direct"] = time.perf_counter() - t
        sizes = [len(o.positions) for o in objs_m]
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        rows_m = Rows(np.concatenate([o.positions for o in objs_m]),
                       np.concatenate([o.normals for o in objs_m]),
                       [offsets[k] + np.arange(sizes[k]) for k in range(len(objs_m))])
        patches, light_rows, positions, normals = _patches(
            dataclasses.replace(scene, objects=objs_m), rows_m, light_albedo)
        V_m, n_obj_m = len(positions), int(offsets[-1])
        light_m = np.arange(n_obj_m, V_m)
        E_m = np.zeros((V_m, 3))
        E_m[:n_obj_m] = np.concatenate(e_dir)
        # Receivers: one row per row of ``result`` (its vertices), the lights' vertices,
        # the hidden element vertices.
        out_rows = np.full(n_obj, -1, np.int64)
        for k in range(len(scene.objects)):
            out_rows[result.object_vertices[k]] = offsets[k] + np.arange(own[k])
        hidden = np.concatenate([offsets[k] + np.arange(own[k], n_elem[k])
                                 for k in range(len(objs_m))])
        receivers = np.concatenate([out_rows, light_m, hidden])
        where = np.full(V_m, -1, np.int64)
        where[receivers] = np.arange(len(receivers))
        for k in range(len(scene.objects)):  # a vertex sharing its row with another's
            v = offsets[k] + np.arange(own[k])
            where[v] = where[out_rows[result.object_vertices[k]]]
        # Pr: (V_m, receivers) every row of the sub-patch mesh as a mean of receivers.
        ii, jj, ww = [light_m], [where[light_m]], [np.ones(len(light_m))]
        for k in range(len(objs_m)):
            P = maps[k].tocoo()
            ii.append(offsets[k] + P.row)
            jj.append(where[offsets[k] + P.col])
            ww.append(P.data)
        Pr = sp.csr_matrix((np.concatenate(ww), (np.concatenate(ii), np.concatenate(jj))),
                           shape=(V_m, len(receivers)))
    columns = len(patches.corners)
    if n:
        eyes, near = hemicube_eyes(positions, normals, patches)
        setup = GatherSetup(patches, resolution, backend, 1024, scene_far(scene))
        if client is None:
            ip, ix, d = gather(setup, eyes[receivers], near[receivers], normals[receivers],
                               chunk)
            F = sp.csr_matrix((d, ix, ip), shape=(len(receivers), columns))
            apply = F.dot
        else:
            from .distributed import gather_distributed

            forms = gather_distributed(client, setup, eyes[receivers], near[receivers],
                                       normals[receivers], chunk)
            apply = forms.dot
    else:  # direct light only: nothing to gather
        F = sp.csr_matrix((len(receivers), columns))
        apply = F.dot
    stats["form factors"] = time.perf_counter() - t
    t = time.perf_counter()
    E_d = E_m[receivers]
    E = E_d
    changes: list[float] = []
    # Each reflection: B = rho E_t / pi per patch (E_t the mean of its corners), gathered
    # as pi F B; a sub-patch's corners: their direct light plus the receivers' indirect
    # light interpolated.
    gain = patches.albedo / 3.0
    c0, c1, c2 = patches.corners.T
    for _ in range(n):
        E_c = E if Pr is None else E_m + Pr @ (E - E_d)
        radiance = gain * (E_c[c0] + E_c[c1] + E_c[c2])
        new = E_d + apply(radiance)
        changes.append(float(np.abs(new - E).sum() / max(np.abs(new).sum(), 1e-300)))
        E = new
        if bounces == "auto" and changes[-1] < tolerance:
            break
    stats["bounces"] = time.perf_counter() - t
    if n and client is not None:  # the form factors come home once, for the result
        F = forms.collect()
        forms.release()
    if not fine and Pr is None:
        return GIResult(positions, normals, E_d, E - E_d, E, result, scene, light_rows, F,
                        patches, len(changes), changes, stats)
    if not fine:  # every row's indirect light interpolated from the gathering subset
        indirect = Pr @ (E - E_d)
        return GIResult(positions, normals, E_m, indirect, E_m + indirect, result, scene,
                        light_rows, F, patches, len(changes), changes, stats)
    # The output rows: ``result``'s (its direct light) and the lights'.
    V = n_obj + len(light_m)
    out_d = np.zeros((V, 3))
    out_d[:n_obj] = np.asarray(result.irradiance).sum(axis=1)
    indirect = E[:V] - E_d[:V]
    lrows = [r - n_obj_m + n_obj for r in light_rows]
    out_pos = np.concatenate([result.positions, positions[light_m]])
    out_nrm = np.concatenate([result.normals, normals[light_m]])
    stats["receivers"] = len(receivers)
    stats["sub-patches"] = len(patches.corners)
    return GIResult(out_pos, out_nrm, out_d, indirect, out_d + indirect, result, scene,
                    lrows, F, patches, len(changes), changes, stats)
