"""The seed's unfinished global illumination (radiosity) version: diffuse interreflection
gathered with hemicubes rendered through the pipeline.

For every sampled receiver vertex, five 90-degree frusta (the front face and the upper
halves of four side faces of a hemicube along its normal) are drawn with each object
triangle's index encoded in its color; each pixel adds its hemicube delta form factor
(Cohen & Greenberg: dF = dA / (pi (x^2 + y^2 + 1)^2) on the top face,
dF = z dA / (pi (x^2 + z^2 + 1)^2) on a side) to the form factor from the vertex to the
triangle it sees.  Then, with L_t the mean outgoing radiance of triangle t's vertices,
the irradiance is iterated (Jacobi):  E = E_direct + pi * sum_t F[v, t] L_t,  with
L = albedo * E / pi  (Lambertian surfaces), for ``bounces`` bounces.
"""

from __future__ import annotations

import numpy as np

from .stages.frusta import look_at, perspective
from .stages.vertex import cube_axes, form_factor_weights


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


def form_factors(scene, result, resolution: int = 32, backend: str = "soft") -> np.ndarray:  # noqa: ANN001
    """(V, T) form factors from each result row (sampled vertices only; others 0) to each
    object triangle (objects in order, T = all their triangles), from hemicubes of
    ``resolution`` pixels a face."""
    from . import create_context

    objects = list(scene.objects)
    T = sum(len(o.triangles) for o in objects)
    if T >= (1 << 24) - 1:
        raise ValueError(f"{T} triangles do not fit a 24-bit index")
    pos = np.concatenate([np.asarray(o.positions)[np.asarray(o.triangles)].reshape(-1, 3)
                          for o in objects])
    ids = np.repeat(np.arange(1, T + 1), 3)
    rgb = np.stack([(ids >> 16) & 255, (ids >> 8) & 255, ids & 255], axis=1) / 255.0
    ctx = create_context(resolution, resolution, backend=backend)
    mesh = ctx.mesh(pos, np.arange(len(pos)).reshape(-1, 3))
    ctx.depth_test = True
    rows = np.flatnonzero(result.sampled)
    scale = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
    F = np.zeros((len(result.positions), T))
    for r in rows:
        n = result.normals[r]
        mvps = hemicube_frusta(result.positions[r], n, 1e-4 * scale, 2.0 * scale,
                               1e-5 * scale)
        weights = hemicube_weights(mvps, n, resolution)
        for face in range(5):
            w = weights[face]
            ctx.clear(color=(0, 0, 0, 0), depth=1.0)
            ctx.draw(mesh, mvp=mvps[face].astype(np.float32), colors=rgb)
            c = ctx.read_color().astype(np.int64)
            hit = (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]
            seen = hit > 0
            np.add.at(F[r], hit[seen] - 1, w[seen])
    return F


def gather(scene, result, resolution: int = 32, bounces: int = 3,  # noqa: ANN001
           backend: str = "soft") -> np.ndarray:
    """Total irradiance (V, 3) per result row, direct (``result.irradiance`` summed over
    lights) plus ``bounces`` bounces of diffuse interreflection (see the module
    docstring); same units as the direct irradiance."""
    if bounces < 0:
        raise ValueError(f"bounces must be >= 0, got {bounces}")
    F = form_factors(scene, result, resolution, backend)
    direct = result.irradiance.sum(axis=1)
    # Triangle t's vertices as result rows, and its albedo.
    corners = np.concatenate([result.object_vertices[k][np.asarray(o.triangles)]
                              for k, o in enumerate(scene.objects)])
    albedo = np.concatenate([np.repeat(np.asarray(o.material.color, np.float64)[None],
                                       len(o.triangles), axis=0) for o in scene.objects])
    E = direct.copy()
    for _ in range(bounces):
        radiance = albedo * E[corners].mean(axis=1) / np.pi  # (T, 3)
        E = direct + np.pi * F @ radiance
    return E
