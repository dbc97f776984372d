"""Stages 1, 2 and 4 (perspective mode only): what the camera can see.

Stage 1 culls object bounds against the camera frustum (a light is culled only when its
whole influence volume misses it); stage 2 draws the surviving objects into a depth buffer
from the camera and queries each object's bounding box, dropping objects with no passing
sample; stage 4 drops faces whose plane has the camera behind it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..geometry import box_corners, boxes_in_frusta, camera_matrix

if TYPE_CHECKING:  # annotations only: no import at run time
    from ..scene import Camera

BOX_TRIANGLES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],
                         dtype=np.int32)


def points_in_frustum(mvp: np.ndarray, corners: np.ndarray) -> bool:
    """Whether the convex hull of ``corners`` (K, 3) may intersect the frustum ``mvp``:
    False only when every corner lies outside the same clip plane."""
    homo = np.concatenate([corners, np.ones((len(corners), 1))], axis=1) @ mvp.T
    x, y, z, w = homo.T
    return not ((x > w).all() or (x < -w).all() or (y > w).all() or (y < -w).all()
                or (z < -w).all() or (z > w).all())


def view_cull(camera: Camera, bounds: np.ndarray) -> np.ndarray:
    """Stage 1: (K,) bool, object k's bounds (K, 2, 3) may be seen by the camera."""
    return boxes_in_frusta(camera_matrix(camera)[None], bounds)[0]


def view_occlusion(camera: Camera, objects: list, keep: np.ndarray, backend: str) -> np.ndarray:
    """Stage 2: (K,) bool, object k (among ``keep``) has a visible bounding-box sample
    after every kept object's depth is drawn from the camera."""
    from .. import create_context

    w, h = camera.size
    ctx = create_context(int(w), int(h), backend=backend)
    mvp = camera_matrix(camera).astype(np.float32)
    ctx.depth_test = True
    ctx.color_mask = (False, False, False, False)
    ctx.clear(depth=1.0)
    meshes = {k: ctx.mesh(objects[k].positions, objects[k].triangles) for k in np.flatnonzero(keep)}
    for m in meshes.values():
        ctx.draw(m, mvp=mvp)
    ctx.depth_mask = False
    ctx.depth_func = "<="
    eye = np.asarray(camera.eye, dtype=np.float64)
    visible = np.zeros(len(objects), dtype=bool)
    for k in meshes:
        b = objects[k].bounds
        if (eye >= b[0]).all() and (eye <= b[1]).all():
            visible[k] = True  # the camera is inside the box: its faces are behind it
            continue
        proxy = ctx.mesh(box_corners(b), BOX_TRIANGLES, name=f"bounds:{objects[k].name}")
        q = ctx.query("any_samples_passed")
        with q:
            ctx.draw(proxy, mvp=mvp)
        visible[k] = q.result
    return visible


def backface_cull(eye: np.ndarray, positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Stage 4: (M,) bool, faces whose plane has ``eye`` strictly in front of it."""
    tri = positions[triangles]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return np.einsum("ij,ij->i", np.asarray(eye) - tri[:, 0], n) > 0
