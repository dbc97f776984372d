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
from .stages.vertex import cube_axes


def hemicube_weights(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Delta form factors of an R x R face of the unit hemicube: (top (R, R), side (R, R))
    indexed [row, col] with row 0 at the bottom; a side face's rows run from the horizon
    (z = -1, below it, weight 0) to the top (z = 1)."""
    c = (np.arange(resolution) + 0.5) / resolution * 2 - 1
    X, Y = np.meshgrid(c, c)
    dA = (2.0 / resolution) ** 2
    top = dA / (np.pi * (X * X + Y * Y + 1) ** 2)
    # On a side face the image's y is the height above the surface.
    side = np.where(Y > 0, Y * dA / (np.pi * (X * X + Y * Y + 1) ** 2), 0.0)
    return top, side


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
    top, side = hemicube_weights(resolution)
    rows = np.flatnonzero(result.sampled)
    scale = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
    F = np.zeros((len(result.positions), T))
    near = 1e-4 * scale
    far = 2.0 * scale
    proj = perspective(1.0, near, far)
    for r in rows:
        p = result.positions[r]
        n = result.normals[r]
        eye = p + n * (1e-5 * scale)
        axes = cube_axes(n[None])[0]
        for face in range(5):
            if face == 0:
                view = look_at(eye, axes[0], axes[1])
                w = top
            else:
                view = look_at(eye, axes[face], n)  # up = the normal: row 0 = below
                w = side
            ctx.clear(color=(0, 0, 0, 0), depth=1.0)
            ctx.draw(mesh, mvp=(proj @ view).astype(np.float32), colors=rgb)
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
