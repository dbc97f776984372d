"""Mesh refinement for global illumination: uniform subdivision, crack-free edge splits,
and refinement where the light changes (``global_illumination(refine=...)``)."""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: no import at run time
    from .radiosity import GIResult
    from .scene import Object


def subdivide(obj: Object, max_edge: float) -> Object:
    """``obj`` with every triangle split into 4 at its edges' midpoints (crack-free: the
    midpoint of an edge is shared by both of its triangles; normals and uvs interpolated)
    as many times as its longest edge needs to be at most ``max_edge`` (world units)."""
    pos, tri = np.asarray(obj.positions), np.asarray(obj.triangles)
    longest = np.linalg.norm(pos[tri] - pos[np.roll(tri, 1, axis=1)], axis=2).max()
    levels = max(0, int(np.ceil(np.log2(longest / max_edge)))) if longest > max_edge else 0
    for _ in range(levels):
        obj, _ = split_edges(obj, np.ones(tri.shape, dtype=bool))
        tri = np.asarray(obj.triangles)
    return obj


def split_edges(obj: Object, marked: np.ndarray) -> tuple:
    """``obj`` with the edges ``marked`` split at their midpoints, crack-free.

    ``marked`` (M, 3) bool: edge i of triangle t runs from its corner i to corner i + 1.
    Edges are matched by their end positions, so an edge marked in one triangle is split
    in its neighbour too, also where the two hold separate vertices (a box's faces, split
    normals).  A triangle with two split edges gets its third split too (repeated until
    none is left: only 1-to-2 and 1-to-4 splits, no slivers of a 1-to-3 split); one split
    edge halves the triangle through its opposite corner, three split it into four.  Each
    midpoint is a new vertex per end-vertex pair (position shared, normal and uv
    interpolated from that pair), so no edge ends in the middle of another: no
    T-junctions.  Returns (the object: its first N vertices are ``obj``'s, in order, the
    new ones after them; (N_new, 2) the two vertices each new one lies between)."""
    pos, tri = np.asarray(obj.positions), np.asarray(obj.triangles)
    nrm = np.asarray(obj.normals)
    uv = None if obj.uvs is None else np.asarray(obj.uvs)
    a, b = tri, np.roll(tri, -1, axis=1)  # edge i: corner i -> corner i + 1
    # Edges by their ends' positions (not indices): one id per geometric edge.
    _, where = np.unique(pos, axis=0, return_inverse=True)
    where = where.reshape(-1)
    ends = np.sort(np.stack([where[a], where[b]], axis=-1).reshape(-1, 2), axis=1)
    _, edge = np.unique(ends, axis=0, return_inverse=True)
    edge = edge.reshape(tri.shape)
    split = np.zeros(edge.max() + 1, dtype=bool)
    split[edge[np.asarray(marked, dtype=bool)]] = True
    while True:
        two = split[edge].sum(axis=1) == 2
        if not two.any():
            break
        split[edge[two]] = True
    m = split[edge]  # (M, 3)
    # The midpoints: one vertex per (sorted) pair of end vertices.
    pairs = np.sort(np.stack([a[m], b[m]], axis=1), axis=1)
    uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
    mid = np.full(tri.shape, -1, dtype=np.int64)
    mid[m] = len(pos) + inv.reshape(-1)
    n = nrm[uniq].sum(axis=1)
    new_pos = np.concatenate([pos, pos[uniq].mean(axis=1)])
    new_nrm = np.concatenate([nrm, n / np.linalg.norm(n, axis=1, keepdims=True)])
    new_uv = None if uv is None else np.concatenate([uv, uv[uniq].mean(axis=1)])
    count = m.sum(axis=1)
    out = [tri[count == 0]]
    one = np.flatnonzero(count == 1)
    i = np.argmax(m[one], axis=1)  # the split edge: corners i, i + 1; i + 2 opposite
    c0, c1, c2 = (tri[one, (i + s) % 3] for s in range(3))
    h = mid[one, i]
    out += [np.stack([c0, h, c2], axis=1), np.stack([h, c1, c2], axis=1)]
    full = count == 3
    t0, t1, t2 = tri[full].T
    ab, bc, ca = mid[full].T
    out += [np.stack(t, axis=1) for t in
            ((t0, ab, ca), (ab, t1, bc), (ca, bc, t2), (ab, bc, ca))]
    triangles = np.concatenate(out).astype(np.int32)
    return (dataclasses.replace(obj, positions=new_pos, triangles=triangles,
                                normals=new_nrm, uvs=new_uv), uniq)


def refine_levels(gi: GIResult, tol: float, depth: int, direct_pass, solve) -> GIResult:
    """``gi`` refined where the light changes (see ``global_illumination``'s ``refine``):
    ``direct_pass(scene)`` samples a refined scene's direct light, ``solve(scene,
    result)`` gathers its interreflection once, on the last level's mesh.

    Between levels only the direct light is sampled: the total at a new vertex is its
    sampled direct light plus the mean of the indirect light at the two vertices it lies
    between (interreflected light varies slowly; the gather runs once, at the end).  The
    direct pass samples every vertex of each level, the old ones too: ``sample`` draws the
    refined meshes as occluders (their split edges rasterize at other, rounded
    midpoints), so an old vertex's counts are not bit for bit those it had, and the pass
    is a few per cent of the gather.  The hemicubes too run for every vertex: each sees
    the patches that were split."""
    from .scene.model import Scene

    t = time.perf_counter()
    scene, result = gi.scene, gi.result
    rows = result.object_vertices
    scale = tol * max(gi.total[:len(result.positions)].sum(axis=1).mean(), 1e-300)
    indirect = [gi.indirect[r] for r in rows]  # per object vertex, (N_k, 3)
    direct = [gi.direct[r].sum(axis=1) for r in rows]
    counts = [len(result.positions)]
    for _ in range(depth):
        objects, split = [], False
        for k, o in enumerate(scene.objects):
            tri = np.asarray(o.triangles)
            e = direct[k] + indirect[k].sum(axis=1)
            a, b = tri, np.roll(tri, -1, axis=1)
            marked = np.maximum(np.abs(direct[k][a] - direct[k][b]),
                                np.abs(e[a] - e[b])) > scale
            if marked.any():
                o, parents = split_edges(o, marked)
                indirect[k] = np.concatenate([indirect[k], indirect[k][parents].mean(axis=1)])
                split = True
            objects.append(o)
        if not split:
            break
        scene = Scene(tuple(objects), scene.lights, scene.camera, scene.source)
        result = direct_pass(scene)
        e_d = np.asarray(result.irradiance).sum(axis=(1, 2))
        direct = [e_d[r] for r in result.object_vertices]
        counts.append(len(result.positions))
    if len(counts) == 1:
        gi.stats["refine vertices"] = counts
        return gi
    seconds = time.perf_counter() - t
    out = solve(scene, result)
    out.stats = {"coarse": sum(gi.stats.values()), "refine direct": seconds, **out.stats,
                 "refine vertices": counts}
    return out


def split_with_map(obj: Object, marked: np.ndarray) -> tuple:
    """``split_edges(obj, marked)`` with its interpolation: returns (the object, the
    scipy CSR (N', N) matrix whose row i gives new vertex i as a weighted mean of
    ``obj``'s N vertices: the identity on the first N, (1/2, 1/2) on each midpoint)."""
    import scipy.sparse as sp

    n = len(obj.positions)
    out, parents = split_edges(obj, marked)
    m = len(parents)
    mid = sp.csr_matrix((np.full(2 * m, 0.5), parents.reshape(-1),
                         np.arange(0, 2 * m + 1, 2)), shape=(m, n))
    return out, sp.vstack([sp.identity(n, format="csr"), mid]).tocsr()


def split_longer(obj: Object, max_edge: float) -> tuple:
    """``obj`` with every edge longer than ``max_edge`` (world units) split, again and
    again until none is (``split_edges``: crack-free), and its interpolation matrix
    (``split_with_map``, composed over the rounds: (N', N))."""
    import scipy.sparse as sp

    P = sp.identity(len(obj.positions), format="csr")
    while True:
        pos, tri = np.asarray(obj.positions), np.asarray(obj.triangles)
        marked = np.linalg.norm(pos[tri] - pos[np.roll(tri, -1, axis=1)], axis=2) > max_edge
        if not marked.any():
            return obj, P
        obj, Q = split_with_map(obj, marked)
        P = (Q @ P).tocsr()


def median_edge(objects: tuple) -> float:
    """The median edge length of the triangles of ``objects`` (world units)."""
    lengths = [np.linalg.norm(np.asarray(o.positions)[np.asarray(o.triangles)]
                              - np.asarray(o.positions)[np.roll(o.triangles, -1, axis=1)],
                              axis=2).reshape(-1) for o in objects]
    return float(np.median(np.concatenate(lengths))) if lengths else 0.0
