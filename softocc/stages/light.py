"""Stage 3: light source frustum culling, and the light tests of stages 5-7.

A spot or 2D light (angle of influence <= 180 degrees; each side of a two-sided light on
its own) gets a frustum: axis along the side's normal through the light's centre, field of
view = the angle of influence (180 - C at 180, since a projection cannot span 180), near
plane just in front of the light's geometry, far plane ``depth`` beyond it.  Objects
outside every light's frustum leave the array; omni lights and lights wider than 180
degrees skip the stage (and then keep every object).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..geometry import box_corners, boxes_in_frusta, look_at, perspective

if TYPE_CHECKING:  # annotations only: no import at run time
    from ..scene import Light

NDC_CORNERS = np.array([[x, y, z, 1.0] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])


def light_sides(light: Light) -> list[np.ndarray]:
    """Unit emission normals of the light's sides: one for a one-sided 2D or spot light,
    two (opposite) for a two-sided one, none for an omni light."""
    if light.kind == "omni":
        return []
    n = np.asarray(light.normal, dtype=np.float64)
    return [n, -n] if light.two_sided else [n]


def enters_stage3(light: Light) -> bool:
    """Whether the light enters stage 3: a 2D or spot light with angle <= 180 degrees."""
    return light.kind != "omni" and light.angle <= 180.0


def light_frustum(light: Light, normal: np.ndarray, depth: float, c_deg: float) -> np.ndarray:
    """The frustum (4, 4) float64 of one side of a light (see the module docstring)."""
    fov = light.angle if light.angle < 180.0 else 180.0 - c_deg
    half_tan = np.tan(np.radians(fov) / 2)
    center = np.asarray(light.center, dtype=np.float64)
    rel = np.asarray(light.positions, dtype=np.float64) - center
    along = rel @ normal
    radius = np.linalg.norm(rel - np.outer(along, normal), axis=1).max()
    back = radius / half_tan + 1e-9
    near = back + max(along.max(), 0.0) + 1e-6 * (1 + radius)
    apex = center - normal * back
    return perspective(half_tan, near, near + depth) @ look_at(apex, normal)


def frustum_corners(mvp: np.ndarray) -> np.ndarray:
    """World-space corners (8, 3) of the frustum ``mvp``."""
    world = NDC_CORNERS @ np.linalg.inv(mvp).T
    return world[:, :3] / world[:, 3:]


def light_cull(lights: list, bounds: np.ndarray, depth: float, c_deg: float) -> np.ndarray:
    """Stage 3: (K,) bool, object k's bounds (K, 2, 3) lie inside some light's frustum (all
    True when a light skips the stage)."""
    if not lights or any(not enters_stage3(light) for light in lights):
        return np.ones(len(bounds), dtype=bool)
    mvps = np.array([light_frustum(light, n, depth, c_deg)
                     for light in lights for n in light_sides(light)])
    return boxes_in_frusta(mvps, bounds).any(axis=0)


def lit_sides(light: Light, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Per-vertex light tests of stages 5-7: (V,) int, the side of ``light`` that lights
    each receiver (0 = its normal side, 1 = its back side of a two-sided light), or -1 when
    the light's whole bounding box is behind the vertex's plane, the vertex is behind the
    light's plane or outside its angle of influence.  (The seed tests the light's centre,
    which drops a light cutting through the receiver's plane although its upper part still
    lights it; the query hides the lower part, Lambert's formula clips it.)  A spot's cone
    belongs to each point of the light, so the test is conservative: the vertex lies in
    the cone from the apex behind the light (``light_frustum``'s) that holds every point's
    cone; what part of the light reaches it is for the weights and the analytic
    irradiance to say."""
    center = np.asarray(light.center, dtype=np.float64)
    side = np.full(len(points), -1)
    corners = box_corners(light.bounds)
    front_of_vertex = (np.einsum("ij,kj->ik", normals, corners)
                       > np.einsum("ij,ij->i", normals, points)[:, None]).any(axis=1)
    if light.kind == "omni":
        side[front_of_vertex] = 0
        return side
    half = np.radians(min(light.angle, 360.0)) / 2
    rel = np.asarray(light.positions, dtype=np.float64) - center
    for s, n in enumerate(light_sides(light)):
        d = points - center
        along = d @ n
        inside = along > 0
        if light.angle < 180.0:
            # The apex: far enough behind the light that its cone holds the cone of every
            # light point (each point's offset from it lies within the cone).
            h = rel @ n
            radius = np.linalg.norm(rel - np.outer(h, n), axis=1).max()
            back = radius / np.tan(half) + max(-h.min(), 0.0)
            da = d + back * n
            inside &= da @ n >= np.cos(half) * np.linalg.norm(da, axis=1)
        side[front_of_vertex & inside & (side < 0)] = s
    return side
