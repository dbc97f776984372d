"""The meshes global illumination solves on, beside the scene's own: hidden element
receivers (long edges split for the solve only), emitter sub-patches lit by their own
sampled direct light, and the subset of rows that gathers on large scenes (the rest
interpolated).  ``softocc.radiosity.global_illumination`` uses them (docs/gi.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: no import at run time
    from .scene import Scene

# The solve's own meshes (global_illumination's ``elements`` and ``emitter_split``):
# elements="auto" splits, for the solve only, every edge longer than ELEMENT_RATIO x the
# median edge length of the scene's triangles (a box of 12 triangles amid 0.125 wall
# quads); emitter_split="auto" splits every patch into four sub-patches (tolerance
# EMITTER_TOLERANCE = 0: the sub-patches carry the linear variation of the indirect light
# too, which no midpoint test of the direct light sees) while the scene has at most
# EMITTER_AUTO_MAX object triangles.
ELEMENT_RATIO = 2.0
EMITTER_TOLERANCE = 0.0
EMITTER_AUTO_MAX = 65536
# gather_at="auto": above GATHER_AUTO_MIN object rows only about GATHER_AUTO of them
# gather (gather_subset), the others' indirect light interpolated from their
# GATHER_NEIGHBOURS nearest gathering rows.
GATHER_AUTO_MIN = 16384
GATHER_AUTO = 1024
GATHER_NEIGHBOURS = 6


@dataclass
class Rows:
    """Receiver rows of the solve's own meshes: one per object vertex, objects in order
    (what ``_patches`` reads of a ``SampleResult``)."""

    positions: np.ndarray
    normals: np.ndarray
    object_vertices: list[np.ndarray]


def emitter_mesh(objects: tuple, lights: tuple, tolerance: float, direct_pass) -> tuple:
    """The sub-patches of ``objects``' triangles and their direct light.

    Every edge is split once and the split scene's direct light sampled
    (``direct_pass(scene)``); then only the edges whose midpoint's direct irradiance
    (summed over the channels) departs from the mean of its ends' by more than
    ``tolerance`` x the mean direct irradiance stay split (``split_edges``: crack-free;
    ``tolerance`` 0: all).  Returns (the split objects, their interpolation matrices
    (N_m, N), their direct irradiance per vertex (N_m, 3))."""
    import scipy.sparse as sp

    from .refine import split_edges
    from .scene.model import Scene as SceneT

    full = [split_edges(o, np.ones(np.asarray(o.triangles).shape, dtype=bool))
            for o in objects]
    res = direct_pass(SceneT(tuple(f[0] for f in full), lights, None, None))
    e_rows = np.asarray(res.irradiance).sum(axis=1)
    scale = tolerance * max(float(e_rows.sum(axis=1).mean()), 1e-300)
    out, maps, direct = [], [], []
    for k, o in enumerate(objects):
        e_full = e_rows[res.object_vertices[k]]
        n = len(o.positions)
        pairs_full = full[k][1]  # (M, 2) sorted end pairs, in np.unique's order

        def midpoint(pairs, n=n, pairs_full=pairs_full):
            key = pairs.min(axis=1).astype(np.int64) * n + pairs.max(axis=1)
            ref = pairs_full[:, 0].astype(np.int64) * n + pairs_full[:, 1]
            return n + np.searchsorted(ref, key)

        tri = np.asarray(o.triangles)
        ends = np.stack([tri, np.roll(tri, -1, axis=1)], axis=-1)  # (M, 3, 2)
        mid = midpoint(ends.reshape(-1, 2)).reshape(tri.shape)
        departure = np.abs(e_full[mid] - 0.5 * (e_full[tri] + e_full[np.roll(tri, -1, axis=1)]))
        marked = departure.sum(axis=-1) > scale if tolerance > 0 else np.ones(tri.shape, bool)
        o_m, parents = split_edges(o, marked)
        m = len(parents)
        Q = sp.vstack([sp.identity(n, format="csr"), sp.csr_matrix(
            (np.full(2 * m, 0.5), parents.reshape(-1), np.arange(0, 2 * m + 1, 2)),
            shape=(m, n))]).tocsr()
        out.append(o_m)
        maps.append(Q)
        direct.append(np.concatenate([e_full[:n], e_full[midpoint(parents)]]))
    return tuple(out), maps, direct


def gather_subset(positions: np.ndarray, normals: np.ndarray, scene: Scene,
                  most: int) -> tuple:
    """About ``most`` of the rows ``positions`` / ``normals`` (V, 3) that gather, and the
    scipy CSR (V, S) interpolation of every row's indirect light from them.

    The subset: one row per cell of a cubic lattice of side h = sqrt(A / most) (A the
    objects' area) and per signed dominant axis of the normal (a box's faces and a thin
    wall's two sides keep their own), the row nearest the mean of the cell's rows (ties
    to the lower index).
    A row's indirect light is the weighted mean of its GATHER_NEIGHBOURS nearest subset
    rows, weights max(n . n_s, 0) ^ 4 / (d^2 + (h / 4)^2) (the nearest one's alone where
    every weight is 0)."""
    import scipy.sparse as sp
    from scipy.spatial import cKDTree

    area = 0.0
    for o in scene.objects:
        p = np.asarray(o.positions)[np.asarray(o.triangles)]
        area += float(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]),
                                     axis=1).sum() / 2)
    h = np.sqrt(area / most)
    lo = positions.min(axis=0)
    cell = np.floor((positions - lo) / h).astype(np.int64)
    axis = np.argmax(np.abs(normals), axis=1)
    side = 2 * axis + (normals[np.arange(len(normals)), axis] > 0)  # the dominant axis, signed
    key = np.concatenate([cell, side[:, None]], axis=1)
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    G = group.max() + 1
    count = np.bincount(group, minlength=G)
    sums = np.stack([np.bincount(group, positions[:, c], minlength=G) for c in range(3)], 1)
    mean = sums.astype(np.float64) / count[:, None]
    d = np.linalg.norm(positions - mean[group], axis=1)
    order = np.lexsort((np.arange(len(d)), d, group))  # by cell, then distance, index
    first = np.ones(len(order), dtype=bool)
    first[1:] = group[order[1:]] != group[order[:-1]]
    subset = np.sort(order[first])
    k = min(GATHER_NEIGHBOURS, len(subset))
    dist, idx = cKDTree(positions[subset]).query(positions, k=k)
    dist, idx = dist.reshape(len(positions), k), idx.reshape(len(positions), k)
    facing = np.maximum(np.einsum("vc,vkc->vk", normals, normals[subset][idx]), 0.0) ** 4
    w = facing / (dist * dist + (h / 4) ** 2)
    none = w.sum(axis=1) <= 0
    w[none, 0] = 1.0
    w /= w.sum(axis=1, keepdims=True)
    own = np.full(len(positions), -1)
    own[subset] = np.arange(len(subset))
    w[subset] = 0.0  # a subset row keeps its own gathered light
    w[subset, 0] = 1.0
    idx[subset, 0] = own[subset]
    rows = np.repeat(np.arange(len(positions)), k)
    P = sp.csr_matrix((w.reshape(-1), (rows, idx.reshape(-1))),
                      shape=(len(positions), len(subset)))
    P.eliminate_zeros()
    return subset, P


def uses_solve_meshes(scene: Scene) -> bool:
    """Whether ``global_illumination``'s defaults (``elements`` and ``emitter_split``
    "auto", no ``result`` given) solve on meshes of their own for ``scene``: then they
    run their own direct passes, and a ``result`` given would turn them off."""
    triangles = sum(len(o.triangles) for o in scene.objects)
    if triangles <= EMITTER_AUTO_MAX:
        return True
    objects = element_objects(scene, "auto")
    return [len(o.positions) for o in objects] != [len(o.positions) for o in scene.objects]


def element_objects(scene: Scene, elements: float | str | None) -> tuple:
    """``scene``'s objects with every edge longer than ``elements`` split (auto:
    ``ELEMENT_RATIO`` x the median edge; None: as they are)."""
    from .refine import median_edge, split_longer

    edge = (ELEMENT_RATIO * median_edge(scene.objects)) if elements == "auto" else elements
    if edge is None:
        return scene.objects
    return tuple(split_longer(o, float(edge))[0] for o in scene.objects)
