"""A ray-traced reference that no method here wrote: per-vertex ground truth by stratified
Monte Carlo shadow rays toward each light's triangles (Embree through ``embreex``,
occlusion-only queries; optional extra ``softocc[ray]``).

Two quantities per (vertex, light), each the mean over independent passes with its
standard error (the reference's own noise):

- ``visibility``: the area-uniform unoccluded fraction of the light seen from the vertex
  (the light's front side, over the vertex's upper hemisphere);
- ``irradiance``: E = L * integral of V cos(theta_receiver) cos(theta_light) / r^2 dA over
  the light, in the scene's radiance units times steradians (times the light's color);
  a spot light (angle < 180) emits from each sample only into its cone about the spot's
  axis (the light's normal; about -normal from the back of a two-sided spot), the light
  model of ``softocc.scene.Light`` and ``softocc.lighting.polygon_irradiance``.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: no import at run time
    from .scene import Scene


@dataclass
class Reference:
    """Reference estimates (V, L) and their standard errors over ``passes`` passes."""

    visibility: np.ndarray
    visibility_stderr: np.ndarray
    irradiance: np.ndarray
    irradiance_stderr: np.ndarray
    samples: int
    passes: int


def _occluder_scene(objects: list):
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as e:
        raise ImportError("the ray-traced reference needs Embree: pip install softocc[ray] "
                          f"(embreex); {e}") from None
    scene = rtcore_scene.EmbreeScene()
    tris = [np.asarray(o.positions, np.float64)[np.asarray(o.triangles)] for o in objects]
    if tris:
        TriangleMesh(scene, np.ascontiguousarray(np.concatenate(tris), dtype=np.float32))
    return scene, bool(tris)


def _light_samples(light, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Stratified points on the light: per triangle a jittered sqrt-warped grid with a
    share of ``n`` proportional to its area.  Returns (points (S, 3), unit normals (S, 3),
    weights (S,) summing to the light's area)."""
    tri = np.asarray(light.positions, np.float64)[np.asarray(light.triangles)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1) / 2
    normal = cross / np.maximum(2 * area[:, None], 1e-300)
    share = np.maximum(1, np.round(n * area / area.sum()).astype(int))
    pts, nrm, wts = [], [], []
    for t in range(len(tri)):
        k = int(np.ceil(np.sqrt(share[t])))
        i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
        u = (i.ravel() + rng.random(k * k)) / k
        v = (j.ravel() + rng.random(k * k)) / k
        su = np.sqrt(u)
        b = np.stack([1 - su, su * (1 - v), su * v], axis=1)
        pts.append(b @ tri[t])
        nrm.append(np.repeat(normal[t][None], k * k, axis=0))
        wts.append(np.full(k * k, area[t] / (k * k)))
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(wts)


def reference(scene: Scene, points: np.ndarray, normals: np.ndarray, samples: int = 256,
              passes: int = 4, seed: int = 0, chunk: int = 2048,
              threads: int | None = None) -> Reference:
    """Shadow-ray reference at ``points`` (V, 3) with unit ``normals`` (V, 3) toward every
    light of ``scene`` (occluders: all its objects), with about ``samples`` stratified
    light samples per light and pass; see the module docstring for the quantities.
    Chunks of ``chunk`` vertices run on ``threads`` threads (default: every core; Embree
    and numpy release the GIL); the result does not depend on the thread count."""
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    if samples < 1 or passes < 1:
        raise ValueError(f"samples and passes must be >= 1, got {samples}, {passes}")
    embree, any_occluder = _occluder_scene(list(scene.objects))
    scale = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
    V, L = len(points), len(scene.lights)
    vis = np.zeros((passes, V, L))
    irr = np.zeros((passes, V, L, 3))
    eps = 1e-5 * scale
    origins = points + normals * eps
    threads = threads or os.cpu_count() or 1
    # (chunk, samples, 3) float64 arrays per thread: keep each near 50 MB.
    chunk = max(1, min(chunk, 2 ** 21 // samples))

    def run_chunk(p: int, li: int, light, y: np.ndarray, ny: np.ndarray,
                  w: np.ndarray, v0: int) -> None:
        o = origins[v0:v0 + chunk]
        d = y[None] - o[:, None]  # (C, S, 3)
        r = np.linalg.norm(d, axis=2)
        d /= np.maximum(r, 1e-300)[..., None]
        cos_r = np.einsum("csk,ck->cs", d, normals[v0:v0 + chunk])
        cos_l = -np.einsum("csk,sk->cs", d, ny)
        if light.angle < 180.0:
            # A spot emits only into its cone: per light sample, about the axis on the
            # side the sample shows the vertex.
            cos_axis = -np.einsum("csk,k->cs", d, np.asarray(light.normal, np.float64))
            inside_cone = np.where(cos_l > 0, cos_axis, -cos_axis) >= np.cos(
                np.radians(light.angle) / 2)
        if light.two_sided:
            cos_l = np.abs(cos_l)
        elif light.kind == "omni":
            cos_l = np.maximum(cos_l, 0.0)
        front = (cos_r > 0) & (cos_l > 0)
        if light.angle < 180.0:
            front &= inside_cone
        seen = front.copy()
        if any_occluder and front.any():
            ci, si = np.nonzero(front)
            # Rays start eps along themselves (a ray's t_near): a vertex on the edge of
            # two faces, moved off its own face along its normal, still lies on the
            # other face's plane, and Embree reports that face at t = 0 as an occluder.
            dc = d[ci, si]
            hit = embree.run((o[ci] + dc * eps).astype(np.float32), dc.astype(np.float32),
                             query="OCCLUDED",
                             dists=(r[ci, si] * (1 - 1e-6) - eps).astype(np.float32))
            seen[ci[hit >= 0], si[hit >= 0]] = False
        total = (w[None] * front).sum(axis=1)
        vis[p, v0:v0 + chunk, li] = np.where(
            total > 0, (w[None] * seen).sum(axis=1) / np.maximum(total, 1e-300), 0.0)
        e = (w[None] * seen * cos_r * cos_l / np.maximum(r, 1e-300) ** 2).sum(axis=1)
        irr[p, v0:v0 + chunk, li] = (e * light.intensity)[:, None] * np.asarray(
            light.color, np.float64)[None]

    with ThreadPoolExecutor(threads) as pool:
        for p in range(passes):
            rng = np.random.default_rng([seed, p])
            for li, light in enumerate(scene.lights):
                y, ny, w = _light_samples(light, samples, rng)
                list(pool.map(lambda v0: run_chunk(p, li, light, y, ny, w, v0),  # noqa: B023 - used at once
                              range(0, V, chunk)))

    def stderr(a: np.ndarray) -> np.ndarray:
        return a.std(axis=0, ddof=1) / np.sqrt(passes) if passes > 1 else np.zeros(a.shape[1:])

    return Reference(vis.mean(axis=0), stderr(vis), irr.mean(axis=0), stderr(irr),
                     int(samples), int(passes))
